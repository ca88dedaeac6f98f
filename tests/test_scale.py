"""``benchmark.scale``: every distance of the method times one factor, so a pond is the paper's lake in lake units.

The check of each distance group: the paper's 58x38 mask written as a file of ``290 s`` m cells and
flown at scale ``s`` is the same mission in cells as the shipped map at scale 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, ConfigError, GPConfig, ObservationConfig, TrainConfig
from lgpmarl.lake import read_map

pytestmark = pytest.mark.usefixtures("one_thread")

S = 0.025  # a 1.7 km pond: the paper's 290 m cells become 7.25 m


@pytest.fixture(scope="module")
def shrunk(tmp_path_factory) -> dict:
    """The paper's mask as a file of 7.25 m cells, at scale S."""
    path = tmp_path_factory.mktemp("scale") / "paper_lake.csv"
    np.savetxt(path, read_map("58x38").astype(int), fmt="%d", delimiter=";")
    return {"map": str(path), "map_cell_m": 290.0 * S, "scale": S, "zones": [[17, 9], [22, 8], [28, 9]]}


@pytest.fixture(scope="module")
def lakes(shrunk):
    return build.mission_grid({"map": "58x38"}), build.mission_grid(shrunk)


def test_the_grid_the_budget_and_the_moves_scale(shrunk, lakes):
    paper, pond = lakes
    assert pond.cell_m == pytest.approx(290.0 * S) and pond.scale == S
    assert torch.equal(pond.nav, paper.nav) and pond.step == paper.step == 2
    assert build.mission_steps(shrunk) == build.mission_steps({"map": "58x38"}) == 50
    # Without the scale, the pond has no move of 580 m on water, and the refusal names the key.
    with pytest.raises(ValueError, match="benchmark.scale=auto"):
        build.mission_grid({**shrunk, "scale": 1.0, "zones": None})


def test_the_zones_scale(lakes):
    paper, pond = lakes
    assert torch.equal(pond.zones, paper.zones)  # 870 m x S: 3 x 3 cells
    from lgpmarl.lake import zone_side

    assert zone_side(BenchmarkConfig().zone_m, pond.cell_m) == 121  # the same key unscaled: 870 m of 7.25 m cells


def test_the_local_gps_scale(lakes):
    paper, pond = lakes
    a, b = build.kernel_config(GPConfig(), paper), build.kernel_config(GPConfig(), pond)
    assert (a.spacing, a.offset) == (b.spacing, b.offset) == (7, 3)
    assert b.lengthscale == pytest.approx(a.lengthscale)
    assert b.lengthscale_bounds == pytest.approx(a.lengthscale_bounds)
    from lgpmarl.gp.local import lake_kernel, lake_radius

    assert lake_radius(pond) == lake_radius(paper)
    assert lake_kernel(pond).spacing == lake_kernel(paper).spacing


def test_the_global_gp_the_fusion_and_the_peak_window_scale(lakes):
    from lgpmarl.gp import global_kernel
    from lgpmarl.metrics import peak_window

    paper, pond = lakes
    assert global_kernel(pond).lengthscale == pytest.approx(global_kernel(paper).lengthscale)
    assert global_kernel(pond).lengthscale_bounds == pytest.approx(global_kernel(paper).lengthscale_bounds)
    assert pond.ref_cells == pytest.approx(1.0) and peak_window(pond) == peak_window(paper) == 5


@pytest.mark.parametrize("benchmark", ["algae", "wqp"])
def test_the_rewards_area_and_the_fields_scale(shrunk, lakes, benchmark):
    """The same missions: the same fields (blooms on pixels of 290 m x S; Shekel's frame is the map's own),
    the same samples, the same rewards (to float precision)."""
    paper, pond = lakes
    cfg = {"agents": 3, "benchmark": {"name": benchmark}, "gp": {}, "observation": {"trail": 0}}
    envs = [build.config_env({**cfg, "benchmark": {**cfg["benchmark"], **bench}}, lake, num_envs=2, seed=3)
            for bench, lake in (({"map": "58x38"}, paper), (shrunk, pond))]
    assert envs[1].field_cell_m == pytest.approx(290.0 * S)
    assert envs[0]._cell_area == 1.0 and envs[1]._cell_area == pytest.approx(1.0)
    assert envs[0]._reach == envs[1]._reach
    tds = [env.reset() for env in envs]
    assert torch.allclose(envs[0].fields, envs[1].fields, atol=1e-6)
    action = torch.tensor([[0, 2, 4], [6, 1, 3]])
    outs = [env.step(td.set(("agents", "action"), action))["next"] for env, td in zip(envs, tds, strict=True)]
    assert torch.allclose(outs[0]["agents", "reward"], outs[1]["agents", "reward"], atol=1e-4)


def test_the_window_view_scales(shrunk, lakes):
    from lgpmarl.dqn import make_renderer

    paper, pond = lakes
    obs = ObservationConfig(view="window")
    a, b = make_renderer(paper, obs), make_renderer(pond, obs)
    assert a.shape == b.shape and b.raster.pixel_m == pytest.approx(290.0 * S)
    assert b.raster.shape == a.raster.shape and torch.equal(b.raster.water, a.raster.water)


def test_auto_is_one_on_the_papers_lake_and_changes_nothing():
    """Both shipped maps of the paper's lake: scale 1, the same grid, GPs and missions to the bit."""
    for name in ("58x38", "150x121"):
        assert build.scale({"map": name, "scale": "auto"}) == 1.0
        a, b = build.mission_grid({"map": name}), build.mission_grid({"map": name, "scale": "auto"})
        assert torch.equal(a.nav, b.nav) and torch.equal(a.zones, b.zones)
        assert (a.cell_m, a.step, a.scale) == (b.cell_m, b.step, b.scale) and b.scale == 1.0
        assert build.kernel_config(GPConfig(), a) == build.kernel_config(GPConfig(), b)
        cfg = {"agents": 3, "benchmark": {"map": name, "name": "algae"}, "gp": {}}
        auto = {**cfg, "benchmark": {**cfg["benchmark"], "scale": "auto"}}
        x, y = (build.config_env(c, lake, num_envs=2, seed=0) for c, lake in ((cfg, a), (auto, b)))
        assert torch.equal(x.reset()["model_sigma"], y.reset()["model_sigma"]) and torch.equal(x.fields, y.fields)


def test_auto_takes_the_square_root_of_the_water_areas_ratio(shrunk):
    # The paper's water at 7.25 m cells: 1/40 of the lake's side.
    assert build.scale({**shrunk, "scale": "auto"}) == S
    quarter = {**shrunk, "map_cell_m": 290.0 / 4, "scale": "auto"}
    assert build.scale(quarter) == 0.25 and build.grid_cell_m(quarter) == 72.5


def test_scale_errors_name_the_key():
    for bad in (0, -1, "big", 1e6, True):
        with pytest.raises(ConfigError, match="benchmark.scale"):
            BenchmarkConfig(scale=bad)
    assert TrainConfig(benchmark=BenchmarkConfig(scale="auto")).benchmark.scale == "auto"


def test_the_start_up_line_gives_the_distances(shrunk, lakes):
    line = build.units({"benchmark": shrunk, "gp": GPConfig(), "observation": ObservationConfig(view="window")},
                       lakes[1])
    assert line.startswith(f"scale {S:g} (benchmark.scale): cells 7.25 m, moves 14.5 m (2 cells)")
    for part in ("budget 0.725 km (50 steps)", "zones 21.75 m", "local GPs every 50.75 m", "window 145 m of 7.25 m"):
        assert part in line, (part, line)
    assert math.isclose(lakes[1].cells(580.0), 2.0)


def test_auto_from_the_grids_own_cells_prints_its_area(tmp_path):
    """A file whose cells are the mission grid's (cell_m given, no map_cell_m): the area comes from cell_m."""
    path = tmp_path / "lake.csv"
    np.savetxt(path, read_map("58x38").astype(int), fmt="%d", delimiter=",")
    bench = {"map": str(path), "cell_m": 290.0 / 2, "scale": "auto", "zones": [[17, 9], [22, 8], [28, 9]]}
    assert build.scale(bench) == 0.5
    line = build.units({"benchmark": bench}, build.mission_grid(bench))
    assert line.startswith("scale 0.5 (auto: 17.39 km^2 of water against the paper's lake's 69.55 km^2)")
