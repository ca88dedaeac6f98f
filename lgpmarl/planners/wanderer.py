"""RWPP: the random-wanderer baseline.

Every vehicle starts with a random allowed heading and keeps it while its next move stays on the
water; when it would be blocked it draws a new heading uniformly among the allowed moves other
than the reverse of the current one (the reverse only when nothing else is allowed).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from lgpmarl.consensus import MASK_KEY
from lgpmarl.planners import Planner, angular_preferences, gather_action, reverse


class RandomWanderer(Planner):
    """Random-wanderer planner; writes ("agents", "action_value") with its heading on top."""

    def __init__(self, env, seed: int = 0):
        super().__init__(env.n_agents, seed)

    def init_state(self, m: int, n: int, device: torch.device) -> None:
        self.heading = torch.zeros(m, n, dtype=torch.long, device=device)

    def _draw(self, allowed: torch.Tensor, fallback: torch.Tensor) -> torch.Tensor:
        """A uniformly random allowed move (M, N); ``fallback`` where none is allowed."""
        u = self.rand(*allowed.shape, device=allowed.device)
        choice = torch.where(allowed, u, -1.0).argmax(-1)
        return torch.where(allowed.any(-1), choice, fallback)

    def reset_state(self, new: torch.Tensor, td: TensorDictBase) -> None:
        mask = td.get(MASK_KEY)
        start = self._draw(mask, self.heading)
        self.heading = torch.where(new[:, None], start, self.heading)

    def decide(self, td: TensorDictBase) -> torch.Tensor:
        mask = td.get(MASK_KEY)  # (M, N, 8)
        heading = self.heading
        back = reverse(heading)
        keep = gather_action(mask, heading)
        not_back = mask & (torch.arange(8, device=mask.device) != back[..., None])
        # Nothing but the reverse open: take it (if even that is closed, keep the heading).
        fallback = torch.where(gather_action(mask, back), back, heading)
        heading = torch.where(keep, heading, self._draw(not_back, fallback))
        self.heading = heading
        return angular_preferences(heading)
