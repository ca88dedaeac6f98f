"""A batch of exact GPyTorch GPs over padded training sets, with safe fitting and prediction.

Every GP of the batch has the same number M of training slots. A slot that holds no sample
(padding, or a candidate cell not sampled yet) keeps a real location of its own GP, target 0,
and a huge fixed noise, so it carries no information: the posterior and the marginal-likelihood
gradients equal those of the unpadded GP to ~1/PAD_NOISE.
"""

from __future__ import annotations

import warnings

import torch

with warnings.catch_warnings():  # gpytorch's import-time torch.jit.script deprecation notice, on every run
    warnings.simplefilter("ignore", FutureWarning)
    import gpytorch
from gpytorch.constraints import GreaterThan, Interval  # noqa: E402
from linear_operator.utils.errors import NanError, NotPSDError  # noqa: E402

from lgpmarl.defaults import BACKENDS, FUSIONS, KernelConfig  # noqa: E402, F401  (the GP's names, re-exported)

PAD_NOISE = 1e8
FIT_ERRORS = (NotPSDError, NanError, RuntimeError, ValueError)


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
