"""Compact prioritised replay of per-agent transitions.

A collected mission-step holds the model maps that all its agents share. They are stored once,
quantised to uint8 on the water cells only, in a mission store (a round-robin torchrl buffer),
and each agent's transition in the prioritised buffer keeps only its slot in that store, its
agent index, action, reward, flags and move masks. The sampling transform ``RebuildObservation``
turns a sampled batch back into full (5, H, W) observations for the loss.

Bytes per per-agent transition: see ``bytes_per_transition``.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictPrioritizedReplayBuffer
from torchrl.envs import Transform

from lgpmarl.env import GAP_SCALE, build_observation
from lgpmarl.lake import Lake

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


class RebuildObservation(Transform):
    """Replay-buffer transform: compact per-agent transitions -> full observations for DQNLoss."""

    def __init__(self, lake: Lake, missions: ReplayBuffer, view: str, coverage: bool = False):
        super().__init__(in_keys=["slot", "agent"], out_keys=["observation", ("next", "observation")])
        self.lake, self.missions, self.view, self.coverage = lake, missions, view, coverage

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        shared = self.missions.storage[td.get("slot").cpu()].to(td.device)
        agent = td.get("agent").long()
        lake = self.lake.to(td.device)
        for prefix in ((), ("next",)):
            obs = build_observation(
                lake,
                dequantise(shared.get((*prefix, "mu"))),
                dequantise(shared.get((*prefix, "sigma"))),
                shared.get((*prefix, "track")).long(),
                agent,
                self.view,
                dequantise(shared.get((*prefix, "gap"))) * GAP_SCALE if self.coverage else None,
            )
            td.set((*prefix, "observation"), obs)
        return td

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return self._call(td)


class FleetReplay:
    """Per-agent prioritised replay over a shared, compact mission store.

    Args:
        lake: the map (to rebuild observations).
        agents: fleet size N.
        capacity: per-agent transitions kept (the paper: 500 000).
        batch_size, alpha, beta, eps: prioritised sampling settings.
        device: where sampled batches go.
        seed: seed of the sampling generator.
        view, coverage: the env's observation frame ("centred" or "map") and whether it shows the
            fleet's coverage (then stored per mission-step).
        n_steps, gamma: transitions are stored with n-step returns; the loss discounts its
            bootstrap by gamma ** ``steps_to_next_obs``.
    """

    def __init__(self, lake: Lake, agents: int, capacity: int, batch_size: int, alpha: float,
                 beta: float, eps: float, device: torch.device | str = "cpu", seed: int = 0,
                 view: str = "centred", n_steps: int = 1, gamma: float = 0.99, coverage: bool = False):
        self.agents, self.n_steps, self.gamma, self.coverage = agents, n_steps, gamma, coverage
        # A dedicated generator: its state is checkpointed, so a resumed run samples the same batches.
        self.generator = torch.Generator().manual_seed(seed)
        self.missions = ReplayBuffer(storage=LazyTensorStorage(math.ceil(capacity / agents), device="cpu"))
        self.buffer = TensorDictPrioritizedReplayBuffer(
            alpha=alpha, beta=beta, eps=eps, priority_key="td_error",
            storage=LazyTensorStorage(capacity, device="cpu"), batch_size=batch_size,
            transform=RebuildObservation(lake.to("cpu"), self.missions, view, coverage), generator=self.generator,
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
            action_mask=data.get(("agents", "action_mask")),
            steps_to_next_obs=steps.to(torch.uint8).reshape(m, 1, 1).expand(m, n, 1),
            next=TensorDict(
                reward=ret, done=done, terminated=terminated,
                action_mask=nxt.get(("agents", "action_mask")), batch_size=[m, n],
            ),
            batch_size=[m, n],
        ).reshape(-1)
        self.buffer.extend(agent_td)
        return agent_td.shape[0]

    def _shared(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        """What all agents of a mission-step share, compact: the model maps, the tracks (the gaps)."""
        shared = dict(mu=quantise(td.get("model_mu")), sigma=quantise(td.get("model_sigma")),
                      track=td.get(("agents", "track")).to(torch.int16))
        if self.coverage:  # only the clipped range of the distance to the samples reaches the network
            shared["gap"] = quantise(td.get("sample_gap") / GAP_SCALE)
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
        return {"missions": self.missions.state_dict(), "buffer": self.buffer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.missions.load_state_dict(state["missions"])
        self.buffer.load_state_dict(state["buffer"])
