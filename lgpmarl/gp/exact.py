"""Closed-form batched exact GP algebra: the hot path of the local and global GPs.

Same model as ``gp.core.BatchExactGP`` (zero mean, ScaleKernel(RBF), fixed noise, exact marginal
likelihood, GPyTorch's constraints for the hyper-parameters), computed with one batched Cholesky
per step and the analytic gradient of the marginal likelihood w.r.t. the kernel matrix,
dNLL/dK = (K^-1 - alpha alpha^T) / 2. On 2 CPU cores this is ~10x faster than backpropagating
through GPyTorch's Cholesky for the small (tens of points) GPs used here; ``tests/test_gp.py``
checks both agree.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.optimize
import torch
from gpytorch.constraints import Interval

from lgpmarl.gp.core import PAD_NOISE, KernelConfig, outputscale_constraint

JITTERS = (1e-8, 1e-6, 1e-4)  # relative to the output scale, tried in turn when a Cholesky fails
#: A grid lengthscale must beat the current one by this much NLL (nats) to replace it: closer
#: than that, the samples cannot tell them apart, and float32 rounding would pick at random.
TIE_NLL = 1e-3


class Hypers:
    """Raw (unconstrained) lengthscale and output scale of a batch of GPs with their constraints."""

    def __init__(self, n: int, kernel: KernelConfig, device: torch.device, dtype: torch.dtype):
        self.kernel = kernel
        self.ls_c = Interval(*kernel.lengthscale_bounds)
        self.os_c = outputscale_constraint(kernel)
        self.raw = torch.zeros(n, 2, device=device, dtype=dtype)
        self.reset(torch.ones(n, dtype=torch.bool, device=device))

    def initial(self) -> torch.Tensor:
        lo, hi = self.kernel.lengthscale_bounds
        ls = torch.tensor(self.kernel.lengthscale, dtype=self.raw.dtype).clamp(lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))
        os_ = torch.tensor(self.kernel.outputscale, dtype=self.raw.dtype)
        return torch.stack((self.ls_c.inverse_transform(ls), self.os_c.inverse_transform(os_))).to(self.raw.device)

    def reset(self, which: torch.Tensor) -> None:
        self.raw[which] = self.initial()

    def constrained(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.ls_c.transform(raw[..., 0]), self.os_c.transform(raw[..., 1])

    @property
    def lengthscale(self) -> torch.Tensor:
        return self.constrained(self.raw)[0]

    @property
    def outputscale(self) -> torch.Tensor:
        return self.constrained(self.raw)[1]


def sq_dist(x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
    """Squared distances (..., n, m) between point sets (..., n, 2) and (..., m, 2)."""
    d0 = x1[..., :, None, 0] - x2[..., None, :, 0]  # per axis: no (..., n, m, 2) intermediate
    d1 = x1[..., :, None, 1] - x2[..., None, :, 1]
    return d0 * d0 + d1 * d1


def rbf(d2: torch.Tensor, ls: torch.Tensor, os_: torch.Tensor) -> torch.Tensor:
    """os * exp(-d2 / (2 ls^2)) from squared distances (G, n, m); ls, os (G,)."""
    return os_[:, None, None] * torch.exp(d2 * (-0.5 / ls[:, None, None] ** 2))


def real_slots(noise: torch.Tensor) -> torch.Tensor:
    """(G, n) which training slots hold a real sample (padding carries ``PAD_NOISE``)."""
    return noise < PAD_NOISE / 2


def decoupled(k: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Kernel matrix (G, n, n) with the padded slots cut off from the real ones (zero covariance).

    The real block then factorises exactly as it would unpadded, so a GP's posterior and fit do
    not depend on how much padding its batch needs (the number of GPs and missions beside it).
    """
    return k.masked_fill(padded_pairs(real), 0.0)


def padded_pairs(real: torch.Tensor) -> torch.Tensor:
    """(..., n, n) the kernel entries that pair a padded slot with any slot, from ``real`` (..., n)."""
    return ~(real[..., :, None] & real[..., None, :])


def kernel_matrix(d2: torch.Tensor, ls: torch.Tensor, os_: torch.Tensor, real: torch.Tensor,
                  noise: torch.Tensor | None = None) -> torch.Tensor:
    """``decoupled(rbf(d2, ls, os_), real)``, plus ``noise`` (G, n) on the diagonal when given.

    The same values to the bit, built in one new tensor with in-place passes: an env step builds
    a dozen of these (G, n, n) matrices, and each pass over them costs as much as a factorisation.
    Under autograd (hyper-parameters that require grad) the same values come out of place.
    """
    if torch.is_grad_enabled() and (ls.requires_grad or os_.requires_grad):
        k = decoupled(rbf(d2, ls, os_), real)
        return k if noise is None else k + torch.diag_embed(noise)
    k = (d2 * (-0.5 / ls[:, None, None] ** 2)).exp_().mul_(os_[:, None, None])
    k.masked_fill_(padded_pairs(real), 0.0)
    if noise is not None:
        k.diagonal(dim1=-2, dim2=-1).add_(noise)
    return k


def safe_cholesky(k: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched Cholesky with increasing jitter for the matrices that fail.

    Returns (L, ok) where ok (G,) is False for a matrix that failed even with the largest jitter
    (its L is then the identity and its GP must fall back to the prior).
    """
    eye = torch.eye(k.shape[-1], dtype=k.dtype, device=k.device)
    chol, info = torch.linalg.cholesky_ex(k)
    for jitter in JITTERS:
        bad = info > 0
        if not bad.any():
            break
        retry, info_r = torch.linalg.cholesky_ex(k + (jitter * scale)[:, None, None] * eye)
        chol = torch.where(bad[:, None, None], retry, chol)
        info = torch.where(bad, info_r, info)
    ok = info == 0
    if ok.all():  # the usual case; a factor reported complete is finite (a non-finite entry fails a pivot)
        return chol, ok
    chol = torch.where(ok[:, None, None], chol, eye)
    return torch.nan_to_num(chol), ok


def chol_solve(y: torch.Tensor, chol: torch.Tensor) -> torch.Tensor:
    """K^-1 y (G, n) from K's lower Cholesky factor (G, n, n): ``torch.cholesky_solve``'s two triangular
    solves, the same values, called apart: on the CPU that is ~2x faster for these small batched matrices."""
    z = torch.linalg.solve_triangular(chol, y[..., None], upper=False)
    return torch.linalg.solve_triangular(chol.mT, z, upper=True)[..., 0]


class _ExactNLL(torch.autograd.Function):
    """Per-GP negative log marginal likelihood (without the constant) from K and y."""

    @staticmethod
    def forward(ctx, k: torch.Tensor, y: torch.Tensor, scale: torch.Tensor):  # type: ignore[override]
        chol, ok = safe_cholesky(k, scale)
        alpha = chol_solve(y, chol)
        nll = 0.5 * (y * alpha).sum(-1) + chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        ctx.save_for_backward(chol, alpha, ok)
        return torch.where(ok, nll, 0.0)

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        chol, alpha, ok = ctx.saved_tensors
        kinv = torch.cholesky_inverse(chol)
        grad_k = 0.5 * (kinv - alpha[:, :, None] * alpha[:, None, :])
        grad_k = grad_k * torch.where(ok, grad, 0.0)[:, None, None]
        return grad_k, None, None


@torch.enable_grad()  # collectors and rollouts run under no_grad; the fit needs its own gradients
def fit(
    hypers: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, n_obs: torch.Tensor,
    h: Hypers, steps: int, lr: float,
) -> torch.Tensor:
    """Fit the raw hyper-parameters (G, 2) of G GPs; returns the new raw values.

    ``h.kernel.optimizer``: "adam", ``steps`` Adam steps on all GPs at once, the loss of each GP its
    NLL divided by its number of real samples, as GPyTorch's ExactMarginalLogLikelihood does (so
    both take the same steps); "lbfgs", each GP to convergence on its own (``lbfgs_each``).
    """
    raw = hypers.detach().clone()
    if h.kernel.grid > 0:
        raw = grid_start(raw, d2, y, noise, n_obs, h)
    if h.kernel.optimizer == "lbfgs":  # the reference fit: each GP alone to convergence, as scikit-learn fits them
        return lbfgs_each(raw, d2, y, noise, h, steps)
    if h.kernel.optimizer == "scoring":
        return scoring(raw, d2, y, noise, h, steps)
    raw.requires_grad_(True)
    real = real_slots(noise)

    def closure() -> torch.Tensor:
        opt.zero_grad(set_to_none=False)
        ls, os_ = h.constrained(raw)
        k = kernel_matrix(d2, ls, os_, real, noise)  # through autograd: built out of place
        loss = (_ExactNLL.apply(k, y, os_.detach()) / n_obs.clamp_min(1)).sum()
        loss.backward()
        return loss

    opt = torch.optim.Adam([raw], lr=lr)
    for _ in range(steps):
        closure()
        opt.step()
    out = raw.detach()
    finite = torch.isfinite(out).all(-1, keepdim=True)
    return torch.where(finite, out, hypers)


ARMIJO = 1e-4  # sufficient decrease of a scoring step, as a fraction of the predicted one
HALVINGS = 6  # step halvings a GP may take before it keeps its current value


def _nll_terms(raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, real: torch.Tensor,
               h: Hypers) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """NLL (G,), its gradient (G, 2) and Fisher information (G, 2, 2), w.r.t. the raw hyper-parameters.

    With log-parameters t = (log l, log s): dK/dt_l = K_f d2 / l^2, dK/dt_s = K_f (K_f the noise-free
    kernel); dNLL/dt_i = tr((K^-1 - alpha alpha^T) dK_i) / 2, F_ij = tr(K^-1 dK_i K^-1 dK_j) / 2 (the
    expected Hessian: positive semi-definite at any point). Chained to the raw values through the
    constraints' derivatives. A GP whose Cholesky fails has an infinite NLL.
    """
    ls, os_ = h.constrained(raw)
    k_f = kernel_matrix(d2, ls, os_, real)
    k = k_f.clone()
    k.diagonal(dim1=-2, dim2=-1).add_(noise)
    chol, alpha, nll, ok = _factor(k, y, real, os_)
    kinv = torch.cholesky_inverse(chol)
    dk = torch.stack((k_f * d2 / ls[:, None, None] ** 2, k_f), 1)  # (G, 2, n, n)
    inner = kinv - alpha[:, :, None] * alpha[:, None, :]
    grad = 0.5 * (inner[:, None] * dk).sum((-2, -1))
    a = kinv[:, None] @ dk  # (G, 2, n, n)
    fisher = 0.5 * (a[:, :, None] * a[:, None].mT).sum((-2, -1))
    with torch.enable_grad():  # d log(theta) / d raw, elementwise
        r = raw.detach().requires_grad_(True)
        log_theta = torch.stack(h.constrained(r), -1).log()
        (jac,) = torch.autograd.grad(log_theta.sum(), r)
    grad = grad * jac
    fisher = fisher * jac[:, :, None] * jac[:, None, :]
    return nll, grad, fisher, ok


def _factor(k: torch.Tensor, y: torch.Tensor, real: torch.Tensor, scale: torch.Tensor):
    """(L, alpha, NLL without the constant, ok) of kernel matrices with noise; the NLL is infinite where K
    does not factorise."""
    chol, ok = safe_cholesky(k, scale)
    alpha = chol_solve(y, chol)
    nll = 0.5 * (y * alpha).sum(-1) + torch.where(real, chol.diagonal(dim1=-2, dim2=-1).log(), 0.0).sum(-1)
    return chol, alpha, torch.where(ok, nll, torch.inf), ok


def _exact_nll(k: torch.Tensor, y: torch.Tensor, real: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """NLL (G,) without the constant from the kernel matrices with noise; infinite where K does not factorise."""
    return _factor(k, y, real, scale)[2]


def _nll(raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, real: torch.Tensor,
         h: Hypers) -> torch.Tensor:
    ls, os_ = h.constrained(raw)
    return _exact_nll(kernel_matrix(d2, ls, os_, real, noise), y, real, os_)


@torch.no_grad()
def scoring(raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, h: Hypers,
            steps: int) -> torch.Tensor:
    """``steps`` Fisher-scoring steps on every GP at once, each GP with its own line search.

    A step solves (F + damping) delta = -grad per GP, then halves it until that GP's NLL falls by
    at least ``ARMIJO`` of the predicted decrease (at most ``HALVINGS`` times; a GP that finds no
    such step keeps its value). So every GP descends its own likelihood, as a per-GP L-BFGS would,
    in batched algebra: a step costs about two batched Choleskys.
    """
    real = real_slots(noise)
    eye = torch.eye(2, dtype=raw.dtype, device=raw.device)
    for _ in range(steps):
        nll, grad, fisher, ok = _nll_terms(raw, d2, y, noise, real, h)
        damping = 1e-6 * fisher.diagonal(dim1=-2, dim2=-1).sum(-1).clamp_min(1e-12)
        delta = -torch.linalg.solve(fisher + damping[:, None, None] * eye, grad[..., None])[..., 0]
        delta = torch.where(torch.isfinite(delta) & ok[:, None], delta, 0.0).clamp(-5.0, 5.0)
        slope = (grad * delta).sum(-1)  # < 0: F is positive definite
        t = torch.ones_like(nll)
        todo = slope < 0
        for _ in range(HALVINGS):
            if not todo.any():
                break
            idx = todo.nonzero()[:, 0]
            trial = raw[idx] + t[idx, None] * delta[idx]
            better = _nll(trial, d2[idx], y[idx], noise[idx], real[idx], h) <= nll[idx] + ARMIJO * t[idx] * slope[idx]
            raw[idx[better]] = trial[better]
            todo[idx[better]] = False
            t[idx[~better]] *= 0.5
    return raw


def _nll_and_grad(log_theta: np.ndarray, d2: np.ndarray, y: np.ndarray, noise: np.ndarray):
    """One GP's NLL and its gradient w.r.t. (log lengthscale, log output scale), as scikit-learn's."""
    with np.errstate(over="ignore"):  # a trial step far out: an infinite kernel, refused below
        ls, os_ = np.exp(log_theta)
        k_f = os_ * np.exp(d2 * (-0.5 / ls**2))
    if not np.isfinite(k_f).all():
        return np.inf, np.zeros(2)
    try:
        chol = scipy.linalg.cholesky(k_f + np.diag(noise), lower=True)
    except np.linalg.LinAlgError:  # scikit-learn's answer to a failed factorisation: -inf likelihood
        return np.inf, np.zeros(2)
    alpha = scipy.linalg.cho_solve((chol, True), y)
    nll = 0.5 * y @ alpha + np.log(np.diag(chol)).sum() + 0.5 * len(y) * np.log(2 * np.pi)
    inner = scipy.linalg.cho_solve((chol, True), np.eye(len(y))) - np.outer(alpha, alpha)
    grad = 0.5 * np.array([(inner * k_f * d2 / ls**2).sum(), (inner * k_f).sum()])
    return nll, grad


def lbfgs_each(
    raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, h: Hypers, steps: int
) -> torch.Tensor:
    """The reference fit: each GP's hyper-parameters to convergence alone, as scikit-learn fits them.

    SciPy's L-BFGS-B on (log lengthscale, log output scale) within the kernel's bounds, from ``raw``,
    on the GP's real samples only (the padding dropped), at most ``steps`` iterations. This is the
    optimiser and parametrisation of scikit-learn's GaussianProcessRegressor, so with the authors'
    kernel it reproduces their maps (``studies.gp_fit``). One L-BFGS over the summed losses of a
    batch would share one line search and one stopping test among the GPs and leave the
    ill-conditioned ones in other optima. It runs on the CPU, a GP at a time (~ms each): a benchmark
    reference, not the training path. A GP whose fit fails keeps its start.
    """
    ls0, os0 = h.constrained(raw)
    lo, hi = h.kernel.lengthscale_bounds
    bounds = [(np.log(lo), np.log(hi)),
              (np.log(h.kernel.outputscale_min), np.log(h.kernel.outputscale_max) if h.kernel.outputscale_max else None)]
    real = real_slots(noise).cpu().numpy()
    d2_, y_, noise_ = (t.detach().cpu().double().numpy() for t in (d2, y, noise))
    start = torch.stack((ls0, os0), -1).detach().cpu().double().log().numpy()
    fitted = start.copy()
    for g in range(raw.shape[0]):
        keep = real[g]
        if not keep.any():
            continue
        args = (d2_[g][np.ix_(keep, keep)], y_[g][keep], noise_[g][keep])
        res = scipy.optimize.minimize(_nll_and_grad, start[g], args=args, jac=True, method="L-BFGS-B",
                                      bounds=bounds, options={"maxiter": max(steps, 1)})
        if np.isfinite(res.fun):
            fitted[g] = res.x
    ls, os_ = torch.from_numpy(np.exp(fitted)).to(raw).unbind(-1)
    # Strictly inside the bounds: GPyTorch's Interval maps a bound itself to an infinite raw value.
    ls = ls.clamp(lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    os_ = os_.clamp(h.kernel.outputscale_min * (1 + 1e-9), (h.kernel.outputscale_max or torch.inf) * (1 - 1e-9))
    out = torch.stack((h.ls_c.inverse_transform(ls), h.os_c.inverse_transform(os_)), -1)
    return torch.where(torch.isfinite(out).all(-1, keepdim=True), out, raw)


@torch.no_grad()
def grid_start(
    raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, n_obs: torch.Tensor, h: Hypers
) -> torch.Tensor:
    """Pick each GP's lengthscale from its current value and a log grid by profile likelihood.

    For a lengthscale l, the output scale that maximises the likelihood is close to
    s = y^T (R_l + N/s_prev)^-1 y / n (R the unit-scale RBF, N the fixed noise); a grid point
    replaces the current lengthscale only when its NLL is lower by more than ``TIE_NLL``: the
    exact NLL at (l, s) (two batched Choleskys of (grid+1) x G matrices), or with the ``adam``
    optimiser the profile NLL n/2 log s + 1/2 log|R_l + N/s_prev| (one; the fit the shipped policies
    were trained with). It moves a GP across the whole bounded range in one update, where a few
    gradient steps from l=10 would not.
    A GP whose likelihood cannot tell lengthscales apart (one sample, or samples too far apart to
    correlate) keeps its current lengthscale instead of the grid's lower edge, and the padded
    slots do not enter the comparison, so the choice does not depend on how many GPs share the batch.
    """
    g = d2.shape[0]
    lo, hi = h.kernel.lengthscale_bounds
    ls0, os0 = h.constrained(raw)
    grid = torch.logspace(torch.log10(torch.tensor(lo * 1.01)), torch.log10(torch.tensor(hi * 0.99)),
                          h.kernel.grid, dtype=raw.dtype, device=raw.device)
    cand = torch.cat((ls0[:, None], grid.expand(g, -1)), 1)  # (G, C), the current value first
    c, n = cand.shape[1], d2.shape[-1]
    rep = lambda t: t.repeat_interleave(c, 0)  # noqa: E731  (G, ...) -> (G C, ...), candidates of a GP together
    real_g = real_slots(noise)
    real = rep(real_g)
    # R_l + N / s_prev for every candidate, (G, C, n, n) -> (G C, n, n): built by broadcasting, in place.
    r4 = (d2[:, None] * (-0.5 / cand[:, :, None, None] ** 2)).exp_()
    r4.masked_fill_(padded_pairs(real_g)[:, None], 0.0)
    rel_noise = noise / os0[:, None]  # (G, n)
    r4.diagonal(dim1=-2, dim2=-1).add_(rel_noise[:, None])
    r = r4.reshape(g * c, n, n)
    chol, ok = safe_cholesky(r, torch.ones(g * c, dtype=raw.dtype, device=raw.device))
    alpha = chol_solve(rep(y), chol)
    nobs = rep(n_obs).clamp_min(1).to(raw.dtype)
    scale = ((rep(y) * alpha).sum(-1) / nobs).clamp(h.kernel.outputscale_min * 1.01,
                                                    (h.kernel.outputscale_max or torch.inf) * 0.99)
    if h.kernel.optimizer == "adam":  # the profile NLL, as the fits before "scoring" chose
        logdet = torch.where(real, chol.diagonal(dim1=-2, dim2=-1).log(), 0.0).sum(-1)
        nll = torch.where(ok, 0.5 * nobs * scale.log() + logdet, torch.inf).reshape(g, c)
    else:
        # The exact NLL at (l, s): the profile holds the noise at N/s_prev relative to the scale,
        # which on the near-singular matrices of long lengthscales is far kinder than the fixed
        # noise, and drew GPs into a long-lengthscale, high-scale basin (NLL hundreds of nats high).
        # s R_l + N: R_l's off-diagonal scaled in place, its diagonal (R_l + N / s_prev - N / s_prev) rebuilt.
        unit_diag = r4.diagonal(dim1=-2, dim2=-1) - rel_noise[:, None]  # (G, C, n)
        k = r.mul_(scale[:, None, None])
        k.diagonal(dim1=-2, dim2=-1).copy_(unit_diag.reshape(g * c, n) * scale[:, None] + rep(noise))
        nll = torch.where(ok, _exact_nll(k, rep(y), real, scale), torch.inf).reshape(g, c)
    best = nll.argmin(1)
    best = torch.where(nll[:, 0] - nll.min(1).values > TIE_NLL, best, 0)
    ls = torch.gather(cand, 1, best[:, None])[:, 0]
    os_ = torch.gather(scale.reshape(g, c), 1, best[:, None])[:, 0]
    new = torch.stack((h.ls_c.inverse_transform(ls), h.os_c.inverse_transform(os_)), -1)
    keep = torch.isfinite(new).all(-1, keepdim=True) & (n_obs > 0)[:, None]
    return torch.where(keep, new, raw)


class Posterior:
    """A batch of fitted GPs conditioned on their samples, to predict at test points in chunks.

    Args:
        d2: (G, n, n) squared distances between training inputs. A GP whose solve fails predicts
            its prior.
    """

    @torch.no_grad()
    def __init__(self, raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, h: Hypers):
        self.ls, self.os_ = h.constrained(raw)
        self.real = real_slots(noise)
        self.chol, self.ok = safe_cholesky(kernel_matrix(d2, self.ls, self.os_, self.real, noise), self.os_)
        self.alpha = chol_solve(y, self.chol)[..., None]

    @torch.no_grad()
    def at(self, d2_star: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and std (G, T) from the squared distances (G, n, T) to the tests."""
        # (G, n, T) is the largest tensor of an env step: two elementwise passes, then matrix products.
        k_star = (d2_star * (-0.5 / self.ls[:, None, None] ** 2)).exp_().mul_((self.os_[:, None] * self.real)[:, :, None])
        mean = (self.alpha.mT @ k_star)[:, 0]
        v = torch.linalg.solve_triangular(self.chol, k_star, upper=False)
        var = (self.os_[:, None] - torch.linalg.vector_norm(v, dim=1).square()).clamp_min(1e-12)
        mean = torch.where(self.ok[:, None], mean, 0.0)
        std = torch.where(self.ok[:, None], var.sqrt(), self.os_.sqrt()[:, None])
        return mean, std


def predict(
    raw: torch.Tensor, d2: torch.Tensor, y: torch.Tensor, noise: torch.Tensor, d2_star: torch.Tensor, h: Hypers
) -> tuple[torch.Tensor, torch.Tensor]:
    """Posterior mean and std (G, T) at the test points; a GP whose solve fails gives its prior.

    Args:
        d2: (G, n, n) squared distances between training inputs; d2_star: (G, n, T) to the tests.
    """
    return Posterior(raw, d2, y, noise, h).at(d2_star)


def pack(observed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Order each row's observed slots first and cut to the largest count.

    Returns (order, valid): ``order`` (G, n) slot indices (padding repeats the row's first slot,
    a real point of the same GP), ``valid`` (G, n) which of them are observed.
    """
    n = max(int(observed.sum(1).max()), 1)
    order = torch.argsort((~observed).to(torch.int8), dim=1, stable=True)[:, :n]
    valid = torch.gather(observed, 1, order)
    return torch.where(valid, order, order[:, :1]), valid


def padded_noise(valid: torch.Tensor, noise: float, dtype: torch.dtype) -> torch.Tensor:
    return torch.where(valid, noise, PAD_NOISE).to(dtype)
