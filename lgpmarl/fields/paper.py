"""The ``paper`` scenario: the field generators behind the paper's tables (REFERENCE.md, "Scenarios").

Narrower than the paper's text: two algae blooms seeded in the lake's middle band, drifted one
step; WQP peaks placed with the row/col scaling of the environment that produced the tables (so
the south of the lake never holds a maximum). Batched over missions and particles, no loops.
"""

from __future__ import annotations

import torch

from lgpmarl.fields.algae import smooth
from lgpmarl.fields.shekel import normalise_over_water
from lgpmarl.lake import Lake, clip_cells

BLOOM_PARTICLES = 100
BLOOM_VARIANCES = (7.0, 3.0)  # px^2, first and second bloom
DRIFT_DT = 0.2
SHORE_GAIN = 2.0
SMOOTH_SIGMA = 0.8
MAX_PEAKS = 4
MAX_REDRAWS = 16  # missions whose bloom missed the water entirely are drawn again


def shore_correction(nav: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(H, W) corrections subtracted from a particle's row and col on its cell.

    Twice the map's one-cell difference, ``2 (g[i, j] - g[i, j-1])`` for the row and
    ``2 (g[i, j] - g[i-1, j])`` for the col (cells beyond the map count as land): the
    environment behind the paper pairs each axis with the other's difference, and so does this.
    """
    g = nav.float()
    left = torch.nn.functional.pad(g, (1, 0))[:, :-1]  # g[i, j-1]
    up = torch.nn.functional.pad(g, (0, 0, 1, 0))[:-1]  # g[i-1, j]
    return SHORE_GAIN * (g - left), SHORE_GAIN * (g - up)


def _cells(pos: torch.Tensor, nav: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Truncated cells of particles (..., 2) and whether they lie on water inside the map."""
    cell, inside = clip_cells(pos.trunc().long(), nav.shape)
    return cell, inside & nav[cell[..., 0], cell[..., 1]]


def _drift(pos: torch.Tensor, alive: torch.Tensor, nav: torch.Tensor, g: torch.Generator):
    """One step of the bloom dynamics for particles (B, P, 2); returns positions and alive mask."""
    h, w = nav.shape
    dev = pos.device
    cell, _ = _cells(pos, nav)
    corr_row, corr_col = shore_correction(nav)
    c_row, c_col = corr_row[cell[..., 0], cell[..., 1]], corr_col[cell[..., 0], cell[..., 1]]
    centre = torch.tensor([h / 2, w / 2], device=dev)
    r = (pos - centre + 1e-6).norm(dim=-1)
    jitter = torch.rand(pos.shape, generator=g, device=dev)
    vortex = torch.stack((-(pos[..., 1] - w / 2), pos[..., 0] - h / 2), -1) / r[..., None] + jitter
    open_water = ((c_row == 0) | (c_col == 0))[..., None]  # the current stops on shore cells
    gain = torch.rand(pos.shape, generator=g, device=dev)
    velocity = torch.where(open_water, vortex, 0.0).clamp(-1, 1) * gain
    limit = torch.tensor([h - 1, w - 1], device=dev, dtype=pos.dtype)
    moved = torch.minimum(pos.clamp_min(0), limit) - torch.stack((c_row, c_col), -1) + DRIFT_DT * velocity
    _, on = _cells(moved, nav)
    return moved, alive & on


def _bloom_draw(lake: Lake, batch: int, g: torch.Generator) -> torch.Tensor:
    dev = g.device
    nav = lake.nav.to(dev)
    h, w = nav.shape
    n_blooms = len(BLOOM_VARIANCES)
    rows = torch.randint(int(h / 4), int(3 * h / 4), (batch, n_blooms), generator=g, device=dev)
    cols = torch.randint(int(w / 2), int(2 * w / 3), (batch, n_blooms), generator=g, device=dev)
    centre = torch.stack((rows, cols), -1).float()  # (B, blooms, 2)
    spread = torch.tensor(BLOOM_VARIANCES, device=dev).sqrt()[None, :, None, None]
    noise = torch.randn(batch, n_blooms, BLOOM_PARTICLES, 2, generator=g, device=dev)
    pos = (centre[:, :, None] + spread * noise).reshape(batch, -1, 2)
    _, alive = _cells(pos, nav)
    pos, alive = _drift(pos, alive, nav, g)
    cell, _ = _cells(pos, nav)
    flat = (cell[..., 0] * w + cell[..., 1]).masked_fill(~alive, h * w)  # dead particles go to a spare slot
    occupancy = torch.zeros(batch, h * w + 1, device=dev).scatter_(1, flat, 1.0)[:, :-1]
    return smooth(occupancy.reshape(batch, h, w), SMOOTH_SIGMA) * nav


def paper_algae_fields(lake: Lake, batch: int, generator: torch.Generator) -> torch.Tensor:
    """``batch`` algae fields of the paper's scenario (batch, H, W), 0 on land, not renormalised.

    Two blooms of 100 particles, N(centre, 7 I) and N(centre, 3 I), centres drawn with row in
    [H/4, 3H/4) and col in [W/2, 2W/3); particles off the water are dropped; one step of drift;
    the occupancy map smoothed with a Gaussian (sigma 0.8), times the map. A mission whose
    particles all missed the water (a centre deep in land on an unusual map) is drawn again.
    """
    field = _bloom_draw(lake, batch, generator)
    for _ in range(MAX_REDRAWS):
        empty = (field.amax((-2, -1)) <= 0).nonzero()[:, 0]
        if empty.numel() == 0:
            break
        field[empty] = _bloom_draw(lake, empty.numel(), generator)
    else:
        raise ValueError("the paper's algae blooms never reach this map's water; use benchmark.scenario=open")
    return field.clamp(0, 1).to(lake.device)


def paper_shekel_fields(lake: Lake, batch: int, generator: torch.Generator) -> torch.Tensor:
    """``batch`` WQP fields of the paper's scenario (batch, H, W) in [0, 1] over water, 0 on land.

    1-4 Shekel peaks, f(p) = sum_i 1 / (c_i + ||q(p) - a_i||^2), c_i ~ U(0.5, 1.5), with the
    point scaled as q = (col / H * 10, row / W * 10) and the peaks drawn as
    a_i = (U(0.1, 1) * 10 W / H, U(0.1, 1) * 10); min-max normalised over the water.
    """
    g, dev = generator, generator.device
    h, w = lake.shape
    n_peaks = torch.randint(1, MAX_PEAKS + 1, (batch,), generator=g, device=dev)
    active = torch.arange(MAX_PEAKS, device=dev) < n_peaks[:, None]  # (B, P)
    u = 0.1 + 0.9 * torch.rand(batch, MAX_PEAKS, 2, generator=g, device=dev)
    peaks = u * torch.tensor([10 * w / h, 10.0], device=dev)
    c = 0.5 + torch.rand(batch, MAX_PEAKS, generator=g, device=dev)
    rows = torch.arange(h, device=dev, dtype=torch.float32)
    cols = torch.arange(w, device=dev, dtype=torch.float32)
    r, k = torch.meshgrid(rows, cols, indexing="ij")
    q = torch.stack((k / h * 10, r / w * 10), -1).reshape(-1, 2)  # (HW, 2)
    d2 = ((q[None, :, None] - peaks[:, None]) ** 2).sum(-1)  # (B, HW, P)
    f = (active[:, None] / (c[:, None] + d2)).sum(-1).reshape(batch, h, w)
    return normalise_over_water(f.to(lake.device), lake.nav)
