"""EG-PSO: the enhanced-GP particle-swarm baseline (Kathen et al.), one particle per vehicle.

Each vehicle keeps a continuous velocity v (px/step) updated at every decision as

    v <- w v + r1 e(pbest - x) + r2 e(gbest - x) + r3 e(argmax sigma - x) + r4 e(argmax mu - x)

with r_i = c_i * U(0, 1) drawn per dimension, e(d) = d / |d| (0 where d = 0), and |v| clamped to
[v_min, v_max] = [2, 5]. pbest is the cell where the vehicle measured its highest value so far
(compared with the *current* measurement, unlike the public implementation's stale comparison),
gbest the fleet's best of those, and argmax sigma / argmax mu are taken over the model maps the
env exposes (root ``model_sigma`` / ``model_mu`` on ``env.lake.water``). The preference of move a
is the cosine between v and the lake's move a; SafeConsensus then picks the best admissible move, which
plays the role of the implementation's "snap to the closest water cell". Meant to run with the
global GP: ``IPPEnv(..., model="global")``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from lgpmarl.keys import MEASUREMENT_KEY, MU_KEY, POSITION_KEY, SIGMA_KEY
from lgpmarl.planners import Planner

#: (w, c1, c2, c3, c4) of the paper's EG-PSO.
COEFFICIENTS = (1.0, 2.0187, 0.0, 3.2697, 0.0)


def unit(d: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    """d / |d| along the last dim, 0 where d = 0."""
    norm = d.norm(dim=-1, keepdim=True)
    return torch.where(norm > eps, d / norm.clamp_min(eps), 0.0)


class EGPSO(Planner):
    """EG-PSO planner; writes ("agents", "action_value") = cos(v, move a).

    Args:
        env: the ``IPPEnv`` (its lake and fleet size are used).
        seed: seed of the random coefficients.
        coefficients: (w, c1, c2, c3, c4).
        speed: (v_min, v_max), the clamp of |v| in the paper's px (290 m) per step. Only v's direction
            picks the move and the attractors enter as unit vectors, so the same values hold on any grid.
    """

    extra_in_keys = (MEASUREMENT_KEY, MU_KEY, SIGMA_KEY)

    def __init__(self, env, seed: int = 0, coefficients: tuple = COEFFICIENTS, speed: tuple = (2.0, 5.0)):
        super().__init__(env.n_agents, seed)
        if len(coefficients) != 5:
            raise ValueError(f"coefficients must be (w, c1, c2, c3, c4), got {coefficients}")
        if not 0 < speed[0] <= speed[1]:
            raise ValueError(f"speed must satisfy 0 < v_min <= v_max, got {speed}")
        self.w, *c = (float(x) for x in coefficients)
        self.c = torch.tensor(c)
        self.v_min, self.v_max = float(speed[0]), float(speed[1])
        self.water = env.lake.water.clone()  # (n_water, 2) long
        self.moves = env.lake.moves.clone()

    def init_state(self, m: int, n: int, device: torch.device) -> None:
        self.velocity = torch.zeros(m, n, 2, device=device)
        self.best_position = torch.zeros(m, n, 2, device=device)
        self.best_value = torch.full((m, n), -torch.inf, device=device)

    def reset_state(self, new: torch.Tensor, td: TensorDictBase) -> None:
        new = new[:, None]
        self.velocity = torch.where(new[..., None], 0.0, self.velocity)
        # -inf best: the first decision's personal-best update takes the start cell.
        self.best_value = torch.where(new, -torch.inf, self.best_value)
        pos = td.get(POSITION_KEY).float()
        self.best_position = torch.where(new[..., None], pos, self.best_position)

    def decide(self, td: TensorDictBase) -> torch.Tensor:
        pos = td.get(POSITION_KEY).float()  # (M, N, 2)
        dev = pos.device
        m, n = pos.shape[:2]
        value = td.get(MEASUREMENT_KEY).reshape(m, n).float()

        # Personal bests from the current measurement; the fleet's best of them.
        better = value > self.best_value
        self.best_value = torch.where(better, value, self.best_value)
        self.best_position = torch.where(better[..., None], pos, self.best_position)
        leader = self.best_value.argmax(1)  # (M,)
        gbest = self.best_position[torch.arange(m, device=dev), leader]  # (M, 2)

        water = self.water.to(dev).float()
        explore = water[td.get(SIGMA_KEY).argmax(-1)]  # (M, 2)
        exploit = water[td.get(MU_KEY).argmax(-1)]

        attractors = torch.stack(
            (self.best_position, gbest[:, None].expand(m, n, 2), explore[:, None].expand(m, n, 2),
             exploit[:, None].expand(m, n, 2)), 2,
        )  # (M, N, 4, 2)
        r = self.c.to(dev)[:, None] * self.rand(m, n, 4, 2, device=dev)
        v = self.w * self.velocity + (r * unit(attractors - pos[:, :, None])).sum(2)

        # |v| in [v_min, v_max]; a zero velocity gets a random heading of speed v_min.
        norm = v.norm(dim=-1, keepdim=True)
        angle = 2 * torch.pi * self.rand(m, n, device=dev)
        random_dir = torch.stack((angle.cos(), angle.sin()), -1)
        v = torch.where(norm > 1e-6, v / norm.clamp_min(1e-6) * norm.clamp(self.v_min, self.v_max),
                        self.v_min * random_dir)
        self.velocity = v

        moves = self.moves.to(dev).float()
        return (v @ moves.T) / (v.norm(dim=-1, keepdim=True) * moves.norm(dim=-1))
