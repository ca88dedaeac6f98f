"""The names and default values that the config schemas and the library share.

Nothing of the library is imported here (only the standard library), so ``lgpmarl.config`` is a
module of schemas: it reads its options and defaults from this module, as the env, the GPs, the
fields and the planners do.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Ground truths and how they are drawn (``lgpmarl.fields``).
BENCHMARKS = ("wqp", "algae")
SCENARIOS = ("paper", "open")
#: What the reward measures around a vehicle: the change of the model's mean (the paper's), of its
#: uncertainty (the paper's), the drop of sigma^2 over the cells of interest (mu + beta sigma >= threshold,
#: the RHP's acquisition), or the drop of the model's squared error against the ground truth (training only).
REWARDS = ("mu", "sigma", "interest", "error")
#: The env's model of the field: the local GPs (the method) or one GP per mission (EG-PSO's).
MODELS = ("local", "global")
#: What an agent sees (``lgpmarl.observation``).
VIEWS = ("centred", "map", "window")
#: The baselines (``lgpmarl.planners``).
BASELINES = ("lmpp", "rwpp", "pso", "rhp")
#: What the receding-horizon planner (``rhp``) maximises along a path: the drop of sigma^2 over the cells
#: of interest (mu + beta sigma >= threshold), or the upper confidence mu + kappa sigma of its new cells.
ACQUISITIONS = ("interest", "ucb")
#: Its longest horizon: 8^5 = 32 768 paths per vehicle before the beam.
MAX_HORIZON = 5
#: The paper's pixel: every distance of the method is defined on the 58x38 map's 290 m cells.
REFERENCE_CELL_M = 290.0
#: The paper's lake: the 58x38 map's 827 water cells of 290 m, 69.55 km^2 (the 150x121 map's water is within
#: 0.05 % of it). ``benchmark.scale=auto`` is the square root of a lake's water area over this one.
REFERENCE_WATER_M2 = 827 * REFERENCE_CELL_M**2
#: The window view's radius: 5.8 km, 10 moves (20 of the paper's pixels: a 41 x 41 window).
WINDOW_M = 5800.0
#: How the local GPs are fitted and predicted: the closed-form batched solver (``gp.exact``, the
#: fast default) or GPyTorch's exact inference (``BatchExactGP``) on the same padded batches.
BACKENDS = ("closed_form", "gpytorch")
#: How the local GPs' means are fused at a cell: ``paper``, exp(-d) weights over every local GP, an
#: empty one contributing its prior mean 0; ``informed``, the same weights renormalised over the GPs
#: that hold a sample (0 where none does). The sigma map is the paper's in both.
FUSIONS = ("paper", "informed")
#: Where the local GPs' centroids lie: "grid", the paper's lattice every D cells, the points on water
#: kept; "cover", that lattice and one more centroid at a time on the water it leaves out of every
#: GP's radius, until none is left out (``gp.local.centroids``).
LATTICES = ("grid", "cover")
#: How the hyper-parameters are fitted (``gp.exact.fit``): ``scoring`` (the default), a grid start
#: judged by the exact likelihood, then ``steps`` Fisher-scoring steps with a line search per GP;
#: ``adam``, a grid start by profile likelihood, then ``steps`` Adam steps (the fit of the policies
#: shipped before 2026-12-20, which their checkpoints record); ``lbfgs``, each GP to convergence with
#: SciPy's L-BFGS-B, as scikit-learn does (the reference fit).
OPTIMIZERS = ("scoring", "adam", "lbfgs")


@dataclass(frozen=True)
class KernelConfig:
    """RBF kernel with a fitted output scale (the paper's C(1.0) * RBF(l) + fixed noise)."""

    lengthscale: float = 10.0  # initial lengthscale, in cells of the mission grid (the paper's px: 2.9 km)
    lengthscale_bounds: tuple[float, float] = (0.5, 10.0)  # cells
    outputscale: float = 1.0  # initial output scale (variance)
    outputscale_min: float = 1e-5
    outputscale_max: float | None = None  # None: unbounded above (the local GPs); the global GP's is 1e5
    noise: float = 1e-5  # fixed observation noise variance
    lr: float = 0.25  # Adam learning rate of the hyper-parameter fit (raw, unconstrained space)
    steps: int = 1  # Adam steps per update, after the grid start
    grid: int = 5  # log-spaced lengthscales tried before the Adam steps (0: gradient steps only)
    optimizer: str = "scoring"  # see OPTIMIZERS
    warm_start: bool = True  # start each fit from the last hyper-parameters (else from the initial ones)
    backend: str = "closed_form"  # "closed_form" (gp.exact) or "gpytorch" (BatchExactGP): see BACKENDS
    fusion: str = "paper"  # how the local GPs' means are fused: see FUSIONS (the global GP has none)
    spacing: int = 7  # local GPs: centroid spacing D in cells (the radius is sqrt(2) D / 2); unused by the global GP
    offset: int = 3  # local GPs: the first centroid's row and col, in cells
    lattice: str = "grid"  # local GPs: where the centroids lie, see LATTICES

    def __post_init__(self) -> None:
        lo, hi = self.lengthscale_bounds
        if not 0 < lo < hi:
            raise ValueError(f"lengthscale_bounds must satisfy 0 < lo < hi, got {self.lengthscale_bounds}")
        if not lo <= self.lengthscale <= hi:
            raise ValueError(f"initial lengthscale {self.lengthscale} is outside its bounds {self.lengthscale_bounds}")
        if self.noise <= 0 or self.outputscale <= 0 or self.steps < 0 or self.grid < 0 or self.lr <= 0:
            raise ValueError("noise, outputscale and lr must be > 0 and steps >= 0")
        if self.outputscale_max is not None and not self.outputscale_min < self.outputscale <= self.outputscale_max:
            raise ValueError(f"initial outputscale {self.outputscale} is outside ({self.outputscale_min}, "
                             f"{self.outputscale_max}]")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {self.fusion!r}")
        if self.lattice not in LATTICES:
            raise ValueError(f"lattice must be one of {LATTICES}, got {self.lattice!r}")
        if self.spacing < 1 or self.offset < 0:
            raise ValueError(f"spacing must be >= 1 and offset >= 0 cells, got {self.spacing}, {self.offset}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.backend == "gpytorch" and self.optimizer != "adam":
            raise ValueError(f"the gpytorch backend fits with Adam only: optimizer 'adam', got {self.optimizer!r}")


@dataclass(frozen=True)
class RHPSettings:
    """The receding-horizon planner's defaults (``lgpmarl.planners.rhp``; ``config.RHPConfig`` reads them)."""

    horizon: int = 3  # moves planned ahead per vehicle; only the first is executed
    acquisition: str = "interest"  # see ACQUISITIONS
    beta: float = 1.0  # interest: a cell is of interest where mu + beta sigma >= threshold
    threshold: float = 0.4  # interest: in the field's units (fields are normalised to [0, 1])
    kappa: float = 1.0  # ucb: the weight of sigma
    beam: int = 64  # partial paths kept per depth: exhaustive while 8^(horizon-1) <= beam (horizon <= 3)
