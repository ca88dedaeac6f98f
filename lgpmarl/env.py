"""IPPEnv: B informative-path-planning missions of N vehicles on the lake, as one TorchRL env.

Per-agent data lives under ``("agents", ...)`` with batch size (B, N); mission-level data (done
flags, the model's error, the model maps used for compact replay) lives at the root with batch
size (B,). The model of every mission is a batched ``LocalGPs`` updated in one call per step.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from lgpmarl.fields import BENCHMARKS, make_fields
from lgpmarl.gp import GLOBAL_KERNEL, GlobalGP, KernelConfig, LocalGPs
from lgpmarl.gp.local import RADIUS
from lgpmarl.lake import Lake, make_lake

#: The 8 moves (d_row, d_col) of 2 px: 0 south, then counter-clockwise as in the paper.
MOVES = torch.tensor([(2, 0), (2, 2), (0, 2), (-2, 2), (-2, 0), (-2, -2), (0, -2), (2, -2)])
REWARDS = ("mu", "sigma")
N_CHANNELS = 5
VIEWS = ("centred", "map")
GAP_SCALE = 2 * RADIUS  # the coverage channel: distance to the nearest sample / 2r (a local GP's reach), clipped


def move_targets(positions: torch.Tensor) -> torch.Tensor:
    """(..., 2) positions -> (..., 8, 2) cells reached by each move."""
    return positions[..., None, :] + MOVES.to(positions.device)


def on_water(lake: Lake, cells: torch.Tensor) -> torch.Tensor:
    """Bool mask of ``cells`` (..., 2) inside the map and on water."""
    h, w = lake.shape
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    r, c = cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)
    return inside & lake.nav[r, c]


def observation_shape(lake: Lake, view: str = "centred", coverage: bool = False) -> tuple[int, int, int]:
    """(C, H, W) of one agent's observation: the map's frame, or a (2H-1, 2W-1) frame centred on the agent.

    C is the paper's 5 channels, plus one when the fleet's coverage is shown.
    """
    h, w = lake.shape
    c = N_CHANNELS + int(coverage)
    return (c, h, w) if view == "map" else (c, 2 * h - 1, 2 * w - 1)


def build_observation(
    lake: Lake, mu: torch.Tensor, sigma: torch.Tensor, track: torch.Tensor, agent: torch.Tensor | None = None,
    view: str = "centred", gap: torch.Tensor | None = None,
) -> torch.Tensor:
    """Egocentric observations from per-water-cell model values.

    Args:
        mu, sigma: (M, n_water) model mean and std of M missions (any float type).
        track: (M, N, 2) long positions of the fleet, or (M, N, L+1, 2) positions now and in the
            last L steps (most recent first): the 'own' channel then also draws the agent's
            recent path, fading linearly from 1 (now) to 1/(L+1) (L steps ago).
        agent: (M,) index of the observing agent; None gives every agent, (M, N, 5, ...).
        view: "map" keeps the map's frame (the paper: the agent is marked by the 'own' channel);
            "centred" shifts every channel so the agent sits at the centre of a (2H-1, 2W-1) frame
            (cells beyond the map read 0, so the whole lake stays in view from any cell), which
            lets a convolutional network relate moves to what lies around the agent.
        gap: optional (M, n_water) distance from each water cell to the mission's nearest
            sample: drawn as a sixth channel, gap / (2r) clipped to [0, 1] (2r: a local GP's reach).

    Returns:
        (M, C, H', W') or (M, N, C, H', W') float32: clip(mu, 0, 1), sigma, the other agents, the
        agent itself (and its fading path), the navigation map (C = 5), and the scaled gap (C = 6).

    Every channel is scattered straight into its frame: only water cells and vehicles are written.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    track = track[:, :, None] if track.ndim == 3 else track
    positions = track[:, :, 0]
    m, n, length = track.shape[:3]
    h, w = lake.shape
    channels, fh, fw = observation_shape(lake, view, gap is not None)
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
        frame[:, 5].scatter_(1, water, (gap[mission].float() / GAP_SCALE).clamp(0, 1))
    shape = (m, n) if agent is None else (m,)
    return frame.reshape(*shape, channels, fh, fw)


class IPPEnv(EnvBase):
    """Batched multi-agent water-monitoring missions (the paper's problem).

    Args:
        benchmark: ground truth, "wqp" (Shekel) or "algae".
        agents: fleet size N (>= 1); agent i deploys in zone i mod Z, distinct cells per zone.
        num_envs: number of missions B stepped at once.
        reward: "mu" (change of the mean) or "sigma" (change of the uncertainty).
        lake: the map (default: the 58x38 Ypacarai map).
        max_steps: steps per mission (distance budget 100 px / 2 px per step).
        max_collisions: end a mission after more than this many rejected moves (None: never).
        kernel: GP kernel and fit settings (default: the paper's local or global GP kernel).
        model: "local" (the method) or "global" (one GP per mission, the PSO baseline's).
        view: observation frame, "centred" on each agent (default) or "map" (the paper's).
        trail: past steps of its own path an agent sees in its 'own' channel (default 10; 0: its
            position only, the paper's observation).
        coverage: add a sixth channel (default; False gives the paper's five): how far each water
            cell lies from the mission's samples, in units of 2r, clipped to 1. The fitted sigma
            does not show it: a local GP that has seen only zeros fits its output scale to its
            floor, so sigma falls over its whole area after one sample.
        device, seed: torch device and the seed of the missions.
    """

    batch_locked = True

    def __init__(
        self,
        benchmark: str = "algae",
        agents: int = 3,
        num_envs: int = 1,
        reward: str = "mu",
        lake: Lake | None = None,
        max_steps: int = 50,
        max_collisions: int | None = None,
        kernel: KernelConfig | None = None,
        model: str = "local",
        view: str = "centred",
        trail: int = 10,
        coverage: bool = True,
        device: torch.device | str = "cpu",
        seed: int = 0,
    ):
        if benchmark not in BENCHMARKS:
            raise ValueError(f"benchmark must be one of {BENCHMARKS}, got {benchmark!r}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if not isinstance(agents, int) or agents < 1:
            raise ValueError(f"agents must be an integer >= 1, got {agents!r}")
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if model not in ("local", "global"):
            raise ValueError(f"model must be 'local' or 'global', got {model!r}")
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        if not isinstance(trail, int) or not 0 <= trail <= 255:
            raise ValueError(f"trail must be an integer in [0, 255], got {trail!r}")
        device = torch.device(device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.lake = (lake or make_lake()).to(device)
        zones = self.lake.zones.shape[0]
        if agents > 9 * zones:
            raise ValueError(f"agents must be <= {9 * zones} (9 cells per deployment zone), got {agents}")
        stuck = ~on_water(self.lake, move_targets(self.lake.water)).any(-1)
        if stuck.any():
            r, c = self.lake.water[stuck][0].tolist()
            raise ValueError(f"the map has {int(stuck.sum())} water cell(s) with no 2-px move onto water, e.g. "
                             f"({r}, {c}): a vehicle there could never move")
        self.benchmark, self.n_agents, self.reward_kind = benchmark, agents, reward
        self.max_steps, self.max_collisions = max_steps, max_collisions
        self.model_kind, self.view, self.trail, self.coverage = model, view, trail, bool(coverage)
        b = num_envs
        if model == "local":
            self.model = LocalGPs(self.lake, b, kernel or KernelConfig())
        else:
            self.model = GlobalGP(self.lake, b, kernel or GLOBAL_KERNEL)
        self.rng = torch.Generator()
        self._set_seed(seed)
        h, w = self.lake.shape
        n = agents
        self.track = torch.zeros(b, n, trail + 1, 2, dtype=torch.long, device=device)  # now, 1, ..., L steps ago
        self.fields = torch.zeros(b, h, w, device=device)
        self.truth = torch.zeros(b, self.lake.n_water, device=device)  # the field on water cells
        self.gap = torch.zeros(b, self.lake.n_water, device=device)  # distance to the nearest sample
        self.steps = torch.zeros(b, dtype=torch.long, device=device)
        self.distance = torch.zeros(b, n, device=device)
        self.collisions = torch.zeros(b, n, dtype=torch.long, device=device)
        self._make_specs()
        # Distances between water cells: influence areas (within r of an agent) and sample gaps.
        self._distance = torch.cdist(self.lake.water.float(), self.lake.water.float())  # (n_water, n_water)
        self._influence = self._distance <= RADIUS

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, (h, w), dev = self.batch_size[0], self.n_agents, self.lake.shape, self.device
        nw = self.lake.n_water
        agents_obs = Composite(
            observation=Bounded(0.0, 1.0, (b, n, *observation_shape(self.lake, self.view, self.coverage)),
                                dtype=torch.float32, device=dev),
            action_mask=Binary(n=8, shape=(b, n, 8), dtype=torch.bool, device=dev),
            position=Bounded(0, max(h, w) - 1, (b, n, 2), dtype=torch.long, device=dev),
            track=Bounded(0, max(h, w) - 1, (b, n, self.trail + 1, 2), dtype=torch.long, device=dev),
            distance=Unbounded((b, n, 1), device=dev),
            collisions=Unbounded((b, n, 1), dtype=torch.long, device=dev),
            measurement=Unbounded((b, n, 1), device=dev),
            shape=(b, n),
        )
        self.observation_spec = Composite(
            agents=agents_obs,
            model_mu=Unbounded((b, nw), device=dev),
            model_sigma=Unbounded((b, nw), device=dev),
            sample_gap=Unbounded((b, nw), device=dev),
            nsor=Unbounded((b, 1), device=dev),
            step=Bounded(0, self.max_steps, (b, 1), dtype=torch.long, device=dev),
            shape=(b,),
        )
        self.action_spec = Composite(
            agents=Composite(action=Categorical(8, shape=(b, n), device=dev), shape=(b, n)), shape=(b,)
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded((b, n, 1), device=dev), shape=(b, n)), shape=(b,)
        )
        flag = Categorical(2, shape=(b, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=(b,))

    @property
    def reward_keys(self):  # noqa: D102
        return [("agents", "reward")]

    @property
    def positions(self) -> torch.Tensor:
        """(B, N, 2) current cells of the fleet: the head of the track (a view, writable)."""
        return self.track[:, :, 0]

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else torch.seed() % 2**63)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b, dev = self.batch_size[0], self.device
        mask = None if tensordict is None else tensordict.get("_reset", None)
        mask = torch.ones(b, dtype=torch.bool, device=dev) if mask is None else mask.reshape(b).to(dev)
        idx = mask.nonzero()[:, 0]
        if idx.numel() > 0:
            k = idx.numel()
            fields = make_fields(self.benchmark, self.lake, k, self.rng).to(dev)
            self.fields[idx] = fields
            self.truth[idx] = fields[:, self.lake.water[:, 0], self.lake.water[:, 1]]
            self.track[idx] = self._start_cells(k)[:, :, None]
            self.steps[idx] = 0
            self.distance[idx] = 0.0
            self.collisions[idx] = 0
            self.gap[idx] = self._gap_to(self.positions[idx])
            self.model.reset(mask)
            self.model.observe(self.positions, self._sample(self.positions), mask[:, None].expand(-1, self.n_agents))
        false = torch.zeros(b, 1, dtype=torch.bool, device=dev)
        out = self._observe()
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _start_cells(self, k: int) -> torch.Tensor:
        """Start cells of k missions: agent i in zone i mod Z, distinct cells within a zone."""
        zones = self.lake.zones  # (Z, 9, 2)
        z = zones.shape[0]
        order = torch.argsort(torch.rand(k, z, 9, generator=self.rng), dim=-1).to(self.device)
        agent = torch.arange(self.n_agents, device=self.device)
        zone, slot = agent % z, agent // z
        cell = order[:, zone, slot]  # (k, N): distinct within a zone because slots differ
        return zones[zone[None].expand(k, -1), cell]

    def _gap_to(self, positions: torch.Tensor) -> torch.Tensor:
        """(K, n_water) distance from every water cell to the nearest of ``positions`` (K, N, 2)."""
        cell = self.lake.cell_index[positions[..., 0], positions[..., 1]]
        return self._distance[cell].amin(1)

    def _sample(self, positions: torch.Tensor) -> torch.Tensor:
        b = torch.arange(positions.shape[0], device=self.device)[:, None]
        return self.fields[b, positions[..., 0], positions[..., 1]]

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action")).long().reshape(self.batch_size[0], self.n_agents)
        old_mu, old_sigma = self.model.mu.clone(), self.model.sigma.clone()
        new_pos, valid = self.resolve_moves(self.positions, action)
        step_len = MOVES.to(self.device)[action].float().norm(dim=-1)
        self.distance += torch.where(valid, step_len, 0.0)
        self.collisions += (~valid).long()
        self.track = torch.cat((new_pos[:, :, None], self.track[:, :, :-1]), 2)
        self.steps += 1
        self.gap = torch.minimum(self.gap, self._gap_to(new_pos))
        self.model.observe(new_pos, self._sample(new_pos))
        delta = (self.model.mu - old_mu) if self.reward_kind == "mu" else (self.model.sigma - old_sigma)
        reward = self.compute_reward(delta.abs(), new_pos, valid)

        truncated = (self.steps >= self.max_steps)[:, None]
        terminated = torch.zeros_like(truncated)
        if self.max_collisions is not None:
            terminated = (self.collisions.sum(1) > self.max_collisions)[:, None]
        out = self._observe()
        out.set(("agents", "reward"), reward[..., None])
        # The budget ends the mission: nothing is gained after it, so it is a terminal state.
        terminated = terminated | truncated
        out.update({"done": terminated.clone(), "terminated": terminated, "truncated": truncated})
        return out

    def resolve_moves(self, positions: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Apply moves; a move off the water or onto another vehicle's final cell is rejected.

        Returns the new positions (B, N, 2) and which moves were executed (B, N). Rejected agents
        stay, which can block another agent's target in turn, so conflicts are resolved until
        stable (at most N rounds).
        """
        target = positions + MOVES.to(self.device)[action]
        valid = on_water(self.lake, target)
        for _ in range(self.n_agents):
            final = torch.where(valid[..., None], target, positions)
            same = (final[:, :, None, :] == final[:, None, :, :]).all(-1)  # (B, N, N)
            same &= ~torch.eye(self.n_agents, dtype=torch.bool, device=self.device)
            clash = same.any(-1) & valid
            if not clash.any():
                break
            valid = valid & ~clash
        return torch.where(valid[..., None], target, positions), valid

    def compute_reward(self, delta: torch.Tensor, positions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """r_j = sum_{x in I_j} |delta(x)| / rho(x) - #(other agents within 2 px); -1 on a collision.

        Args:
            delta: (B, n_water) absolute change of the model map.
            positions: (B, N, 2) positions after the move.
            valid: (B, N) executed moves.
        """
        cell = self.lake.cell_index[positions[..., 0], positions[..., 1]]  # (B, N)
        influence = self._influence[cell].float()  # (B, N, n_water)
        rho = influence.sum(1, keepdim=True).clamp_min(1.0)
        gain = (influence * delta[:, None, :] / rho).sum(-1)
        dist = torch.cdist(positions.float(), positions.float())
        close = (dist <= 2.0).sum(-1) - 1  # other agents within 2 px
        reward = gain - close.float()
        return torch.where(valid, reward, -1.0)

    # ------------------------------------------------------------------ observations
    def _observe(self) -> TensorDict:
        b, n = self.batch_size[0], self.n_agents
        targets = move_targets(self.positions)
        obs = build_observation(self.lake, self.model.mu, self.model.sigma, self.track, view=self.view,
                                gap=self.gap if self.coverage else None)
        agents = TensorDict(
            observation=obs,
            action_mask=on_water(self.lake, targets),
            position=self.positions.clone(),
            track=self.track.clone(),
            distance=self.distance[..., None].clone(),
            collisions=self.collisions[..., None].clone(),
            measurement=self._sample(self.positions)[..., None],
            batch_size=(b, n),
            device=self.device,
        )
        return TensorDict(
            agents=agents, model_mu=self.model.mu.clone(), model_sigma=self.model.sigma.clone(),
            sample_gap=self.gap.clone(), nsor=self.nsor()[:, None], step=self.steps[:, None].clone(),
            batch_size=(b,), device=self.device,
        )

    def nsor(self) -> torch.Tensor:
        """(B,) normalised sum of absolute errors of the current model over the water."""
        return (self.model.mu - self.truth).abs().sum(1) / self.truth.sum(1).clamp_min(1e-12)


def make_env(
    benchmark: str = "algae",
    agents: int = 3,
    num_envs: int = 16,
    reward: str = "mu",
    device: str | torch.device = "cpu",
    seed: int = 0,
    map_name: str = "58x38",
    **kwargs,
) -> IPPEnv:
    """Build a batched ``IPPEnv`` without Hydra, e.g. ``make_env("algae", agents=3, num_envs=16)``."""
    return IPPEnv(benchmark=benchmark, agents=agents, num_envs=num_envs, reward=reward,
                  lake=make_lake(map_name), device=device, seed=seed, **kwargs)


__all__ = ["IPPEnv", "make_env", "GAP_SCALE", "MOVES", "VIEWS", "build_observation", "move_targets", "observation_shape",
           "on_water"]
