"""A global GP per mission over all its samples (the PSO baseline's model and the comparison)."""

from __future__ import annotations

from dataclasses import replace

import torch

from lgpmarl.gp import exact
from lgpmarl.gp.core import KernelConfig
from lgpmarl.gp.exact import Hypers
from lgpmarl.gp.local import SampleModel
from lgpmarl.lake import Lake

#: The global GP of the PSO baseline on the paper's grid (px of 290 m): C(1.0) * RBF(100, bounds
#: (0.5, 1e4)), noise 1e-3, fitted by 3 Adam steps per step from where the last step left it, with no
#: profile-likelihood grid (a grid over the bounds jumps to the degenerate maximum at the lengthscale
#: bound: a huge output scale and a flat mean; the docs' performance page has the measurements).
GLOBAL_KERNEL = KernelConfig(lengthscale=100.0, lengthscale_bounds=(0.5, 1e4), noise=1e-3, grid=0, steps=3,
                             outputscale_max=1e5, optimizer="adam")
#: The same lengthscales in metres (29 km, bounds 145 m and 2 900 km).
GLOBAL_LENGTHSCALE_M = (29_000.0, 145.0, 2_900_000.0)
#: Test points x samples x missions per prediction chunk (float64: 32 MB a tensor).
TEST_ELEMENTS = 1 << 22


def global_kernel(lake: Lake, base: KernelConfig = GLOBAL_KERNEL) -> KernelConfig:
    """``base`` with the global GP's lengthscales in metres converted to ``lake``'s cells (unchanged on 58x38)."""
    start, lo, hi = (lake.cells(m) for m in GLOBAL_LENGTHSCALE_M)
    return replace(base, lengthscale=start, lengthscale_bounds=(lo, hi))


class GlobalGP(SampleModel):
    """One exact GP per mission trained on every distinct sample; predicts every water cell.

    Same interface as ``LocalGPs``. Its cost grows cubically with the number of samples.
    """

    def __init__(self, lake: Lake, batch: int, kernel: KernelConfig | None = None,
                 dtype: torch.dtype = torch.float64):
        self._init_store(lake, batch, dtype)
        self.kernel = kernel = global_kernel(lake) if kernel is None else kernel
        self.hypers = Hypers(batch, kernel, lake.device, dtype)
        self._water = lake.water.to(dtype)  # distances from the samples' cells per update: no n_water^2 matrix
        self.mu = torch.zeros(batch, lake.n_water, device=lake.device)
        self.sigma = torch.ones(batch, lake.n_water, device=lake.device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        mask = self._forget(mask)
        self.hypers.reset(mask)
        self.mu = torch.where(mask[:, None], 0.0, self.mu)
        self.sigma = torch.where(mask[:, None], 1.0, self.sigma)

    def observe(self, cells: torch.Tensor, values: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
        """Add samples; refit and re-predict the missions that got a new one. Returns (B,) mask."""
        changed = self.store(cells, values, valid).any(1)
        missions = changed.nonzero()[:, 0]
        if missions.numel() == 0:
            return changed
        order, valid_slots = exact.pack(self.sampled[missions])
        x = self._water[order]  # (M, n, 2) the samples' cells (padding slots: any cell, masked by the noise)
        d2 = exact.sq_dist(x, x)
        y = torch.where(valid_slots, torch.gather(self.values[missions], 1, order), 0.0)
        noise = exact.padded_noise(valid_slots, self.kernel.noise, self.dtype)
        raw = self.hypers.raw[missions]
        if not self.kernel.warm_start:
            raw = self.hypers.initial().expand_as(raw)
        raw = exact.fit(raw, d2, y, noise, valid_slots.sum(1), self.hypers, self.kernel.steps, self.kernel.lr)
        self.hypers.raw[missions] = raw
        posterior = exact.Posterior(raw, d2, y, noise, self.hypers)
        # The test cells in chunks: (M, n, n_water) float64 on a 6 636-cell lake would be ~0.13 GB a tensor.
        chunk = max(1, TEST_ELEMENTS // (x.shape[0] * x.shape[1]))
        mu, sigma = self.mu.clone(), self.sigma.clone()  # new maps: the last step's may be held elsewhere
        for start in range(0, self._water.shape[0], chunk):
            cells = slice(start, start + chunk)
            mean, std = posterior.at(exact.sq_dist(x, self._water[cells]))
            mu[missions, cells], sigma[missions, cells] = mean.float(), std.float()
        self.mu, self.sigma = mu, sigma
        return changed

    @property
    def lengthscales(self) -> torch.Tensor:
        """(B, 1) fitted lengthscales."""
        return self.hypers.lengthscale[:, None]
