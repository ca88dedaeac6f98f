"""Local Gaussian processes: K GPs per mission on fixed centroids, fused into mean and sigma maps.

One ``BatchExactGP`` holds the K local GPs of each of the B missions as a (B*K) batch. The lake is
a grid and the field is static during a mission, so a sample is identified by its water cell:
samples live in a (B, n_water) store, and re-visiting a cell is the duplicate removal that the
method asks for. Each local GP's training slots are the water cells within ``radius`` of its
centroid (a fixed, padded set, see ``gp.core``), so every update has the same shapes and cost.
"""

from __future__ import annotations

import math

import torch

from lgpmarl.gp import exact
from lgpmarl.gp.core import DEFAULT_KERNEL, KernelConfig, gpytorch_update
from lgpmarl.gp.exact import Hypers
from lgpmarl.lake import Lake

#: The paper's centroid spacing D and first centroid, in metres (7 and 3 px of 290 m).
SPACING_M = 2030.0
OFFSET_M = 870.0
SPACING = 7
OFFSET = 3
RADIUS = math.sqrt(2) * SPACING / 2  # 4.95 px: the paper's radius on its own grid (gp_radius(SPACING))
#: GPs x samples x test cells per update chunk (float64: 64 MB a tensor); a training step on the
#: paper's lake (B = 16) is one chunk.
GP_ELEMENTS = 1 << 23


def gp_radius(spacing: int) -> float:
    """A local GP's training radius in cells, sqrt(2) D / 2 (the paper's 1.44 km): its cells cover the lake."""
    return math.sqrt(2) * spacing / 2


def lake_radius(lake: Lake) -> float:
    """The local GPs' radius in ``lake``'s cells at the paper's spacing (the reach used by rewards and views)."""
    return gp_radius(lake.whole_cells(SPACING_M))


def lake_kernel(lake: Lake, base: KernelConfig = DEFAULT_KERNEL) -> KernelConfig:
    """``base`` (in the paper's px) with its distances in ``lake``'s cells: unchanged on 58x38."""
    from dataclasses import replace

    from lgpmarl.defaults import REFERENCE_CELL_M

    lo, hi = base.lengthscale_bounds
    return replace(base, lengthscale=lake.cells(base.lengthscale * REFERENCE_CELL_M),
                   lengthscale_bounds=(lake.cells(lo * REFERENCE_CELL_M), lake.cells(hi * REFERENCE_CELL_M)),
                   spacing=lake.whole_cells(base.spacing * REFERENCE_CELL_M),
                   offset=lake.whole_cells(base.offset * REFERENCE_CELL_M, 0))


def centroid_grid(lake: Lake, spacing: int = SPACING, offset: int = OFFSET) -> torch.Tensor:
    """(K, 2) centroids every ``spacing`` cells from ``offset``, stopping before dim-offset, on water."""
    h, w = lake.shape
    rows = torch.arange(offset, max(offset, h - offset), spacing)
    cols = torch.arange(offset, max(offset, w - offset), spacing)
    grid = torch.cartesian_prod(rows, cols)
    if len(grid) == 0:
        return grid.to(lake.device)
    keep = lake.nav.cpu()[grid[:, 0], grid[:, 1]]
    return grid[keep].to(lake.device)


def centroids(lake: Lake, kernel: KernelConfig) -> torch.Tensor:
    """(K, 2) the local GPs' centroids of ``kernel`` on ``lake``: its ``lattice`` (see ``LATTICES``).

    "cover" adds, to the paper's lattice, the water cell whose radius holds the most water that no
    centroid's does, then the next, until every water cell lies in some local GP's radius: on any lake
    and grid no sample is left out of every GP, whatever the rounding of the lattice to the cells.
    """
    grid = centroid_grid(lake, kernel.spacing, kernel.offset)
    if kernel.lattice == "grid":
        return grid
    radius = gp_radius(kernel.spacing)
    water = lake.water.to(torch.float64)
    covered = (torch.cdist(grid.to(torch.float64), water) <= radius).any(0) if len(grid) else \
        torch.zeros(lake.n_water, dtype=torch.bool, device=water.device)
    left = (~covered).nonzero()[:, 0]  # the water cells no centroid covers
    reach = torch.cdist(water[left], water[left]) <= radius  # (U, U): which of them a centroid on each would cover
    added = []
    open_ = torch.ones(len(left), dtype=torch.bool, device=water.device)
    while open_.any():
        best = int((reach & open_).sum(1).argmax())  # the first of the cells that cover the most (deterministic)
        added.append(left[best])
        open_ &= ~reach[best]
    extra = lake.water[torch.stack(added)] if added else grid[:0]
    return torch.cat([grid, extra.to(grid)])


def _padded_neighbourhoods(dist: torch.Tensor, radius: float) -> tuple[torch.Tensor, torch.Tensor]:
    """For each row of ``dist`` (K, n_water): the cells within ``radius``, padded to one length.

    Padding repeats the GP's own nearest cell, so padded inputs stay on a real point of the GP.
    """
    inside = dist <= radius
    width = int(inside.sum(1).max())
    # Cells inside first (by distance), then the rest; padded slots point at the nearest cell.
    order = torch.argsort(torch.where(inside, dist, math.inf), dim=1, stable=True)[:, :width]
    valid = torch.gather(inside, 1, order)
    cells = torch.where(valid, order, order[:, :1])
    return cells, valid


class SampleModel:
    """Shared part of the local and global GP models: the (B, n_water) sample store and the maps.

    Subclasses set ``mu`` and ``sigma`` (B, n_water) after every ``observe``.
    """

    lake: Lake
    dtype: torch.dtype
    sampled: torch.Tensor
    values: torch.Tensor
    mu: torch.Tensor
    sigma: torch.Tensor

    def _init_store(self, lake: Lake, batch: int, dtype: torch.dtype) -> None:
        self.lake, self.batch, self.dtype = lake, batch, dtype
        self.sampled = torch.zeros(batch, lake.n_water, dtype=torch.bool, device=lake.device)
        self.values = torch.zeros(batch, lake.n_water, dtype=dtype, device=lake.device)

    def _forget(self, mask: torch.Tensor | None) -> torch.Tensor:
        mask = torch.ones(self.batch, dtype=torch.bool, device=self.lake.device) if mask is None else mask
        self.sampled &= ~mask[:, None]
        self.values.masked_fill_(mask[:, None], 0.0)
        return mask

    def store(self, cells: torch.Tensor, values: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
        """Write samples into the (B, n_water) store; return the mask of newly sampled cells.

        Samples on land, masked out by ``valid`` or with a non-finite value are ignored.
        """
        idx = self.lake.cell_index[cells[..., 0], cells[..., 1]]  # (B, N), -1 on land
        values = values.to(self.dtype)
        usable = (idx >= 0) & torch.isfinite(values)
        valid = usable if valid is None else valid & usable
        # Ignored samples are written to a spare last column, so they never overwrite a real
        # sample of the same call at the same cell (or at cell 0, where land used to be clamped).
        idx = torch.where(valid, idx, self.lake.n_water)
        spare = torch.zeros(self.batch, 1, dtype=self.dtype, device=idx.device)
        hit = torch.zeros(self.batch, self.lake.n_water + 1, dtype=torch.bool, device=idx.device)
        new = hit.scatter_(1, idx, True)[:, :-1] & ~self.sampled
        self.values.copy_(torch.cat((self.values, spare), 1).scatter_(1, idx, values)[:, :-1])
        self.sampled |= new
        return new

    def maps(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Fused mean and standard deviation maps (B, H, W), 0 on land."""
        return to_map(self.lake, self.mu), to_map(self.lake, self.sigma)


    @property
    def n_samples(self) -> torch.Tensor:
        """(B,) number of distinct sampled cells per mission."""
        return self.sampled.sum(1)


class LocalGPs(SampleModel):
    """The online model of B missions: sample store, K local GPs each, and the fused maps.

    Args:
        lake: the navigation map.
        batch: number of missions B.
        kernel: kernel settings and fit schedule, in cells (default: the paper's, ``lake_kernel``).
        radius: training radius r in cells (default sqrt(2) D / 2 for the kernel's spacing D); a GP
            predicts on the water cells within 2r.
        dtype: floating type of the GP algebra. float64 (default): the fitted GPs are often
            ill-conditioned (an output scale of hundreds over a lengthscale twice the radius,
            with noise 1e-5), and in float32 a mission's maps then change by up to 0.02 with the
            batch it runs in; in float64 they agree exactly, at ~15 % of the env's throughput at
            B = 16.
    """

    def __init__(
        self,
        lake: Lake,
        batch: int,
        kernel: KernelConfig | None = None,
        radius: float | None = None,
        dtype: torch.dtype = torch.float64,
    ):
        self._init_store(lake, batch, dtype)
        self.kernel = kernel = lake_kernel(lake) if kernel is None else kernel
        dev = lake.device
        self.radius = radius = gp_radius(kernel.spacing) if radius is None else radius
        self.centroids = centroids(lake, kernel)
        if len(self.centroids) == 0:
            raise ValueError("no local-GP centroid falls on water; use a smaller spacing")
        water = lake.water.to(dtype)
        dist = torch.cdist(self.centroids.to(dtype), water)  # (K, n_water)
        self.member = dist <= radius  # (K, n_water): cell trains GP k
        if not self.member.any(0).any():
            raise ValueError("no water cell lies within the local-GP radius of a centroid")
        self.train_cells, self.train_valid = _padded_neighbourhoods(dist, radius)
        self.test_cells, self.test_valid = _padded_neighbourhoods(dist, 2 * radius)
        # exp(-d) fusion with d in the paper's pixels (290 m; the lake's cells on 58x38), normalised over the K GPs.
        weights = torch.softmax(-dist / lake.ref_cells, dim=0)
        self.test_weight = torch.gather(weights, 1, self.test_cells) * self.test_valid
        k = self.n_gps
        self.hypers = Hypers(batch * k, kernel, dev, dtype)
        # Per-GP posterior on its own test cells, cached: only refitted GPs are recomputed.
        self.gp_mean = torch.zeros(batch * k, self.test_cells.shape[1], dtype=dtype, device=dev)
        self.gp_std = torch.ones_like(self.gp_mean)
        self.mu = torch.zeros(batch, lake.n_water, device=dev)
        self.sigma = torch.ones(batch, lake.n_water, device=dev)
        self._fuse()

    @property
    def n_gps(self) -> int:
        return self.centroids.shape[0]

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the samples and hyper-parameters of the missions in ``mask`` (B,) (all if None)."""
        mask = self._forget(mask)
        per_gp = mask.repeat_interleave(self.n_gps)
        self.hypers.reset(per_gp)
        self.gp_mean.masked_fill_(per_gp[:, None], 0.0)
        self.gp_std.masked_fill_(per_gp[:, None], 1.0)
        self._fuse()

    def observe(
        self, cells: torch.Tensor, values: torch.Tensor, valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Add samples and update the model; return the (B, K) mask of GPs that were refitted.

        Args:
            cells: (B, N, 2) long (row, col) of the samples.
            values: (B, N) measured values.
            valid: (B, N) bool, which samples to use (default all); samples off the water are ignored.
        """
        new = self.store(cells, values, valid)
        changed = (new.to(self.dtype) @ self.member.T.to(self.dtype)) > 0  # (B, K): GPs with a new sample
        self.update(changed.reshape(-1).nonzero()[:, 0])
        self._fuse()
        return changed

    def update(self, gps: torch.Tensor) -> None:
        """Refit and re-predict the local GPs with flat indices ``gps`` (into B*K).

        In chunks of GPs whose (GPs, samples, test cells) tensors hold at most ``GP_ELEMENTS``: on
        a large lake, or with many missions at once, a single batch would hold gigabytes. A GP's
        fit does not depend on the GPs beside it (``exact.decoupled``), so the chunks change nothing.
        """
        if gps.numel() == 0:
            return
        mission, k = gps // self.n_gps, gps % self.n_gps
        observed = self.sampled[mission[:, None], self.train_cells[k]] & self.train_valid[k]
        per_gp = max(int(observed.sum(1).max()), 1) * self.test_cells.shape[1]
        chunk = max(1, GP_ELEMENTS // per_gp)
        for start in range(0, gps.numel(), chunk):
            self._update(gps[start:start + chunk], observed[start:start + chunk])

    def _update(self, gps: torch.Tensor, observed: torch.Tensor) -> None:
        mission, k = gps // self.n_gps, gps % self.n_gps
        cells = self.train_cells[k]  # (G, M)
        order, valid = exact.pack(observed)
        cells = torch.gather(cells, 1, order)
        # Distances from the samples' coordinates (exact: integer cells), per update: (G, n, n) and
        # (G, n, T), so memory grows with the GPs' cells, not with their square.
        water = self.lake.water.to(self.dtype)
        x = water[cells]
        d2, d2_star = exact.sq_dist(x, x), exact.sq_dist(x, water[self.test_cells[k]])
        y = torch.where(valid, self.values[mission[:, None], cells], 0.0)
        noise = exact.padded_noise(valid, self.kernel.noise, self.dtype)
        n_obs = valid.sum(1)
        raw = self.hypers.raw[gps]
        if not self.kernel.warm_start:
            raw = self.hypers.initial().expand_as(raw)
        if self.kernel.backend == "gpytorch":
            if self.kernel.grid > 0:  # the same profile-likelihood start, then GPyTorch's Adam and posterior
                raw = exact.grid_start(raw, d2, y, noise, n_obs, self.hypers)
            x_star = water[self.test_cells[k]]
            raw, mean, std = gpytorch_update(raw, water[cells], y, valid, x_star, self.kernel)
        else:
            raw = exact.fit(raw, d2, y, noise, n_obs, self.hypers, self.kernel.steps, self.kernel.lr)
            mean, std = exact.predict(raw, d2, y, noise, d2_star, self.hypers)
        self.hypers.raw[gps] = raw
        empty = (n_obs == 0)[:, None]
        self.gp_mean[gps] = torch.where(empty, 0.0, mean)
        self.gp_std[gps] = torch.where(empty, 1.0, std)

    def _fuse(self) -> None:
        """exp(-d)-weighted fusion of the cached per-GP posteriors into (B, n_water) maps.

        ``kernel.fusion == "informed"`` renormalises the mean's weights over the GPs that hold a
        sample, so a GP without data no longer pulls its neighbours' predictions towards 0.
        """
        b = self.batch
        w = self.test_weight.to(self.dtype).expand(b, -1, -1)  # (B, K, T)
        mean = self.gp_mean.reshape(b, self.n_gps, -1)
        std = self.gp_std.reshape(b, self.n_gps, -1)
        flat = self.test_cells.reshape(1, -1).expand(b, -1)
        zeros = torch.zeros(b, self.lake.n_water, dtype=self.dtype, device=self.lake.device)
        if self.kernel.fusion == "informed":
            w_mean = w * (self.member_counts() > 0)[..., None]
            total = zeros.scatter_add(1, flat, w_mean.reshape(b, -1))
            mu = zeros.scatter_add(1, flat, (w_mean * mean).reshape(b, -1)) / total.clamp_min(1e-300)
        else:
            mu = zeros.scatter_add(1, flat, (w * mean).reshape(b, -1))
        sigma = (zeros + 1.0).scatter_add_(1, flat, (w * (std - 1.0)).reshape(b, -1))
        self.mu, self.sigma = mu.float(), sigma.float().clamp_min(0)

    def member_counts(self) -> torch.Tensor:
        """(B, K) number of distinct samples each local GP is trained on."""
        return (self.sampled.to(self.dtype) @ self.member.T.to(self.dtype)).round().long()

    @property
    def lengthscales(self) -> torch.Tensor:
        """(B, K) fitted lengthscales."""
        return self.hypers.lengthscale.reshape(self.batch, self.n_gps)


def to_map(lake: Lake, values: torch.Tensor) -> torch.Tensor:
    """Scatter per-water-cell values (B, n_water) onto (B, H, W) maps, 0 on land."""
    h, w = lake.shape
    out = torch.zeros(values.shape[0], h * w, dtype=values.dtype, device=values.device)
    flat = lake.water[:, 0] * w + lake.water[:, 1]
    out[:, flat] = values
    return out.reshape(-1, h, w)
