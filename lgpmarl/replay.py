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

from lgpmarl.env import build_observation
from lgpmarl.lake import Lake

QUANT = 255.0


def quantise(x: torch.Tensor) -> torch.Tensor:
    return (x.clamp(0, 1) * QUANT).round().to(torch.uint8)


def dequantise(q: torch.Tensor) -> torch.Tensor:
    return q.float() / QUANT


class RebuildObservation(Transform):
    """Replay-buffer transform: compact per-agent transitions -> full observations for DQNLoss."""

    def __init__(self, lake: Lake, missions: ReplayBuffer):
        super().__init__(in_keys=["slot", "agent"], out_keys=["observation", ("next", "observation")])
        self.lake, self.missions = lake, missions

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        shared = self.missions.storage[td.get("slot").cpu()].to(td.device)
        agent = td.get("agent").long()
        lake = self.lake.to(td.device)
        for prefix in ((), ("next",)):
            obs = build_observation(
                lake,
                dequantise(shared.get((*prefix, "mu"))),
                dequantise(shared.get((*prefix, "sigma"))),
                shared.get((*prefix, "positions")).long(),
                agent,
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
    """

    def __init__(self, lake: Lake, agents: int, capacity: int, batch_size: int, alpha: float,
                 beta: float, eps: float, device: torch.device | str = "cpu", seed: int = 0):
        self.agents = agents
        # A dedicated generator: its state is checkpointed, so a resumed run samples the same batches.
        self.generator = torch.Generator().manual_seed(seed)
        self.missions = ReplayBuffer(storage=LazyTensorStorage(math.ceil(capacity / agents), device="cpu"))
        self.buffer = TensorDictPrioritizedReplayBuffer(
            alpha=alpha, beta=beta, eps=eps, priority_key="td_error",
            storage=LazyTensorStorage(capacity, device="cpu"), batch_size=batch_size,
            transform=RebuildObservation(lake.to("cpu"), self.missions), generator=self.generator,
        )
        self.device = torch.device(device)

    def extend(self, data: TensorDictBase) -> int:
        """Store a collected batch (any leading dims, env layout). Returns per-agent transitions added."""
        data = data.reshape(-1).to("cpu")
        m, n = data.shape[0], self.agents
        nxt = data.get("next")
        shared = TensorDict(
            mu=quantise(data.get("model_mu")), sigma=quantise(data.get("model_sigma")),
            positions=data.get(("agents", "position")).to(torch.int16),
            next=TensorDict(
                mu=quantise(nxt.get("model_mu")), sigma=quantise(nxt.get("model_sigma")),
                positions=nxt.get(("agents", "position")).to(torch.int16), batch_size=[m],
            ),
            batch_size=[m],
        )
        slot = self.missions.extend(shared)
        slot = torch.as_tensor(slot).reshape(m, 1).expand(m, n)
        done = nxt.get("done").reshape(m, 1, 1).expand(m, n, 1)
        terminated = nxt.get("terminated").reshape(m, 1, 1).expand(m, n, 1)
        agent_td = TensorDict(
            slot=slot, agent=torch.arange(n, dtype=torch.int16).expand(m, n),
            action=data.get(("agents", "action")),
            action_mask=data.get(("agents", "action_mask")),
            next=TensorDict(
                reward=nxt.get(("agents", "reward")), done=done, terminated=terminated,
                action_mask=nxt.get(("agents", "action_mask")), batch_size=[m, n],
            ),
            batch_size=[m, n],
        ).reshape(-1)
        self.buffer.extend(agent_td)
        return agent_td.shape[0]

    def sample(self) -> TensorDictBase:
        return self.buffer.sample().to(self.device)

    def update_priority(self, td: TensorDictBase) -> None:
        self.buffer.update_tensordict_priority(td.to("cpu"))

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
