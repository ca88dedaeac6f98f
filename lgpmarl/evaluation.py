"""Rollouts of a fleet policy over held-out missions, and their summary figures."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from lgpmarl.env import IPPEnv

#: Seed offsets of the mission streams, so the streams never coincide with the training seed's.
TRAIN_EVAL_SEED = 1_000_003  # periodic evaluation during training
TEST_SEED = 2_000_003  # evaluate.py


@torch.no_grad()
def rollout(env: IPPEnv, policy, seed: int) -> TensorDictBase:
    """One greedy mission per env slot, from the missions that ``seed`` draws: (B, T) tensordict."""
    env.set_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(env.max_steps, policy, break_when_any_done=False)


def summarise(td: TensorDictBase) -> dict[str, float]:
    """Mean final nSoR, mean per-agent return and total rejected moves of a rollout."""
    nxt = td.get("next")
    return {
        "nsor": nxt.get("nsor")[:, -1].mean().item(),
        "return": nxt.get(("agents", "reward")).sum(1).mean().item(),
        "collisions": nxt.get(("agents", "collisions"))[:, -1].sum().item(),
    }


def paths(td: TensorDictBase, mission: int = 0) -> torch.Tensor:
    """(T+1, N, 2) positions of one mission, start included."""
    start = td.get(("agents", "position"))[mission, :1]
    return torch.cat((start, td.get(("next", "agents", "position"))[mission]), 0)
