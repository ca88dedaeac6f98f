"""Algae-bloom benchmark: particle blooms advected by a vortex current and pushed off the shore."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from lgpmarl.lake import Lake, clip_cells

MAX_BLOOMS = 5
PARTICLES = (81, 99)  # particles per bloom, inclusive range
SPREAD = (3.0, 7.0)  # variance of a bloom's initial Gaussian cloud, px^2
MAX_ADVECTION_STEPS = 50  # the mission starts after U{0..this} steps of drift
DT = (0.1, 0.2)
SHORE_GAIN = 2.0
SMOOTH_SIGMA = 0.8


def gaussian_kernel(sigma: float, device: torch.device) -> torch.Tensor:
    """A normalised 2-D Gaussian kernel (1, 1, k, k) covering +-3 sigma."""
    half = max(1, math.ceil(3 * sigma))
    x = torch.arange(-half, half + 1, device=device, dtype=torch.float32)
    g = torch.exp(-(x**2) / (2 * sigma**2))
    k = g[:, None] * g[None, :]
    return (k / k.sum())[None, None]


def smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian-smooth a (B, H, W) stack with zero padding."""
    k = gaussian_kernel(sigma, x.device)
    return F.conv2d(x[:, None], k, padding=k.shape[-1] // 2)[:, 0]


def shore_push(nav: torch.Tensor) -> torch.Tensor:
    """(H, W, 2) field pointing from the shore into the water: the gradient of the smoothed map."""
    soft = smooth(nav.float()[None], 1.0)[0]
    gr, gc = torch.gradient(soft)
    return torch.stack((gr, gc), -1)


def _alive(pos: torch.Tensor, alive: torch.Tensor, nav: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cells of the particles and their alive mask after dropping those off the water."""
    cell, inside = clip_cells(pos.round().long(), nav.shape)
    return cell, alive & inside & nav[cell[..., 0], cell[..., 1]]


def _raster(cell: torch.Tensor, alive: torch.Tensor, nav: torch.Tensor) -> torch.Tensor:
    b = cell.shape[0]
    h, w = nav.shape
    flat = (cell[..., 0] * w + cell[..., 1]).reshape(b, -1)
    density = torch.zeros(b, h * w, device=cell.device)
    density.scatter_add_(1, flat, alive.reshape(b, -1).float())
    return smooth(density.reshape(b, h, w), SMOOTH_SIGMA) * nav


def algae_fields(lake: Lake, batch: int, generator: torch.Generator) -> torch.Tensor:
    """Return ``batch`` algae-bloom fields (batch, H, W) in [0, 1] over water, 0 on land.

    1-5 blooms of 81-99 particles start at random water cells, drift with the vortex current
    for a random number of steps (any stage of dispersion), are rasterised, smoothed with a
    Gaussian (sigma 0.8) and normalised by the field's maximum.
    """
    g, dev = generator, generator.device
    nav = lake.nav.to(dev)
    h, w = nav.shape
    n_blooms = torch.randint(1, MAX_BLOOMS + 1, (batch, 1), generator=g, device=dev)
    n_part = torch.randint(PARTICLES[0], PARTICLES[1] + 1, (batch, MAX_BLOOMS, 1), generator=g, device=dev)
    exists = (torch.arange(MAX_BLOOMS, device=dev) < n_blooms)[..., None] & (
        torch.arange(PARTICLES[1], device=dev) < n_part
    )  # (B, blooms, particles)
    water = lake.water.to(dev).float()
    centre = water[torch.randint(0, water.shape[0], (batch, MAX_BLOOMS), generator=g, device=dev)]
    spread = SPREAD[0] + (SPREAD[1] - SPREAD[0]) * torch.rand(batch, MAX_BLOOMS, 1, 1, generator=g, device=dev)
    noise = torch.randn(batch, MAX_BLOOMS, PARTICLES[1], 2, generator=g, device=dev)
    pos = (centre[:, :, None] + spread.sqrt() * noise).reshape(batch, -1, 2)
    alive = exists.reshape(batch, -1)
    cell, alive = _alive(pos, alive, nav)
    initial = _raster(cell, alive, nav)

    steps = torch.randint(0, MAX_ADVECTION_STEPS + 1, (batch, 1), generator=g, device=dev)
    dt = DT[0] + (DT[1] - DT[0]) * torch.rand(batch, 1, 1, generator=g, device=dev)
    push = shore_push(nav) * SHORE_GAIN
    centre_map = torch.tensor([h / 2, w / 2], device=dev)
    for t in range(MAX_ADVECTION_STEPS):
        moving = (t < steps)[..., None]  # (B, 1, 1): missions still drifting
        rel = pos - centre_map
        r = rel.norm(dim=-1, keepdim=True).clamp_min(1.0)
        jitter = torch.rand(pos.shape, generator=g, device=dev)
        vortex = torch.stack((-rel[..., 1], rel[..., 0]), -1) / r + jitter
        gain = torch.rand(pos.shape[:-1] + (1,), generator=g, device=dev)
        velocity = vortex.clamp(-1, 1) * gain + push[cell[..., 0], cell[..., 1]]
        pos = torch.where(moving, pos + dt * velocity, pos)
        cell, alive = _alive(pos, alive, nav)

    field = _raster(cell, alive, nav)
    # A mission whose particles all left the water keeps its undispersed bloom.
    empty = field.amax((-2, -1), keepdim=True) <= 0
    field = torch.where(empty, initial, field)
    field = field / field.amax((-2, -1), keepdim=True).clamp_min(1e-12)
    return field.clamp(0, 1).to(lake.device)
