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

from lgpmarl.defaults import REFERENCE_CELL_M, VIEWS, WINDOW_M
from lgpmarl.gp.local import lake_radius
from lgpmarl.keys import (
    BUDGET_KEY,
    FLEET_KEY,
    FRAME_KEY,
    GAP_KEY,
    LAKE_KEY,
    MU_KEY,
    SIGMA_KEY,
    TRACK_KEY,
)
from lgpmarl.lake import Lake
from lgpmarl.raster import Raster, RasterBank, coarse_index, window_side

#: The paper's channels: clip(mu), sigma, the other vehicles, the vehicle itself, the navigation map.
PAPER_CHANNELS = 5
#: The coverage channel: distance to the nearest sample / 2r (a local GP's reach), clipped to 1: ``gap_scale``.

#: Keys of the compact state, as the env writes them (per mission at the root, per agent under "agents").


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
    The frames are channels-last in memory (``torch.channels_last``); their values do not depend on it.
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
    # Drawn pixel-major, (O, H' W', C), so the frames come out channels-last: the layout oneDNN's
    # convolutions read, which the network would otherwise copy every batch into.
    pixels = torch.zeros(mission.shape[0], fh * fw, channels, device=dev)
    frame = pixels.transpose(1, 2)  # (O, C, H' W'), a view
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


def window_shape(side: int, coverage: bool = False, budget: bool = False) -> tuple[int, int, int]:
    """(C, side, side) of a window observation: the window's channels, then the whole lake's."""
    return (2 * (PAPER_CHANNELS + int(coverage) + int(budget)), side, side)


def render_window(
    raster: Raster | RasterBank, mu: torch.Tensor, sigma: torch.Tensor, track: torch.Tensor, side: int,
    agent: torch.Tensor | None = None, gap: torch.Tensor | None = None, budget: torch.Tensor | None = None,
    lakes: torch.Tensor | None = None, fleet: torch.Tensor | None = None,
) -> torch.Tensor:
    """Frames of a fixed size on any lake: a window around the agent, beside a view of the whole lake.

    Args:
        raster: the lake's pixels (``lgpmarl.raster.Raster``).
        mu, sigma: (M, n_pixels) the model's maps pooled on the raster (``raster.pool``).
        track: (M, N, L+1, 2) long grid cells of the fleet now and in the last L steps.
        side: pixels along a side of both views (odd).
        agent: (M,) index of the observing agent; None gives every agent, (M, N, C, ...).
        gap: optional (M, n_pixels) pooled distance to the samples, already scaled to [0, 1].
        budget: optional (M,) fraction of the budget left.
        lakes: with a ``RasterBank``, (M,) the lake of each mission (its maps padded to the bank's pixels).
        fleet: optional (M,) vehicles of each mission: the track's agents past it are padding, drawn nowhere.

    Returns:
        (M, C, side, side) or (M, N, C, side, side) float32. Channels, for the window (the raster's
        pixels within side // 2 of the agent's, the agent at the centre; beyond the lake 0) and then
        for the whole lake (the raster shrunk to fit, means over the pixels it merges): clip(mu),
        clip(sigma), the other agents, the agent and its fading path, the water fraction, then the gap
        and the budget left when given. Channels-last in memory, as ``render``'s frames.
    """
    bank = lakes is not None
    track = raster.pixels(track, lakes) if bank else raster.pixels(track)
    m, n, length = track.shape[:3]
    dev = track.device
    if agent is None:  # a row per agent of each mission
        mission = torch.arange(m, device=dev).repeat_interleave(n)
        observer = torch.arange(n, device=dev).repeat(m)
        per_row = lambda t: t[mission]  # noqa: E731
    else:  # a row per mission, seen by its agent: its tensors are the rows' as they come
        mission, observer = torch.arange(m, device=dev), agent.long()
        per_row = lambda t: t  # noqa: E731
    o, size, half = observer.shape[0], side * side, side // 2
    maps = [mu.float().clamp(0, 1), sigma.float().clamp(0, 1)] + ([gap.float().clamp(0, 1)] if gap is not None else [])
    map_channels = (0, 1, 5)[: len(maps)]
    channels = PAPER_CHANNELS + len(maps) - 2 + int(budget is not None)
    positions = per_row(track[:, :, 0])  # (O, N, 2) the fleet's pixels
    path = track[mission, observer]  # (O, L+1, 2) the observer's pixels, now first
    others = (torch.arange(n, device=dev) != observer[:, None]).float()  # (O, N)
    if fleet is not None:
        others = others * (torch.arange(n, device=dev) < per_row(fleet)[:, None])
    fade = (1.0 - torch.arange(length, device=dev) / length).expand(o, -1)

    # The frames, channels-last (see ``render``), are the first O * size pixel rows of ``pixels``; a
    # last, spare row takes what falls outside the window, so every view is drawn in place.
    pixels = torch.zeros(o * size + 1, 2 * channels, device=dev)
    frame = pixels[:-1].view(o, size, 2 * channels)
    row = torch.arange(o, device=dev)[:, None] * size  # (O, 1) each row's first pixel row

    # The window: raster pixels relative to the agent's.
    me = path[:, 0]

    def local(at: torch.Tensor) -> torch.Tensor:  # (O, K, 2) raster pixels -> (O, K) pixel rows
        d = at - me[:, None] + half
        inside = ((d >= 0) & (d < side)).all(-1)
        return torch.where(inside, row + d[..., 0] * side + d[..., 1], o * size).flatten()

    def draw(channel: int, at: torch.Tensor, values: torch.Tensor, how: str | None = None) -> None:
        if how is None:
            pixels[:, channel].scatter_(0, at, values.flatten())
        elif how == "sum":
            pixels[:, channel].scatter_add_(0, at, values.flatten())
        else:
            pixels[:, channel].scatter_reduce_(0, at, values.flatten(), how)

    if bank:
        own = lakes[mission]
        water_pixels, water_fraction, raster_shape = raster.water[own], raster.water_fraction[own], raster.shape[own]
    else:
        water_pixels, water_fraction = raster.water[None].expand(o, -1, -1), raster.water_fraction.float().expand(o, -1)
        raster_shape = raster.shape
    water = local(water_pixels)
    for ch, values in zip(map_channels, maps, strict=True):
        draw(ch, water, per_row(values))
    draw(2, local(positions), others, "sum")
    draw(3, local(path), fade, "amax")
    draw(4, water, water_fraction)

    # The whole lake: per-mission means over the merged pixels, then each observer's fleet and path.
    if bank:  # each mission's own merge; padded pixels go to a spare last slot
        where, count, wet_fraction = raster.where[lakes], raster.count[lakes], raster.wet[lakes]
        for ch, values in zip(map_channels, maps, strict=True):
            merged = torch.zeros(m, size + 1, device=dev).scatter_add_(1, where, values)
            frame[:, :, channels + ch] = per_row(merged[:, :size] / count.clamp_min(1))
        wet = per_row(count) > 0
        frame[:, :, channels + 4] = per_row(wet_fraction)
    else:
        where, count, wet_fraction = raster.whole_lake(side)
        for ch, values in zip(map_channels, maps, strict=True):
            merged = torch.zeros(m, size, device=dev).index_add_(1, where, values)
            frame[:, :, channels + ch] = per_row(merged / count.clamp_min(1))
        wet = count > 0
        frame[:, :, channels + 4] = wet_fraction
    coarse = lambda at: (row + coarse_index(raster_shape, at, side)).flatten()  # noqa: E731
    draw(channels + 2, coarse(positions), others, "sum")
    draw(channels + 3, coarse(path), fade, "amax")
    if budget is not None:  # over the lake's water in both views
        left = per_row(budget.float().clamp(0, 1))[:, None]
        draw(channels - 1, water, left * (water_fraction > 0))
        frame[:, :, -1] = left * wet
    shape = (m, n) if agent is None else (m,)
    return frame.transpose(1, 2).reshape(*shape, 2 * channels, side, side)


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
        bank: a window view's learner on many lakes (``RasterBank``): each row's maps are pooled on its
            lake's pixels and padded (the distance to the samples already scaled), its lake index under
            ``LAKE_KEY`` and its fleet size under ``FLEET_KEY`` (the track's agents past it are padding).
    """

    def __init__(self, lake: Lake, view: str = "centred", trail: int = 0, coverage: bool = False,
                 observer: str | None = None, reuse: bool = False, budget: bool = False,
                 window_m: float = WINDOW_M, pixel_m: float = REFERENCE_CELL_M, pooled: bool = False,
                 bank: RasterBank | None = None):
        super().__init__()
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        if bank is not None and (view != "window" or observer is None):
            raise ValueError("a raster bank renders the window view's learner (view='window', one agent per row)")
        self.bank = bank
        self.lake, self.view, self.trail, self.coverage, self.observer = lake, view, int(trail), bool(coverage), observer
        self.budget, self.reuse, self.pooled = bool(budget), reuse, bool(pooled)
        self.window_m, self.pixel_m = float(window_m), float(pixel_m)
        self.raster = Raster(lake, pixel_m) if view == "window" and bank is None else None
        self.track_key = TRACK_KEY if observer is None else "track"
        self.in_keys = [MU_KEY, SIGMA_KEY, self.track_key] + ([GAP_KEY] if coverage else []) + \
            ([BUDGET_KEY] if budget else []) + ([observer] if observer else []) + \
            ([LAKE_KEY, FLEET_KEY] if bank is not None else [])
        self.out_keys = [FRAME_KEY if observer is None else "observation"]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, H', W') of one frame."""
        if self.view == "window":
            return window_shape(window_side(self.window_m, self.pixel_m), self.coverage, self.budget)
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
        track = track[..., : self.trail + 1, :].long()
        lake = self.lake if self.lake.device == mu.device else self.lake.to(mu.device)
        agent = flat(tensordict.get(self.observer)) if self.observer else None
        gap = flat(tensordict.get(GAP_KEY)) if self.coverage else None
        budget = flat(tensordict.get(BUDGET_KEY))[:, 0] if self.budget else None
        mu, sigma = flat(mu), flat(tensordict.get(SIGMA_KEY))
        if self.bank is not None:
            bank = self.bank = self.bank.to(mu.device)
            lakes, fleet = (flat(tensordict.get(k))[:, 0].long() for k in (LAKE_KEY, FLEET_KEY))
            frame = render_window(bank, mu, sigma, track, bank.side, agent, gap, budget, lakes, fleet)
        elif self.view == "window":
            raster = self.raster = self.raster.to(mu.device)
            if not self.pooled:
                mu, sigma = raster.pool(mu), raster.pool(sigma)
                gap = raster.pool(gap) if gap is not None else None
            gap = (gap / gap_scale(lake)) if gap is not None else None
            frame = render_window(raster, mu, sigma, track, window_side(self.window_m, self.pixel_m), agent, gap, budget)
        else:
            frame = render(lake, mu, sigma, track, agent, self.view, gap, budget)
        tensordict.set(self.out_keys[0], frame.reshape(*lead, *frame.shape[1:]))
        return tensordict

    def extra_repr(self) -> str:
        window = f", window_m={self.window_m:g}, pixel_m={self.pixel_m:g}" if self.view == "window" else ""
        return (f"view={self.view!r}{window}, trail={self.trail}, coverage={self.coverage}, budget={self.budget}, "
                f"observer={self.observer!r}" + (", pooled=True" if self.pooled else "")
                + (", reuse=True" if self.reuse else ""))


__all__ = ["VIEWS", "PAPER_CHANNELS", "gap_scale", "BUDGET_KEY", "Renderer", "observation_shape", "render"]
