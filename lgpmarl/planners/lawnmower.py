"""LMPP: the lawn-mower baseline, a boustrophedon sweep of parallel lines per vehicle.

Every vehicle draws a random heading ``a`` and a sweep side ``s = (a - 2) mod 8`` (perpendicular)
at the start of a mission. It travels along its heading; when the next move is blocked (the
action mask says it would leave the water), it moves ``sidesteps`` times towards ``s`` and then
reverses its heading, so successive lines are parallel and ``2 * sidesteps`` px apart. The side
is kept fixed (not recomputed from the reversed heading), otherwise the vehicle would step back
and forth between the same two lines. When the side move is blocked the vehicle takes the
allowed move closest in angle to it; when the whole side half-plane (s-1, s, s+1) is blocked the
sweep has reached the lake's edge and the side flips, sweeping back the other way.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from lgpmarl.consensus import MASK_KEY
from lgpmarl.planners import Planner, angular_preferences, closest_allowed, gather_action, reverse


class LawnMower(Planner):
    """Lawn-mower planner; writes ("agents", "action_value") with the sweep move on top.

    Args:
        env: the ``IPPEnv`` (its fleet size is used).
        seed: seed of the initial headings.
        sidesteps: moves taken sideways between two lines (the public implementation takes 3).
    """

    def __init__(self, env, seed: int = 0, sidesteps: int = 3):
        super().__init__(env.n_agents, seed)
        if sidesteps < 1:
            raise ValueError(f"sidesteps must be >= 1, got {sidesteps}")
        self.sidesteps = int(sidesteps)

    def init_state(self, m: int, n: int, device: torch.device) -> None:
        self.heading = torch.zeros(m, n, dtype=torch.long, device=device)
        self.side = torch.zeros(m, n, dtype=torch.long, device=device)
        self.turn = torch.zeros(m, n, dtype=torch.long, device=device)  # sideways moves left

    def reset_state(self, new: torch.Tensor, td: TensorDictBase) -> None:
        m, n = self.heading.shape
        heading = self.randint(8, m, n, device=self.heading.device)
        new = new[:, None]
        self.heading = torch.where(new, heading, self.heading)
        self.side = torch.where(new, (heading - 2) % 8, self.side)
        self.turn = torch.where(new, 0, self.turn)

    def decide(self, td: TensorDictBase) -> torch.Tensor:
        mask = td.get(MASK_KEY)  # (M, N, 8)
        heading, side, turn = self.heading, self.side, self.turn

        # Turning between two lines: take the side move while it is open, else end the turn.
        turning = turn > 0
        side_ok = gather_action(mask, side)
        sidestep = turning & side_ok
        cut = turning & ~side_ok  # side blocked mid-turn: reverse now and go on along the line
        heading = torch.where(cut, reverse(heading), heading)
        turn = torch.where(cut, 0, turn)

        # Travelling along the line: keep the heading while its move is open.
        travelling = ~sidestep
        fwd_ok = gather_action(mask, heading)
        forward = travelling & fwd_ok
        blocked = travelling & ~fwd_ok

        # Blocked: start a turn. At the lake's edge (no move towards the side at all), flip side.
        half_open = side_ok | gather_action(mask, (side + 1) % 8) | gather_action(mask, (side - 1) % 8)
        side = torch.where(blocked & ~half_open, reverse(side), side)
        turn_move = closest_allowed(mask, side, tiebreak=reverse(heading))

        action = torch.where(sidestep, side, torch.where(forward, heading, turn_move))
        # One side move is done now (the blocked case's move or the turn's next one).
        turn = torch.where(sidestep, turn - 1, torch.where(blocked, self.sidesteps - 1, turn))
        ends_turn = (sidestep | blocked) & (turn == 0)
        heading = torch.where(ends_turn, reverse(heading), heading)

        self.heading, self.side, self.turn = heading, side, turn
        return angular_preferences(action, tiebreak=heading)
