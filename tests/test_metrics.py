"""Mission metrics on hand-made fields: SoR / nSoR, peaks (with the argmax fallback), checkpoints."""

from __future__ import annotations

import pytest
import torch

from lgpmarl.gp import to_map
from lgpmarl.metrics import (
    METRIC_KEYS,
    budget_checkpoints,
    error_by_sigma,
    find_peaks,
    mission_metrics,
    nsor,
    peak_errors,
    sigma_bands,
    sor,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def bump(lake, centre, width: float = 3.0, height: float = 1.0) -> torch.Tensor:
    """(n_water,) Gaussian bump on the water cells."""
    d2 = (lake.water.float() - torch.tensor(centre).float()).square().sum(-1)
    return height * torch.exp(-d2 / (2 * width**2))


def cell(lake, rc) -> int:
    idx = lake.cell_index[rc].item()
    assert idx >= 0, f"{rc} is land"
    return idx


def test_single_peak_found_at_its_cell(lake) -> None:
    f = bump(lake, (30, 15))[None]
    peaks = find_peaks(lake, f)
    assert peaks.shape == f.shape and peaks.sum() == 1
    assert peaks[0, cell(lake, (30, 15))]


def test_two_peaks_and_their_errors(lake) -> None:
    a, b = (30, 15), (12, 15)
    f = (bump(lake, a) + bump(lake, b, height=0.6))[None]
    peaks = find_peaks(lake, f)
    assert peaks.sum() == 2 and peaks[0, cell(lake, a)] and peaks[0, cell(lake, b)]
    mu = f.clone()
    mu[0, cell(lake, a)] -= 0.3
    mu[0, cell(lake, b)] += 0.1
    mean, top = peak_errors(lake, f, mu)
    torch.testing.assert_close(mean, torch.tensor([0.2]))
    torch.testing.assert_close(top, torch.tensor([0.3]))


def test_perfect_model_scores_zero(lake) -> None:
    f = torch.stack((bump(lake, (30, 15)), bump(lake, (12, 15)) + 0.5 * bump(lake, (45, 25))))
    out = mission_metrics(lake, f, f.clone(), torch.full_like(f, 0.25))
    assert set(out) == set(METRIC_KEYS)
    for key in ("sor", "nsor", "peak_error_mean", "peak_error_max"):
        assert out[key].shape == (2,)
        torch.testing.assert_close(out[key], torch.zeros(2))
    torch.testing.assert_close(out["sigma_mean"], torch.full((2,), 0.25))


def test_constant_offset_model(lake) -> None:
    f = bump(lake, (30, 15))[None]
    c = 0.05
    out = mission_metrics(lake, f, f + c, torch.zeros_like(f))
    n = lake.n_water
    torch.testing.assert_close(out["sor"], torch.tensor([c * n]), rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(out["nsor"], torch.tensor([c * n / f.sum().item()]), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["peak_error_mean"], torch.tensor([c]))
    torch.testing.assert_close(out["peak_error_max"], torch.tensor([c]))
    torch.testing.assert_close(sor(f, f - c), torch.tensor([c * n]), rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(nsor(f, f + c), out["nsor"])


def test_flat_field_falls_back_to_argmax(lake) -> None:
    # A gentle slope (range 0.05 over the lake): no neighbourhood reaches a 0.1 range.
    rows = lake.water[:, 0].float()
    f = (0.5 + 0.05 * rows / rows.max())[None]
    peaks = find_peaks(lake, f)
    assert peaks.sum() == 1 and peaks[0, f[0].argmax()]
    mu = f.clone()
    mu[0, f[0].argmax()] += 0.2
    mean, top = peak_errors(lake, f, mu)
    torch.testing.assert_close(mean, torch.tensor([0.2]))
    torch.testing.assert_close(top, torch.tensor([0.2]))


def test_land_is_not_part_of_the_neighbourhood(lake) -> None:
    """A constant field over the water has no peak (land = 0 would make every shore cell one)."""
    f = torch.full((1, lake.n_water), 0.7)
    f[0, 100] = 0.7001  # a unique argmax for the fallback
    peaks = find_peaks(lake, f)
    assert peaks.sum() == 1 and peaks[0, 100]


def test_peak_window_is_five_by_five(lake) -> None:
    """A lower bump 2 px from a higher one lies in its 5x5 window and is no peak; 3 px away it is."""
    base = (30, 15)
    f_close = (bump(lake, base, 0.8) + bump(lake, (32, 15), 0.8, height=0.9))[None]
    assert find_peaks(lake, f_close).sum() == 1
    f_far = (bump(lake, base, 0.8) + bump(lake, (33, 15), 0.8, height=0.9))[None]
    assert find_peaks(lake, f_far).sum() == 2


def test_batched_equals_single(lake) -> None:
    fields = torch.stack((bump(lake, (30, 15)), bump(lake, (12, 15)), torch.full((lake.n_water,), 0.3)))
    mu = fields + 0.1 * torch.randn_like(fields)
    sigma = torch.rand_like(fields)
    batch = mission_metrics(lake, fields, mu, sigma)
    for b in range(3):
        one = mission_metrics(lake, fields[b : b + 1], mu[b : b + 1], sigma[b : b + 1])
        for key in METRIC_KEYS:
            torch.testing.assert_close(batch[key][b : b + 1], one[key])


def test_maps_over_steps_equal_each_step_alone(lake) -> None:
    # (B, T, n_water) maps against each mission's one field: the metrics of each map on its own
    fields = torch.stack((bump(lake, (30, 15)), bump(lake, (12, 15))))
    mu = fields[:, None] + 0.1 * torch.randn(2, 4, lake.n_water)
    sigma = torch.rand(2, 4, lake.n_water)
    steps = mission_metrics(lake, fields, mu, sigma)
    for t in range(4):
        one = mission_metrics(lake, fields, mu[:, t], sigma[:, t])
        for key in METRIC_KEYS:
            assert steps[key].shape == (2, 4)
            torch.testing.assert_close(steps[key][:, t], one[key])


def test_peaks_match_the_grid_definition(lake) -> None:
    """Brute force over the (H, W) grid for a random smooth field."""
    g = torch.Generator().manual_seed(0)
    f = sum(bump(lake, (torch.randint(5, 50, (1,), generator=g).item(), torch.randint(5, 30, (1,), generator=g).item()),
                 width=2.0, height=torch.rand(1, generator=g).item()) for _ in range(6))[None]
    peaks = find_peaks(lake, f)
    grid, nav = to_map(lake, f)[0], lake.nav
    h, w = nav.shape
    expected = torch.zeros_like(peaks)
    for i, (r, c) in enumerate(lake.water.tolist()):
        r0, r1, c0, c1 = max(0, r - 2), min(h, r + 3), max(0, c - 2), min(w, c + 3)
        vals = grid[r0:r1, c0:c1][nav[r0:r1, c0:c1]]
        expected[0, i] = grid[r, c] == vals.max() and vals.max() - vals.min() > 0.1
    if not expected.any():
        expected[0, f[0].argmax()] = True
    assert torch.equal(peaks, expected)


def test_budget_checkpoints() -> None:
    assert budget_checkpoints(50) == {"33%": round(0.33 * 50), "66%": round(0.66 * 50), "100%": 50}
    assert budget_checkpoints(100) == {"33%": 33, "66%": 66, "100%": 100}
    assert budget_checkpoints(1) == {"33%": 1, "66%": 1, "100%": 1}
    assert all(v >= 1 for v in budget_checkpoints(2).values())
    with pytest.raises(ValueError):
        budget_checkpoints(0)


def test_error_by_sigma_puts_each_cell_in_its_band_and_adds_up_to_the_pooled_nsor() -> None:
    truth = torch.tensor([[1.0, 1.0, 0.5, 0.0], [2.0, 0.0, 0.0, 0.5]])
    mu = torch.tensor([[1.5, 0.0, 0.5, 0.25], [2.0, 0.0, 0.0, 0.0]])
    sigma = torch.tensor([[0.01, 0.1, 0.3, 0.9], [0.05, 0.2, 0.5, 0.999]])  # edges belong to the band above
    bands = error_by_sigma(truth, mu, sigma)
    assert sigma_bands() == ["sigma < 0.05", "0.05-0.2", "0.2-0.5", "sigma >= 0.5"]
    assert bands["cells"].tolist() == [1, 2, 2, 3]
    assert bands["error"].tolist() == [0.5, 1.0, 0.0, 0.75]
    assert bands["over"].tolist() == [0.5, 0.0, 0.0, 0.25]
    assert bands["field"].tolist() == [1.0, 3.0, 0.5, 0.5]
    pooled = (mu - truth).abs().sum() / truth.sum()
    assert bands["error"].sum() / bands["field"].sum() == pytest.approx(pooled.item())
