"""SafeConsensus: the censoring that keeps every vehicle off land and off each other's cells.

It is a torchrl ``Transform`` used as the last module of the policy, so the action it writes is
the one the environment executes and the one the Collector stores.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Transform
from torchrl.envs.utils import ExplorationType, exploration_type

from lgpmarl.keys import ACTION_KEY, GAP_KEY, MASK_KEY, POSITION_KEY, VALUE_KEY
from lgpmarl.lake import clip_cells
from lgpmarl.navigation import MOVES, move_targets


def safe_consensus(values: torch.Tensor, positions: torch.Tensor, water_mask: torch.Tensor,
                   moves: torch.Tensor = MOVES, new: torch.Tensor | None = None) -> torch.Tensor:
    """Censored joint action (B, N) from action values (B, N, 8); ``moves`` are the lake's (``lake.moves``).

    Agents decide in descending order of their max value; each takes its best move that stays on
    water and whose target no earlier agent claimed, then claims that target. Vectorised over
    missions; the loop over agents is the sequential part the method demands. An agent with no
    admissible move keeps its best water move (the environment rejects it and counts it).

    ``new`` (B, N, 8), when given, marks the moves onto a cell the mission has not sampled yet: they
    rank above every other move (``prefer_new``), so an agent revisits only when it has no new cell
    within reach, and agents with a new cell in reach decide first.
    """
    if new is not None:
        values = prefer_new(values, new)
    b, n, _ = values.shape
    order = values.amax(-1).argsort(dim=1, descending=True)  # (B, N)
    targets = move_targets(positions, moves)  # (B, N, 8, 2)
    rows = torch.arange(b, device=values.device)
    claimed = torch.zeros(b, n, 2, dtype=positions.dtype, device=values.device)
    action = torch.zeros(b, n, dtype=torch.long, device=values.device)
    low = torch.finfo(values.dtype).min
    for rank in range(n):
        agent = order[:, rank]
        tgt = targets[rows, agent]  # (B, 8, 2)
        free = water_mask[rows, agent]
        if rank > 0:
            hit = (tgt[:, :, None, :] == claimed[:, None, :rank, :]).all(-1).any(-1)  # (B, 8)
            free = free & ~hit
        v = values[rows, agent]
        fallback = torch.where(water_mask[rows, agent], v, low).argmax(-1)
        choice = torch.where(free.any(-1), torch.where(free, v, low).argmax(-1), fallback)
        action[rows, agent] = choice
        claimed[:, rank] = tgt[rows, choice]
    return action


def prefer_new(values: torch.Tensor, new: torch.Tensor) -> torch.Tensor:
    """``values`` (B, N, 8) lifted by more than their whole range where ``new``: the order within each
    kind of move is kept, and every new move outranks every other."""
    span = (values.amax() - values.amin()).clamp_min(0) + 1
    return values + new.to(values.dtype) * span


def new_targets(positions: torch.Tensor, gap: torch.Tensor, moves: torch.Tensor, cell_index: torch.Tensor
                ) -> torch.Tensor:
    """(B, N, 8) bool: the move leads onto a water cell the mission has not sampled yet.

    ``gap`` (B, n_water) is each water cell's distance to the mission's nearest sample (0 where sampled);
    ``cell_index`` (H, W) the lake's water-cell index (-1 on land, and so never new).
    """
    targets, inside = clip_cells(move_targets(positions, moves), cell_index.shape)
    index = cell_index[targets[..., 0], targets[..., 1]]
    far = torch.gather(gap, 1, index.clamp_min(0).flatten(1)).view_as(index) > 0.5  # cells are 1 apart
    return inside & (index >= 0) & far


class SafeConsensus(Transform):
    """Write ``("agents", "action")`` from ``("agents", "action_value")`` by safe consensus.

    Reads the values, the fleet's positions and the per-agent water masks from the tensordict;
    ``moves`` are the lake's (``lake.moves``; the default is the paper's grid). With a ``cell_index``
    (the lake's), it also reads the sample gap and prefers the moves onto cells the mission has not
    sampled (``safe_consensus``'s ``new``; the setting ``consensus.prefer_new``).
    """

    def __init__(self, moves: torch.Tensor = MOVES, cell_index: torch.Tensor | None = None):
        keys = [VALUE_KEY, POSITION_KEY, MASK_KEY] + ([GAP_KEY] if cell_index is not None else [])
        super().__init__(in_keys=keys, out_keys=[ACTION_KEY])
        self.moves = moves.cpu()
        self.cell_index = cell_index

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        values = tensordict.get(VALUE_KEY)
        lead = values.shape[:-2]
        flat = lambda t: t.reshape(-1, *t.shape[len(lead):])  # noqa: E731  (missions, N, ...)
        positions = flat(tensordict.get(POSITION_KEY))
        new = None
        if self.cell_index is not None:
            index = self.cell_index.to(values.device)
            new = new_targets(positions, flat(tensordict.get(GAP_KEY)), self.moves.to(values.device), index)
        action = safe_consensus(flat(values), positions, flat(tensordict.get(MASK_KEY)), self.moves, new)
        tensordict.set(ACTION_KEY, action.reshape(*lead, -1))
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset


class RandomValues(TensorDictModuleBase):
    """Epsilon exploration on action values: with prob. eps a mission's fleet decides on U(0, 1) values.

    One coin per mission and step, as in the paper's consensus: the whole fleet then runs the same
    censoring procedure on random values instead of Q-values.

    Epsilon falls linearly from ``eps_init`` to ``eps_end`` over ``annealing_frames`` frames
    (``step(frames)`` advances it). Greedy (no noise) under ``ExplorationType.DETERMINISTIC``.
    """

    def __init__(self, eps_init: float = 1.0, eps_end: float = 0.05, annealing_frames: int = 1,
                 generator: torch.Generator | None = None):
        super().__init__()
        if not 0 <= eps_end <= eps_init <= 1:
            raise ValueError(f"need 0 <= eps_end <= eps_init <= 1, got {eps_init}, {eps_end}")
        self.in_keys, self.out_keys = [VALUE_KEY], [VALUE_KEY]
        self.eps_init, self.eps_end, self.annealing_frames = eps_init, eps_end, max(1, annealing_frames)
        self.register_buffer("frames", torch.zeros((), dtype=torch.long))
        self.generator = generator

    @property
    def eps(self) -> float:
        frac = min(1.0, self.frames.item() / self.annealing_frames)
        return self.eps_init + frac * (self.eps_end - self.eps_init)

    def step(self, frames: int = 1) -> None:
        self.frames += frames

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() in (ExplorationType.DETERMINISTIC, ExplorationType.MODE):
            return tensordict
        values = tensordict.get(VALUE_KEY)
        dev = values.device
        u = torch.rand(values.shape, generator=self.generator, device="cpu").to(dev)
        pick = torch.rand(values.shape[:-2], generator=self.generator, device="cpu").to(dev) < self.eps
        tensordict.set(VALUE_KEY, torch.where(pick[..., None, None], u, values))
        return tensordict


def random_fleet_policy(seed: int = 0, moves: torch.Tensor = MOVES):
    """The epsilon = 1 policy: uniform random action values for every agent, then SafeConsensus."""
    from tensordict.nn import TensorDictModule, TensorDictSequential

    zeros = TensorDictModule(lambda mask: torch.zeros(mask.shape, device=mask.device),
                             in_keys=[MASK_KEY], out_keys=[VALUE_KEY])
    return TensorDictSequential(zeros, RandomValues(1.0, 1.0, 1, torch.Generator().manual_seed(seed)),
                                SafeConsensus(moves))
