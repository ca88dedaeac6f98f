"""Ground-truth generators: shapes, ranges, land, seeding and device independence."""

from __future__ import annotations

import pytest
import torch

from lgpmarl.build import mission_grid
from lgpmarl.defaults import BENCHMARKS, SCENARIOS
from lgpmarl.fields import make_fields
from lgpmarl.fields.paper import shore_correction

pytestmark = pytest.mark.usefixtures("one_thread")
B = 6


@pytest.fixture(scope="module", params=BENCHMARKS)
def benchmark(request) -> str:
    return request.param


@pytest.fixture(scope="module", params=SCENARIOS)
def scenario(request) -> str:
    return request.param


def peaks_at_one(benchmark: str, scenario: str) -> bool:
    """Every generator but the paper's algae normalises its fields to a peak of 1."""
    return (benchmark, scenario) != ("algae", "paper")


def test_shape_range_and_land(lake, benchmark, scenario):
    """(B, H, W) fields in [0, 1], peak 1 on every normalised field, exactly 0 on land."""
    f = make_fields(benchmark, lake, B, seed=3, scenario=scenario)
    assert f.shape == (B, *lake.shape)
    assert f.dtype == torch.float32
    assert torch.isfinite(f).all()
    assert f.min() >= 0 and f.max() <= 1
    if peaks_at_one(benchmark, scenario):
        torch.testing.assert_close(f.amax((-2, -1)), torch.ones(B), atol=1e-6, rtol=0)
    else:
        assert torch.all(f.amax((-2, -1)) > 0.5)
    assert torch.all(f[:, ~lake.nav] == 0)
    # Not trivial: every field has a real spread over the water.
    water = f[:, lake.nav]
    assert torch.all(water.std(1) > 0.02)


def test_wqp_min_max_normalised(lake, scenario):
    """The Shekel fields are min-max normalised over the water: their water minimum is 0."""
    f = make_fields("wqp", lake, B, seed=4, scenario=scenario)
    torch.testing.assert_close(f[:, lake.nav].amin(1), torch.zeros(B), atol=1e-6, rtol=0)


def test_same_seed_same_fields(lake, benchmark, scenario):
    a = make_fields(benchmark, lake, B, seed=11, scenario=scenario)
    b = make_fields(benchmark, lake, B, seed=11, scenario=scenario)
    assert torch.equal(a, b)


def test_different_seeds_differ(lake, benchmark, scenario):
    """Different seeds, and different missions of one batch, give different fields."""
    a = make_fields(benchmark, lake, B, seed=11, scenario=scenario)
    b = make_fields(benchmark, lake, B, seed=12, scenario=scenario)
    assert (a - b).abs().amax((-2, -1)).min() > 0.05
    assert (a[0] - a[1]).abs().max() > 0.05


def test_generator_is_advanced(lake, benchmark, scenario):
    """A torch.Generator seed is consumed: two calls give different fields."""
    g = torch.Generator().manual_seed(5)
    a = make_fields(benchmark, lake, 2, g, scenario)
    b = make_fields(benchmark, lake, 2, g, scenario)
    assert (a - b).abs().max() > 0.05
    # The int seed equals a fresh generator with that seed.
    assert torch.equal(a, make_fields(benchmark, lake, 2, 5, scenario))


def test_other_map(benchmark, scenario):
    """The generators work on the fine map too."""
    big = mission_grid({"map": "150x121"})
    f = make_fields(benchmark, big, 2, seed=0, scenario=scenario)
    assert f.shape == (2, 150, 121)
    assert torch.all(f[:, ~big.nav] == 0)
    if peaks_at_one(benchmark, scenario):
        torch.testing.assert_close(f.amax((-2, -1)), torch.ones(2), atol=1e-6, rtol=0)
    assert torch.all(f.amax((-2, -1)) > 0)


def test_paper_blooms_in_the_middle_band(lake):
    """The paper's two blooms are seeded with row in [H/4, 3H/4) and col in [W/2, 2W/3): every
    field's centre of mass lies in that band, up to the spread of the particles and one drift step."""
    f = make_fields("algae", lake, 200, seed=0, scenario="paper")
    h, w = lake.shape
    mass = f.sum((-2, -1))
    row = (f * torch.arange(h).float()[:, None]).sum((-2, -1)) / mass
    col = (f * torch.arange(w).float()).sum((-2, -1)) / mass
    assert row.min() > h / 4 - 3 and row.max() < 3 * h / 4 + 1
    assert col.min() > w / 2 - 3 and col.max() < 2 * w / 3 + 1
    # Not renormalised: the occupancy map smoothed, so a thin bloom stays below 1.
    assert f.max() <= 1 and (f.amax((-2, -1)) < 0.99).any()
    # The open scenario spreads its blooms over the whole lake.
    open_ = make_fields("algae", lake, 200, seed=0, scenario="open")
    open_row = (open_ * torch.arange(h).float()[:, None]).sum((-2, -1)) / open_.sum((-2, -1))
    assert open_row.max() > 3 * h / 4 + 3


def test_paper_wqp_peaks_never_in_the_south(lake):
    """The paper's peak scaling puts every maximum at a row below the map's width (38 of 58 rows)."""
    f = make_fields("wqp", lake, 300, seed=0, scenario="paper")
    h, w = lake.shape
    top = f.flatten(1).argmax(1) // w
    assert top.max() <= w and top.min() >= 2
    best_open = make_fields("wqp", lake, 300, seed=0, scenario="open").flatten(1).argmax(1) // w
    assert best_open.max() > w + 5


def test_shore_correction_pairs_each_axis_with_the_others_difference():
    """2 (g[i, j] - g[i, j-1]) for rows and 2 (g[i, j] - g[i-1, j]) for cols, land beyond the map."""
    g = torch.tensor([[0, 1, 1], [1, 1, 0]], dtype=torch.bool)
    row, col = shore_correction(g)
    assert torch.equal(row, torch.tensor([[0.0, 2.0, 0.0], [2.0, 0.0, -2.0]]))
    assert torch.equal(col, torch.tensor([[0.0, 2.0, 2.0], [2.0, 0.0, -2.0]]))


def test_bad_arguments(lake):
    with pytest.raises(ValueError, match="unknown benchmark 'oil'"):
        make_fields("oil", lake, 2, 0)
    with pytest.raises(ValueError, match="batch must be >= 1"):
        make_fields("wqp", lake, 0, 0)
    with pytest.raises(ValueError, match="batch must be >= 1"):
        make_fields("algae", lake, -3, 0)
    with pytest.raises(ValueError, match="unknown scenario 'calm'"):
        make_fields("algae", lake, 2, 0, "calm")


@pytest.mark.cuda
def test_cuda_matches_cpu(lake, benchmark, scenario):
    """On a CUDA lake the same int seed gives the CPU fields, on the lake's device."""
    cpu = make_fields(benchmark, lake, B, seed=7, scenario=scenario)
    gpu = make_fields(benchmark, lake.to("cuda"), B, seed=7, scenario=scenario)
    assert gpu.device.type == "cuda"
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-6, rtol=0)
    assert torch.all(gpu[:, ~lake.nav.cuda()] == 0)
