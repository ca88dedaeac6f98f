"""IPPEnv: B informative-path-planning missions of N vehicles on the lake, as one TorchRL env.

The env emits the compact mission state only: per-agent data (positions, recent track, move
masks, counters) under ``("agents", ...)`` with batch size (B, N); per-mission data (the model
maps and the distance to the samples on the water cells, the model's error, done flags) at the
root with batch size (B,). The agents' frames are rendered from it inside the policy
(``lgpmarl.observation.Renderer``). The model of every mission is a batched ``LocalGPs``
updated in one call per step.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from lgpmarl.defaults import BENCHMARKS, MODELS, REFERENCE_CELL_M, REWARDS, SCENARIOS, RHPSettings
from lgpmarl.fields import make_fields
from lgpmarl.gp import GlobalGP, KernelConfig, LocalGPs, global_kernel
from lgpmarl.gp.local import lake_kernel, lake_radius
from lgpmarl.keys import BUDGET_KEY, GAP_KEY, MU_KEY, NSOR_KEY, SIGMA_KEY, STEP_KEY
from lgpmarl.lake import Lake, make_lake
from lgpmarl.metrics import cells_of_interest, nsor
from lgpmarl.navigation import (
    N_ACTIONS,
    check_movable,
    max_agents,
    move_lengths,
    move_targets,
    on_water,
    resolve_moves,
    start_cells,
)


class IPPEnv(EnvBase):
    """Batched multi-agent water-monitoring missions (the paper's problem).

    Args:
        benchmark: ground truth, "wqp" (Shekel) or "algae".
        scenario: how the ground truths are drawn: "paper" (the generators behind the paper's
            tables) or "open" (blooms and peaks anywhere); see ``lgpmarl.fields``.
        agents: fleet size N (>= 1); agent i deploys in zone i mod Z, distinct cells per zone.
        num_envs: number of missions B stepped at once.
        reward: what a vehicle is rewarded for around it (``defaults.REWARDS``): "mu", the absolute
            change of the mean, or "sigma", of the uncertainty (the paper's two); "interest", the drop
            of sigma^2 over the cells of interest of the model before the step (mu + beta sigma >=
            threshold, ``interest``); "error", the drop of the model's squared error against the
            ground truth (the truth enters the reward only: the policy still sees the model).
        interest: (beta, threshold) of the "interest" reward.
        lake: the map (default: the 58x38 Ypacarai map).
        max_steps: steps per mission (the paper's 29 km budget / 580 m per move = 50).
        max_collisions: end a mission after more than this many rejected moves (None: never).
        kernel: GP kernel and fit settings in the lake's cells (default: the paper's local or global GP
            kernel, converted to the lake's cells).
        model: "local" (the method) or "global" (one GP per mission, the PSO baseline's).
        trail: past steps of the fleet's track kept in the state (``("agents", "track")`` holds
            the positions now and in the last ``trail`` steps), for policies that draw a trail.
        field_cell_m: the algae generators' pixel in metres (the paper's 290 m; see ``lgpmarl.fields``).
        device, seed: torch device and the seed of the missions.

    Missions are drawn from the env's generator, so they depend on the batch size. Setting
    ``mission_seeds`` (B,) before a reset draws each mission from its own seed instead: mission
    seed s is then the same mission whatever the batch it runs in (``evaluation.run_missions``).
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
        trail: int = 10,
        device: torch.device | str = "cpu",
        seed: int = 0,
        scenario: str = "paper",
        field_cell_m: float = REFERENCE_CELL_M,
        interest: tuple[float, float] = (RHPSettings.beta, RHPSettings.threshold),
    ):
        if benchmark not in BENCHMARKS:
            raise ValueError(f"benchmark must be one of {BENCHMARKS}, got {benchmark!r}")
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if not isinstance(agents, int) or agents < 1:
            raise ValueError(f"agents must be an integer >= 1, got {agents!r}")
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        if not isinstance(trail, int) or not 0 <= trail <= 255:
            raise ValueError(f"trail must be an integer in [0, 255], got {trail!r}")
        device = torch.device(device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.lake = (lake or make_lake()).to(device)
        if agents > max_agents(self.lake):
            raise ValueError(f"agents must be <= {max_agents(self.lake)} (one per cell of each deployment zone), got {agents}")
        check_movable(self.lake)
        self.benchmark, self.scenario, self.n_agents, self.reward_kind = benchmark, scenario, agents, reward
        self.interest = (float(interest[0]), float(interest[1]))
        self.max_steps, self.max_collisions = max_steps, max_collisions
        self.model_kind, self.trail, self.field_cell_m = model, trail, float(field_cell_m)
        b = num_envs
        if model == "local":
            self.model = LocalGPs(self.lake, b, kernel or lake_kernel(self.lake))
        else:
            self.model = GlobalGP(self.lake, b, kernel or global_kernel(self.lake))
        self.rng = torch.Generator()
        self._set_seed(seed)
        self.rng_at_reset = self.rng.get_state()
        self.mission_seeds: torch.Tensor | None = None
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
        # An agent's influence area: the water cells within a local GP's radius of it.
        self._reach = self.model.radius if model == "local" else lake_radius(self.lake)
        # A reward sums |change| over cells: counted in the paper's 290 m pixels at the lake's scale, so
        # it means the same on any grid and any lake (1.0 on 58x38).
        self._cell_area = (self.lake.cell_m / (REFERENCE_CELL_M * self.lake.scale)) ** 2

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, n, (h, w), dev = self.batch_size[0], self.n_agents, self.lake.shape, self.device
        nw = self.lake.n_water
        agents_obs = Composite(
            action_mask=Binary(n=N_ACTIONS, shape=(b, n, N_ACTIONS), dtype=torch.bool, device=dev),
            position=Bounded(0, max(h, w) - 1, (b, n, 2), dtype=torch.long, device=dev),
            track=Bounded(0, max(h, w) - 1, (b, n, self.trail + 1, 2), dtype=torch.long, device=dev),
            distance=Unbounded((b, n, 1), device=dev),
            collisions=Unbounded((b, n, 1), dtype=torch.long, device=dev),
            measurement=Unbounded((b, n, 1), device=dev),
            shape=(b, n),
        )
        self.observation_spec = Composite({
            "agents": agents_obs,
            MU_KEY: Unbounded((b, nw), device=dev),
            SIGMA_KEY: Unbounded((b, nw), device=dev),
            GAP_KEY: Unbounded((b, nw), device=dev),
            NSOR_KEY: Unbounded((b, 1), device=dev),
            STEP_KEY: Bounded(0, self.max_steps, (b, 1), dtype=torch.long, device=dev),
            BUDGET_KEY: Bounded(0.0, 1.0, (b, 1), device=dev),
        }, shape=(b,))
        self.action_spec = Composite(
            agents=Composite(action=Categorical(N_ACTIONS, shape=(b, n), device=dev), shape=(b, n)), shape=(b,)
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
            # The generator before this draw: a resumed run that restores it draws the same missions.
            self.rng_at_reset = self.rng.get_state()
            fields, starts = self._draw(idx)
            self.fields[idx] = fields
            self.truth[idx] = fields[:, self.lake.water[:, 0], self.lake.water[:, 1]]
            self.track[idx] = starts[:, :, None]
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

    def _draw(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ground truths (K, H, W) and start cells (K, N, 2) of the missions ``idx`` being reset."""
        if self.mission_seeds is None:
            k = idx.numel()
            fields = make_fields(self.benchmark, self.lake, k, self.rng, self.scenario, self.field_cell_m)
            return fields.to(self.device), start_cells(self.lake, k, self.n_agents, self.rng)
        drawn = []
        for seed in self.mission_seeds.reshape(-1)[idx.cpu()].tolist():
            g = torch.Generator().manual_seed(int(seed))
            drawn.append((make_fields(self.benchmark, self.lake, 1, g, self.scenario, self.field_cell_m),
                          start_cells(self.lake, 1, self.n_agents, g)))
        fields, starts = zip(*drawn, strict=True)
        return torch.cat(fields).to(self.device), torch.cat(starts)

    def _gap_to(self, positions: torch.Tensor) -> torch.Tensor:
        """(K, n_water) distance from every water cell to the nearest of ``positions`` (K, N, 2)."""
        return self.lake.distances_to(positions).amin(1)

    def _sample(self, positions: torch.Tensor) -> torch.Tensor:
        b = torch.arange(positions.shape[0], device=self.device)[:, None]
        return self.fields[b, positions[..., 0], positions[..., 1]]

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action")).long().reshape(self.batch_size[0], self.n_agents)
        old_mu, old_sigma = self.model.mu.clone(), self.model.sigma.clone()
        new_pos, valid = resolve_moves(self.lake, self.positions, action)
        self.distance += torch.where(valid, move_lengths(action, self.lake.moves), 0.0)
        self.collisions += (~valid).long()
        self.track = torch.cat((new_pos[:, :, None], self.track[:, :, :-1]), 2)
        self.steps += 1
        distances = self.lake.distances_to(new_pos)  # (B, N, n_water), for the gap and the reward
        self.gap = torch.minimum(self.gap, distances.amin(1))
        self.model.observe(new_pos, self._sample(new_pos))
        reward = self.compute_reward(self._gain(old_mu, old_sigma), new_pos, valid, distances)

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

    def _gain(self, old_mu: torch.Tensor, old_sigma: torch.Tensor) -> torch.Tensor:
        """(B, n_water) what the last update gained at each cell, as ``reward`` measures it."""
        mu, sigma = self.model.mu, self.model.sigma
        if self.reward_kind == "mu":
            return (mu - old_mu).abs()
        if self.reward_kind == "sigma":
            return (sigma - old_sigma).abs()
        if self.reward_kind == "interest":  # the cells of interest as the vehicles saw them when they moved
            return (old_sigma.square() - sigma.square()) * cells_of_interest(old_mu, old_sigma, *self.interest)
        return (old_mu - self.truth).square() - (mu - self.truth).square()  # "error"

    def compute_reward(self, delta: torch.Tensor, positions: torch.Tensor, valid: torch.Tensor,
                       distances: torch.Tensor | None = None) -> torch.Tensor:
        """r_j = sum_{x in I_j} delta(x) / rho(x) - #(other agents within one move); -1 on a collision.

        The sum counts cells in the paper's pixels (times the cell's area in them), so a reward is
        the same on a finer grid of the same lake.

        Args:
            delta: (B, n_water) the gain at each cell (the paper's: the absolute change of a model map).
            positions: (B, N, 2) positions after the move.
            valid: (B, N) executed moves.
            distances: ``lake.distances_to(positions)`` when the caller has it.
        """
        distances = self.lake.distances_to(positions) if distances is None else distances
        influence = (distances <= self._reach).float()  # (B, N, n_water)
        rho = influence.sum(1, keepdim=True).clamp_min(1.0)
        gain = (influence * delta[:, None, :] / rho).sum(-1) * self._cell_area
        dist = torch.cdist(positions.float(), positions.float())
        close = (dist <= float(self.lake.step)).sum(-1) - 1  # other agents within one move (2 px on 58x38)
        reward = gain - close.float()
        return torch.where(valid, reward, -1.0)

    # ------------------------------------------------------------------ observations
    def _observe(self) -> TensorDict:
        b, n = self.batch_size[0], self.n_agents
        targets = move_targets(self.positions, self.lake.moves)
        agents = TensorDict(
            action_mask=on_water(self.lake, targets),
            position=self.positions.clone(),
            track=self.track.clone(),
            distance=self.distance[..., None].clone(),
            collisions=self.collisions[..., None].clone(),
            measurement=self._sample(self.positions)[..., None],
            batch_size=(b, n),
            device=self.device,
        )
        return TensorDict({
            "agents": agents, MU_KEY: self.model.mu.clone(), SIGMA_KEY: self.model.sigma.clone(),
            GAP_KEY: self.gap.clone(), NSOR_KEY: self.nsor()[:, None], STEP_KEY: self.steps[:, None].clone(),
            BUDGET_KEY: (1 - self.steps[:, None] / self.max_steps).float(),
        }, batch_size=(b,), device=self.device)

    def nsor(self) -> torch.Tensor:
        """(B,) normalised sum of absolute errors of the current model over the water."""
        return nsor(self.truth, self.model.mu)


__all__ = ["IPPEnv", "REWARDS", "MODELS"]
