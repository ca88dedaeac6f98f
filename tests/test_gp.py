"""The GP models: the closed-form solver against GPyTorch, and the local and global GP maps."""

from __future__ import annotations

import math

import gpytorch
import numpy as np
import pytest
import torch
from gpytorch.constraints import GreaterThan, Interval

from lgpmarl.fields import make_fields
from lgpmarl.gp import GLOBAL_KERNEL, GlobalGP, KernelConfig, LocalGPs, exact, to_map
from lgpmarl.gp.core import BatchExactGP
from lgpmarl.gp.exact import Hypers

F64 = torch.float64
DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.cuda)]
pytestmark = pytest.mark.usefixtures("one_thread")

# --------------------------------------------------------------------------------------------
# Helpers: a ragged batch of small GPs, packed like LocalGPs.update does, and GPyTorch models.
# --------------------------------------------------------------------------------------------


class Ragged:
    """G small GPs with ``counts`` real samples each among ``slots`` candidate cells of a 7x7 window.

    ``x``/``y``/``noise``/``valid`` are the packed, padded training sets (see ``exact.pack``),
    ``real`` the unpadded (x, y) of each GP and ``xs`` (G, T, 2) the test points.
    """

    def __init__(self, counts, noise=1e-4, slots=14, tests=25, seed=0):
        g = torch.Generator().manual_seed(seed)
        n_gps = len(counts)
        cells = torch.stack([torch.randperm(49, generator=g)[:slots] for _ in range(n_gps)])
        x_slots = torch.stack((cells // 7, cells % 7), -1).to(F64)  # (G, S, 2)
        phase = torch.rand(n_gps, 1, generator=g, dtype=F64) * 6
        y_slots = torch.sin(x_slots[..., 0] / 2 + phase) * torch.cos(x_slots[..., 1] / 3)
        y_slots = y_slots + 0.01 * torch.randn(y_slots.shape, generator=g, dtype=F64)
        observed = torch.zeros(n_gps, slots, dtype=torch.bool)
        for i, n in enumerate(counts):
            observed[i, torch.randperm(slots, generator=g)[:n]] = True
        order, valid = exact.pack(observed)
        self.x = torch.gather(x_slots, 1, order[..., None].expand(-1, -1, 2))
        self.y = torch.where(valid, torch.gather(y_slots, 1, order), 0.0)
        self.valid, self.n_obs = valid, valid.sum(1)
        self.noise_value = noise
        self.noise = exact.padded_noise(valid, noise, F64)
        self.real = [(x_slots[i][observed[i]], y_slots[i][observed[i]]) for i in range(n_gps)]
        # Test at the training inputs and at random points around them.
        around = torch.rand(n_gps, tests, 2, generator=g, dtype=F64) * 9 - 1
        self.xs = torch.cat((self.x, around), 1)
        self.d2 = exact.sq_dist(self.x, self.x)
        self.d2_star = exact.sq_dist(self.x, self.xs)


def hypers_at(kernel: KernelConfig, ls: torch.Tensor, os_: torch.Tensor) -> Hypers:
    """Hypers of len(ls) GPs set to the given lengthscales and output scales."""
    h = Hypers(len(ls), kernel, torch.device("cpu"), F64)
    h.raw = torch.stack((h.ls_c.inverse_transform(ls), h.os_c.inverse_transform(os_)), -1)
    return h


class SingleGP(gpytorch.models.ExactGP):
    """One plain, unpadded GPyTorch GP: ZeroMean, ScaleKernel(RBF), fixed noise."""

    def __init__(self, x, y, noise: float, kernel: KernelConfig, raw: torch.Tensor):
        lik = gpytorch.likelihoods.FixedNoiseGaussianLikelihood(
            noise=torch.full_like(y, noise), learn_additional_noise=False
        )
        super().__init__(x, y, lik)
        self.mean_module = gpytorch.means.ZeroMean()
        rbf = gpytorch.kernels.RBFKernel(lengthscale_constraint=Interval(*kernel.lengthscale_bounds))
        self.covar_module = gpytorch.kernels.ScaleKernel(
            rbf, outputscale_constraint=GreaterThan(kernel.outputscale_min)
        )
        self.double()
        with torch.no_grad():
            self.covar_module.base_kernel.raw_lengthscale.fill_(raw[0])
            self.covar_module.raw_outputscale.fill_(raw[1])

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    def hypers(self) -> tuple[float, float]:
        return self.covar_module.base_kernel.lengthscale.item(), self.covar_module.outputscale.item()


def reference_nll(raw, d2, y, noise, h):
    """Per-GP NLL (no constant) by autograd through torch.linalg.cholesky."""
    ls, os_ = h.constrained(raw)
    k = exact.rbf(d2, ls, os_) + torch.diag_embed(noise)
    chol = torch.linalg.cholesky(k)
    alpha = torch.cholesky_solve(y[..., None], chol)[..., 0]
    return 0.5 * (y * alpha).sum(-1) + chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def closed_form_nll(raw, d2, y, noise, h):
    """Per-GP NLL through exact's analytic-gradient autograd Function."""
    ls, os_ = h.constrained(raw)
    k = exact.rbf(d2, ls, os_) + torch.diag_embed(noise)
    return exact._ExactNLL.apply(k, y, os_.detach())


COUNTS = (1, 3, 7, 12, 5, 14)

# --------------------------------------------------------------------------------------------
# (a) Equivalence of the closed-form solver with GPyTorch.
# --------------------------------------------------------------------------------------------


def test_predict_matches_gpytorch():
    """Padded closed-form posteriors equal unpadded GPyTorch ExactGPs within 1e-4."""
    p = Ragged(COUNTS + (0,))
    kernel = KernelConfig(noise=p.noise_value)
    ls = torch.tensor([1.0, 2.0, 3.5, 1.5, 0.8, 2.5, 2.0], dtype=F64)
    os_ = torch.tensor([1.0, 0.5, 2.0, 1.3, 0.7, 0.9, 1.5], dtype=F64)
    h = hypers_at(kernel, ls, os_)
    mean, std = exact.predict(h.raw, p.d2, p.y, p.noise, p.d2_star, h)
    assert mean.shape == std.shape == p.xs.shape[:2]
    for i, (x, y) in enumerate(p.real):
        if len(y) == 0:  # no data: the prior
            torch.testing.assert_close(mean[i], torch.zeros_like(mean[i]), atol=1e-6, rtol=0)
            torch.testing.assert_close(std[i], os_[i].sqrt().expand_as(std[i]), atol=1e-6, rtol=0)
            continue
        model = SingleGP(x, y, p.noise_value, kernel, h.raw[i]).eval()
        with torch.no_grad(), gpytorch.settings.fast_pred_var(False):
            post = model(p.xs[i])
        torch.testing.assert_close(mean[i], post.mean, atol=1e-4, rtol=0)
        torch.testing.assert_close(std[i], post.variance.clamp_min(0).sqrt(), atol=1e-4, rtol=0)
        # Not trivial: the posterior really differs from the prior.
        assert std[i].min() < 0.5 * os_[i].sqrt()


def test_fit_matches_gpytorch_adam():
    """Adam on the closed-form NLL takes the same steps as Adam on GPyTorch's -mll per GP."""
    steps, lr = 8, 0.1
    p = Ragged(COUNTS, seed=1)
    kernel = KernelConfig(lengthscale=3.0, grid=0, steps=steps, lr=lr, noise=p.noise_value, optimizer="adam")
    h = Hypers(len(COUNTS), kernel, torch.device("cpu"), F64)
    g = torch.Generator().manual_seed(3)
    start = h.raw + 0.3 * torch.randn(h.raw.shape, generator=g, dtype=F64)
    out = exact.fit(start, p.d2, p.y, p.noise, p.n_obs, h, steps, lr)
    ls, os_ = h.constrained(out)
    ls0, os0 = h.constrained(start)
    for i, (x, y) in enumerate(p.real):
        model = SingleGP(x, y, p.noise_value, kernel, start[i]).train()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        opt = torch.optim.Adam(model.parameters(), lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            loss = -mll(model(x), y)
            loss.backward()
            opt.step()
        ref_ls, ref_os = model.hypers()
        assert ls[i].item() == pytest.approx(ref_ls, rel=1e-5)
        assert os_[i].item() == pytest.approx(ref_os, rel=1e-5)
    # Not trivial: the hyper-parameters moved.
    assert ((ls - ls0).abs() > 0.05).all() or ((os_ - os0).abs() > 0.05).all()


def test_batch_exact_gp_matches_closed_form():
    """The GPyTorch reference model (BatchExactGP) fits and predicts like exact.fit/predict."""
    steps, lr = 5, 0.1
    p = Ragged(COUNTS, seed=2)
    kernel = KernelConfig(lengthscale=3.0, grid=0, steps=steps, lr=lr, noise=p.noise_value, optimizer="adam")
    h = Hypers(len(COUNTS), kernel, torch.device("cpu"), F64)
    model = BatchExactGP(p.x, p.y, p.noise, kernel).double()
    model.set_data(p.y, p.valid)
    with torch.no_grad():  # same start (reset_hypers clamps the initial lengthscale slightly differently)
        model.covar_module.base_kernel.raw_lengthscale.copy_(h.raw[:, 0].reshape(-1, 1, 1))
        model.covar_module.raw_outputscale.copy_(h.raw[:, 1])
    assert model.fit(torch.ones(len(COUNTS), dtype=torch.bool))
    out = exact.fit(h.raw, p.d2, p.y, p.noise, p.n_obs, h, steps, lr)
    ls, os_ = h.constrained(out)
    torch.testing.assert_close(ls, model.lengthscale.detach(), rtol=1e-3, atol=0)
    torch.testing.assert_close(os_, model.outputscale.detach(), rtol=1e-3, atol=0)
    mean, std = exact.predict(out, p.d2, p.y, p.noise, p.d2_star, h)
    ref_mean, ref_std = model.predict(p.xs)
    torch.testing.assert_close(mean, ref_mean, atol=1e-4, rtol=0)
    torch.testing.assert_close(std, ref_std, atol=1e-4, rtol=0)


def test_nll_gradient_matches_autograd():
    """The analytic NLL gradient equals autograd through torch.linalg.cholesky and is non-zero."""
    p = Ragged(COUNTS, noise=1e-3, seed=4)
    kernel = KernelConfig(noise=1e-3)
    h = hypers_at(kernel, torch.linspace(1.0, 2.5, len(COUNTS), dtype=F64),
                  torch.linspace(0.5, 1.5, len(COUNTS), dtype=F64))
    raw = h.raw.clone().requires_grad_(True)
    nll = closed_form_nll(raw, p.d2, p.y, p.noise, h)
    (grad,) = torch.autograd.grad((nll / p.n_obs).sum(), raw)
    raw_ref = h.raw.clone().requires_grad_(True)
    ref = reference_nll(raw_ref, p.d2, p.y, p.noise, h)
    (grad_ref,) = torch.autograd.grad((ref / p.n_obs).sum(), raw_ref)
    torch.testing.assert_close(nll.detach(), ref.detach(), rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(grad, grad_ref, rtol=1e-6, atol=1e-9)
    assert (grad.norm(dim=1) > 1e-3).all()


def test_nll_gradcheck():
    """Finite differences agree with the analytic gradient (torch.autograd.gradcheck, float64)."""
    p = Ragged((2, 4, 6), noise=1e-2, slots=8, seed=5)
    kernel = KernelConfig(noise=1e-2)
    h = hypers_at(kernel, torch.tensor([1.0, 1.5, 2.0], dtype=F64), torch.tensor([0.8, 1.0, 1.2], dtype=F64))
    raw = h.raw.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda r: closed_form_nll(r, p.d2, p.y, p.noise, h), (raw,), eps=1e-6, atol=1e-5, rtol=1e-4
    )


# --------------------------------------------------------------------------------------------
# (d) Failure safety of the solver.
# --------------------------------------------------------------------------------------------


def test_safe_cholesky_flags_non_psd():
    """A non-PSD matrix gets ok False and the identity; PSD and singular PSD ones succeed."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(5, 5, generator=g, dtype=F64)
    spd = a @ a.T + torch.eye(5, dtype=F64)
    neg = torch.eye(5, dtype=F64)
    neg[2, 2] = -1.0
    singular = torch.ones(5, 5, dtype=F64)  # PSD, rank 1: needs the jitter
    k = torch.stack((spd, neg, singular, torch.eye(5, dtype=F64)))
    chol, ok = exact.safe_cholesky(k, torch.ones(4, dtype=F64))
    assert ok.tolist() == [True, False, True, True]
    assert torch.isfinite(chol).all()
    torch.testing.assert_close(chol[0], torch.linalg.cholesky(spd))
    torch.testing.assert_close(chol[1], torch.eye(5, dtype=F64))
    torch.testing.assert_close(chol[2] @ chol[2].T, singular, atol=1e-3, rtol=0)


def test_predict_falls_back_to_prior():
    """A GP whose kernel matrix is not PSD predicts its prior; the others are unaffected."""
    p = Ragged((4, 6, 5), seed=6)
    kernel = KernelConfig(noise=p.noise_value)
    ls = torch.tensor([1.5, 2.0, 2.5], dtype=F64)
    os_ = torch.tensor([0.8, 1.7, 1.2], dtype=F64)
    h = hypers_at(kernel, ls, os_)
    noise = p.noise.clone()
    noise[1, 0] = -10.0  # negative noise on a real sample: K is indefinite
    mean, std = exact.predict(h.raw, p.d2, p.y, noise, p.d2_star, h)
    assert torch.isfinite(mean).all() and torch.isfinite(std).all()
    torch.testing.assert_close(mean[1], torch.zeros_like(mean[1]))
    torch.testing.assert_close(std[1], os_[1].sqrt().expand_as(std[1]))
    good = torch.tensor([0, 2])
    h_good = hypers_at(kernel, ls[good], os_[good])
    ref_mean, ref_std = exact.predict(h_good.raw, p.d2[good], p.y[good], p.noise[good], p.d2_star[good], h_good)
    torch.testing.assert_close(mean[good], ref_mean)
    torch.testing.assert_close(std[good], ref_std)


def test_fit_survives_non_psd():
    """exact.fit keeps finite hyper-parameters when one GP's matrix cannot be factorised."""
    p = Ragged((4, 6, 5), seed=7)
    kernel = KernelConfig(noise=p.noise_value, grid=8)
    h = Hypers(3, kernel, torch.device("cpu"), F64)
    noise = p.noise.clone()
    noise[1, 0] = -10.0
    out = exact.fit(h.raw, p.d2, p.y, noise, p.n_obs, h, 3, 0.25)
    assert torch.isfinite(out).all()
    good = torch.tensor([0, 2])
    h_good = Hypers(2, kernel, torch.device("cpu"), F64)
    ref = exact.fit(h_good.raw, p.d2[good], p.y[good], p.noise[good], p.n_obs[good], h_good, 3, 0.25)
    torch.testing.assert_close(out[good], ref)


# --------------------------------------------------------------------------------------------
# (b, e, f) The local and global GP models on algae fields.
# --------------------------------------------------------------------------------------------


def water_values(lake, fields):
    """(B, n_water) ground truth at the water cells."""
    return fields[:, lake.water[:, 0], lake.water[:, 1]]


def nsor(model, truth):
    """Normalised sum of residuals per mission: sum |mu - f| / sum f over the water."""
    return (model.mu - truth).abs().sum(1) / truth.sum(1)


def check_invariants(model, lake) -> None:
    """Finite maps, sigma in [0, prior std], lengthscales strictly inside their bounds."""
    assert model.mu.shape == model.sigma.shape == (model.batch, lake.n_water)
    assert torch.isfinite(model.mu).all() and torch.isfinite(model.sigma).all()
    assert model.sigma.min() >= 0
    # The output scale is fitted, so the prior std sqrt(os) may exceed 1; sigma never exceeds it.
    prior = max(1.0, model.hypers.outputscale.max().sqrt().item())
    assert model.sigma.max() <= prior * 1.001 + 1e-6
    lo, hi = model.kernel.lengthscale_bounds
    assert model.lengthscales.min() > lo and model.lengthscales.max() < hi


def run_random_cells(model, lake, truth, n_max=150, per_call=3, seed=0):
    """Observe ``per_call`` random new water cells per mission at a time; nSoR at 6 and n_max."""
    b = truth.shape[0]
    g = torch.Generator().manual_seed(seed)
    order = torch.stack([torch.randperm(lake.n_water, generator=g)[:n_max] for _ in range(b)])
    order = order.to(lake.device)
    errors = {}
    for n in range(per_call, n_max + 1, per_call):
        idx = order[:, n - per_call:n]
        model.observe(lake.water[idx], truth.gather(1, idx))
        check_invariants(model, lake)
        assert (model.n_samples == n).all()
        if n in (6, n_max):
            errors[n] = nsor(model, truth)
    return errors[6], errors[n_max]


@pytest.mark.parametrize("device", DEVICES)
def test_local_gps_error_falls_random_cells(lake, device):
    """LocalGPs on algae fields: nSoR falls by half or more from 6 to 150 random samples."""
    lake = lake.to(device)
    truth = water_values(lake, make_fields("algae", lake, 4, seed=1, scenario="open"))
    model = LocalGPs(lake, 4)
    early, late = run_random_cells(model, lake, truth)
    assert (early > 0.7).all()  # a handful of samples barely knows the blooms
    assert (late < 0.8 * early).all()
    assert late.mean() < 0.5 * early.mean()
    assert late.mean() < 0.5


@pytest.mark.parametrize("device", DEVICES)
def test_local_gps_error_falls_along_paths(lake, paths, device):
    """3 agents wandering from the zones: invariants at every step, the error falls overall."""
    b, agents = 6, 3
    lake = lake.to(device)
    fields = make_fields("algae", lake, b, seed=2, scenario="open")
    truth = water_values(lake, fields)
    model = LocalGPs(lake, b)
    walk = paths(lake, b, agents, 90, seed=2).to(device)
    early = late = None
    rows = torch.arange(b, device=device)[:, None]
    for cells in walk:
        model.observe(cells, fields[rows, cells[..., 0], cells[..., 1]])
        check_invariants(model, lake)
        if early is None and (model.n_samples >= 5).all():
            early = nsor(model, truth)
        if (model.n_samples >= 150).all():
            late = nsor(model, truth)
            break
    assert early is not None and late is not None, "the agents did not collect 150 distinct samples"
    assert (late <= early + 0.02).all()
    assert late.mean() < 0.8 * early.mean()


def test_local_gps_fits_sampled_cells(lake):
    """After 150 samples the map is close to the samples and confident there."""
    truth = water_values(lake, make_fields("algae", lake, 2, seed=3, scenario="open"))
    model = LocalGPs(lake, 2)
    run_random_cells(model, lake, truth, seed=3)
    seen = model.sampled
    # The fusion mixes in neighbours that do not train on a cell, so the fit is close, not exact.
    residual = ((model.mu - truth).abs() * seen).sum(1) / (truth * seen).sum(1)
    assert (residual < 0.3).all()
    assert model.sigma[seen].mean() < 0.5 * model.sigma[~seen].mean()


@pytest.mark.parametrize("device", DEVICES)
def test_global_gp_error_falls(lake, device):
    """GlobalGP, same interface: nSoR falls with the samples, maps finite and bounded."""
    lake = lake.to(device)
    truth = water_values(lake, make_fields("algae", lake, 4, seed=1, scenario="open"))
    model = GlobalGP(lake, 4)
    assert model.kernel == GLOBAL_KERNEL
    early, late = run_random_cells(model, lake, truth)
    assert late.mean() < 0.6 * early.mean()
    assert late.mean() < 0.5
    mu_map, sigma_map = model.maps()
    assert mu_map.shape == sigma_map.shape == (4, *lake.shape)
    assert (mu_map[:, ~lake.nav] == 0).all() and (sigma_map[:, ~lake.nav] == 0).all()


def test_local_gps_update_in_chunks_as_in_one(lake, monkeypatch):
    """The local GPs refitted in chunks of a few GPs (large lakes, many missions) give the one-batch maps."""
    from lgpmarl.gp import local

    truth = water_values(lake, make_fields("algae", lake, 3, seed=4))
    maps = []
    for elements in (1 << 30, 3000):
        monkeypatch.setattr(local, "GP_ELEMENTS", elements)
        model = LocalGPs(lake, 3)
        run_random_cells(model, lake, truth, n_max=45)
        maps.append((model.mu, model.sigma, model.lengthscales))
    for chunked, whole in zip(maps[1], maps[0], strict=True):
        torch.testing.assert_close(chunked, whole)


def test_global_gp_predicts_in_chunks_as_in_one(lake, monkeypatch):
    """The global GP's prediction in chunks of test cells (large lakes) gives the one-piece maps."""
    from lgpmarl.gp import global_

    truth = water_values(lake, make_fields("wqp", lake, 3, seed=2))
    maps = []
    for elements in (1 << 30, 1000):  # one chunk, then chunks of a few cells
        monkeypatch.setattr(global_, "TEST_ELEMENTS", elements)
        model = GlobalGP(lake, 3)
        run_random_cells(model, lake, truth, n_max=30)
        maps.append((model.mu, model.sigma))
    torch.testing.assert_close(maps[1][0], maps[0][0])
    torch.testing.assert_close(maps[1][1], maps[0][1])


# --------------------------------------------------------------------------------------------
# (c) Store semantics: masks, duplicates, empty models and resets (both models).
# --------------------------------------------------------------------------------------------

MODELS = [LocalGPs, GlobalGP]


def sample_at(lake, truth, idx):
    """(cells, values) of water-cell indices ``idx`` (B, N)."""
    return lake.water[idx], truth.gather(1, idx)


@pytest.fixture(scope="module")
def truth(lake):
    return water_values(lake, make_fields("algae", lake, 3, seed=5, scenario="open"))


@pytest.mark.parametrize("cls", MODELS)
def test_empty_model_is_the_prior(lake, cls, truth):
    """Before any sample and right after reset(): mu == 0 and sigma == 1 on every water cell."""
    model = cls(lake, 3)
    assert (model.mu == 0).all() and (model.sigma == 1).all()
    assert (model.n_samples == 0).all()
    cells, values = sample_at(lake, truth, torch.randint(0, lake.n_water, (3, 20)))
    model.observe(cells, values)
    assert (model.mu != 0).any()
    model.reset()
    assert (model.mu == 0).all() and (model.sigma == 1).all()
    assert (model.n_samples == 0).all()
    torch.testing.assert_close(model.hypers.raw, model.hypers.initial().expand_as(model.hypers.raw))
    mu_map, sigma_map = model.maps()
    assert torch.equal(sigma_map, to_map(lake, torch.ones(3, lake.n_water)))
    assert (mu_map == 0).all()


@pytest.mark.parametrize("cls", MODELS)
def test_partial_reset(lake, cls, truth):
    """reset(mask) clears only the masked missions; a cleared one then refits like a new model."""
    model = cls(lake, 3)
    idx = torch.randint(0, lake.n_water, (3, 30))
    model.observe(*sample_at(lake, truth, idx))
    mu, sigma, n = model.mu.clone(), model.sigma.clone(), model.n_samples.clone()
    mask = torch.tensor([False, True, False])
    model.reset(mask)
    assert (model.mu[1] == 0).all() and (model.sigma[1] == 1).all() and model.n_samples[1] == 0
    assert torch.equal(model.mu[~mask], mu[~mask]) and torch.equal(model.sigma[~mask], sigma[~mask])
    assert torch.equal(model.n_samples[~mask], n[~mask])
    # Observing mission 1 again (alone) gives back its previous maps.
    valid = mask[:, None].expand_as(idx)
    model.observe(*sample_at(lake, truth, idx), valid)
    torch.testing.assert_close(model.mu, mu, atol=1e-5, rtol=0)
    torch.testing.assert_close(model.sigma, sigma, atol=1e-5, rtol=0)


@pytest.mark.parametrize("cls", MODELS)
def test_valid_mask_drops_agents(lake, cls, truth):
    """Masked-out samples are ignored: each mission equals a model that got only its valid ones."""
    g = torch.Generator().manual_seed(1)
    start = torch.stack([torch.randperm(lake.n_water, generator=g)[:3] for _ in range(3)])
    steps = [(start + 37 * t) % lake.n_water for t in range(8)]  # 3 agents, 8 distinct cells each
    valid = torch.tensor([[True, False, True], [True, True, True], [False, False, True]])
    model = cls(lake, 3)
    for idx in steps:  # the same agents are masked at every step
        model.observe(*sample_at(lake, truth, idx), valid)
    assert model.n_samples.tolist() == [16, 24, 8]
    for b in range(3):
        alone = cls(lake, 1)
        for idx in steps:
            sel = idx[b][valid[b]][None]
            alone.observe(*sample_at(lake, truth[b : b + 1], sel))
        # A different batch packs to a different width: float32 round-off, within the 1e-4 target.
        torch.testing.assert_close(model.mu[b], alone.mu[0], atol=1e-4, rtol=0)
        torch.testing.assert_close(model.sigma[b], alone.sigma[0], atol=1e-4, rtol=0)


@pytest.mark.parametrize("cls", MODELS)
def test_duplicates_change_nothing(lake, cls, truth):
    """Re-observing sampled cells (or one cell twice in a call) adds no sample and no change."""
    model = cls(lake, 3)
    idx = torch.randint(0, lake.n_water, (3, 10))
    idx[:, 1] = idx[:, 0]  # the same cell twice in one call
    cells, values = sample_at(lake, truth, idx)
    model.observe(cells, values)
    n = model.n_samples.clone()
    assert (n <= 9).all()
    assert torch.equal(n, torch.tensor([len(set(r.tolist())) for r in idx]))
    mu, sigma, raw = model.mu.clone(), model.sigma.clone(), model.hypers.raw.clone()
    changed = model.observe(cells, values)
    assert not changed.any()
    assert torch.equal(model.n_samples, n)
    assert torch.equal(model.mu, mu) and torch.equal(model.sigma, sigma)
    assert torch.equal(model.hypers.raw, raw)


@pytest.mark.parametrize("cls", MODELS)
def test_masked_duplicate_keeps_the_valid_sample(lake, cls, truth):
    """A masked-out agent on the same cell as a valid one (or a sample on land next to water
    cell 0) does not erase the valid sample of the same call."""
    model = cls(lake, 2)
    cell = lake.water[100]
    land = torch.nonzero(~lake.nav)[0]
    cells = torch.stack((torch.stack((cell, cell)), torch.stack((lake.water[0], land))))
    values = torch.tensor([[0.7, 0.3], [0.4, 0.9]])
    model.observe(cells, values, torch.tensor([[True, False], [True, True]]))
    assert model.n_samples.tolist() == [1, 1]
    assert model.sampled[0, 100] and model.sampled[1, 0]
    assert model.values[0, 100].item() == pytest.approx(0.7)
    assert model.values[1, 0].item() == pytest.approx(0.4)


@pytest.mark.parametrize("cls", MODELS)
def test_non_finite_values_are_ignored(lake, cls, truth):
    """NaN/inf measurements do not raise, are not stored and leave the maps finite."""
    idx = torch.stack([torch.randperm(lake.n_water)[:6] for _ in range(3)])
    cells, values = sample_at(lake, truth, idx)
    bad = values.clone()
    bad[0, 1], bad[1, 4], bad[2, 0] = float("nan"), float("inf"), float("-inf")
    model = cls(lake, 3)
    model.observe(cells, bad)
    assert torch.isfinite(model.mu).all() and torch.isfinite(model.sigma).all()
    assert model.n_samples.tolist() == [5, 5, 5]
    assert torch.isfinite(model.hypers.raw).all()
    ref = cls(lake, 3)
    ref.observe(cells, values, torch.isfinite(bad))
    assert torch.equal(model.mu, ref.mu) and torch.equal(model.sigma, ref.sigma)
    # A later finite measurement of such a cell is accepted.
    model.observe(cells[:, :2], values[:, :2])
    assert model.n_samples.tolist() == [6, 5, 6]


def test_local_gps_changed_mask(lake, truth):
    """observe returns (B, K) and refits only the GPs whose training area got a new sample."""
    model = LocalGPs(lake, 3)
    trained = model.member.any(0).nonzero()[:, 0]  # cells inside some GP's training radius
    idx = trained[torch.randint(0, len(trained), (3, 1))]
    changed = model.observe(*sample_at(lake, truth, idx))
    assert changed.shape == (3, model.n_gps)
    torch.testing.assert_close(changed, model.member[:, idx[:, 0]].T)
    assert changed.sum(1).min() >= 1
    assert model.lengthscales.shape == (3, model.n_gps)
    # GPs without a new sample keep the initial hyper-parameters.
    init = model.hypers.initial()[0]
    untouched = ~changed.reshape(-1)
    assert torch.all(model.hypers.raw[untouched, 0] == init)


def test_kernel_config_validation():
    with pytest.raises(ValueError, match="outside its bounds"):
        KernelConfig(lengthscale=20.0)
    with pytest.raises(ValueError, match="0 < lo < hi"):
        KernelConfig(lengthscale_bounds=(2.0, 1.0))
    with pytest.raises(ValueError):
        KernelConfig(noise=0.0)


@pytest.mark.parametrize("cls", MODELS)
def test_observe_under_no_grad(lake, cls, truth):
    """Rollouts run under torch.no_grad(): the hyper-parameter fit still runs and moves them."""
    model = cls(lake, 3)
    idx = torch.stack([torch.randperm(lake.n_water)[:40] for _ in range(3)])
    with torch.no_grad():
        model.observe(*sample_at(lake, truth, idx))
    ref = cls(lake, 3)
    ref.observe(*sample_at(lake, truth, idx))
    assert torch.equal(model.hypers.raw, ref.hypers.raw)
    assert torch.equal(model.mu, ref.mu)
    assert not torch.equal(model.hypers.raw, model.hypers.initial().expand_as(model.hypers.raw))


def test_flat_likelihood_keeps_the_current_lengthscale():
    """A GP holding one sample cannot tell lengthscales apart: the grid start keeps the current
    one (here the initial 10), never the grid's lower edge; an informative GP still moves."""
    p = Ragged((1, 6, 8), seed=3)
    kernel = KernelConfig(noise=p.noise_value, grid=5)
    h = Hypers(3, kernel, torch.device("cpu"), F64)
    ls0 = h.lengthscale.clone()
    out = exact.grid_start(h.raw.clone(), p.d2, p.y, p.noise, p.n_obs, h)
    ls = h.constrained(out)[0]
    assert ls[0] == ls0[0]
    assert ls[2] < 5  # eight sin/cos samples prefer a much shorter lengthscale
    # Padding does not enter the choice: the same GPs padded to twice the slots choose the same.
    pad = p.d2.shape[1]
    wide = exact.grid_start(h.raw.clone(), p.d2.repeat(1, 2, 2), torch.cat((p.y, torch.zeros_like(p.y)), 1),
                            torch.cat((p.noise, torch.full_like(p.noise, 1e8)), 1), p.n_obs, h)
    assert pad > 0 and torch.equal(wide, out)


@pytest.mark.parametrize("benchmark, fusion", [("algae", "paper"), ("wqp", "paper"), ("wqp", "informed")])
def test_maps_do_not_depend_on_the_batch(lake, benchmark, fusion):
    """The same samples give the same maps whether a mission runs alone or beside seven others."""
    from lgpmarl.studies.gp_compare import bounce_paths

    fields = make_fields(benchmark, lake, 8, seed=3, scenario="paper")
    paths = bounce_paths(lake, 8, 3, 30, 2)
    rows = torch.arange(8)[:, None]
    kernel = KernelConfig(fusion=fusion)
    together = LocalGPs(lake, 8, kernel)
    alone = [LocalGPs(lake, 1, kernel) for _ in range(8)]
    for cells in paths:
        values = fields[rows, cells[..., 0], cells[..., 1]]
        together.observe(cells, values)
        for m, gp in enumerate(alone):
            gp.observe(cells[m:m + 1], values[m:m + 1])
    for m, gp in enumerate(alone):
        torch.testing.assert_close(gp.mu[0], together.mu[m], atol=1e-4, rtol=0)
        torch.testing.assert_close(gp.sigma[0], together.sigma[m], atol=1e-4, rtol=0)


def bounce_models(lake, fields, kernels: dict, agents: int, steps: int, seed: int) -> dict:
    """One LocalGPs per kernel (name -> KernelConfig), all fed the same non-reactive paths over ``fields``."""
    from lgpmarl.studies.gp_compare import bounce_paths

    b = fields.shape[0]
    rows = torch.arange(b)[:, None]
    models = {name: LocalGPs(lake, b, k) for name, k in kernels.items()}
    for cells in bounce_paths(lake, b, agents, steps, seed):
        for m in models.values():
            m.observe(cells, fields[rows, cells[..., 0], cells[..., 1]])
    return models


def test_informed_fusion_ignores_the_gps_without_data(lake):
    """gp.fusion=informed: a cell takes the means of the GPs that hold a sample, renormalised; the
    sigma map is the paper's. One sample on a centroid informs that GP alone (centroids are 7 px
    apart, the training radius 4.95), so its test cells get exactly its own posterior mean."""
    models = {f: LocalGPs(lake, 1, KernelConfig(fusion=f)) for f in ("paper", "informed")}
    k = 7
    for m in models.values():
        m.observe(m.centroids[k].reshape(1, 1, 2), torch.tensor([[0.8]]))
    paper, informed = models["paper"], models["informed"]
    assert torch.equal(paper.sigma, informed.sigma)
    cells = informed.test_cells[k][informed.test_valid[k]]
    own = informed.gp_mean[k][informed.test_valid[k]].float()
    torch.testing.assert_close(informed.mu[0, cells], own)
    shrunk = paper.mu[0, cells].abs() < own.abs() - 1e-6  # the paper's fusion mixes in the empty GPs' zeros
    assert shrunk.any()
    outside = torch.ones(lake.n_water, dtype=torch.bool)
    outside[cells] = False
    assert (informed.mu[0, outside] == 0).all() and (paper.mu[0, outside] == 0).all()
    with pytest.raises(ValueError, match="fusion must be one of"):
        KernelConfig(fusion="mean")


def test_informed_fusion_is_more_accurate_on_smooth_fields(lake):
    """The measured reason for gp.fusion=informed: on the smooth WQP fields one vehicle's first
    third of a mission maps better when empty GPs do not pull the predictions to 0."""
    fields = make_fields("wqp", lake, 8, seed=2, scenario="paper")
    truth = water_values(lake, fields)
    models = bounce_models(lake, fields, {f: KernelConfig(fusion=f) for f in ("paper", "informed")}, 1, 33, 2)
    paper, informed = nsor(models["paper"], truth), nsor(models["informed"], truth)
    assert (informed < paper).float().mean() >= 0.75 and informed.mean() < 0.9 * paper.mean()


def test_gpytorch_backend_gives_the_closed_form_maps(lake):
    """gp.backend=gpytorch fits and predicts with GPyTorch's exact inference: the same maps."""
    fields = make_fields("algae", lake, 3, seed=0)
    models = bounce_models(lake, fields, {b: KernelConfig(backend=b, optimizer="adam") for b in ("closed_form", "gpytorch")}, 3, 15, 1)
    fast, ref = models["closed_form"], models["gpytorch"]
    torch.testing.assert_close(ref.mu, fast.mu, atol=1e-3, rtol=0)
    torch.testing.assert_close(ref.sigma, fast.sigma, atol=1e-3, rtol=0)
    torch.testing.assert_close(ref.lengthscales, fast.lengthscales, atol=1e-2, rtol=1e-3)
    assert fast.mu.abs().max() > 0.1  # not trivial: the model learned something
    with pytest.raises(ValueError, match="backend must be one of"):
        KernelConfig(backend="sklearn")


# --------------------------------------------------------------------------------------------
# (e) The fits to convergence: Fisher scoring per GP, and the per-GP L-BFGS reference.
# --------------------------------------------------------------------------------------------

#: 14 samples of an algae bloom around one local GP (cells, values): the case where the profile
#: likelihood of the grid start chose lengthscale 9.9 and output scale 31 (exact NLL 553) over
#: the optimum near lengthscale 1.4 and output scale 0.14 (exact NLL ~ -10).
BLOOM_X = [[16, 17], [16, 16], [18, 18], [16, 15], [18, 19], [14, 17], [20, 17], [18, 14], [20, 16], [20, 18],
           [14, 15], [20, 19], [16, 13], [20, 20]]
BLOOM_Y = [0.5626, 0.4483, 0.6926, 0.2599, 0.6857, 0.7483, 0.2877, 0.1148, 0.1454, 0.5188, 0.3682, 0.4057,
           0.0107, 0.4002]


def bloom(kernel: KernelConfig):
    x = torch.tensor([BLOOM_X], dtype=F64)
    y = torch.tensor([BLOOM_Y], dtype=F64)
    valid = torch.ones_like(y, dtype=torch.bool)
    h = hypers_at(kernel, torch.tensor([1.68], dtype=F64), torch.tensor([0.126], dtype=F64))
    return h, exact.sq_dist(x, x), y, exact.padded_noise(valid, kernel.noise, F64), valid.sum(1)


def exact_nll(h, raw, d2, y, noise):
    return exact._nll(raw, d2, y, noise, exact.real_slots(noise), h)


def test_the_scoring_grid_start_judges_candidates_by_their_exact_likelihood():
    """The profile NLL sends the bloom GP to the long-lengthscale basin; the exact NLL does not."""
    scoring = KernelConfig(optimizer="scoring")
    h, d2, y, noise, n = bloom(scoring)
    start = exact_nll(h, h.raw, d2, y, noise)
    picked = exact.grid_start(h.raw, d2, y, noise, n, h)
    assert exact_nll(h, picked, d2, y, noise) <= start
    assert h.constrained(picked)[0].item() < 3
    adam = KernelConfig(optimizer="adam")  # the shipped policies' fit keeps its profile criterion
    h_adam, *_ = bloom(adam)
    assert h_adam.constrained(exact.grid_start(h_adam.raw, d2, y, noise, n, h_adam))[0].item() > 9


def test_scoring_gradient_and_fisher():
    """_nll_terms: the NLL equals the unpadded one, its raw-space gradient autograd's; the Fisher
    information is PSD."""
    p = Ragged(COUNTS, noise=1e-3, seed=4)
    kernel = KernelConfig(noise=1e-3, optimizer="scoring")
    ls, os_ = torch.linspace(1.0, 2.5, len(COUNTS), dtype=F64), torch.linspace(0.5, 1.5, len(COUNTS), dtype=F64)
    h = hypers_at(kernel, ls, os_)
    nll, grad, fisher, ok = exact._nll_terms(h.raw, p.d2, p.y, p.noise, exact.real_slots(p.noise), h)
    raw = h.raw.clone().requires_grad_(True)
    (grad_ref,) = torch.autograd.grad(exact_nll(h, raw, p.d2, p.y, p.noise).sum(), raw)
    alone = []
    for g, (x, y) in enumerate(p.real):  # each GP on its real samples only, in SciPy's per-GP form
        value, _ = exact._nll_and_grad(torch.stack((ls[g], os_[g])).log().numpy(), exact.sq_dist(x, x).numpy(),
                                       y.numpy(), torch.full_like(y, 1e-3).numpy())
        alone.append(value - 0.5 * len(y) * math.log(2 * math.pi))
    assert ok.all()
    torch.testing.assert_close(nll, torch.tensor(alone, dtype=F64), rtol=1e-7, atol=1e-9)  # raw round trip
    torch.testing.assert_close(grad, grad_ref, rtol=1e-6, atol=1e-9)
    assert (torch.linalg.eigvalsh(fisher) > -1e-10).all()


def test_scoring_descends_every_gp_to_the_reference_optimum():
    """Each GP's NLL never rises along the scoring steps, and ends at the per-GP L-BFGS optimum."""
    p = Ragged(COUNTS, noise=1e-3, seed=8)
    kernel = KernelConfig(noise=1e-3, optimizer="scoring", grid=0)
    h = hypers_at(kernel, torch.full((len(COUNTS),), 3.0, dtype=F64), torch.full((len(COUNTS),), 1.0, dtype=F64))
    raw, last = h.raw.clone(), exact_nll(h, h.raw, p.d2, p.y, p.noise)
    for _ in range(30):
        raw = exact.scoring(raw, p.d2, p.y, p.noise, h, 1)
        now = exact_nll(h, raw, p.d2, p.y, p.noise)
        assert (now <= last + 1e-9).all()
        last = now
    ref = exact.lbfgs_each(h.raw, p.d2, p.y, p.noise, h, 200)
    assert (last <= exact_nll(h, ref, p.d2, p.y, p.noise) + 1e-3).all()


def test_lbfgs_each_fits_each_gp_as_if_alone():
    """The reference fit of a GP does not depend on the GPs beside it (its own line search and stop)."""
    p = Ragged(COUNTS, noise=1e-3, seed=9)
    kernel = KernelConfig(noise=1e-3, optimizer="lbfgs", grid=0)
    h = hypers_at(kernel, torch.full((len(COUNTS),), 5.0, dtype=F64), torch.full((len(COUNTS),), 1.0, dtype=F64))
    together = exact.lbfgs_each(h.raw, p.d2, p.y, p.noise, h, 100)
    for g in range(len(COUNTS)):
        alone = exact.lbfgs_each(h.raw[g:g + 1], p.d2[g:g + 1], p.y[g:g + 1], p.noise[g:g + 1], h, 100)
        torch.testing.assert_close(together[g:g + 1], alone)


def test_lbfgs_each_survives_gps_that_do_not_factorise_or_run_off():
    """A non-PSD GP keeps its start; a trial step to an infinite output scale is refused, not raised."""
    p = Ragged((4, 6, 5), seed=7)
    kernel = KernelConfig(noise=p.noise_value, optimizer="lbfgs", grid=0)  # output scale unbounded above
    h = Hypers(3, kernel, torch.device("cpu"), F64)
    noise = p.noise.clone()
    noise[1, 0] = -10.0
    out = exact.lbfgs_each(h.raw, p.d2, p.y, noise, h, 50)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[1], h.raw[1])
    value, grad = exact._nll_and_grad(np.array([0.0, 800.0]), p.d2[0].numpy(), p.y[0].numpy(), p.noise[0].numpy())
    assert value == np.inf and (grad == 0).all()


def test_in_place_kernel_and_solves_equal_the_plain_ones_to_the_bit():
    """kernel_matrix and chol_solve (the env's hot path, built in place / as two triangular solves)
    give decoupled(rbf) + noise and torch.cholesky_solve's values exactly, padding included."""
    p = Ragged(COUNTS, noise=1e-5, seed=3)
    ls, os_ = torch.linspace(0.8, 9.0, len(COUNTS), dtype=F64), torch.linspace(0.3, 300.0, len(COUNTS), dtype=F64)
    real = exact.real_slots(p.noise)
    plain = exact.decoupled(exact.rbf(p.d2, ls, os_), real) + torch.diag_embed(p.noise)
    assert torch.equal(exact.kernel_matrix(p.d2, ls, os_, real, p.noise), plain)
    assert torch.equal(exact.kernel_matrix(p.d2, ls, os_, real), exact.decoupled(exact.rbf(p.d2, ls, os_), real))
    chol, ok = exact.safe_cholesky(plain, os_)
    assert ok.all()
    assert torch.equal(exact.chol_solve(p.y, chol), torch.cholesky_solve(p.y[..., None], chol)[..., 0])


def reference_grid_start(raw, d2, y, noise, n_obs, h):
    """grid_start as written before its matrices were built in place (repeat, out-of-place passes)."""
    g = d2.shape[0]
    lo, hi = h.kernel.lengthscale_bounds
    ls0, os0 = h.constrained(raw)
    grid = torch.logspace(torch.log10(torch.tensor(lo * 1.01)), torch.log10(torch.tensor(hi * 0.99)),
                          h.kernel.grid, dtype=raw.dtype, device=raw.device)
    cand = torch.cat((ls0[:, None], grid.expand(g, -1)), 1)
    c = cand.shape[1]
    rep = lambda t: t.repeat_interleave(c, 0)  # noqa: E731
    real = rep(exact.real_slots(noise))
    r = exact.decoupled(torch.exp(rep(d2) * (-0.5 / cand.reshape(-1, 1, 1) ** 2)), real)
    r = r + torch.diag_embed(rep(noise) / rep(os0)[:, None])
    chol, ok = exact.safe_cholesky(r, torch.ones(g * c, dtype=raw.dtype))
    alpha = torch.cholesky_solve(rep(y)[..., None], chol)[..., 0]
    nobs = rep(n_obs).clamp_min(1).to(raw.dtype)
    scale = ((rep(y) * alpha).sum(-1) / nobs).clamp(h.kernel.outputscale_min * 1.01, torch.inf)
    unit = r - torch.diag_embed(rep(noise) / rep(os0)[:, None])
    k = scale[:, None, None] * unit + torch.diag_embed(rep(noise))
    chol_k, ok_k = exact.safe_cholesky(k, scale)
    alpha_k = torch.cholesky_solve(rep(y)[..., None], chol_k)[..., 0]
    logdet = torch.where(real, chol_k.diagonal(dim1=-2, dim2=-1).log(), 0.0).sum(-1)
    exact_nll = torch.where(ok_k, 0.5 * (rep(y) * alpha_k).sum(-1) + logdet, torch.inf)
    nll = torch.where(ok, exact_nll, torch.inf).reshape(g, c)
    best = nll.argmin(1)
    best = torch.where(nll[:, 0] - nll.min(1).values > exact.TIE_NLL, best, 0)
    ls = torch.gather(cand, 1, best[:, None])[:, 0]
    os_ = torch.gather(scale.reshape(g, c), 1, best[:, None])[:, 0]
    new = torch.stack((h.ls_c.inverse_transform(ls), h.os_c.inverse_transform(os_)), -1)
    keep = torch.isfinite(new).all(-1, keepdim=True) & (n_obs > 0)[:, None]
    return torch.where(keep, new, raw)


def test_the_lengthscale_grid_built_in_place_picks_the_same_values_to_the_bit():
    """grid_start's in-place, broadcast matrices give the plain construction's choice exactly."""
    p = Ragged(COUNTS, noise=1e-5, seed=6)
    kernel = KernelConfig(noise=1e-5, optimizer="scoring")
    h = hypers_at(kernel, torch.linspace(1.0, 9.0, len(COUNTS), dtype=F64), torch.linspace(0.5, 40.0, len(COUNTS), dtype=F64))
    out = exact.grid_start(h.raw.clone(), p.d2, p.y, p.noise, p.n_obs, h)
    assert torch.equal(out, reference_grid_start(h.raw.clone(), p.d2, p.y, p.noise, p.n_obs, h))
    assert not torch.equal(out, h.raw)  # the grid moved some GP
