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
import functools
import math
import os
from typing import Any

import numpy as np
import torch

from lgpmarl import gis, lakegen
from lgpmarl.config import BenchmarkConfig, ConfigError, GPConfig
from lgpmarl.defaults import REFERENCE_CELL_M, REFERENCE_WATER_M2, RHPSettings
from lgpmarl.env import IPPEnv
from lgpmarl.gp import KernelConfig
from lgpmarl.lake import (
    SHIPPED_CELL_M,
    SHIPPED_ZONES,
    Lake,
    cell_size,
    cells,
    make_lake,
    read_map,
    zone_side,
)
from lgpmarl.maps import Chart, Georeference, MapError, describe, read_georef, resample, tidy

__all__ = ["benchmark_config", "chart", "scale", "units", "grid_cell_m", "move_cells", "mission_steps", "mission_grid", "georeference",
           "kernel_config", "config_env", "make_env", "saved_env", "check_fleet"]


def benchmark_config(bench: BenchmarkConfig | dict) -> BenchmarkConfig:
    """A checked ``BenchmarkConfig`` from itself or its dict form (a checkpoint's; unknown keys ignored)."""
    if isinstance(bench, BenchmarkConfig):
        return bench
    names = {f.name for f in dataclasses.fields(BenchmarkConfig)}
    return BenchmarkConfig(**{k: v for k, v in dict(bench).items() if k in names})


#: Appended to every error of a lake too small or too large for the method's distances.
SCALE_HINT = "or set benchmark.scale=auto (every distance scaled to the lake's size)"


def chart(bench: BenchmarkConfig | dict) -> Chart:
    """The lake as its files give it: the mask on the file's cells, their size and its georeference.

    Read once per file state (cached): ``benchmark.scale=auto`` and the builder both need it.
    """
    bench = benchmark_config(bench)
    return _read_chart(str(bench.map), bench.water, bench.georef, _cell_pair(bench.map_cell_m),
                       _stamp(bench.map), _stamp(bench.georef))


def _stamp(path: str | None) -> float | None:
    """A file's modification time (None for a shipped map or no file): a rewritten file is read anew."""
    return os.stat(path).st_mtime_ns if path and os.path.isfile(path) else None


def _cell_pair(cell: Any) -> tuple[float, float] | None:
    if cell is None:
        return None
    return (float(cell), float(cell)) if isinstance(cell, int | float) else (float(cell[0]), float(cell[1]))


@functools.lru_cache(maxsize=16)
def _read_chart(source: str, water: int | None, georef: str | None, map_cell: tuple[float, float] | None,
                *_stamps) -> Chart:
    if source in SHIPPED_CELL_M:
        cell = SHIPPED_CELL_M[source]
        return Chart(read_map(source), (cell, cell), None, f"shipped map {source}")
    if source.startswith(lakegen.PREFIX):
        mask, name = lakegen.from_name(source)
        return Chart(mask, (REFERENCE_CELL_M, REFERENCE_CELL_M), None, name)
    if source.lower().endswith(gis.SUFFIXES):
        found = gis.read_chart(source, water=water)
    else:
        found = Chart(read_map(source, water), None, None, f"mask {source}")
    if georef:
        if found.georef is not None:
            raise MapError(f"{source} is georeferenced by its own file: drop benchmark.georef={georef}")
        grid = read_georef(georef, found.mask.shape)
        found = dataclasses.replace(found, georef=grid, cell=(grid.row_m, grid.col_m),
                                    source=f"{found.source}, georeferenced by {georef} ({grid.note})")
    if map_cell is not None:
        if found.georef is not None and not georef:
            raise MapError(f"{source} gives its own cell size: drop benchmark.map_cell_m")
        found = dataclasses.replace(found, cell=map_cell)
    return found


def water_m2(bench: BenchmarkConfig | dict) -> float | None:
    """The lake's water area in square metres from its files (None when they do not give its size)."""
    bench = benchmark_config(bench)
    found = chart(bench)
    if found.water_m2 is None and bench.cell_m is not None:  # the file's cells are the mission grid's
        return float(found.mask.sum()) * bench.cell_m**2
    return found.water_m2


def scale(bench: BenchmarkConfig | dict) -> float:
    """``benchmark.scale``; ``auto``: the square root of the lake's water area over the paper's lake's, to two
    significant digits (1 on both shipped maps of the paper's lake)."""
    bench = benchmark_config(bench)
    if bench.scale != "auto":
        return float(bench.scale)
    area = water_m2(bench)
    if area is None:
        raise ConfigError(f"benchmark.scale=auto needs the size of map {bench.map!r} in metres: set "
                          "benchmark.map_cell_m=<the file's cell size> or benchmark.georef=<its lat,lon grid>")
    return float(f"{math.sqrt(area / REFERENCE_WATER_M2):.2g}")


def grid_cell_m(bench: BenchmarkConfig | dict) -> float:
    """The mission grid's cell size in metres: ``benchmark.cell_m``, a shipped map's, else the paper's 290 m
    times the scale."""
    bench = benchmark_config(bench)
    cell = cell_size(bench.map, bench.cell_m)
    return cell if cell is not None else REFERENCE_CELL_M * scale(bench)


def move_cells(bench: BenchmarkConfig | dict) -> int:
    """A move's length along an axis in cells (2 on the paper's map)."""
    bench = benchmark_config(bench)
    return cells(bench.move_m * scale(bench), grid_cell_m(bench))


def mission_steps(bench: BenchmarkConfig | dict) -> int:
    """Steps per mission: ``max_steps`` if set, else the budget over a move's length (50 on the paper's map)."""
    bench = benchmark_config(bench)
    if bench.max_steps is not None:
        return int(bench.max_steps)
    return max(1, round(bench.budget_km * scale(bench) * 1000 / (move_cells(bench) * grid_cell_m(bench))))


def mission_grid(bench: BenchmarkConfig | dict, device: torch.device | str = "cpu", verbose: bool = False) -> Lake:
    """The ``Lake`` of a benchmark config: the map read with its conventions, resampled to square cells of
    ``cell_m`` when the file's cells differ, tidied (the largest water body, every cell with a move onto
    water), with its deployment zones and scale. ``verbose`` prints what changed and the zones chosen."""
    bench = benchmark_config(bench)
    source = chart(bench)
    grid, factor, cell_m, step = source.mask, scale(bench), grid_cell_m(bench), move_cells(bench)
    src = source.cell or (cell_m, cell_m)
    before = describe(grid)
    resampled = not np.allclose(src, (cell_m, cell_m), rtol=1e-9)
    if resampled:
        grid = resample(grid, src, cell_m)
        if not grid.any():
            raise MapError(f"{bench.map}: no water is left on cells of {cell_m:g} m; use a smaller benchmark.cell_m, "
                           + SCALE_HINT)
    water = int(grid.sum())
    grid = tidy(grid, step)
    dropped = water - int(grid.sum())
    if not grid.any():
        raise MapError(f"{bench.map}: no water cell has a move of {step} cells ({bench.move_m * factor:g} m) onto "
                       f"water: the lake is small for the method's distances; {SCALE_HINT}")
    if verbose and (resampled or dropped or str(bench.map) not in SHIPPED_CELL_M):
        src_txt = f"{src[0]:g} m" if src[0] == src[1] else f"{src[0]:g} x {src[1]:g} m"
        print(f"map {bench.map} ({source.source}): {before} of {src_txt} -> mission grid {describe(grid)} of "
              f"{cell_m:g} m; {dropped} water cells dropped (cut off from the main water body, or with no move of "
              f"{step} cells onto water)")
    if verbose and bench.scenario == "paper" and str(bench.map) not in SHIPPED_CELL_M:
        print("benchmark.scenario=paper places the paper lake's blooms and peaks by this map's frame, wherever its "
              "water is; benchmark.scenario=open draws them anywhere on the water (the scenario for a lake of your own)")
    side = zone_side(bench.zone_m * factor, cell_m)
    zones = bench.zones
    if zones is None and not resampled and str(bench.map) in SHIPPED_ZONES:
        zones = SHIPPED_ZONES[str(bench.map)]
    try:
        lake = make_lake(grid, zones=zones, device=device, cell_m=cell_m, step=step, zone_cells=side, scale=factor)
    except MapError as err:
        raise MapError(f"{err}; {SCALE_HINT}" if zones is None else str(err)) from None
    if verbose and zones is None:
        centres = ",".join(f"[{z[len(z) // 2][0]},{z[len(z) // 2][1]}]" for z in lake.zones.tolist())
        print(f"deployment zones chosen on water ({side}x{side} cells): benchmark.zones=[{centres}]")
    return lake


def georeference(bench: BenchmarkConfig | dict) -> Georeference | None:
    """The mission grid's georeference: from the map's files (``benchmark.georef``, a GIS file) or
    ``benchmark.origin`` (north-up), or None."""
    bench = benchmark_config(bench)
    found = chart(bench).georef if (bench.georef or str(bench.map).lower().endswith(gis.SUFFIXES)) else None
    if bench.origin is not None:
        if found is not None:
            raise MapError(f"{bench.map} is georeferenced by its own file: drop benchmark.origin")
        return Georeference(tuple(bench.origin), grid_cell_m(bench))
    return None if found is None else found.mission(grid_cell_m(bench))


def units(cfg: Any, lake: Lake) -> str:
    """The distances a config gives on ``lake``, in metres and cells: printed at start-up."""
    get = (lambda key: cfg.get(key)) if isinstance(cfg, dict) else (lambda key: getattr(cfg, key, None))
    bench = benchmark_config(get("benchmark"))
    s, cell = lake.scale, lake.cell_m
    how = f"auto: {water_m2(bench) / 1e6:.4g} km^2 of water against the paper's lake's " \
          f"{REFERENCE_WATER_M2 / 1e6:.4g} km^2" if bench.scale == "auto" else "benchmark.scale"
    m = lambda metres: f"{metres * s:.4g} m"  # noqa: E731
    parts = [f"scale {s:g} ({how}): cells {cell:.4g} m", f"moves {m(bench.move_m)} ({lake.step} cells)",
             f"budget {bench.budget_km * s:.4g} km ({mission_steps(bench)} steps)" if bench.max_steps is None else
             f"budget {bench.max_steps} steps (benchmark.max_steps)", f"zones {m(bench.zone_m)}",
             f"algae pixels {m(bench.field_cell_m)}"]
    gp = get("gp")
    if gp:
        g = gp if isinstance(gp, GPConfig) else GPConfig(**gp)
        parts.append(f"local GPs every {m(g.spacing_m)} from {m(g.offset_m)}, lengthscale {m(g.lengthscale_m)} "
                     f"in [{m(g.lengthscale_min_m)}, {m(g.lengthscale_max_m)}]")
    obs = get("observation")
    view = (obs.get("view") if isinstance(obs, dict) else getattr(obs, "view", None)) if obs else None
    if view == "window":
        w, p = (obs[k] if isinstance(obs, dict) else getattr(obs, k) for k in ("window_m", "pixel_m"))
        parts.append(f"window {m(w)} of {m(p)} pixels")
    return ", ".join(parts)


def kernel_config(gp: GPConfig | dict, lake: Lake) -> KernelConfig:
    """The local GPs' settings in ``lake``'s cells from a ``GPConfig`` in metres (or its saved dict form)."""
    from lgpmarl.gp.local import centroid_grid

    g = gp if isinstance(gp, GPConfig) else GPConfig(**gp)
    spacing, offset = lake.whole_cells(g.spacing_m), lake.whole_cells(g.offset_m, 0)
    h, w = lake.shape
    if len(centroid_grid(lake, spacing, offset)) == 0:
        raise ConfigError(f"config key 'gp.spacing_m' = {g.spacing_m:g} (offset {g.offset_m:g} m, at scale "
                          f"{lake.scale:g}) puts no local-GP centroid on the water of this {h * lake.cell_m:g} x "
                          f"{w * lake.cell_m:g} m map: set gp.spacing_m and gp.offset_m to a fraction of the lake "
                          f"(the paper: 2030 and 870 m), {SCALE_HINT}")
    return KernelConfig(lengthscale=lake.cells(g.lengthscale_m),
                        lengthscale_bounds=(lake.cells(g.lengthscale_min_m), lake.cells(g.lengthscale_max_m)),
                        noise=g.noise, grid=g.grid, optimizer=g.optimizer, steps=g.steps, lr=g.lr, backend=g.backend,
                        fusion=g.fusion, lattice=g.lattice,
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
    rew = get("reward") or {}
    rew = rew if isinstance(rew, dict) else dataclasses.asdict(rew)
    if reward is None:
        reward = rew.get("kind", "mu")
    interest = (rew.get("beta", RHPSettings.beta), rew.get("threshold", RHPSettings.threshold))
    check_fleet(int(get("agents")), lake)
    return IPPEnv(bench.name, scenario=bench.scenario, agents=int(get("agents")), num_envs=num_envs, reward=reward,
                  lake=lake, max_steps=mission_steps(bench), model=model,
                  kernel=kernel if model == "local" else None, trail=int(trail),
                  field_cell_m=bench.field_cell_m * lake.scale, interest=interest,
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
