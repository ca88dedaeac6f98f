"""Compact prioritised replay of per-agent transitions.

A collected mission-step holds the state that all its agents share: the model maps and the
distance to the samples on the water cells, and the fleet's recent track. It is stored once,
the maps quantised to uint8, in a mission store (a round-robin torchrl buffer); each agent's
transition in the prioritised buffer keeps only its slot in that store, the slot of the state
it bootstraps from, its agent index, action, reward, flags and move masks. That next state is
the store's row of a later step of the same mission, except after a mission's last step (or a
collected batch's): those states are never a step's own, and go to a second store, ``ends``.
The sampling transform ``JoinMissionState`` puts the shared states back beside each sampled
transition, under the env's keys, and the loss's own renderer draws the frames: no frame is
ever stored.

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
from lgpmarl.keys import (
    BUDGET_KEY,
    FLEET_KEY,
    GAP_KEY,
    LAKE_KEY,
    MASK_KEY,
    MU_KEY,
    SIGMA_KEY,
    TRACK_KEY,
)
from lgpmarl.raster import RasterBank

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

    def __init__(self, missions: ReplayBuffer, ends: ReplayBuffer, coverage: bool = False, budget: bool = False,
                 gap_scale: float = PAPER_GAP):
        super().__init__(in_keys=["slot", "next_slot", "next_end", "agent"], out_keys=[MU_KEY, SIGMA_KEY, "track"])
        self.missions, self.ends = missions, ends
        self.coverage, self.budget, self.gap_scale = coverage, budget, gap_scale

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        slot, next_slot, end = (td.get(k).cpu() for k in ("slot", "next_slot", "next_end"))
        n = slot.shape[0]
        states = self.missions.storage[torch.cat((slot, torch.where(end, slot, next_slot)))]
        current, following = states[:n], states[n:]
        if end.any():
            following[end] = self.ends.storage[next_slot[end]]
        agent = td.get("agent").long()
        for prefix, shared in (((), current), (("next",), following)):
            shared = shared.to(td.device)
            td.set((*prefix, MU_KEY), dequantise(shared.get("mu")))
            td.set((*prefix, SIGMA_KEY), dequantise(shared.get("sigma")))
            td.set((*prefix, "track"), shared.get("track").long())
            if self.coverage:
                td.set((*prefix, GAP_KEY), dequantise(shared.get("gap")) * self.gap_scale)
            if self.budget:
                td.set((*prefix, BUDGET_KEY), dequantise(shared.get("budget")))
            if LAKE_KEY in shared.keys():
                td.set((*prefix, LAKE_KEY), shared.get(LAKE_KEY).long())
                td.set((*prefix, FLEET_KEY), shared.get(FLEET_KEY).long())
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
        bank: the lakes of a run on many lakes (``raster.RasterBank``): each batch is stored with its
            lake's index (``extend(data, lake=k)``), its maps pooled on that lake's pixels and padded, the
            distance to the samples scaled by that lake's ``gap_scale``, the fleet's track padded to
            ``max_agents`` vehicles and its fleet size; ``agents`` is then the smallest fleet flown.
    """

    def __init__(self, agents: int, capacity: int, batch_size: int, alpha: float, beta: float, eps: float,
                 device: torch.device | str = "cpu", seed: int = 0, n_steps: int = 1, gamma: float = 0.99,
                 trail: int = 0, coverage: bool = False, budget: bool = False, gap_scale: float = PAPER_GAP,
                 pool: Callable[[torch.Tensor], torch.Tensor] | None = None, bank: RasterBank | None = None,
                 max_agents: int | None = None, gap_scales: list[float] | None = None):
        self.agents, self.n_steps, self.gamma, self.trail, self.coverage = agents, n_steps, gamma, trail, coverage
        self.budget, self.gap_scale, self.pool = budget, gap_scale, pool or (lambda maps: maps)
        self.bank, self.max_agents, self.gap_scales = bank, max_agents or agents, gap_scales
        if bank is not None:
            if gap_scales is None or len(gap_scales) != len(bank):
                raise ValueError("a replay on many lakes needs each lake's gap scale")
            gap_scale = 1.0  # stored already scaled, each lake by its own
        # A dedicated generator: its state is checkpointed, so a resumed run samples the same batches.
        self.generator = torch.Generator().manual_seed(seed)
        rows = math.ceil(capacity / agents)  # a mission-step's state outlives its agents' transitions
        self.missions = ReplayBuffer(storage=LazyTensorStorage(rows, device="cpu"))
        # The next states that are no step's own state. Fewer than the steps, so this store never wraps
        # before the transitions that read it are gone; its pages are resident only as far as it is written.
        self.ends = ReplayBuffer(storage=LazyTensorStorage(rows, device="cpu"))
        self.buffer = TensorDictPrioritizedReplayBuffer(
            alpha=alpha, beta=beta, eps=eps, priority_key="td_error",
            storage=LazyTensorStorage(capacity, device="cpu"), batch_size=batch_size,
            transform=JoinMissionState(self.missions, self.ends, coverage, budget, gap_scale), generator=self.generator,
        )
        self.device = torch.device(device)

    def extend(self, data: TensorDictBase, lake: int | None = None) -> int:
        """Store a collected batch (B, T) in the collector's layout, time last (``lake``: its lake in the bank).

        Returns the number of per-agent transitions added.
        """
        if (lake is None) != (self.bank is None):
            raise ValueError("a replay on many lakes stores each batch with its lake (extend(data, lake=k)), "
                             "and only such a replay")
        data = data.to("cpu")
        if data.ndim == 1:
            data = data[None]
        b, t_len = data.shape
        following = data.get("next")
        done_at = following.get("done")  # (B, T, 1)
        ret, last, steps = n_step_returns(following.get(("agents", "reward")), done_at, self.n_steps, self.gamma)
        rows = torch.arange(b)[:, None]
        # Each transition bootstraps from the state after its window: its flags and masks here, its maps by slot.
        nxt = following.select("done", "terminated", MASK_KEY)[rows, last]
        state_slot = torch.as_tensor(self.missions.extend(TensorDict(self._shared(data.reshape(-1), lake),
                                                                     batch_size=[b * t_len])))
        state_slot = state_slot.reshape(b, t_len)
        # The state after step t is step t + 1's own unless the mission ended at t or the batch does.
        ended = done_at[..., 0].clone()
        ended[:, -1] = True
        end_slot = torch.zeros(b, t_len, dtype=torch.long)
        nxt_ended = following[ended]
        end_slot[ended] = torch.as_tensor(self.ends.extend(TensorDict(self._shared(nxt_ended, lake),
                                                                      batch_size=nxt_ended.shape)))
        next_end = ended[rows, last]
        next_slot = torch.where(next_end, end_slot[rows, last], state_slot[rows, (last + 1).clamp_max(t_len - 1)])
        data, nxt = data.reshape(-1), nxt.reshape(-1)
        ret, steps = ret.reshape(-1, *ret.shape[-2:]), steps.reshape(-1)
        m, n = data.shape[0], data.get(("agents", "action")).shape[-1]
        per_agent = lambda x: x.reshape(m, 1).expand(m, n)  # noqa: E731
        done = nxt.get("done").reshape(m, 1, 1).expand(m, n, 1)
        terminated = nxt.get("terminated").reshape(m, 1, 1).expand(m, n, 1)
        agent_td = TensorDict(
            slot=per_agent(state_slot), next_slot=per_agent(next_slot), next_end=per_agent(next_end),
            agent=torch.arange(n, dtype=torch.int16).expand(m, n),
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

    def _shared(self, td: TensorDictBase, lake: int | None = None) -> dict[str, torch.Tensor]:
        """What all agents of a mission-step share, compact: the model maps, the tracks (the gaps); on many lakes,
        pooled on lake ``lake``'s pixels, with its index and the fleet's size."""
        pool, gap_scale = self.pool, self.gap_scale
        track = td.get(TRACK_KEY)[..., : self.trail + 1, :].to(torch.int16)
        if self.bank is not None:
            k = lake
            pool = lambda maps: self.bank.pad(k, self.bank.rasters[k].pool(maps))  # noqa: E731
            gap_scale = self.gap_scales[k]
            fleet = track.shape[-3]
            if fleet > self.max_agents:
                raise ValueError(f"a batch of {fleet} vehicles in a replay padded to {self.max_agents}")
            track = torch.nn.functional.pad(track, (0, 0, 0, 0, 0, self.max_agents - fleet))
        shared = dict(mu=quantise(pool(td.get(MU_KEY))), sigma=quantise(pool(td.get(SIGMA_KEY))), track=track)
        if self.bank is not None:
            shared[LAKE_KEY] = torch.full((track.shape[0], 1), k, dtype=torch.int16)
            shared[FLEET_KEY] = torch.full((track.shape[0], 1), fleet, dtype=torch.uint8)
        if self.coverage:  # only the clipped range of the distance to the samples reaches the network
            shared["gap"] = quantise(pool(td.get(GAP_KEY)) / gap_scale)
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
        """Resident storage bytes per transition kept: every row written to the three stores, over ``len(self)``.

        Rows of the end store stay resident once written, so the figure counts them all."""
        def stored_bytes(store: ReplayBuffer) -> int:
            td = store.storage._storage
            return len(store) * sum(v[0].numel() * v.element_size() for v in td.values(True, True))
        if len(self.buffer) == 0:
            raise RuntimeError("the buffer is empty")
        return sum(stored_bytes(store) for store in (self.buffer, self.missions, self.ends)) / len(self.buffer)

    def state_dict(self) -> dict:
        """The stores as far as they are filled (not their allocated capacity), priorities and cursors.

        Tensors and plain containers only (the rows a nested dict, the sampler's segment trees the
        tensors of their leaves): a checkpoint loads with ``weights_only=True``.
        """
        return {"missions": _store_state(self.missions), "ends": _store_state(self.ends),
                "buffer": _store_state(self.buffer)}

    def load_state_dict(self, state: dict) -> None:
        state = {k: {**v, "rows": as_rows(v["rows"])} for k, v in state.items()}
        if "ends" not in state:
            state = _with_ends(state)
        stored = [state[k]["rows"] for k in ("missions", "ends") if state[k]["rows"] is not None]
        if len(stored) == 2 and set(stored[0].keys(True, True)) != set(stored[1].keys(True, True)):
            raise ValueError("a replay checkpoint whose end states hold other keys than its mission states")
        _load_store(self.missions, state["missions"])
        _load_store(self.ends, state["ends"])
        _load_store(self.buffer, state["buffer"])


#: The sampler's segment trees in its ``state_dict``: saved as the tensors of their leaves.
TREES = ("_sum_tree", "_min_tree")


def as_rows(rows: TensorDictBase | dict | None) -> TensorDictBase | None:
    """A store's saved rows (a nested dict of tensors, one row per leading index) as a TensorDict."""
    if rows is None or isinstance(rows, TensorDictBase):
        return rows
    return TensorDict(rows).auto_batch_size_(batch_dims=1)


def _store_state(buffer: ReplayBuffer) -> dict:
    """A torchrl buffer's rows as far as it is filled, with its writer's cursor and its sampler.

    A store at least half full gives a view of its live storage, not a copy (a copy of a full
    150x121 buffer would add ~0.5 GB at every checkpoint): write the state before the buffer
    changes, as ``checkpoint.save`` does, synchronously. ``torch.save`` writes a view's whole
    storage, so a store less full gives a copy of its rows: the file holds at most twice the rows.
    """
    n = len(buffer.storage)
    rows = buffer.storage[:n] if n else None
    if rows is not None and 2 * n < buffer.storage.max_size:
        rows = rows.clone()
    sampler = buffer.sampler.state_dict()
    for key in TREES:
        if key in sampler:  # torchrl's C++ tree pickles as a numpy array: its leaves as a tensor
            sampler[key] = sampler[key].at(torch.arange(sampler[key].size))
    return {"rows": None if rows is None else rows.to_dict(), "writer": buffer.writer.state_dict(), "sampler": sampler}


def _load_store(buffer: ReplayBuffer, state: dict) -> None:
    if state["rows"] is not None:
        buffer.storage.set(torch.arange(state["rows"].shape[0]), state["rows"])
    buffer.writer.load_state_dict(state["writer"])
    sampler = dict(state["sampler"])
    for key in TREES:
        if isinstance(sampler.get(key), torch.Tensor):  # its leaves: a tree of the sampler's own kind that holds them
            leaves = sampler[key].to("cpu", torch.float32)
            tree = type(getattr(buffer.sampler, key))(leaves.numel())
            tree.update(torch.arange(leaves.numel()), leaves)
            sampler[key] = tree
    buffer.sampler.load_state_dict(sampler)


def _with_ends(state: dict) -> dict:
    """A buffer state of the layout before ``ends`` (each mission row held its next state too) in this one.

    Every old row's next state becomes the ``ends`` row of the same index, which each transition then
    reads: the same samples, at the old layout's memory.
    """
    missions, buffer = dict(state["missions"]), dict(state["buffer"])
    rows, transitions = missions["rows"], buffer["rows"]
    ends = {"rows": None, "writer": missions["writer"], "sampler": missions["sampler"]}
    if rows is not None:
        ends["rows"], missions["rows"] = rows.get("next"), rows.exclude("next")
    if transitions is not None:
        slot = transitions.get("slot")
        buffer["rows"] = transitions.clone(False).update(
            {"next_slot": slot, "next_end": torch.ones_like(slot, dtype=torch.bool)})
    return {"missions": missions, "ends": ends, "buffer": buffer}
