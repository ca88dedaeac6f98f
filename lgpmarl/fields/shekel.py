"""WQP benchmark: Shekel fields with 1-4 peaks placed anywhere on the water."""

from __future__ import annotations

import torch

from lgpmarl.lake import Lake

MAX_PEAKS = 4


def shekel_fields(lake: Lake, batch: int, generator: torch.Generator) -> torch.Tensor:
    """Return ``batch`` Shekel fields (batch, H, W) in [0, 1] over water, 0 on land.

    f(p) = sum_i 1 / (c_i + ||p - a_i||^2) with p scaled so the map's longer side spans [0, 10]
    (one scale for both axes keeps the peaks round), c_i ~ U(0.5, 1.5) and the peak centres a_i
    drawn uniformly inside water cells. The field is then min-max normalised over the water
    (the paper's z-score before it does not change the result).
    """
    gdev = generator.device
    h, w = lake.shape
    scale = 10.0 / max(h, w)
    n_peaks = torch.randint(1, MAX_PEAKS + 1, (batch,), generator=generator, device=gdev)
    active = torch.arange(MAX_PEAKS, device=gdev) < n_peaks[:, None]  # (B, P)
    water = lake.water.to(gdev).float()
    cell = torch.randint(0, water.shape[0], (batch, MAX_PEAKS), generator=generator, device=gdev)
    jitter = torch.rand(batch, MAX_PEAKS, 2, generator=generator, device=gdev) - 0.5
    centres = (water[cell] + jitter) * scale  # (B, P, 2)
    c = 0.5 + torch.rand(batch, MAX_PEAKS, generator=generator, device=gdev)

    rows = torch.arange(h, device=gdev, dtype=torch.float32)
    cols = torch.arange(w, device=gdev, dtype=torch.float32)
    grid = torch.stack(torch.meshgrid(rows, cols, indexing="ij"), -1).reshape(-1, 2) * scale
    d2 = ((grid[None, :, None, :] - centres[:, None]) ** 2).sum(-1)  # (B, HW, P)
    f = (active[:, None] / (c[:, None] + d2)).sum(-1).reshape(batch, h, w)
    return normalise_over_water(f.to(lake.device), lake.nav)


def normalise_over_water(f: torch.Tensor, nav: torch.Tensor) -> torch.Tensor:
    """Min-max normalise each field of (B, H, W) over the water cells; land is set to 0."""
    big = torch.finfo(f.dtype).max
    lo = torch.where(nav, f, big).amin((-2, -1), keepdim=True)
    hi = torch.where(nav, f, -big).amax((-2, -1), keepdim=True)
    out = (f - lo) / (hi - lo).clamp_min(1e-12)
    return torch.where(nav, out.clamp(0, 1), 0.0)
