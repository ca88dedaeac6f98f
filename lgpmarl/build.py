"""One path from a config to an env: the mission grid, its units, the GP settings and the ``IPPEnv``.

Every entry point (train.py, evaluate.py, plan.py, the studies, the benchmarks) builds its lake and
env here, from a ``BenchmarkConfig`` (or the dict a checkpoint saved), so a map or unit setting
reaches all of them. Distances are metres in the config and cells from here on:

    lake = build.mission_grid(cfg.benchmark)          # reads, converts, resamples, tidies, zones
    env = build.config_env(cfg, lake, num_envs=16, seed=0)

``make_env`` is the same without Hydra: ``make_env("algae", agents=3, num_envs=16, map_name="58x38")``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from lgpmarl.config import BenchmarkConfig, ConfigError, GPConfig
from lgpmarl.env import IPPEnv
from lgpmarl.gp import KernelConfig
from lgpmarl.lake import SHIPPED_ZONES, Lake, cell_size, cells, make_lake, read_map, zone_side
from lgpmarl.maps import Georeference, MapError, describe, read_georef, resample, tidy

__all__ = ["benchmark_config", "grid_cell_m", "move_cells", "mission_steps", "mission_grid", "georeference",
           "kernel_config", "config_env", "make_env", "saved_env", "check_fleet"]


def benchmark_config(bench: BenchmarkConfig | dict) -> BenchmarkConfig:
    """A checked ``BenchmarkConfig`` from itself or its dict form (a checkpoint's; unknown keys ignored)."""
    if isinstance(bench, BenchmarkConfig):
        return bench
    names = {f.name for f in dataclasses.fields(BenchmarkConfig)}
    return BenchmarkConfig(**{k: v for k, v in dict(bench).items() if k in names})


def grid_cell_m(bench: BenchmarkConfig | dict) -> float:
    """The mission grid's cell size in metres; a map that is not shipped needs ``benchmark.cell_m``."""
    bench = benchmark_config(bench)
    cell = cell_size(bench.map, bench.cell_m)
    if cell is None:
        raise ConfigError(f"config key 'benchmark.cell_m' is required for map {bench.map!r}: the size in metres of "
                          "a mission-grid cell (e.g. benchmark.cell_m=100)")
    return cell


def move_cells(bench: BenchmarkConfig | dict) -> int:
    """A move's length along an axis in cells (2 on the paper's map)."""
    bench = benchmark_config(bench)
    return cells(bench.move_m, grid_cell_m(bench))


def mission_steps(bench: BenchmarkConfig | dict) -> int:
    """Steps per mission: ``max_steps`` if set, else the budget over a move's length (50 on the paper's map)."""
    bench = benchmark_config(bench)
    if bench.max_steps is not None:
        return int(bench.max_steps)
    return max(1, round(bench.budget_km * 1000 / (move_cells(bench) * grid_cell_m(bench))))


def _source_cell(bench: BenchmarkConfig, georef) -> tuple[float, float]:
    """The file's cell size (along rows, along cols) in metres."""
    if bench.map_cell_m is not None:
        c = bench.map_cell_m
        return (float(c), float(c)) if isinstance(c, int | float) else (float(c[0]), float(c[1]))
    if georef is not None:
        return georef.row_m, georef.col_m
    cell = grid_cell_m(bench)
    return cell, cell


def mission_grid(bench: BenchmarkConfig | dict, device: torch.device | str = "cpu", verbose: bool = False) -> Lake:
    """The ``Lake`` of a benchmark config: the map read with its conventions, resampled to square cells of
    ``cell_m`` when the file's cells differ, tidied (the largest water body, every cell with a move onto
    water), with its deployment zones. ``verbose`` prints what changed and the zones chosen."""
    bench = benchmark_config(bench)
    grid = read_map(bench.map, bench.water)
    cell_m = grid_cell_m(bench)
    step = move_cells(bench)
    georef = read_georef(bench.georef) if bench.georef else None
    if georef is not None and georef.shape != grid.shape:
        raise MapError(f"{bench.georef}: a {georef.shape[0]}x{georef.shape[1]} grid of lat,lon pairs for the "
                       f"{grid.shape[0]}x{grid.shape[1]} map {bench.map!r}: they must have the same shape")
    src = _source_cell(bench, georef)
    before = describe(grid)
    resampled = not np.allclose(src, (cell_m, cell_m), rtol=1e-9)
    if resampled:
        grid = resample(grid, src, cell_m)
        if not grid.any():
            raise MapError(f"{bench.map}: no water is left on cells of {cell_m:g} m; use a smaller benchmark.cell_m")
    water = int(grid.sum())
    grid = tidy(grid, step)
    dropped = water - int(grid.sum())
    if not grid.any():
        raise MapError(f"{bench.map}: no water cell has a move of {step} cells ({bench.move_m:g} m) onto water")
    if verbose and (resampled or dropped):
        src_txt = f"{src[0]:g} m" if src[0] == src[1] else f"{src[0]:g} x {src[1]:g} m"
        print(f"map {bench.map}: {before} of {src_txt} -> mission grid {describe(grid)} of {cell_m:g} m; "
              f"{dropped} water cells dropped (cut off from the main water body, or with no move of {step} cells "
              "onto water)")
    side = zone_side(bench.zone_m, cell_m)
    zones = bench.zones
    if zones is None and not resampled and str(bench.map) in SHIPPED_ZONES:
        zones = SHIPPED_ZONES[str(bench.map)]
    lake = make_lake(grid, zones=zones, device=device, cell_m=cell_m, step=step, zone_cells=side)
    if verbose and zones is None:
        centres = ",".join(f"[{z[len(z) // 2][0]},{z[len(z) // 2][1]}]" for z in lake.zones.tolist())
        print(f"deployment zones chosen on water ({side}x{side} cells): benchmark.zones=[{centres}]")
    return lake


def georeference(bench: BenchmarkConfig | dict) -> Georeference | None:
    """The mission grid's georeference: from ``benchmark.georef`` or ``benchmark.origin`` (north-up), or None."""
    bench = benchmark_config(bench)
    if bench.georef:
        return read_georef(bench.georef).mission(grid_cell_m(bench))
    if bench.origin is not None:
        return Georeference(tuple(bench.origin), grid_cell_m(bench))
    return None


def kernel_config(gp: GPConfig | dict, lake: Lake) -> KernelConfig:
    """The local GPs' settings in ``lake``'s cells from a ``GPConfig`` in metres (or its saved dict form)."""
    from lgpmarl.gp.local import centroid_grid

    g = gp if isinstance(gp, GPConfig) else GPConfig(**gp)
    spacing, offset = cells(g.spacing_m, lake.cell_m), cells(g.offset_m, lake.cell_m, 0)
    h, w = lake.shape
    if len(centroid_grid(lake, spacing, offset)) == 0:
        raise ConfigError(f"config key 'gp.spacing_m' = {g.spacing_m:g} (offset {g.offset_m:g} m) puts no local-GP "
                          f"centroid on the water of this {h * lake.cell_m:g} x {w * lake.cell_m:g} m map: set "
                          "gp.spacing_m and gp.offset_m to a fraction of the lake (the paper: 2030 and 870 m)")
    return KernelConfig(lengthscale=lake.cells(g.lengthscale_m),
                        lengthscale_bounds=(lake.cells(g.lengthscale_min_m), lake.cells(g.lengthscale_max_m)),
                        noise=g.noise, grid=g.grid, optimizer=g.optimizer, steps=g.steps, lr=g.lr, backend=g.backend,
                        fusion=g.fusion,
                        spacing=spacing, offset=offset)


def check_fleet(agents: int, lake: Lake) -> None:
    """``agents`` must fit the map's deployment zones (one distinct start cell each in a zone)."""
    from lgpmarl.navigation import max_agents, zone_cells

    if agents > max_agents(lake):
        raise ConfigError(f"config key 'agents' = {agents!r} is invalid: expected at most {max_agents(lake)} on this "
                          f"map ({lake.zones.shape[0]} deployment zones of {zone_cells(lake)} cells)")


def config_env(cfg: Any, lake: Lake, *, num_envs: int, seed: int, model: str = "local",
             kernel: KernelConfig | None = None, trail: int | None = None, reward: str | None = None,
             device: torch.device | str | None = None) -> IPPEnv:
    """The ``IPPEnv`` of a train or eval config (or a checkpoint's saved config dict) on ``lake``.

    ``kernel`` replaces the config's local-GP settings (an evaluation flies every planner on the first
    checkpoint's); ``trail`` the observation trail (default: the config's, 0 without one).
    """
    get = (lambda key, default=None: cfg.get(key, default)) if isinstance(cfg, dict) else (
        lambda key, default=None: getattr(cfg, key, default))
    bench = benchmark_config(get("benchmark"))
    if model == "local" and kernel is None:
        gp = get("gp")
        kernel = kernel_config(gp, lake) if gp else kernel_config(GPConfig(), lake)
    if trail is None:
        obs = get("observation")
        trail = (obs["trail"] if isinstance(obs, dict) else obs.trail) if obs else 0
    if reward is None:
        rew = get("reward")
        reward = (rew["kind"] if isinstance(rew, dict) else rew.kind) if rew else "mu"
    check_fleet(int(get("agents")), lake)
    return IPPEnv(bench.name, scenario=bench.scenario, agents=int(get("agents")), num_envs=num_envs, reward=reward,
                  lake=lake, max_steps=mission_steps(bench), model=model,
                  kernel=kernel if model == "local" else None, trail=int(trail), field_cell_m=bench.field_cell_m,
                  device=lake.device if device is None else device, seed=seed)


def saved_env(saved: dict, num_envs: int, *, model: str = "local", lake: Lake | None = None,
              trail: int | None = None, seed: int = 0) -> IPPEnv:
    """The ``IPPEnv`` a checkpoint's saved config describes: its benchmark, scenario, fleet, map, GP and trail.

    ``model="global"`` gives the same missions on EG-PSO's global GP; ``lake`` reuses a map already
    built, ``trail`` overrides the saved observation trail (a table of several checkpoints renders the longest).
    """
    lake = lake if lake is not None else mission_grid(saved["benchmark"])
    return config_env(saved, lake, num_envs=num_envs, seed=seed, model=model, trail=trail)


def make_env(
    benchmark: str = "algae",
    agents: int = 3,
    num_envs: int = 16,
    reward: str = "mu",
    device: str | torch.device = "cpu",
    seed: int = 0,
    map_name: str = "58x38",
    cell_m: float | None = None,
    **kwargs,
) -> IPPEnv:
    """Build a batched ``IPPEnv`` without Hydra, e.g. ``make_env("algae", agents=3, num_envs=16)``.

    The map goes through the config's builder (``build.mission_grid``): a file needs ``cell_m``.
    ``kwargs`` go to ``IPPEnv`` (e.g. ``max_steps``, ``trail``, ``model``).
    """
    return IPPEnv(benchmark=benchmark, agents=agents, num_envs=num_envs, reward=reward,
                  lake=mission_grid({"map": map_name, "cell_m": cell_m}, device), device=device, seed=seed, **kwargs)
