"""Compact prioritised replay of per-agent transitions.

A collected mission-step holds the state that all its agents share: the model maps and the
distance to the samples on the water cells, and the fleet's recent track. It is stored once,
the maps quantised to uint8, in a mission store (a round-robin torchrl buffer); each agent's
transition in the prioritised buffer keeps only its slot in that store, its agent index,
action, reward, flags and move masks. The sampling transform ``JoinMissionState`` puts the
shared state back beside each sampled transition, under the env's keys, and the loss's own
renderer draws the frames: no frame is ever stored.

Bytes per per-agent transition: see ``bytes_per_transition``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictPrioritizedReplayBuffer
from torchrl.envs import Transform

from lgpmarl.gp.local import RADIUS
from lgpmarl.keys import BUDGET_KEY, GAP_KEY, MASK_KEY, MU_KEY, SIGMA_KEY, TRACK_KEY

QUANT = 255.0


def quantise(x: torch.Tensor) -> torch.Tensor:
    return (x.clamp(0, 1) * QUANT).round().to(torch.uint8)


def dequantise(q: torch.Tensor) -> torch.Tensor:
    return q.float() / QUANT


def n_step_returns(reward: torch.Tensor, done: torch.Tensor, n: int, gamma: float):
    """n-step discounted returns along the time dim of a collected batch.

    Args:
        reward: (..., T, N, 1) per-agent rewards; done: (..., T, 1) mission ends.

    The window of step t stops at the first done or at the end of the batch (where the last
    stored next state is bootstrapped from). Returns the returns (like ``reward``), the index of
    each window's last step (..., T) and the window lengths (..., T).
    """
    t_len = done.shape[-2]
    t = torch.arange(t_len, device=done.device)
    done = done[..., 0]
    ret = torch.zeros_like(reward)
    last = t.expand_as(done).clone()
    alive = torch.ones_like(done)
    for k in range(n):
        j = (t + k).clamp_max(t_len - 1)
        valid = alive & (t + k < t_len)
        ret += gamma**k * valid[..., None, None] * reward.index_select(-3, j)
        last = torch.where(valid, j, last)
        alive = valid & ~done.index_select(-1, j)
    return ret, last, last - t + 1


PAPER_GAP = 2 * RADIUS  # the coverage channel's range on the paper's grid (``observation.gap_scale``)


class JoinMissionState(Transform):
    """Replay-buffer transform: each sampled transition gains its mission-step's state (and the next).

    Writes ``model_mu``, ``model_sigma``, (``sample_gap``, ``budget_left``), ``track`` (the fleet's,
    (N, L+1, 2)) and ``agent`` at the root and under ``next``: what ``Renderer(observer="agent")`` reads.
    """

    def __init__(self, missions: ReplayBuffer, coverage: bool = False, budget: bool = False, gap_scale: float = PAPER_GAP):
        super().__init__(in_keys=["slot", "agent"], out_keys=[MU_KEY, SIGMA_KEY, "track"])
        self.missions, self.coverage, self.budget, self.gap_scale = missions, coverage, budget, gap_scale

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        shared = self.missions.storage[td.get("slot").cpu()].to(td.device)
        agent = td.get("agent").long()
        for prefix in ((), ("next",)):
            td.set((*prefix, MU_KEY), dequantise(shared.get((*prefix, "mu"))))
            td.set((*prefix, SIGMA_KEY), dequantise(shared.get((*prefix, "sigma"))))
            td.set((*prefix, "track"), shared.get((*prefix, "track")).long())
            if self.coverage:
                td.set((*prefix, GAP_KEY), dequantise(shared.get((*prefix, "gap"))) * self.gap_scale)
            if self.budget:
                td.set((*prefix, BUDGET_KEY), dequantise(shared.get((*prefix, "budget"))))
            td.set((*prefix, "agent"), agent)
        return td

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return self._call(td)


class FleetReplay:
    """Per-agent prioritised replay over a shared, compact mission store.

    Args:
        agents: fleet size N.
        capacity: per-agent transitions kept (the paper: 500 000).
        batch_size, alpha, beta, eps: prioritised sampling settings.
        device: where sampled batches go.
        seed: seed of the sampling generator.
        trail, coverage, budget: what the policy's renderer reads: the last ``trail`` steps of the
            track, (``coverage``) the distance to the samples and (``budget``) the budget left; only
            that is stored.
        gap_scale: the distance to the samples at which the coverage channel saturates (its stored
            range), ``observation.gap_scale(lake)``.
        n_steps, gamma: transitions are stored with n-step returns; the loss discounts its
            bootstrap by gamma ** ``steps_to_next_obs``.
        pool: optional map of the per-cell maps (..., n_water) to what is stored (a window policy's
            raster pooling, ``raster.Raster.pool``); the sampled maps are then the pooled ones.
    """

    def __init__(self, agents: int, capacity: int, batch_size: int, alpha: float, beta: float, eps: float,
                 device: torch.device | str = "cpu", seed: int = 0, n_steps: int = 1, gamma: float = 0.99,
                 trail: int = 0, coverage: bool = False, budget: bool = False, gap_scale: float = PAPER_GAP,
                 pool: Callable[[torch.Tensor], torch.Tensor] | None = None):
        self.agents, self.n_steps, self.gamma, self.trail, self.coverage = agents, n_steps, gamma, trail, coverage
        self.budget, self.gap_scale, self.pool = budget, gap_scale, pool or (lambda maps: maps)
        # A dedicated generator: its state is checkpointed, so a resumed run samples the same batches.
        self.generator = torch.Generator().manual_seed(seed)
        self.missions = ReplayBuffer(storage=LazyTensorStorage(math.ceil(capacity / agents), device="cpu"))
        self.buffer = TensorDictPrioritizedReplayBuffer(
            alpha=alpha, beta=beta, eps=eps, priority_key="td_error",
            storage=LazyTensorStorage(capacity, device="cpu"), batch_size=batch_size,
            transform=JoinMissionState(self.missions, coverage, budget, gap_scale), generator=self.generator,
        )
        self.device = torch.device(device)

    def extend(self, data: TensorDictBase) -> int:
        """Store a collected batch (B, T) in the collector's layout, time last.

        Returns the number of per-agent transitions added.
        """
        data = data.to("cpu")
        if data.ndim == 1:
            data = data[None]
        reward, nxt = data.get(("next", "agents", "reward")), data.get("next")
        ret, last, steps = n_step_returns(reward, nxt.get("done"), self.n_steps, self.gamma)
        if self.n_steps > 1:  # each transition bootstraps from the state after its window
            nxt = nxt[torch.arange(data.shape[0])[:, None], last]
        data, nxt = data.reshape(-1), nxt.reshape(-1)
        ret, steps = ret.reshape(-1, *ret.shape[-2:]), steps.reshape(-1)
        m, n = data.shape[0], self.agents
        shared = TensorDict({**self._shared(data), "next": TensorDict(self._shared(nxt), batch_size=[m])},
                            batch_size=[m])
        slot = self.missions.extend(shared)
        slot = torch.as_tensor(slot).reshape(m, 1).expand(m, n)
        done = nxt.get("done").reshape(m, 1, 1).expand(m, n, 1)
        terminated = nxt.get("terminated").reshape(m, 1, 1).expand(m, n, 1)
        agent_td = TensorDict(
            slot=slot, agent=torch.arange(n, dtype=torch.int16).expand(m, n),
            action=data.get(("agents", "action")),
            action_mask=data.get(MASK_KEY),
            steps_to_next_obs=steps.to(torch.uint8).reshape(m, 1, 1).expand(m, n, 1),
            next=TensorDict(
                reward=ret, done=done, terminated=terminated,
                action_mask=nxt.get(MASK_KEY), batch_size=[m, n],
            ),
            batch_size=[m, n],
        ).reshape(-1)
        self.buffer.extend(agent_td)
        return agent_td.shape[0]

    def _shared(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        """What all agents of a mission-step share, compact: the model maps, the tracks (the gaps)."""
        pool = self.pool
        shared = dict(mu=quantise(pool(td.get(MU_KEY))), sigma=quantise(pool(td.get(SIGMA_KEY))),
                      track=td.get(TRACK_KEY)[..., : self.trail + 1, :].to(torch.int16))
        if self.coverage:  # only the clipped range of the distance to the samples reaches the network
            shared["gap"] = quantise(pool(td.get(GAP_KEY)) / self.gap_scale)
        if self.budget:  # k / max_steps, to 1/255
            shared["budget"] = quantise(td.get(BUDGET_KEY))
        return shared

    def sample(self) -> TensorDictBase:
        return self.buffer.sample().to(self.device)

    def update_priority(self, td: TensorDictBase) -> None:
        """Set the priorities of a sampled batch from the loss's ``td_error``.

        TorchRL's DQNLoss writes the squared TD error; the method prioritises by |delta| (+ eps),
        so the square root is taken here.
        """
        td = td.select("index", "td_error").to("cpu")
        td.set("td_error", td.get("td_error").detach().clamp_min(0).sqrt())
        self.buffer.update_tensordict_priority(td)

    @property
    def beta(self) -> float:
        return self.buffer.sampler.beta

    @beta.setter
    def beta(self, value: float) -> None:
        self.buffer.sampler.beta = value

    def __len__(self) -> int:
        return len(self.buffer)

    def bytes_per_transition(self) -> float:
        """Storage bytes per per-agent transition (its own row plus its share of the mission row)."""
        def row_bytes(storage) -> int:
            td = storage._storage
            return sum(v[0].numel() * v.element_size() for v in td.values(True, True))
        if len(self.buffer) == 0:
            raise RuntimeError("the buffer is empty")
        return row_bytes(self.buffer.storage) + row_bytes(self.missions.storage) / self.agents

    def state_dict(self) -> dict:
        """Both stores as far as they are filled (not their allocated capacity), priorities and cursors."""
        return {"missions": _store_state(self.missions), "buffer": _store_state(self.buffer)}

    def load_state_dict(self, state: dict) -> None:
        _load_store(self.missions, state["missions"])
        _load_store(self.buffer, state["buffer"])


def _store_state(buffer: ReplayBuffer) -> dict:
    """A torchrl buffer's rows as far as it is filled, with its writer's cursor and its sampler.

    The rows are a view of the live storage, not a copy (a copy of a full 150x121 buffer would add
    ~1 GB at every checkpoint): write the state before the buffer changes, as ``checkpoint.save``
    does, synchronously.
    """
    n = len(buffer.storage)
    rows = buffer.storage[:n] if n else None
    return {"rows": rows, "writer": buffer.writer.state_dict(), "sampler": buffer.sampler.state_dict()}


def _load_store(buffer: ReplayBuffer, state: dict) -> None:
    if state["rows"] is not None:
        buffer.storage.set(torch.arange(state["rows"].shape[0]), state["rows"])
    buffer.writer.load_state_dict(state["writer"])
    buffer.sampler.load_state_dict(state["sampler"])
