"""LMPP: the lawn-mower baseline, a boustrophedon sweep of parallel lines per vehicle.

Every vehicle draws a random heading ``a`` (uniform over the moves open at its start cell) and a
sweep side ``s = (a - 2) mod 8`` (perpendicular) at the start of a mission. It travels along its
heading; when the next move is blocked (the action mask says it would leave the water), it moves
``sidesteps`` times towards ``s`` and then reverses its heading, so successive lines are parallel
and ``2 * sidesteps`` px apart. The side is kept fixed (not recomputed from the reversed heading),
otherwise the vehicle would step back and forth between the same two lines. When the side move
is blocked the vehicle takes the open diagonal next to it (the one away from the wall), which
gains as much sideways; a turn with no such move left ends early, and the side flips so the
sweep goes on away from that wall. When no side move
(s-1, s, s+1) is open at a blocked line end, the sweep has reached the lake's edge: the side
flips and that turn takes only
``max(1, sidesteps // 2)`` side moves, so the return sweep runs between the outgoing lines
instead of retracing them.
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
        mask = td.get(MASK_KEY)
        u = self.rand(*mask.shape, device=mask.device)
        heading = torch.where(mask | ~mask.any(-1, keepdim=True), u, -1.0).argmax(-1)
        new = new[:, None]
        self.heading = torch.where(new, heading, self.heading)
        self.side = torch.where(new, (heading - 2) % 8, self.side)
        self.turn = torch.where(new, 0, self.turn)

    @staticmethod
    def _side_open(mask: torch.Tensor, side: torch.Tensor) -> torch.Tensor:
        """Whether a side move is open: the side itself or a diagonal next to it (2 px sideways)."""
        return gather_action(mask, side) | gather_action(mask, (side + 1) % 8) | gather_action(mask, (side - 1) % 8)

    def decide(self, td: TensorDictBase) -> torch.Tensor:
        mask = td.get(MASK_KEY)  # (M, N, 8)
        heading, side, turn = self.heading, self.side, self.turn

        # Turning between two lines: keep moving sideways while possible. A turn cut short meets
        # a wall on the side: reverse now, and sweep away from that wall from then on.
        turning = turn > 0
        side_open = self._side_open(mask, side)
        sidestep = turning & side_open
        cut = turning & ~side_open
        heading = torch.where(cut, reverse(heading), heading)
        side = torch.where(cut, reverse(side), side)
        turn = torch.where(cut, 0, turn)

        # Travelling along the line: keep the heading while its move is open.
        travelling = ~sidestep
        fwd_ok = gather_action(mask, heading)
        forward = travelling & fwd_ok
        blocked = travelling & ~fwd_ok

        # Blocked: start a turn. At the lake's edge (no side move at all) the side flips and the
        # turn is half as wide, so the way back runs between the lines already swept.
        flip = blocked & ~self._side_open(mask, side)
        side = torch.where(flip, reverse(side), side)
        # The side move closest to the side; between the two diagonals, the one away from the wall.
        side_move = closest_allowed(mask, side, tiebreak=reverse(heading))
        action = torch.where(forward, heading, side_move)

        width = torch.where(flip, max(1, self.sidesteps // 2), self.sidesteps)
        turn = torch.where(sidestep, turn - 1, torch.where(blocked, width - 1, turn))
        ends_turn = (sidestep | blocked) & (turn == 0)
        heading = torch.where(ends_turn, reverse(heading), heading)

        self.heading, self.side, self.turn = heading, side, turn
        return angular_preferences(action, tiebreak=heading)
