"""Non-learned baseline planners (lawn mower, random wanderer, EG-PSO, receding horizon) as batched fleet policies.

Each planner is a ``TensorDictModuleBase`` that reads the env's tensordict and writes
``("agents", "action_value")`` (..., N, 8) float preferences; ``make_planner`` composes it with
``SafeConsensus`` so the executed action avoids land and cells already claimed by the fleet.

A planner keeps per-(mission, agent) state tensors (heading, velocity, personal best...) that are
re-initialised, vectorised with ``torch.where``, for every mission whose root ``"step"`` is 0 (a
fresh or auto-reset mission). The state assumes that the tensordicts it sees are consecutive steps
of the same B missions (what ``env.rollout`` and a Collector give); it is re-allocated when the
batch shape or device changes. Randomness comes from a CPU ``torch.Generator`` seeded at
construction, so a planner's choices do not depend on the device.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from lgpmarl.consensus import SafeConsensus
from lgpmarl.defaults import BASELINES
from lgpmarl.keys import MASK_KEY, POSITION_KEY, STEP_KEY, VALUE_KEY

N_ACTIONS = 8


def angular_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Number of 45-degree turns (0..4) between move directions ``a`` and ``b`` (broadcast)."""
    d = (a - b) % N_ACTIONS
    return torch.minimum(d, N_ACTIONS - d)


def reverse(a: torch.Tensor) -> torch.Tensor:
    return (a + N_ACTIONS // 2) % N_ACTIONS


def gather_action(x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """x (..., 8), a (...) long -> x[..., a]."""
    return torch.gather(x, -1, a[..., None])[..., 0]


def closest_allowed(mask: torch.Tensor, target: torch.Tensor, tiebreak: torch.Tensor | None = None) -> torch.Tensor:
    """The allowed move (mask (..., 8)) closest in angle to ``target`` (...); ties go to the move
    closest to ``tiebreak``, then the lowest index. Where no move is allowed, ``target``."""
    actions = torch.arange(N_ACTIONS, device=mask.device)
    score = -angular_distance(actions, target[..., None]).float()
    if tiebreak is not None:
        score = score - 0.01 * angular_distance(actions, tiebreak[..., None]).float()
    choice = torch.where(mask, score, -torch.inf).argmax(-1)
    return torch.where(mask.any(-1), choice, target)


def angular_preferences(chosen: torch.Tensor, tiebreak: torch.Tensor | None = None) -> torch.Tensor:
    """(..., 8) values: highest (8) at ``chosen``, then decreasing with the angle from it, so a
    consensus that must reject the chosen move falls back to its nearest neighbours."""
    actions = torch.arange(N_ACTIONS, device=chosen.device)
    values = N_ACTIONS - angular_distance(actions, chosen[..., None]).float()
    if tiebreak is not None:
        values = values - 0.01 * angular_distance(actions, tiebreak[..., None]).float()
    return values


class Planner(TensorDictModuleBase):
    """Base class: flattens the tensordict to (M missions, N agents), keeps the state, writes values.

    Subclasses implement ``init_state(m, n, device)`` (allocate), ``reset_state(new, td)`` (set the
    state of the missions in the (M,) bool mask ``new``) and ``decide(td) -> (M, N, 8)`` values,
    where ``td`` is a flat view with batch (M,). Reading and writing use the keys in ``in_keys``.
    """

    extra_in_keys: tuple = ()

    def __init__(self, n_agents: int, seed: int = 0):
        super().__init__()
        self.n_agents = n_agents
        self.in_keys = [MASK_KEY, POSITION_KEY, STEP_KEY, *self.extra_in_keys]
        self.out_keys = [VALUE_KEY]
        self.generator = torch.Generator().manual_seed(int(seed))
        self._shape: tuple | None = None

    # -------------------------------------------------------------- randomness
    def rand(self, *shape: int, device: torch.device) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator).to(device)

    def randint(self, high: int, *shape: int, device: torch.device) -> torch.Tensor:
        return torch.randint(high, shape, generator=self.generator).to(device)

    # -------------------------------------------------------------- hooks
    def init_state(self, m: int, n: int, device: torch.device) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset_state(self, new: torch.Tensor, td: TensorDictBase) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def decide(self, td: TensorDictBase) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    # -------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        mask = tensordict.get(MASK_KEY)
        lead, n = mask.shape[:-2], mask.shape[-2]
        m = max(1, lead.numel())
        td = tensordict.select(*self.in_keys).reshape(m)
        dev = mask.device
        new = td.get(STEP_KEY).reshape(m) == 0
        shape = (m, n, dev)
        if shape != self._shape:
            self.init_state(m, n, dev)
            self._shape = shape
            new = torch.ones_like(new)
        self.reset_state(new, td)
        values = self.decide(td)
        tensordict.set(VALUE_KEY, values.reshape(*lead, n, N_ACTIONS))
        return tensordict


def make_planner(name: str, env, seed: int = 0, prefer_new: bool = False, **kwargs) -> TensorDictSequential:
    """Baseline ``name`` ("lmpp", "rwpp", "pso" or "rhp") for ``env`` -> SafeConsensus, as one policy.

    ``kwargs`` go to the planner (e.g. ``sidesteps`` of the lawn mower, ``coefficients`` of the
    PSO, ``horizon`` of the receding-horizon planner). The PSO is meant for ``IPPEnv(..., model="global")``;
    the receding-horizon planner plans on whichever model ``env`` has (``env.model``). ``prefer_new``:
    the consensus of ``consensus.prefer_new`` (moves onto cells not sampled yet first).
    """
    from lgpmarl.planners.lawnmower import LawnMower
    from lgpmarl.planners.pso import EGPSO
    from lgpmarl.planners.rhp import RecedingHorizon
    from lgpmarl.planners.wanderer import RandomWanderer

    planners = {"lmpp": LawnMower, "rwpp": RandomWanderer, "pso": EGPSO, "rhp": RecedingHorizon}
    key = name.lower()
    if key not in planners:
        raise ValueError(f"unknown planner {name!r}; expected one of {sorted(planners)}")
    planner = planners[key](env, seed=seed, **kwargs)
    return TensorDictSequential(planner, SafeConsensus(env.lake.moves, env.lake.cell_index if prefer_new else None))


PLANNERS = BASELINES

__all__ = ["make_planner", "Planner", "PLANNERS", "angular_distance", "closest_allowed", "angular_preferences"]
