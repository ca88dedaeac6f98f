"""Typed schemas of every config group, registered in Hydra's ConfigStore.

OmegaConf checks types and unknown keys when the YAML files are merged onto these schemas;
``validate`` turns the merged config into dataclasses, whose ``__post_init__`` checks ranges, so
a bad value stops the run at start-up with a message that names the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue

from lgpmarl.defaults import (
    ACQUISITIONS,
    BACKENDS,
    BASELINES,
    BENCHMARKS,
    FUSIONS,
    LATTICES,
    MAX_HORIZON,
    OPTIMIZERS,
    REFERENCE_CELL_M,
    REWARDS,
    SCENARIOS,
    VIEWS,
    WINDOW_M,
    KernelConfig,
    RHPSettings,
)


class ConfigError(ValueError):
    """A configuration value that is out of range; the message names the key."""


def _check(ok: bool, key: str, value: Any, expected: str) -> None:
    if not ok:
        raise ConfigError(f"config key '{key}' = {value!r} is invalid: expected {expected}")


_KERNEL = KernelConfig()
_RHP = RHPSettings()


def _check_device(device: str) -> None:
    _check(device == "auto" or device.split(":")[0] in ("cpu", "cuda"), "device", device, "'auto', 'cpu' or 'cuda[:i]'")


def _check_threads(threads: int) -> None:
    _check(isinstance(threads, int) and threads >= 0, "threads", threads, "an integer >= 0 (0: one per core)")


#: Seeds select mission streams spaced by SEED_STRIDE from a base: they must stay inside torch's 64-bit range.
MAX_SEED = 2**31 - 1


def _check_seed(seed: int) -> None:
    _check(isinstance(seed, int) and 0 <= seed <= MAX_SEED, "seed", seed, f"an integer in [0, {MAX_SEED}]")


#: ``benchmark.scale``'s range: from a 20 m pond (1e-3) to a lake 100 times the paper's (1.7 Mm, 100).
MIN_SCALE, MAX_SCALE = 1e-3, 100.0
#: ``benchmark.map`` of a run on many generated lakes (``LakesConfig``).
RANDOM_MAP = "random"


def _one_of(options: tuple[str, ...]) -> str:
    return "one of " + ", ".join(repr(o) for o in options)


@dataclass
class BenchmarkConfig:
    """The missions: ground truth, lake and budget. Distances are in metres (or km) and become cells of
    the mission grid (square cells of ``cell_m``) in ``lgpmarl.build``; on 58x38 they are the paper's pixels."""

    name: str = "algae"  # ground truth: "algae" (drifting blooms) or "wqp" (Shekel peaks)
    scenario: str = "paper"  # "paper": the generators behind the paper's tables; "open": anywhere, any stage
    map: str = "58x38"  # navigation map: a shipped map name; a mask file (text with commas, semicolons, spaces or tabs; .npy; .png); GIS (.geojson, .gpkg, .shp shoreline polygon in WGS84, .tif mask), needs lgpmarl[gis]; generated:<seed> (a generated lake of 290 m cells); training only: random (many generated lakes, the lakes group)
    scale: Any = 1.0  # factor on every distance of the method (budget, moves, zones, GPs, blooms, views); "auto": the lake's size against the paper's lake
    cell_m: float | None = None  # mission-grid cell size in metres (None: the shipped map's, 290 / 102.4; else the paper's 290 m times the scale)
    map_cell_m: Any = None  # the file's cell size in metres, or [along rows, along cols] (None: the georef's, else cell_m)
    water: int | None = None  # value that marks water in the file, 1 or 0 (None: 1, and a map that looks inverted is refused)
    georef: str | None = None  # the file's lat,lon grid: one map row per line, pairs separated by ; spaces or tabs; its cells' centres, or their corners (one row and column more)
    zones: list[list[int]] | None = None  # deployment-zone centres [[row, col], ...] on the mission grid (default: chosen on water)
    zone_m: float = 870.0  # side of a square deployment zone (the paper's 3 x 3 px)
    budget_km: float = 29.0  # distance budget per vehicle (the paper's 100 px)
    move_m: float = 580.0  # length of a move along an axis (the paper's 2 px); diagonals are sqrt(2) longer
    max_steps: int | None = None  # steps per mission (None: budget_km / the move, 50 on the paper's map)
    field_cell_m: float = 290.0  # the algae generators' pixel: blooms are drawn on it (the paper's 290 m), smaller for a small lake
    origin: list[float] | None = None  # [lat, lon] of the mission cell (0, 0)'s centre (a north-up grid; or use georef)

    def __post_init__(self) -> None:
        _check(self.name in BENCHMARKS, "benchmark.name", self.name, _one_of(BENCHMARKS))
        _check(self.scenario in SCENARIOS, "benchmark.scenario", self.scenario, _one_of(SCENARIOS))
        _check(self.max_steps is None or self.max_steps >= 1, "benchmark.max_steps", self.max_steps, "null or >= 1")
        _check(self.zones is None or (len(self.zones) >= 1 and all(len(z) == 2 for z in self.zones)),
               "benchmark.zones", self.zones, "a list of [row, col] centres")
        _check(self.water is None or self.water in (0, 1), "benchmark.water", self.water, "1 or 0 (the value that marks water)")
        _check(self.scale == "auto" or (isinstance(self.scale, int | float) and not isinstance(self.scale, bool)
                                        and MIN_SCALE <= self.scale <= MAX_SCALE),
               "benchmark.scale", self.scale, f"'auto' or a number in [{MIN_SCALE:g}, {MAX_SCALE:g}]")
        for key in ("zone_m", "budget_km", "move_m", "field_cell_m"):
            _check(getattr(self, key) > 0, f"benchmark.{key}", getattr(self, key), "> 0")
        cell = self.map_cell_m
        ok = cell is None or (isinstance(cell, int | float) and cell > 0) or (
            isinstance(cell, list | tuple) and len(cell) == 2 and all(isinstance(c, int | float) and c > 0 for c in cell))
        _check(ok, "benchmark.map_cell_m", cell, "a cell size in metres > 0, or [along rows, along cols]")
        _check(self.origin is None or self.georef is None, "benchmark.origin", self.origin,
               "null when benchmark.georef is set (the georef gives the origin)")
        check_georeference(self.origin, self.cell_m, "benchmark.")


@dataclass
class RewardConfig:
    """What a vehicle is rewarded for: the change it makes to the model around it."""

    kind: str = "mu"  # "mu" / "sigma": change of the model mean / uncertainty (the paper's); "interest": drop of sigma^2 where mu + beta sigma >= threshold; "error": drop of the squared error against the truth
    beta: float = _RHP.beta  # interest: the weight of sigma in the test for a cell of interest
    threshold: float = _RHP.threshold  # interest: mu + beta sigma at or above it makes a cell of interest (the fields span [0, 1])

    def __post_init__(self) -> None:
        _check(self.kind in REWARDS, "reward.kind", self.kind, _one_of(REWARDS))
        _check(self.beta >= 0, "reward.beta", self.beta, ">= 0")
        _check(0 <= self.threshold <= 1, "reward.threshold", self.threshold, "in [0, 1]")


@dataclass
class GPConfig:
    """The local GPs' kernel and fit; the defaults are ``gp.KernelConfig``'s, read from there."""

    lengthscale_m: float = _KERNEL.lengthscale * REFERENCE_CELL_M  # initial RBF lengthscale (m; the paper's 10 px)
    lengthscale_min_m: float = _KERNEL.lengthscale_bounds[0] * REFERENCE_CELL_M  # lengthscale bounds (m)
    lengthscale_max_m: float = _KERNEL.lengthscale_bounds[1] * REFERENCE_CELL_M  # (the paper's 10 px)
    spacing_m: float = _KERNEL.spacing * REFERENCE_CELL_M  # centroid spacing D (m); a GP's radius is sqrt(2) D / 2
    offset_m: float = _KERNEL.offset * REFERENCE_CELL_M  # row and col of the first centroid (m from cell (0, 0))
    noise: float = _KERNEL.noise  # fixed observation noise variance
    grid: int = _KERNEL.grid  # log-spaced lengthscales tried at each fit (profile likelihood start)
    optimizer: str = _KERNEL.optimizer  # scoring (default) | adam (the fit of the policies shipped before 2026-12-20) | lbfgs (the reference)
    steps: int = _KERNEL.steps  # optimiser steps per fit after the grid start (lbfgs: at most, per GP)
    lr: float = _KERNEL.lr  # Adam learning rate (unconstrained parameters)
    backend: str = _KERNEL.backend  # "closed_form" (fast batched solver) or "gpytorch" (GPyTorch exact inference)
    fusion: str = _KERNEL.fusion  # "paper" (exp(-d) over every local GP) or "informed" (over those with a sample)
    lattice: str = _KERNEL.lattice  # centroids: "grid" (the paper's, on water) or "cover" (and more until every water cell is in a GP's radius)

    def __post_init__(self) -> None:
        _check(self.backend in BACKENDS, "gp.backend", self.backend, _one_of(BACKENDS))
        _check(self.fusion in FUSIONS, "gp.fusion", self.fusion, _one_of(FUSIONS))
        _check(self.lattice in LATTICES, "gp.lattice", self.lattice, _one_of(LATTICES))
        _check(self.optimizer in OPTIMIZERS, "gp.optimizer", self.optimizer, _one_of(OPTIMIZERS))
        _check(self.backend != "gpytorch" or self.optimizer == "adam", "gp.optimizer", self.optimizer,
               "adam with gp.backend=gpytorch (gp=gpytorch sets both)")
        _check(0 < self.lengthscale_min_m < self.lengthscale_max_m, "gp.lengthscale_min_m/max_m",
               (self.lengthscale_min_m, self.lengthscale_max_m), "0 < min < max")
        _check(self.lengthscale_min_m <= self.lengthscale_m <= self.lengthscale_max_m, "gp.lengthscale_m",
               self.lengthscale_m, "within the bounds")
        _check(self.spacing_m > 0, "gp.spacing_m", self.spacing_m, "> 0")
        _check(self.offset_m >= 0, "gp.offset_m", self.offset_m, ">= 0")
        _check(self.noise > 0, "gp.noise", self.noise, "> 0")
        _check(self.grid >= 0, "gp.grid", self.grid, ">= 0")
        _check(self.steps >= 0, "gp.steps", self.steps, ">= 0")
        _check(self.lr > 0, "gp.lr", self.lr, "> 0")


@dataclass
class ObservationConfig:
    """What an agent sees: rendered from the mission state by the policy, stored with the network."""

    view: str = "centred"  # frame: "centred" on the agent, "map" (the paper's) or "window" (fixed size on any lake)
    trail: int = 10  # past steps of its own path an agent sees (0: its position only, the paper's)
    coverage: bool = True  # a sixth channel: distance to the nearest sample (not in the paper)
    budget: bool = False  # one more channel: the fraction of the mission's budget left (not in the paper)
    window_m: float = WINDOW_M  # view=window: the window's radius in metres (beside it, the whole lake at the same size)
    pixel_m: float = REFERENCE_CELL_M  # view=window: the pixel both views are drawn on, in metres (the paper's 290 m)

    def __post_init__(self) -> None:
        _check(self.view in VIEWS, "observation.view", self.view, _one_of(VIEWS))
        _check(0 <= self.trail <= 255, "observation.trail", self.trail, "in [0, 255]")
        _check(self.pixel_m > 0, "observation.pixel_m", self.pixel_m, "> 0")
        _check(self.pixel_m <= self.window_m <= 200 * self.pixel_m, "observation.window_m", self.window_m,
               f"in [pixel_m, 200 pixel_m] = [{self.pixel_m:g}, {200 * self.pixel_m:g}]")


#: The paper's observation (5 channels in the map's frame); also what checkpoints from before
#: ``observation`` existed were trained on.
PAPER_OBSERVATION = ObservationConfig(view="map", trail=0, coverage=False)


@dataclass
class ModelConfig:
    """Sizes of the dueling Q-network (defaults: the lean preset); inputs and outputs come from the specs."""

    name: str = "lean"  # label of the network preset
    convs: list[list[int]] = field(default_factory=lambda: [[16, 4, 4], [32, 3, 2], [32, 3, 1]])  # (out, kernel, stride)
    hidden: list[int] = field(default_factory=lambda: [256, 256, 256])  # fully connected widths
    head: int = 64  # width of the value and advantage heads

    def __post_init__(self) -> None:
        _check(len(self.convs) >= 1 and all(len(c) == 3 and min(c) >= 1 for c in self.convs),
               "model.convs", self.convs, "a list of [out_channels, kernel, stride] with values >= 1")
        _check(len(self.hidden) >= 1 and min(self.hidden) >= 1, "model.hidden", self.hidden, "widths >= 1")
        _check(self.head >= 1, "model.head", self.head, ">= 1")


@dataclass
class AlgoConfig:
    num_envs: int = 16  # missions stepped at once by the collector
    workers: int = 0  # collector processes (TorchRL's MultiSyncCollector), each stepping num_envs / workers missions; 0: in the learner's process
    lr: float = 1e-4  # Adam learning rate
    gamma: float = 0.99  # discount
    n_steps: int = 1  # n-step TD targets (the paper: 1)
    batch_size: int = 64  # transitions per gradient step
    buffer_size: int = 500_000  # per-agent transitions kept in the replay buffer
    alpha: float = 0.2  # prioritisation exponent
    beta: float = 0.4  # initial importance-sampling exponent, annealed to 1
    beta_fraction: float = 0.9  # fraction of training over which beta reaches 1
    priority_eps: float = 1e-6  # added to |td error| for the priorities
    eps_init: float = 1.0  # epsilon-greedy schedule (random action values)
    eps_end: float = 0.05
    eps_fraction: float = 0.5  # fraction of training over which epsilon falls
    learning_starts: int = 100  # episodes collected before the first gradient step
    train_every: int = 10  # one gradient step per this many mission-steps
    tau: float = 0.001  # soft target update rate per mission-step (1-(1-tau)^train_every per gradient step)
    grad_clip: float = 10.0  # max gradient norm
    double_dqn: bool = True  # double DQN targets
    loss: str = "l2"  # TD loss: "l2" or "smooth_l1"

    def __post_init__(self) -> None:
        for key in ("num_envs", "batch_size", "buffer_size", "train_every", "n_steps"):
            _check(getattr(self, key) >= 1, f"algo.{key}", getattr(self, key), ">= 1")
        _check(self.workers == 0 or (self.workers > 0 and self.num_envs % self.workers == 0), "algo.workers",
               self.workers, f"0 or a divisor of algo.num_envs ({self.num_envs}): each worker steps as many missions")
        _check(self.lr > 0, "algo.lr", self.lr, "> 0")
        _check(0 <= self.gamma <= 1, "algo.gamma", self.gamma, "in [0, 1]")
        _check(self.alpha >= 0, "algo.alpha", self.alpha, ">= 0")
        _check(0 <= self.beta <= 1, "algo.beta", self.beta, "in [0, 1]")
        _check(0 < self.beta_fraction <= 1, "algo.beta_fraction", self.beta_fraction, "in (0, 1]")
        _check(self.priority_eps > 0, "algo.priority_eps", self.priority_eps, "> 0")
        _check(0 <= self.eps_end <= self.eps_init <= 1, "algo.eps_init/eps_end",
               (self.eps_init, self.eps_end), "0 <= eps_end <= eps_init <= 1")
        _check(0 < self.eps_fraction <= 1, "algo.eps_fraction", self.eps_fraction, "in (0, 1]")
        _check(self.learning_starts >= 0, "algo.learning_starts", self.learning_starts, ">= 0")
        _check(0 < self.tau <= 1, "algo.tau", self.tau, "in (0, 1]")
        _check(self.grad_clip > 0, "algo.grad_clip", self.grad_clip, "> 0")
        _check(self.loss in ("l2", "smooth_l1"), "algo.loss", self.loss, "'l2' or 'smooth_l1'")


@dataclass
class LoggerConfig:
    backend: str = "wandb"  # "wandb" or "csv"
    mode: str = "offline"  # wandb mode: "offline" (default, `wandb sync` uploads later), "online", "disabled"
    project: str = "lgpmarl"  # wandb project
    group: str | None = None  # wandb group (default: the sweep's name, so dashboards compare its runs)
    progress: bool = True  # progress bar with ETA on the console

    def __post_init__(self) -> None:
        _check(self.backend in ("wandb", "csv"), "logger.backend", self.backend, "'wandb' or 'csv'")
        _check(self.mode in ("offline", "online", "disabled"), "logger.mode", self.mode,
               "'offline', 'online' or 'disabled'")


@dataclass
class ExperimentConfig:
    name: str = "paper"  # preset label
    episodes: int = 10_000  # training missions
    eval_every: int = 200  # evaluate every this many training missions
    eval_episodes: int = 50  # held-out missions per evaluation
    keep_evaluated: bool = False  # also keep each evaluated network as checkpoints/eval_<missions>.pt (without the buffer)
    stop_after: int | None = None  # end this session after this many missions; resume=<run dir> continues

    def __post_init__(self) -> None:
        _check(self.episodes >= 1, "experiment.episodes", self.episodes, ">= 1")
        _check(self.eval_every >= 1, "experiment.eval_every", self.eval_every, ">= 1")
        _check(self.eval_episodes >= 1, "experiment.eval_episodes", self.eval_episodes, ">= 1")
        _check(self.stop_after is None or self.stop_after >= 1, "experiment.stop_after", self.stop_after, ">= 1")


@dataclass
class ConsensusConfig:
    """How the fleet turns its action values into moves (``lgpmarl.consensus``), in training and when flown."""

    prefer_new: bool = True  # a vehicle takes a move onto a cell its mission has not sampled whenever it has one (false: the paper's consensus)


@dataclass
class LakesConfig:
    """``benchmark.map=random``: the generated lakes a policy trains on, and the fleets and budgets flown there.

    Lake k of the run is ``generated:<first_seed + k>`` at ``benchmark.scale=auto`` (``lgpmarl.lakegen``); every
    batch of missions draws one lake, a fleet size and a budget. Generated lakes of seeds below ``first_seed``
    are never trained on: held-out shapes to evaluate on.
    """

    count: int = 256  # training lakes
    first_seed: int = 100_000  # the first training lake's seed
    agents: list[int] = field(default_factory=lambda: [1, 5])  # fleet sizes drawn per batch (inclusive range)
    budget: list[float] = field(default_factory=lambda: [0.5, 1.5])  # budget drawn per batch, times the lake's
    validation: list[int] = field(default_factory=lambda: [90_000, 90_001, 90_002])  # held-out lakes of the in-training evaluation (each lake's budget)
    validation_agents: list[int] = field(default_factory=lambda: [3])  # fleet sizes flown on every validation lake (each brought into lakes.agents)

    def __post_init__(self) -> None:
        _check(1 <= self.count <= 32767, "lakes.count", self.count, "in [1, 32767] (the replay stores a lake's index in 16 bits)")
        _check(self.first_seed >= 0, "lakes.first_seed", self.first_seed, ">= 0")
        _check(len(self.agents) == 2 and 1 <= self.agents[0] <= self.agents[1] <= 255, "lakes.agents", self.agents,
               "[smallest, largest] fleet, 1 <= smallest <= largest <= 255")
        _check(len(self.budget) == 2 and 0 < self.budget[0] <= self.budget[1], "lakes.budget", self.budget,
               "[lowest, highest] factor on the lake's budget, 0 < lowest <= highest")
        _check(len(self.validation) >= 1 and all(0 <= v < self.first_seed for v in self.validation),
               "lakes.validation", self.validation, f"one or more seeds in [0, lakes.first_seed = {self.first_seed})")
        _check(len(self.validation_agents) >= 1 and all(1 <= n <= 255 for n in self.validation_agents),
               "lakes.validation_agents", self.validation_agents, "one or more fleet sizes in [1, 255]")


@dataclass
class TrainConfig:
    agents: int = 3  # fleet size N
    seed: int = 0  # seed of the training missions, networks and exploration
    device: str = "auto"  # "auto" (cuda when present), "cpu", "cuda", "cuda:1", ...
    threads: int = 0  # CPU threads of this process (0: torch's default, one per core); see apply_threads
    resume: str | None = None  # run directory (or checkpoint file) to continue from
    save_buffer: bool = False  # also checkpoint the replay buffer, so a resumed run repeats the uninterrupted one
    buffer_every: int = 200  # with save_buffer: missions between checkpoints (a kill loses at most these)
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    consensus: ConsensusConfig = field(default_factory=ConsensusConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    lakes: LakesConfig = field(default_factory=LakesConfig)

    def __post_init__(self) -> None:
        _check(isinstance(self.agents, int) and self.agents >= 1, "agents", self.agents, "an integer >= 1")
        if self.benchmark.map == RANDOM_MAP:
            _check(self.observation.view == "window", "observation.view", self.observation.view,
                   "'window' with benchmark.map=random (the one view of the same size on every lake)")
            _check(self.benchmark.scale == "auto", "benchmark.scale", self.benchmark.scale,
                   "'auto' with benchmark.map=random (each generated lake at the paper's proportions)")
            _check(self.algo.workers == 0, "algo.workers", self.algo.workers, "0 with benchmark.map=random")
        _check_seed(self.seed)
        _check(self.buffer_every >= 1, "buffer_every", self.buffer_every, ">= 1")
        _check_threads(self.threads)
        _check_device(self.device)


def register() -> None:
    """Register the root schemas (conf/*.yaml and the group files merge onto them, typed) and the
    observation options, which live here once because checkpoints need the paper's too."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="eval_schema", node=EvalConfig)
    cs.store(name="plan_schema", node=PlanConfig)
    cs.store(group="observation", name="centred", node=ObservationConfig())
    cs.store(group="observation", name="paper", node=PAPER_OBSERVATION)
    cs.store(group="observation", name="window", node=ObservationConfig(view="window"))


def validate(cfg: DictConfig, schema: type = TrainConfig) -> Any:
    """Return the config as checked dataclasses; range errors become ``ConfigError``."""
    try:
        obj = OmegaConf.to_object(cfg)
    except ConfigError:
        raise
    except MissingMandatoryValue as err:
        raise ConfigError(f"config key '{err.full_key}' is required: add {err.full_key}=...") from None
    except Exception as err:  # OmegaConf wraps errors raised in __post_init__
        cause = err.__cause__ or err
        if isinstance(cause, ConfigError):
            raise cause from None
        raise ConfigError(str(err)) from None
    if not isinstance(obj, schema):
        raise ConfigError(f"the config is not a {schema.__name__}: is the schema in its defaults list?")
    return obj


PLANNERS = ("dqn", *BASELINES)


@dataclass
class RHPConfig:
    """The receding-horizon planner (``planners=[...,rhp]``): each step, each vehicle in turn picks the path
    of ``horizon`` moves that maximises the acquisition on the mission's model, and makes its first move."""

    horizon: int = _RHP.horizon  # moves planned ahead per vehicle (only the first is made, then it replans)
    acquisition: str = _RHP.acquisition  # "interest": drop of sigma^2 where mu + beta sigma >= threshold; "ucb": mu + kappa sigma of the path's new cells
    beta: float = _RHP.beta  # interest: the weight of sigma in the test for a cell of interest
    threshold: float = _RHP.threshold  # interest: mu + beta sigma at or above it makes a cell of interest (the fields span [0, 1])
    kappa: float = _RHP.kappa  # ucb: the weight of sigma
    beam: int = _RHP.beam  # partial paths kept per depth and vehicle (8^(horizon-1) <= beam: every path is scored)

    def __post_init__(self) -> None:
        _check(isinstance(self.horizon, int) and 1 <= self.horizon <= MAX_HORIZON, "rhp.horizon", self.horizon,
               f"an integer in [1, {MAX_HORIZON}]")
        _check(self.acquisition in ACQUISITIONS, "rhp.acquisition", self.acquisition, _one_of(ACQUISITIONS))
        _check(self.beta >= 0, "rhp.beta", self.beta, ">= 0")
        _check(0 <= self.threshold <= 1, "rhp.threshold", self.threshold, "in [0, 1]")
        _check(self.kappa >= 0, "rhp.kappa", self.kappa, ">= 0")
        _check(isinstance(self.beam, int) and 1 <= self.beam <= 8 ** (MAX_HORIZON - 1), "rhp.beam", self.beam,
               f"an integer in [1, {8 ** (MAX_HORIZON - 1)}]")


@dataclass
class EvalConfig:
    agents: int = 3  # fleet size N
    planners: list[str] = field(default_factory=lambda: ["lmpp", "rwpp", "pso"])  # any of dqn, lmpp, rwpp, pso, rhp
    checkpoint: Any = None  # dqn: a run dir or checkpoint file, or a list of them
    episodes: int = 300  # held-out missions per planner (the same missions for every planner)
    num_envs: int = 50  # missions stepped at once (at most 132 720 water cells' worth: 20 on 150x121)
    seed: int = 0  # selects the held-out mission stream (never a training stream)
    device: str = "auto"  # auto | cpu | cuda | cuda:i
    threads: int = 0  # CPU threads of this process (0: torch's default, one per core)
    out: str = "results/${benchmark.name}_n${agents}"  # output folder
    fusion: str | None = None  # the local GPs' fusion of the means for every planner (null: the first checkpoint's)
    fit: str | None = None  # the local GPs' fit (gp.optimizer) for every planner (null: the first checkpoint's, else scoring)
    prefer_new: bool | None = None  # every planner's consensus prefers moves onto cells not sampled yet (true) or not (false); null: each policy as it was trained, the baselines not
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)  # the same group as training's
    reward: RewardConfig = field(default_factory=RewardConfig)  # reward in the rollouts (not in the metrics)
    rhp: RHPConfig = field(default_factory=RHPConfig)  # the receding-horizon planner's settings

    def __post_init__(self) -> None:
        _check(isinstance(self.agents, int) and self.agents >= 1, "agents", self.agents, "an integer >= 1")
        _check(len(self.planners) >= 1, "planners", self.planners, "at least one planner")
        for p in self.planners:
            _check(p in PLANNERS, "planners", p, _one_of(PLANNERS))
        _check(self.episodes >= 1, "episodes", self.episodes, ">= 1")
        _check(self.num_envs >= 1, "num_envs", self.num_envs, ">= 1")
        _check_seed(self.seed)
        _check_threads(self.threads)
        _check_device(self.device)
        _check(self.fusion is None or self.fusion in FUSIONS, "fusion", self.fusion, "null or " + _one_of(FUSIONS))
        _check(self.fit is None or self.fit in OPTIMIZERS, "fit", self.fit, "null or " + _one_of(OPTIMIZERS))
        _check("dqn" not in self.planners or bool(self.checkpoint), "checkpoint", self.checkpoint,
               "a run directory or checkpoint file when planners include dqn")

    @property
    def checkpoints(self) -> list[str]:
        if not self.checkpoint:
            return []
        return [str(c) for c in self.checkpoint] if isinstance(self.checkpoint, list | tuple) else [str(self.checkpoint)]


def check_georeference(origin: list[float] | None, cell_m: float | None, prefix: str = "") -> None:
    """``origin`` = [lat, lon] in degrees and a positive ``cell_m``."""
    _check(cell_m is None or cell_m > 0, prefix + "cell_m", cell_m, "a cell size in metres > 0")
    _check(origin is None or (len(origin) == 2 and -90 <= origin[0] <= 90 and -180 <= origin[1] <= 180),
           prefix + "origin", origin, "[lat, lon] in degrees")


@dataclass
class GeoreferenceConfig:
    """plan.py's ``benchmark`` group: the map comes with the policy (its georeference may be set), except for a
    policy trained on many lakes, which is given the lake here."""

    origin: list[float] | None = None  # [lat, lon] of cell (0, 0) (default: the policy's benchmark.origin)
    cell_m: float | None = None  # cell size in metres (default: the policy's benchmark.cell_m)
    georef: str | None = None  # the map file's per-cell lat,lon grid (default: the policy's benchmark.georef)
    map: str | None = None  # a policy trained on many lakes (benchmark.map=random) only: the lake, as train.py's benchmark.map
    map_cell_m: Any = None  # with map: the file's cell size in metres, as train.py's (a GIS file gives its own)
    water: int | None = None  # with map: the value that marks water in the file, as train.py's

    def __post_init__(self) -> None:
        check_georeference(self.origin, self.cell_m, "benchmark.")
        _check(self.origin is None or self.georef is None, "benchmark.origin", self.origin,
               "null when benchmark.georef is set")


@dataclass
class PlanConfig:
    policy: str = "???"  # a shipped policy (policies/<name>.pt), a checkpoint file or a run dir
    samples: str = "???"  # the fleet's measurement log: step,vehicle,row,col,value (or lat,lon for row,col)
    out: str = "plan"  # output folder: plan.json, model.npz, plan.png (replay.csv in replay mode)
    steps: int = 1  # moves planned ahead, the model held fixed
    replay: bool = False  # walk the whole log: what the policy would have done at each step beside what was done
    device: str = "cpu"  # cpu | cuda | cuda:i | auto
    budget_steps: int | None = None  # a policy that reads the budget left (observation.budget=true): the mission's steps in all
    benchmark: GeoreferenceConfig = field(default_factory=lambda: GeoreferenceConfig())  # the policy's map's, overridden

    def __post_init__(self) -> None:
        _check(isinstance(self.steps, int) and self.steps >= 1, "steps", self.steps, "an integer >= 1")
        _check(self.budget_steps is None or (isinstance(self.budget_steps, int) and self.budget_steps >= 1),
               "budget_steps", self.budget_steps, "null or an integer >= 1")
        _check_device(self.device)
