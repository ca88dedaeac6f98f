"""The agents' observations: frames rendered from the compact mission state, inside the policy.

The env emits only what defines a mission's state (the model maps on the water cells, the
fleet's recent track, the distance to the samples); the ``Renderer`` at the head of the
Q-network's ``TensorDictSequential`` turns it into frames, the same way for acting, for learning
from replay batches and for evaluation. Frames are never stored.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from lgpmarl.gp.local import lake_radius
from lgpmarl.lake import Lake

VIEWS = ("centred", "map")
#: The paper's channels: clip(mu), sigma, the other vehicles, the vehicle itself, the navigation map.
PAPER_CHANNELS = 5
#: The coverage channel: distance to the nearest sample / 2r (a local GP's reach), clipped to 1: ``gap_scale``.

#: Keys of the compact state, as the env writes them (per mission at the root, per agent under "agents").
MU_KEY, SIGMA_KEY, GAP_KEY, TRACK_KEY = "model_mu", "model_sigma", "sample_gap", ("agents", "track")
BUDGET_KEY = "budget_left"  # (..., 1) fraction of the mission's steps still to go: 1 at the start, 0 at the end
FRAME_KEY = ("agents", "observation")


def gap_scale(lake: Lake) -> float:
    """2r in ``lake``'s cells: the distance to the samples at which the coverage channel reads 1."""
    return 2 * lake_radius(lake)


def observation_shape(lake: Lake, view: str = "centred", coverage: bool = False,
                      budget: bool = False) -> tuple[int, int, int]:
    """(C, H, W) of one agent's observation: the map's frame, or a (2H-1, 2W-1) frame centred on the agent.

    C is the paper's 5 channels, plus one each when the fleet's coverage and the budget left are shown.
    """
    h, w = lake.shape
    c = PAPER_CHANNELS + int(coverage) + int(budget)
    return (c, h, w) if view == "map" else (c, 2 * h - 1, 2 * w - 1)


def render(
    lake: Lake, mu: torch.Tensor, sigma: torch.Tensor, track: torch.Tensor, agent: torch.Tensor | None = None,
    view: str = "centred", gap: torch.Tensor | None = None, budget: torch.Tensor | None = None,
) -> torch.Tensor:
    """Egocentric frames from per-water-cell model values.

    Args:
        mu, sigma: (M, n_water) model mean and std of M missions (any float type).
        track: (M, N, 2) long positions of the fleet, or (M, N, L+1, 2) positions now and in the
            last L steps (most recent first): the 'own' channel then also draws the agent's
            recent path, fading linearly from 1 (now) to 1/(L+1) (L steps ago).
        agent: (M,) index of the observing agent; None gives every agent, (M, N, C, ...).
        view: "map" keeps the map's frame (the paper: the agent is marked by the 'own' channel);
            "centred" shifts every channel so the agent sits at the centre of a (2H-1, 2W-1) frame
            (cells beyond the map read 0, so the whole lake stays in view from any cell), which
            lets a convolutional network relate moves to what lies around the agent.
        gap: optional (M, n_water) distance from each water cell to the mission's nearest
            sample: drawn as a sixth channel, gap / (2r) clipped to [0, 1] (2r: a local GP's reach).
        budget: optional (M,) fraction of the mission's budget left, drawn on the water cells as
            the last channel (a mission's value of acting depends on how long it has left).

    Returns:
        (M, C, H', W') or (M, N, C, H', W') float32: clip(mu, 0, 1), sigma, the other agents, the
        agent itself (and its fading path), the navigation map (C = 5), then the scaled gap and
        the budget left when given.

    Every channel is scattered straight into its frame: only water cells and vehicles are written.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    track = track[:, :, None] if track.ndim == 3 else track
    positions = track[:, :, 0]
    m, n, length = track.shape[:3]
    h, w = lake.shape
    channels, fh, fw = observation_shape(lake, view, gap is not None, budget is not None)
    dev = positions.device
    if agent is None:  # every agent observes: O = M * N observers
        mission = torch.arange(m, device=dev).repeat_interleave(n)
        observer = torch.arange(n, device=dev).repeat(m)
    else:
        mission, observer = torch.arange(m, device=dev), agent.long()
    me = positions[mission, observer]  # (O, 2)
    # Flat index of map cell (0, 0) in each observer's frame.
    origin = torch.zeros_like(me[:, 0]) if view == "map" else (h - 1 - me[:, 0]) * fw + (w - 1 - me[:, 1])
    flat = lambda cells: origin[:, None] + cells[..., 0] * fw + cells[..., 1]  # noqa: E731  (O, K) frame indices
    water = flat(lake.water[None])  # (O, n_water)
    fleet = flat(positions[mission])  # (O, N)
    frame = torch.zeros(mission.shape[0], channels, fh * fw, device=dev)
    # A fitted output scale > 1 can push sigma above 1: both channels are clipped to [0, 1].
    frame[:, 0].scatter_(1, water, mu[mission].float().clamp(0, 1))
    frame[:, 1].scatter_(1, water, sigma[mission].float().clamp(0, 1))
    others = (torch.arange(n, device=dev) != observer[:, None]).float()  # (O, N)
    frame[:, 2].scatter_add_(1, fleet, others)
    fade = 1.0 - torch.arange(length, device=dev) / length  # 1 now, 1/(L+1) L steps ago; revisits keep the max
    frame[:, 3].scatter_reduce_(1, flat(track[mission, observer]), fade.expand(me.shape[0], -1), "amax")
    frame[:, 4].scatter_(1, water, 1.0)
    if gap is not None:
        frame[:, 5].scatter_(1, water, (gap[mission].float() / gap_scale(lake)).clamp(0, 1))
    if budget is not None:
        frame[:, -1].scatter_(1, water, budget[mission].float().clamp(0, 1)[:, None].expand_as(water))
    shape = (m, n) if agent is None else (m,)
    return frame.reshape(*shape, channels, fh, fw)


class Renderer(TensorDictModuleBase):
    """TensorDict module: compact mission state -> the agents' frames (the head of the Q-network).

    Two layouts share it:
    - the fleet's (acting, evaluation): reads the env's keys and writes every agent's frame to
      ``("agents", "observation")`` (..., N, C, H', W');
    - one agent per row (learning): with ``observer="agent"``, reads the same root keys, the
      fleet's track under ``"track"`` and the observing agent's index under ``"agent"``, and writes
      ``"observation"`` (..., C, H', W').

    Args:
        lake: the map the policy was trained on.
        view, trail, coverage, budget: the observation settings (``config.ObservationConfig``).
        observer: None for the fleet layout, else the key of the observing agent's index.
        reuse: leave a frame already in the tensordict as it is (the DQN loss draws a batch's next
            frames once for its two reads of them, ``dqn.FleetDQNLoss``).
    """

    def __init__(self, lake: Lake, view: str = "centred", trail: int = 0, coverage: bool = False,
                 observer: str | None = None, reuse: bool = False, budget: bool = False):
        super().__init__()
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        self.lake, self.view, self.trail, self.coverage, self.observer = lake, view, int(trail), bool(coverage), observer
        self.budget, self.reuse = bool(budget), reuse
        self.track_key = TRACK_KEY if observer is None else "track"
        self.in_keys = [MU_KEY, SIGMA_KEY, self.track_key] + ([GAP_KEY] if coverage else []) + \
            ([BUDGET_KEY] if budget else []) + ([observer] if observer else [])
        self.out_keys = [FRAME_KEY if observer is None else "observation"]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, H', W') of one frame."""
        return observation_shape(self.lake, self.view, self.coverage, self.budget)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.reuse and self.out_keys[0] in tensordict.keys(include_nested=True):
            return tensordict
        mu = tensordict.get(MU_KEY)
        lead = mu.shape[:-1]
        flat = lambda t: t.reshape(-1, *t.shape[len(lead):])  # noqa: E731  (missions, ...)
        track = flat(tensordict.get(self.track_key))
        if track.shape[-2] < self.trail + 1:
            raise ValueError(f"the policy draws a trail of {self.trail} steps, the state holds a track of "
                             f"{track.shape[-2] - 1}: build the env with trail >= {self.trail}")
        lake = self.lake if self.lake.device == mu.device else self.lake.to(mu.device)
        agent = flat(tensordict.get(self.observer)) if self.observer else None
        gap = flat(tensordict.get(GAP_KEY)) if self.coverage else None
        budget = flat(tensordict.get(BUDGET_KEY))[:, 0] if self.budget else None
        frame = render(lake, flat(mu), flat(tensordict.get(SIGMA_KEY)), track[..., : self.trail + 1, :].long(),
                       agent, self.view, gap, budget)
        tensordict.set(self.out_keys[0], frame.reshape(*lead, *frame.shape[1:]))
        return tensordict

    def extra_repr(self) -> str:
        return (f"view={self.view!r}, trail={self.trail}, coverage={self.coverage}, budget={self.budget}, "
                f"observer={self.observer!r}"
                + (", reuse=True" if self.reuse else ""))


__all__ = ["VIEWS", "PAPER_CHANNELS", "gap_scale", "BUDGET_KEY", "Renderer", "observation_shape", "render"]
