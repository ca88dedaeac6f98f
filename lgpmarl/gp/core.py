"""A batch of exact GPyTorch GPs over padded training sets, with safe fitting and prediction.

Every GP of the batch has the same number M of training slots. A slot that holds no sample
(padding, or a candidate cell not sampled yet) keeps a real location of its own GP, target 0,
and a huge fixed noise, so it carries no information: the posterior and the marginal-likelihood
gradients equal those of the unpadded GP to ~1/PAD_NOISE.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch

with warnings.catch_warnings():  # gpytorch's import-time torch.jit.script deprecation notice, on every run
    warnings.simplefilter("ignore", FutureWarning)
    import gpytorch
from gpytorch.constraints import GreaterThan, Interval  # noqa: E402
from linear_operator.utils.errors import NanError, NotPSDError  # noqa: E402

PAD_NOISE = 1e8
#: How the local GPs are fitted and predicted: the closed-form batched solver (``gp.exact``, the
#: fast default) or GPyTorch's exact inference (``BatchExactGP``) on the same padded batches.
BACKENDS = ("closed_form", "gpytorch")
#: How the local GPs' means are fused at a cell: ``paper``, exp(-d) weights over every local GP, an
#: empty one contributing its prior mean 0; ``informed``, the same weights renormalised over the GPs
#: that hold a sample (0 where none does). The sigma map is the paper's in both.
FUSIONS = ("paper", "informed")
FIT_ERRORS = (NotPSDError, NanError, RuntimeError, ValueError)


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
    optimizer: str = "adam"  # "adam": a few steps per update; "lbfgs": to convergence (the reference fit)
    warm_start: bool = True  # start each fit from the last hyper-parameters (else from the initial ones)
    backend: str = "closed_form"  # "closed_form" (gp.exact) or "gpytorch" (BatchExactGP): see BACKENDS
    fusion: str = "paper"  # how the local GPs' means are fused: see FUSIONS (the global GP has none)
    spacing: int = 7  # local GPs: centroid spacing D in cells (the radius is sqrt(2) D / 2); unused by the global GP
    offset: int = 3  # local GPs: the first centroid's row and col, in cells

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
        if self.spacing < 1 or self.offset < 0:
            raise ValueError(f"spacing must be >= 1 and offset >= 0 cells, got {self.spacing}, {self.offset}")
        if self.optimizer not in ("adam", "lbfgs"):
            raise ValueError(f"optimizer must be 'adam' or 'lbfgs', got {self.optimizer!r}")


def outputscale_constraint(kernel: KernelConfig) -> GreaterThan | Interval:
    """``[outputscale_min, outputscale_max]`` as a GPyTorch constraint (GreaterThan when unbounded above)."""
    if kernel.outputscale_max is None:
        return GreaterThan(kernel.outputscale_min)
    return Interval(kernel.outputscale_min, kernel.outputscale_max)


class BatchExactGP(gpytorch.models.ExactGP):
    """``batch`` independent zero-mean GPs with ScaleKernel(RBF), exact inference."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, kernel: KernelConfig):
        likelihood = gpytorch.likelihoods.FixedNoiseGaussianLikelihood(noise=noise, learn_additional_noise=False)
        super().__init__(x, y, likelihood)
        batch = torch.Size([x.shape[0]])
        lo, hi = kernel.lengthscale_bounds
        # The bounds are hard: an Interval constraint keeps the lengthscale strictly inside them.
        rbf = gpytorch.kernels.RBFKernel(batch_shape=batch, lengthscale_constraint=Interval(lo, hi))
        self.covar_module = gpytorch.kernels.ScaleKernel(
            rbf, batch_shape=batch, outputscale_constraint=outputscale_constraint(kernel)
        )
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=batch)
        self.kernel = kernel
        self.reset_hypers(torch.ones(batch, dtype=torch.bool, device=x.device))

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    @property
    def lengthscale(self) -> torch.Tensor:
        return self.covar_module.base_kernel.lengthscale.reshape(-1)

    @property
    def outputscale(self) -> torch.Tensor:
        return self.covar_module.outputscale.reshape(-1)

    @torch.no_grad()
    def reset_hypers(self, which: torch.Tensor) -> None:
        """Put the GPs selected by the (batch,) bool mask back to the initial hyper-parameters."""
        raw_ls = self.covar_module.base_kernel.raw_lengthscale
        raw_os = self.covar_module.raw_outputscale
        c_ls = self.covar_module.base_kernel.raw_lengthscale_constraint
        c_os = self.covar_module.raw_outputscale_constraint
        init_ls = c_ls.inverse_transform(torch.full_like(raw_ls, self.kernel.lengthscale).clamp(
            self.kernel.lengthscale_bounds[0] * 1.001, self.kernel.lengthscale_bounds[1] * 0.999))
        init_os = c_os.inverse_transform(torch.full_like(raw_os, self.kernel.outputscale))
        raw_ls.copy_(torch.where(which.reshape(-1, 1, 1), init_ls, raw_ls))
        raw_os.copy_(torch.where(which, init_os, raw_os))

    def set_data(self, y: torch.Tensor, observed: torch.Tensor) -> None:
        """Set the targets and which training slots hold a real sample (the inputs are fixed)."""
        noise = torch.where(observed, self.kernel.noise, PAD_NOISE).to(y.dtype)
        self.set_train_data(targets=torch.where(observed, y, 0.0), strict=False)
        self.likelihood.noise = noise

    def fit(self, active: torch.Tensor, steps: int | None = None, lr: float | None = None) -> bool:
        """Maximise each active GP's exact marginal likelihood with a few Adam steps.

        ``active`` (batch,) selects the GPs to update; the others keep their hyper-parameters.
        Returns False (and restores the previous hyper-parameters) when the fit failed.
        """
        steps = self.kernel.steps if steps is None else steps
        if steps == 0:
            return True
        params = [self.covar_module.base_kernel.raw_lengthscale, self.covar_module.raw_outputscale]
        saved = [p.detach().clone() for p in params]
        opt = torch.optim.Adam(params, lr=self.kernel.lr if lr is None else lr)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(self.likelihood, self)
        self.train()
        gate = active.to(params[0].dtype)
        try:
            with gpytorch.settings.max_cholesky_size(10**6), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for _ in range(steps):
                    opt.zero_grad(set_to_none=False)
                    loss = -mll(self(*self.train_inputs), self.train_targets).sum()
                    loss.backward()
                    params[0].grad.mul_(gate.reshape(-1, 1, 1))
                    params[1].grad.mul_(gate)
                    opt.step()
            ok = all(torch.isfinite(p).all() for p in params)
        except FIT_ERRORS:
            ok = False
        if not ok:
            with torch.no_grad():
                for p, s in zip(params, saved, strict=True):
                    p.copy_(s)
        self.eval()
        return ok

    @torch.no_grad()
    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and standard deviation (batch, T) at ``x`` (batch, T, 2).

        If the exact solve fails even with GPyTorch's jitter, every GP falls back to its prior
        (mean 0, std sqrt(outputscale)) rather than stopping the mission.
        """
        self.eval()
        try:
            with gpytorch.settings.max_cholesky_size(10**6), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out = self(x)
                mean, var = out.mean, out.variance
            if not (torch.isfinite(mean).all() and torch.isfinite(var).all()):
                raise NanError("non-finite posterior")
        except FIT_ERRORS:
            mean = torch.zeros(x.shape[:-1], dtype=x.dtype, device=x.device)
            var = self.outputscale[:, None].expand_as(mean)
        return mean, var.clamp_min(0).sqrt()


@torch.enable_grad()
def gpytorch_update(raw: torch.Tensor, x: torch.Tensor, y: torch.Tensor, valid: torch.Tensor,
                    x_star: torch.Tensor, kernel: KernelConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fit and predict G GPs with GPyTorch: the ``gpytorch`` backend of ``LocalGPs.update``.

    Args:
        raw: (G, 2) raw lengthscale and output scale to start from (the closed-form solver's
            parameterisation: the same GPyTorch constraints).
        x, y, valid: (G, n, 2) packed training inputs, (G, n) targets and which slots are real.
        x_star: (G, T, 2) test inputs.
    Returns the fitted raw hyper-parameters (G, 2) and the posterior mean and std (G, T).
    """
    noise = torch.where(valid, kernel.noise, PAD_NOISE).to(x.dtype)
    model = BatchExactGP(x, y, noise, kernel).to(x.dtype)
    model.set_data(y, valid)
    with torch.no_grad():
        model.covar_module.base_kernel.raw_lengthscale.copy_(raw[:, 0].reshape(-1, 1, 1))
        model.covar_module.raw_outputscale.copy_(raw[:, 1])
    model.fit(torch.ones(x.shape[0], dtype=torch.bool, device=x.device))
    mean, std = model.predict(x_star)
    fitted = torch.stack((model.covar_module.base_kernel.raw_lengthscale.reshape(-1),
                          model.covar_module.raw_outputscale.reshape(-1)), -1).detach()
    return fitted, mean.detach(), std.detach()


#: The method's local-GP kernel and the fast fit schedule.
DEFAULT_KERNEL = KernelConfig()

#: The public implementation's fit: every touched GP re-optimised from its initial
#: hyper-parameters to convergence with L-BFGS at every step (the benchmark's reference mode).
REFERENCE_KERNEL = KernelConfig(optimizer="lbfgs", steps=100, grid=0, warm_start=False)
