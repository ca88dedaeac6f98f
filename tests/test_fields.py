"""Ground-truth generators: shapes, ranges, land, seeding and device independence."""

from __future__ import annotations

import pytest
import torch

from lgpmarl.fields import BENCHMARKS, make_fields
from lgpmarl.lake import make_lake

pytestmark = pytest.mark.usefixtures("one_thread")
B = 6


@pytest.fixture(scope="module", params=BENCHMARKS)
def benchmark(request) -> str:
    return request.param


def test_shape_range_and_land(lake, benchmark):
    """(B, H, W) fields in [0, 1], peak 1 on every field, exactly 0 on land."""
    f = make_fields(benchmark, lake, B, seed=3)
    assert f.shape == (B, *lake.shape)
    assert f.dtype == torch.float32
    assert torch.isfinite(f).all()
    assert f.min() >= 0 and f.max() <= 1
    torch.testing.assert_close(f.amax((-2, -1)), torch.ones(B), atol=1e-6, rtol=0)
    assert torch.all(f[:, ~lake.nav] == 0)
    # Not trivial: every field has a real spread over the water.
    water = f[:, lake.nav]
    assert torch.all(water.std(1) > 0.02)


def test_wqp_min_max_normalised(lake):
    """The Shekel fields are min-max normalised over the water: their water minimum is 0."""
    f = make_fields("wqp", lake, B, seed=4)
    torch.testing.assert_close(f[:, lake.nav].amin(1), torch.zeros(B), atol=1e-6, rtol=0)


def test_same_seed_same_fields(lake, benchmark):
    a = make_fields(benchmark, lake, B, seed=11)
    b = make_fields(benchmark, lake, B, seed=11)
    assert torch.equal(a, b)


def test_different_seeds_differ(lake, benchmark):
    """Different seeds, and different missions of one batch, give different fields."""
    a = make_fields(benchmark, lake, B, seed=11)
    b = make_fields(benchmark, lake, B, seed=12)
    assert (a - b).abs().amax((-2, -1)).min() > 0.05
    assert (a[0] - a[1]).abs().max() > 0.05


def test_generator_is_advanced(lake, benchmark):
    """A torch.Generator seed is consumed: two calls give different fields."""
    g = torch.Generator().manual_seed(5)
    a = make_fields(benchmark, lake, 2, g)
    b = make_fields(benchmark, lake, 2, g)
    assert (a - b).abs().max() > 0.05
    # The int seed equals a fresh generator with that seed.
    assert torch.equal(a, make_fields(benchmark, lake, 2, 5))


def test_other_map(benchmark):
    """The generators work on the fine map too."""
    big = make_lake("150x121")
    f = make_fields(benchmark, big, 2, seed=0)
    assert f.shape == (2, 150, 121)
    assert torch.all(f[:, ~big.nav] == 0)
    torch.testing.assert_close(f.amax((-2, -1)), torch.ones(2), atol=1e-6, rtol=0)


def test_shekel_alias(lake):
    assert torch.equal(make_fields("shekel", lake, 2, 1), make_fields("wqp", lake, 2, 1))


def test_bad_arguments(lake):
    with pytest.raises(ValueError, match="unknown benchmark 'oil'"):
        make_fields("oil", lake, 2, 0)
    with pytest.raises(ValueError, match="batch must be >= 1"):
        make_fields("wqp", lake, 0, 0)
    with pytest.raises(ValueError, match="batch must be >= 1"):
        make_fields("algae", lake, -3, 0)


@pytest.mark.cuda
def test_cuda_matches_cpu(lake, benchmark):
    """On a CUDA lake the same int seed gives the CPU fields, on the lake's device."""
    cpu = make_fields(benchmark, lake, B, seed=7)
    gpu = make_fields(benchmark, lake.to("cuda"), B, seed=7)
    assert gpu.device.type == "cuda"
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-6, rtol=0)
    assert torch.all(gpu[:, ~lake.nav.cuda()] == 0)
