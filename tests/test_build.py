"""The method in metres: one builder from config to env, and the paper's pixels on the shipped 58x38 map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from runs import ROOT

from lgpmarl import build, checkpoint
from lgpmarl.config import BenchmarkConfig, ConfigError, GPConfig, TrainConfig
from lgpmarl.gp import GLOBAL_KERNEL, KernelConfig, global_kernel
from lgpmarl.gp.local import RADIUS, lake_kernel, lake_radius
from lgpmarl.metrics import peak_window

pytestmark = pytest.mark.usefixtures("one_thread")


def test_the_defaults_in_metres_are_the_papers_pixels_on_58x38():
    """29 km, 580 m moves, 870 m zones, 2.03 km centroid spacing, lengthscales 145 m-2.9 km: exactly today's cells."""
    bench = BenchmarkConfig()
    lake = build.mission_grid(bench)
    assert (lake.cell_m, lake.step, build.mission_steps(bench)) == (290.0, 2, 50)
    assert lake.moves.tolist() == [[2, 0], [2, 2], [0, 2], [-2, 2], [-2, 0], [-2, -2], [0, -2], [2, -2]]
    assert lake.zones.shape == (3, 9, 2) and lake.zones[:, 4].tolist() == [[17, 9], [22, 8], [28, 9]]
    kernel = build.kernel_config(GPConfig(), lake)
    assert kernel == KernelConfig() == lake_kernel(lake)  # every field equal, floats to the bit
    assert global_kernel(lake) == GLOBAL_KERNEL
    assert lake_radius(lake) == RADIUS and peak_window(lake) == 5 and lake.ref_cells == 1.0


def test_the_fine_map_is_the_same_lake_in_metres():
    bench = BenchmarkConfig(map="150x121")
    lake = build.mission_grid(bench)
    assert lake.cell_m == 102.4 and lake.step == 6  # 580 m / 102.4 m
    assert build.mission_steps(bench) == 47  # 29 km / (6 x 102.4 m)
    kernel = build.kernel_config(GPConfig(), lake)
    assert kernel.lengthscale == pytest.approx(2900 / 102.4) and kernel.spacing == 20 and kernel.offset == 8
    assert lake.zones.shape == (3, 81, 2)  # 870 m zones: 9 x 9 cells
    assert global_kernel(lake).lengthscale == pytest.approx(29_000 / 102.4)
    assert peak_window(lake) == 13
    # Water area in km^2 within 1 % of the 58x38 map's.
    assert lake.n_water * 0.1024**2 == pytest.approx(827 * 0.29**2, rel=0.01)


def test_a_map_of_ones_own_without_a_cell_size(tmp_path):
    """Its cells are the mission grid's: the paper's 290 m times the scale; scale=auto asks for its size."""
    grid = np.zeros((20, 30), dtype=int)
    grid[2:-2, 2:-2] = 1
    path = tmp_path / "pond.csv"
    np.savetxt(path, grid, fmt="%d", delimiter=",")
    assert build.mission_grid({"map": str(path)}).cell_m == 290.0
    assert build.mission_grid({"map": str(path), "scale": 0.5}).cell_m == 145.0
    with pytest.raises(ConfigError, match=r"^benchmark.scale=auto needs the size of map .* benchmark.map_cell_m") as err:
        build.mission_grid({"map": str(path), "scale": "auto"})
    assert "\n" not in str(err.value)
    lake = build.mission_grid({"map": str(path), "cell_m": 145.0})  # half the paper's pixel: moves of 4 cells
    assert lake.step == 4 and lake.zones.shape[1] == 49  # 870 m = 6 cells, made odd: 7 x 7
    assert build.mission_steps({"map": str(path), "cell_m": 145.0}) == 50


def test_range_errors_name_the_key():
    for key, value in (("water", 2), ("move_m", 0), ("budget_km", -1), ("map_cell_m", [1, 2, 3]), ("zone_m", 0)):
        with pytest.raises(ConfigError, match=f"benchmark.{key}"):
            BenchmarkConfig(**{key: value})
    with pytest.raises(ConfigError, match="gp.lengthscale_m"):
        GPConfig(lengthscale_m=5000.0)
    with pytest.raises(ConfigError, match="gp.optimizer"):
        GPConfig(optimizer="newton")
    with pytest.raises(ConfigError, match="gp.optimizer"):  # GPyTorch's backend fits with Adam only
        GPConfig(backend="gpytorch")
    with pytest.raises(ConfigError, match="'seed' = -5"):
        TrainConfig(seed=-5)


def test_checkpoints_from_before_metres_read_as_todays_defaults():
    """A 58x38 config in pixels (max_steps 50, lengthscales 10 / 0.5 / 10) migrates to today's defaults exactly,
    but for its fit: a config without gp.optimizer was fitted with Adam, and keeps it."""
    old = {"benchmark": {"name": "algae", "scenario": "paper", "map": "58x38", "zones": None, "max_steps": 50,
                         "cell_m": None, "origin": None},
           "gp": {"lengthscale": 10.0, "lengthscale_min": 0.5, "lengthscale_max": 10.0, "noise": 1e-5, "grid": 5,
                  "steps": 1, "lr": 0.25, "backend": "closed_form", "fusion": "paper"}}
    new = checkpoint.migrate(old)
    assert build.benchmark_config(new["benchmark"]) == BenchmarkConfig()
    assert GPConfig(**new["gp"]) == GPConfig(optimizer="adam")
    short = checkpoint.migrate({**old, "benchmark": {**old["benchmark"], "max_steps": 10}})
    assert build.mission_steps(short["benchmark"]) == 10
    # A map of its own without a cell size had the paper's pixels.
    own = checkpoint.migrate({**old, "benchmark": {**old["benchmark"], "map": "pond.csv"}})
    assert own["benchmark"]["cell_m"] == 290.0 and own["gp"]["lengthscale_m"] == 2900.0


def test_the_envs_of_every_entry_point_agree():
    """train.py's, evaluate.py's and a checkpoint's env come from one builder: the same settings."""
    cfg = TrainConfig(agents=2)
    lake = build.mission_grid(cfg.benchmark)
    a = build.config_env(cfg, lake, num_envs=2, seed=0)
    b = build.saved_env({"benchmark": {"map": "58x38", "name": "algae"}, "agents": 2,
                         "gp": {}, "observation": {"trail": 10}}, 2)
    assert a.model.kernel == b.model.kernel and a.max_steps == b.max_steps == 50
    assert math.isclose(a._cell_area, 1.0) and a.trail == b.trail == 10


def test_a_lake_smaller_than_the_local_gps_names_their_spacing():
    from lgpmarl.lake import make_lake

    grid = np.zeros((30, 30), dtype=int)
    grid[2:-2, 2:-2] = 1
    pond = make_lake(grid, cell_m=5.0, step=2)  # a 150 m pond: the paper's 2 km spacing puts no centroid on it
    with pytest.raises(ConfigError, match="gp.spacing_m"):
        build.kernel_config(GPConfig(), pond)
    assert build.kernel_config(GPConfig(spacing_m=35.0, offset_m=15.0), pond).spacing == 7


@pytest.mark.parametrize("scenario", ["paper", "open"])
def test_blooms_are_the_same_in_metres_at_two_resolutions(scenario):
    """Drawn on the paper's 290 m pixels and interpolated, the 150x121 map's blooms cover the same km^2."""
    from lgpmarl.fields import make_fields

    area = {}
    for name in ("58x38", "150x121"):
        lake = build.mission_grid({"map": name})
        f = make_fields("algae", lake, 64, 0, scenario)[:, lake.nav]
        area[name] = float((f > 0.05).float().sum(1).mean()) * (lake.cell_m / 1000) ** 2
        assert f.max() <= 1 and f.min() >= 0
    assert area["150x121"] == pytest.approx(area["58x38"], rel=0.15)


def test_a_small_lake_draws_its_blooms_on_a_smaller_pixel(tmp_path):
    from lgpmarl.fields import make_fields
    from lgpmarl.lake import make_lake
    from lgpmarl.maps import MapError

    grid = np.zeros((30, 30), dtype=int)
    grid[2:-2, 2:-2] = 1
    pond = make_lake(grid, cell_m=10.0, step=2)  # a 260 m pond: under one of the paper's 290 m pixels
    with pytest.raises(MapError, match="benchmark.field_cell_m"):
        make_fields("algae", pond, 2, 0)
    f = make_fields("algae", pond, 2, 0, pixel_m=20.0)
    assert f.shape == (2, 30, 30) and f.max() > 0


def test_shipped_policies_keep_the_fit_they_were_trained_with():
    """A checkpoint from before gp.optimizer flies with its Adam fit, not today's default."""
    state = checkpoint.load(ROOT / "policies" / "wqp_paper_n1_mu_s0.pt", map_location="cpu")
    lake = build.mission_grid(build.benchmark_config(state["config"]["benchmark"]))
    assert build.kernel_config(state["config"]["gp"], lake).optimizer == "adam"
    assert GPConfig().optimizer == "scoring"
