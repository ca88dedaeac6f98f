"""RHP: a receding-horizon planner on the mission's own model, the model-based baseline a practitioner writes.

Every step, each vehicle in turn (by index) scores the paths of ``horizon`` moves from its cell on the
model's current fused mean and sigma (root ``model_mu`` / ``model_sigma``), and makes the first move of
the best; the paths chosen by the vehicles before it count as sampled, so two vehicles do not claim the
same uncertainty. The next step it replans on the updated model. The planner writes, per vehicle and
first move, the value of the best path that starts with it, offset by the vehicle's rank so that
SafeConsensus decides in the same order (a move it must reject falls back to the next best path's).

Acquisitions (``acquisition``):

- ``interest`` (default): the drop of sigma^2 summed over the cells of interest, those with
  mu + beta sigma >= threshold at decision time (a mission with none left scores the drop over every cell);
- ``ucb``: the sum of mu + kappa sigma over the path's new cells, sigma reduced by the samples before it.

The sigma update is an approximation. The maps do not give the posterior covariance, so it is taken as
Sigma(c, x) = rho(c, x) sigma(c) sigma(x): the fused sigma map as the marginal standard deviation, and as
correlation the RBF rho = exp(-d^2 / (2 l^2)) at the model's fitted lengthscale l of the sample's cell x
(the local GP whose centroid is nearest x; the global GP's own). One sample at x then changes sigma^2 as
one observation with the kernel's noise would (``sample_update``):

    sigma2'(c) = sigma2(c) - (rho(c, x) sigma(c) sigma(x))^2 / (sigma2(x) + noise)

which takes sigma(x) to ~sqrt(noise) and leaves far cells as they were. The earlier vehicles' paths, then
the path's own samples, are applied one at a time, each to the map the ones before left, with the same correlation:
exact for one sample under the assumed covariance, approximate for the next (the exact update would carry
one covariance row per sample and path). With the local GPs a sample reaches only the cells predicted by a
GP that trains on it (within 2r of a centroid within r of x). A sample on a cell sampled already (the
mission's ``sample_gap`` is 0 there, or the path or an earlier vehicle's path passed it) adds nothing: the
model keeps one sample per cell. Not modelled: the refit of the hyper-parameters after a sample (with the
local GPs, a region's first samples of a flat field fit a tiny output scale and shrink its sigma far more
than this predicts), the change of the mean, and the local GPs' fusion (the fused sigma is treated as one
GP's). The output scale does not enter: the sigma map is the posterior's already, in the field's units.

Search: the paths are a tree of depth ``horizon``, scored a depth at a time, batched over the missions,
the nodes and their 8 children; the interest gains of a depth are one batched matrix product of the
nodes' sigma maps with the squared correlations of the (2 horizon + 1)^2 cells the vehicle can reach. A
move onto land or off the map excludes its paths. A depth with more than ``beam`` partial paths expands
only the ``beam`` of highest value so far: every path is scored while 8^(horizon-1) <= beam (horizon <= 3
at the default 64: 512 paths), horizons 4 and 5 are a beam search (``beam=4096`` scores all 8^5). Cost,
one CPU thread, 50 missions of 3 vehicles on 58x38: ~130 ms a step at horizon 3, ~17 ms at 1, ~410 ms at 5
(the env's step: ~30 ms).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from lgpmarl.defaults import ACQUISITIONS, MAX_HORIZON, RHPSettings
from lgpmarl.gp.local import LocalGPs
from lgpmarl.keys import GAP_KEY, MU_KEY, POSITION_KEY, SIGMA_KEY
from lgpmarl.lake import DIRECTIONS
from lgpmarl.metrics import cells_of_interest
from lgpmarl.navigation import on_water
from lgpmarl.planners import N_ACTIONS, Planner

_DEFAULTS = RHPSettings()


def squared_correlations(water: torch.Tensor, cells: torch.Tensor, lengthscale: torch.Tensor) -> torch.Tensor:
    """rho^2 (..., n_water) between samples at ``cells`` (..., 2) and the ``water`` cells (n_water, 2), the
    RBF of the samples' ``lengthscale`` (...): exp(-d^2 / l^2)."""
    cells, water = cells.float(), water.float()
    d0 = cells[..., 0, None] - water[:, 0]  # per axis: no (..., n_water, 2) intermediate
    d1 = cells[..., 1, None] - water[:, 1]
    return torch.exp((d0 * d0 + d1 * d1) * (-1.0 / lengthscale[..., None].square()))


def sample_update(sigma2: torch.Tensor, r2: torch.Tensor, x: torch.Tensor, noise: float,
                  fresh: torch.Tensor | None = None) -> torch.Tensor:
    """sigma^2 maps (..., n_water) after one sample at water cell ``x`` (...) long, whose squared correlations
    with every cell are ``r2`` (..., n_water); where ``fresh`` (...) is False (a cell sampled already) nothing
    changes."""
    s2x = sigma2.gather(-1, x[..., None])
    keep = s2x / (s2x + noise)
    if fresh is not None:
        keep = keep * fresh[..., None]
    return sigma2 * (1.0 - r2 * keep)  # r2 <= 1 and keep < 1: never below 0


def _take(t: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """t (M, A, ...) at ``index`` (M, ...) along dim 1, for any number of index dims."""
    m, a = t.shape[:2]
    if t.dim() == 2:
        return t.gather(1, index.reshape(m, -1)).reshape(index.shape)
    # Whole rows by a flat index: far cheaper than a gather with an index expanded over the maps.
    rows = (torch.arange(m, device=t.device).reshape(m, *(1,) * (index.dim() - 1)) * a + index).reshape(-1)
    return t.reshape(m * a, *t.shape[2:])[rows].reshape(*index.shape, *t.shape[2:])


class RecedingHorizon(Planner):
    """Receding-horizon planner; writes ("agents", "action_value") = each first move's best path value.

    Args:
        env: the ``IPPEnv``: its lake, fleet and model (``env.model``, whose fitted lengthscales and noise
            the sigma update uses; the tensordicts the planner sees must be that env's current steps).
        seed: unused (the planner is deterministic); kept for ``make_planner``'s interface.
        horizon: moves planned ahead (1: greedy).
        acquisition: "interest" or "ucb" (see the module's docstring).
        beta, threshold: interest: a cell is of interest where mu + beta sigma >= threshold.
        kappa: ucb: the weight of sigma.
        beam: partial paths expanded per depth.
    """

    extra_in_keys = (MU_KEY, SIGMA_KEY, GAP_KEY)

    def __init__(self, env, seed: int = 0, horizon: int = _DEFAULTS.horizon,
                 acquisition: str = _DEFAULTS.acquisition, beta: float = _DEFAULTS.beta,
                 threshold: float = _DEFAULTS.threshold, kappa: float = _DEFAULTS.kappa, beam: int = _DEFAULTS.beam):
        super().__init__(env.n_agents, seed)
        if not 1 <= int(horizon) <= MAX_HORIZON:
            raise ValueError(f"horizon must be in [1, {MAX_HORIZON}], got {horizon}")
        if acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {ACQUISITIONS}, got {acquisition!r}")
        if beta < 0 or kappa < 0 or int(beam) < 1:
            raise ValueError(f"beta and kappa must be >= 0 and beam >= 1, got {beta}, {kappa}, {beam}")
        self.horizon, self.acquisition, self.beam = int(horizon), acquisition, int(beam)
        self.beta, self.threshold, self.kappa = float(beta), float(threshold), float(kappa)
        self.lake, self.model = env.lake, env.model  # the model is read, never changed
        self.noise = float(env.model.kernel.noise)
        dev = self.lake.device
        # The cells a vehicle can reach in ``horizon`` moves: a (2h+1)^2 grid of moves around it, and per
        # grid cell the grid cell each move leads to (clamped at the edge, which only depth h reaches).
        h, side = self.horizon, 2 * self.horizon + 1
        r = torch.arange(-h, h + 1, device=dev)
        grid = torch.stack(torch.meshgrid(r, r, indexing="ij"), -1).reshape(-1, 2)
        self.offsets = grid * self.lake.step  # (C, 2) cells
        self.root = side * side // 2
        nxt = (grid[:, None] + torch.tensor(DIRECTIONS, device=dev)).clamp(-h, h) + h
        self.children = nxt[..., 0] * side + nxt[..., 1]  # (C, 8)
        self.owner = self.trains = self.predicts = None
        if isinstance(env.model, LocalGPs):
            m = env.model
            # A sample takes the lengthscale of the GP whose centroid is nearest, and reaches the cells
            # predicted by the GPs it trains: trains (n_water, K) @ predicts (K, n_water) > 0.
            self.owner = torch.cdist(self.lake.water.float(), m.centroids.float()).argmin(1)
            self.trains = m.member.T.float()
            predicts = torch.zeros(m.n_gps, self.lake.n_water, device=dev)
            self.predicts = predicts.scatter_add_(1, m.test_cells, m.test_valid.float()).clamp_max(1.0)

    def init_state(self, m: int, n: int, device: torch.device) -> None:
        pass  # nothing carried between steps: every decision is a fresh plan on the tensordict's maps

    def reset_state(self, new: torch.Tensor, td: TensorDictBase) -> None:
        pass

    # -------------------------------------------------------------- model
    def _lengthscales(self, m: int) -> torch.Tensor:
        """(M, n_water) the fitted lengthscale a sample at each water cell would be correlated with."""
        ls = self.model.lengthscales.float()
        if ls.shape[0] != m:
            raise ValueError(f"the planner's env models {ls.shape[0]} missions, the tensordict holds {m}")
        return ls[:, self.owner] if self.owner is not None else ls.expand(m, self.lake.n_water)

    def _reachable(self, position: torch.Tensor, ls: torch.Tensor):
        """For one vehicle per mission at ``position`` (M, 2): its reachable grid's water index (M, C), whether
        each grid cell is water (M, C), and the squared correlations of a sample there (M, C, n_water)."""
        lake = self.lake
        cells = position[:, None] + self.offsets
        water = on_water(lake, cells)
        h, w = lake.shape
        idx = lake.cell_index[cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)].clamp_min(0)
        r2 = squared_correlations(lake.water, cells, ls.gather(1, idx))
        reach = water[..., None] if self.trains is None else ((self.trains[idx] @ self.predicts) > 0) & water[..., None]
        return idx, water, r2.masked_fill_(~reach, 0.0)

    # -------------------------------------------------------------- search
    def _search(self, sigma2: torch.Tensor, sampled: torch.Tensor, mu: torch.Tensor, weight: torch.Tensor | None,
                idx: torch.Tensor, water: torch.Tensor, r2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One vehicle's tree search: the best path value per first move (M, 8) (-inf: none) and the grid
        cells of the best path (M, horizon)."""
        m, dev = sigma2.shape[0], sigma2.device
        s = sigma2[:, None]  # (M, K, n_water): sigma^2 after each node's path
        node = torch.full((m, 1), self.root, dtype=torch.long, device=dev)  # each node's grid cell
        path = node[..., None][..., :0]  # (M, K, depth) the grid cells of each node's path
        value = torch.zeros(m, 1, device=dev)
        first = torch.zeros(m, 1, dtype=torch.long, device=dev)
        moves = torch.arange(N_ACTIONS, device=dev)
        # Interest: the gain of a sample at x is sum_c w(c) rho^2(x, c) sigma2(c) times its keep factor.
        weighted = None if weight is None else (r2 * weight[:, None]).transpose(1, 2)  # (M, n_water, C)
        for depth in range(1, self.horizon + 1):
            k = node.shape[1]
            child = self.children[node]  # (M, K, 8)
            x = _take(idx, child)
            fresh = ~_take(sampled, x) & ~(child[..., None] == path[:, :, None]).any(-1)
            s2x = s.gather(2, x)
            keep = s2x / (s2x + self.noise) * fresh
            if weighted is None:  # ucb
                gain = (_take(mu, x) + self.kappa * s2x.sqrt()) * fresh
            else:
                gain = torch.bmm(s, weighted).gather(2, child) * keep
            v = torch.where(_take(water, child), value[..., None] + gain, -torch.inf).reshape(m, -1)
            start = moves.expand(m, 1, -1) if depth == 1 else first[..., None].expand(-1, -1, N_ACTIONS)
            parent = torch.arange(k, device=dev).repeat_interleave(N_ACTIONS).expand(m, -1)
            child, keep, start = child.reshape(m, -1), keep.reshape(m, -1), start.reshape(m, -1)
            if depth == self.horizon:
                break
            if v.shape[1] > self.beam:  # a beam search: the partial paths of highest value so far
                top = v.topk(self.beam, dim=1).indices
                v, parent, child, keep, start = (t.gather(1, top) for t in (v, parent, child, keep, start))
            s = _take(s, parent) * (1.0 - _take(r2, child) * keep[..., None])  # sample_update at each child
            path = torch.cat((_take(path, parent), child[..., None]), 2)
            node, value, first = child, v, start
        best = torch.full((m, N_ACTIONS), -torch.inf, device=dev).scatter_reduce(1, start, v, "amax")
        b = v.argmax(1, keepdim=True)
        chosen = torch.cat((_take(path, parent.gather(1, b))[:, 0], child.gather(1, b)), 1)
        return best, chosen

    def _commit(self, sigma2: torch.Tensor, sampled: torch.Tensor, idx: torch.Tensor, r2: torch.Tensor,
                chosen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The maps after a vehicle's chosen path (M, horizon) grid cells, its samples one at a time."""
        for j in range(self.horizon):
            g = chosen[:, j:j + 1]
            x = idx.gather(1, g)
            sigma2 = sample_update(sigma2, _take(r2, g)[:, 0], x[:, 0], self.noise, ~sampled.gather(1, x)[:, 0])
            sampled = sampled.scatter(1, x, True)
        return sigma2, sampled

    def decide(self, td: TensorDictBase) -> torch.Tensor:
        pos = td.get(POSITION_KEY)  # (M, N, 2)
        m, n = pos.shape[:2]
        mu, sigma = td.get(MU_KEY).float(), td.get(SIGMA_KEY).float()
        sigma2, sampled = sigma.square(), td.get(GAP_KEY) == 0
        weight = None
        if self.acquisition == "interest":
            weight = cells_of_interest(mu, sigma, self.beta, self.threshold)
        ls = self._lengthscales(m)
        values = torch.empty(m, n, N_ACTIONS, device=pos.device)
        for i in range(n):  # sequential by design: vehicle i plans on the paths of vehicles 0..i-1
            idx, water, r2 = self._reachable(pos[:, i], ls)
            best, chosen = self._search(sigma2, sampled, mu, weight, idx, water, r2)
            sigma2, sampled = self._commit(sigma2, sampled, idx, r2, chosen)
            values[:, i] = rank_preferences(best, n - i)
        return values


def rank_preferences(best: torch.Tensor, rank: int) -> torch.Tensor:
    """(M, 8) preferences from the best path values per first move: the values scaled to [-1, 0] (a move
    without a path -2), plus 3 ``rank``, so a higher rank's vehicle decides first in SafeConsensus."""
    finite = torch.isfinite(best)
    top = best.amax(-1, keepdim=True)
    top = torch.where(torch.isfinite(top), top, 0.0)
    low = torch.where(finite, best, top).amin(-1, keepdim=True)
    scaled = torch.where(finite, (best - top) / (top - low).clamp_min(1e-30), -2.0)
    return scaled + 3.0 * rank
