"""A global GP per mission over all its samples (the PSO baseline's model and the comparison)."""

from __future__ import annotations

import torch

from lgpmarl.gp import exact
from lgpmarl.gp.core import KernelConfig
from lgpmarl.gp.exact import Hypers
from lgpmarl.gp.local import SampleModel
from lgpmarl.lake import Lake

#: The global GP of the PSO baseline: C(1.0) * RBF(100, bounds (0.5, 1e4)), noise 1e-3, fitted by 3
#: Adam steps per step from where the last step left it, with no profile-likelihood grid. The paper's
#: fit (L-BFGS from C = 1, l = 100 at every step) stays in the likelihood's basin around its start;
#: a grid over (0.5, 1e4) jumps to the degenerate maximum at the lengthscale bound (a huge output
#: scale, a flat mean), which ended 1 EG-PSO mission in 10 above nSoR 2 on algae. On 50 held-out
#: missions (3 vehicles) the grid-free fit gives EG-PSO 0.25 instead of 0.50 on algae, 0.074
#: instead of 0.077 on WQP, at a fraction of the cost; the paper's own fit gives 0.34 on 20 algae
#: missions at 55x the cost.
GLOBAL_KERNEL = KernelConfig(lengthscale=100.0, lengthscale_bounds=(0.5, 1e4), noise=1e-3, grid=0, steps=3,
                             outputscale_max=1e5)


class GlobalGP(SampleModel):
    """One exact GP per mission trained on every distinct sample; predicts every water cell.

    Same interface as ``LocalGPs``. Its cost grows cubically with the number of samples.
    """

    def __init__(self, lake: Lake, batch: int, kernel: KernelConfig = GLOBAL_KERNEL,
                 dtype: torch.dtype = torch.float64):
        self._init_store(lake, batch, dtype)
        self.kernel = kernel
        self.hypers = Hypers(batch, kernel, lake.device, dtype)
        water = lake.water.to(dtype)
        self.d2 = exact.sq_dist(water, water)  # (n_water, n_water), gathered per update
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
        d2 = self.d2[order[:, :, None], order[:, None, :]]
        y = torch.where(valid_slots, torch.gather(self.values[missions], 1, order), 0.0)
        noise = exact.padded_noise(valid_slots, self.kernel.noise, self.dtype)
        raw = self.hypers.raw[missions]
        if not self.kernel.warm_start:
            raw = self.hypers.initial().expand_as(raw)
        raw = exact.fit(raw, d2, y, noise, valid_slots.sum(1), self.hypers, self.kernel.steps, self.kernel.lr)
        self.hypers.raw[missions] = raw
        mean, std = exact.predict(raw, d2, y, noise, self.d2[order], self.hypers)
        self.mu = self.mu.index_put((missions,), mean.float())
        self.sigma = self.sigma.index_put((missions,), std.float())
        return changed

    @property
    def lengthscales(self) -> torch.Tensor:
        """(B, 1) fitted lengthscales."""
        return self.hypers.lengthscale[:, None]
