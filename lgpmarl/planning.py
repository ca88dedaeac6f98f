"""Plan a real fleet's next moves with a trained policy, from the log of what it has measured.

The log is a CSV with one row per measurement, ``step,vehicle,row,col,value`` (or ``lat,lon`` in
place of ``row,col`` on a georeferenced map). The planner rebuilds the local-GP model from the
log exactly as a mission would have built it (the same samples, in the same order, with the
policy's GP settings), renders the observations the policy was trained on, and applies the safe
consensus: the next cells it returns are the ones the simulator would execute in that state.

    state = load_planner("policies/algae_paper_n3_mu_s0.pt")
    log = read_log("samples.csv", state.lake)
    plan = plan_moves(state, log, steps=1)

``python -m lgpmarl.planning POLICY log.csv [--latlon]`` writes the log of a simulated mission (a
planner's test input), with ``--latlon`` in the policy's georeference.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from lgpmarl import checkpoint
from lgpmarl.gp import LocalGPs, to_map
from lgpmarl.keys import ACTION_KEY, BUDGET_KEY, POSITION_KEY, VALUE_KEY
from lgpmarl.lake import Lake
from lgpmarl.maps import Georeference, MapError
from lgpmarl.navigation import max_agents, move_targets, on_water, resolve_moves

#: Compass names of the 8 moves, in action order (rows grow southwards).
MOVE_NAMES = ("S", "SE", "E", "NE", "N", "NW", "W", "SW")


class LogError(ValueError):
    """A measurement log that cannot describe a fleet on this map; the message names the row."""


@dataclass
class PolicyState:
    """A shipped or trained policy ready to plan: its greedy fleet policy, map and model settings."""

    policy: object
    lake: Lake
    config: dict
    trail: int
    path: str
    budget_steps: int | None = None  # the mission's steps in all, for a policy that reads the budget left

    @property
    def map_name(self) -> str:
        return str(self.config.get("benchmark", {}).get("map", "58x38"))

    def new_model(self) -> LocalGPs:
        """An empty model of one mission with the GP settings the policy was trained with."""
        from lgpmarl.build import kernel_config

        gp = self.config.get("gp")
        return LocalGPs(self.lake, 1, kernel_config(gp, self.lake)) if gp else LocalGPs(self.lake, 1)


def load_planner(path: str | Path, device: torch.device | str = "cpu", lake_map: dict | None = None,
                 budget_steps: int | None = None) -> PolicyState:
    """The greedy fleet policy of a checkpoint (a file, a run dir's ``best.pt`` or a shipped policy's name) on its own
    map, or for a policy trained on many lakes on ``lake_map`` (``map``, ``map_cell_m``, ``water`` as train.py's
    ``benchmark`` keys, at ``benchmark.scale=auto``). A policy that reads the budget left needs ``budget_steps``,
    the mission's steps in all."""
    from lgpmarl.build import mission_grid
    from lgpmarl.checkpoint import POLICY_DIR
    from lgpmarl.config import RANDOM_MAP
    from lgpmarl.dqn import fleet_policy

    shipped = POLICY_DIR / f"{path}.pt"
    path = shipped if not Path(path).exists() and shipped.is_file() else path
    state = checkpoint.load(checkpoint.policy_file(path), map_location=device)
    cfg = state["config"]
    bench = dict(cfg.get("benchmark") or {"map": "58x38"})
    lake_map = {k: v for k, v in (lake_map or {}).items() if v is not None}
    if bench["map"] == RANDOM_MAP:
        if "map" not in lake_map:
            raise checkpoint.CheckpointError(f"{path} was trained on many lakes and flies on any: name the lake with "
                                             "benchmark.map=<file> (and benchmark.map_cell_m=<its cell size in metres>)")
        bench.update(lake_map, scale="auto", zones=None)
        cfg = {**cfg, "benchmark": bench}
    elif lake_map:
        raise checkpoint.CheckpointError(f"{path} flies on the map it was trained on ({bench['map']!r}): drop "
                                         f"benchmark.{', benchmark.'.join(lake_map)}")
    lake = mission_grid(bench, device)
    trail = int(cfg["observation"]["trail"])
    if cfg["observation"].get("budget") and budget_steps is None:
        raise checkpoint.CheckpointError(
            f"{path} reads the mission's remaining budget (observation.budget=true), which a fleet's log "
            "does not give: set budget_steps=<the mission's steps in all>, or plan with a policy trained without it")
    policy = fleet_policy(state, lake, torch.device(device), path, bench.get("map"))
    return PolicyState(policy, lake, cfg, trail, str(path), budget_steps if cfg["observation"].get("budget") else None)


# ------------------------------------------------------------------------------------------ the log
@dataclass
class FleetLog:
    """A fleet's measurements by step: T steps of N vehicles.

    Attributes:
        steps: (T,) the logged step numbers, increasing.
        vehicles: (N,) the vehicle ids, increasing.
        cells: (T, N, 2) long, each vehicle's cell at each step (carried over a step it did not report).
        values: (T, N) measurements (0 where none).
        reported: (T, N) bool, whether the vehicle reported at that step.
    """

    steps: np.ndarray
    vehicles: np.ndarray
    cells: torch.Tensor
    values: torch.Tensor
    reported: torch.Tensor

    def __len__(self) -> int:
        return len(self.steps)

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicles)

    @property
    def n_samples(self) -> int:
        return int(self.reported.sum())


def read_log(source: str | Path, lake: Lake, geo: Georeference | None = None, max_vehicles: int | None = None
             ) -> FleetLog:
    """Read and check a measurement log (see the module doc); errors name the offending row.

    Refused: a missing column, a non-numeric or non-finite entry, two rows for one vehicle and
    step, a vehicle off the map or on land, a shift that is not one of the lake's moves per step, a
    vehicle that does not report at the last step, more vehicles than ``max_vehicles``.
    """
    path = Path(source)
    if not path.is_file():
        raise LogError(f"no measurement log at {path}")
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        reader.fieldnames = header
        rows = list(reader)
    where = "lat,lon" if {"lat", "lon"} <= set(header) else "row,col"
    missing = [c for c in ("step", "vehicle", *where.split(","), "value") if c not in header]
    if missing:
        raise LogError(f"{path}: missing column(s) {', '.join(missing)}; expected step,vehicle,row,col,value "
                       f"(or lat,lon in place of row,col on a georeferenced map)")
    if where == "lat,lon" and geo is None:
        raise LogError(f"{path} gives lat,lon but the map has no georeference: set benchmark.origin=[lat,lon] "
                       f"of cell (0, 0) or benchmark.georef=<lat,lon grid file>")
    if not rows:
        raise LogError(f"{path}: the log has no measurement")
    table = np.zeros((len(rows), 5))
    for i, row in enumerate(rows):
        line = i + 2  # the header is line 1
        for j, key in enumerate(("step", "vehicle", *where.split(","), "value")):
            try:
                table[i, j] = float(row[key])
            except (TypeError, ValueError):
                raise LogError(f"{path} line {line}: {key} = {row[key]!r} is not a number") from None
            if not math.isfinite(table[i, j]):
                raise LogError(f"{path} line {line}: {key} = {row[key]!r} is not finite")
    for j, key in ((0, "step"), (1, "vehicle")):
        bad = np.nonzero((table[:, j] != np.rint(table[:, j])) | (table[:, j] < 0))[0]
        if bad.size:
            raise LogError(f"{path} line {bad[0] + 2}: {key} = {table[bad[0], j]:g} must be an integer >= 0")
    step, vehicle = table[:, 0].astype(np.int64), table[:, 1].astype(np.int64)
    if where == "lat,lon":
        cells = geo.to_cells(table[:, 2], table[:, 3])
    else:
        bad = np.nonzero((table[:, 2:4] != np.rint(table[:, 2:4])).any(1))[0]
        if bad.size:
            raise LogError(f"{path} line {bad[0] + 2}: row, col = {table[bad[0], 2]:g}, {table[bad[0], 3]:g} "
                           f"must be whole cells")
        cells = table[:, 2:4].astype(np.int64)
    return _fleet_log(path, step, vehicle, cells, table[:, 4], lake, max_vehicles)


def _cell(cell: np.ndarray) -> str:
    """``(19, 18)``: a cell or shift as plain integers."""
    return f"({int(cell[0])}, {int(cell[1])})"


def _fleet_log(path: Path, step: np.ndarray, vehicle: np.ndarray, cells: np.ndarray, values: np.ndarray,
               lake: Lake, max_vehicles: int | None) -> FleetLog:
    line = lambda i: f"{path} line {i + 2} (step {int(step[i])}, vehicle {int(vehicle[i])})"  # noqa: E731
    ids, v_of = np.unique(vehicle, return_inverse=True)
    limit = max_vehicles if max_vehicles is not None else max_agents(lake)
    if len(ids) > limit:
        raise LogError(f"{path}: {len(ids)} vehicles; the policy drives at most {limit} on this map "
                       f"(one per start cell of its deployment zones, as in training)")
    h, w = lake.shape
    nav = lake.nav.cpu().numpy()
    for i, (r, c) in enumerate(cells):
        if not (0 <= r < h and 0 <= c < w):
            raise LogError(f"{line(i)}: cell ({int(r)}, {int(c)}) is outside the {h}x{w} map")
        if not nav[r, c]:
            raise LogError(f"{line(i)}: cell ({int(r)}, {int(c)}) is on land")
    steps, t_of = np.unique(step, return_inverse=True)
    t, n = len(steps), len(ids)
    seen = np.full((t, n), -1)
    for i in range(len(step)):
        if seen[t_of[i], v_of[i]] >= 0:
            raise LogError(f"{line(i)}: a second row for this vehicle and step (first at line {seen[t_of[i], v_of[i]] + 2})")
        seen[t_of[i], v_of[i]] = i
    absent = np.nonzero(seen[-1] < 0)[0]
    if absent.size:
        raise LogError(f"{path}: vehicle {ids[absent[0]]} has no row at the last step {steps[-1]}: "
                       f"the planner needs every vehicle's current cell")
    grid = np.zeros((t, n, 2), dtype=np.int64)
    value = np.zeros((t, n))
    for v in range(n):
        rows = seen[:, v]
        known = np.nonzero(rows >= 0)[0]
        k = lake.step
        for a, b in zip(known[:-1], known[1:], strict=True):  # each step is one move of k cells along each axis, or none
            ia, ib = rows[a], rows[b]
            shift = cells[ib] - cells[ia]
            jump, gap = int(np.abs(shift).max()), int(steps[b] - steps[a])
            if jump > k * gap or (shift % k).any():
                where = f"from {_cell(cells[ia])} at step {steps[a]} to {_cell(cells[ib])}"
                raise LogError(f"{line(ib)}: moved {where}: a step is one move of {k} cells along each axis "
                               f"({lake.step * lake.cell_m:g} m) or none, so {gap} step(s) cannot shift it by "
                               f"{_cell(shift)}")
        # Before its first report a vehicle stands where it first reported; after, it stays until it reports again.
        last = rows[known[0]]
        for k in range(t):
            last = rows[k] if rows[k] >= 0 else last
            grid[k, v] = cells[last]
            value[k, v] = values[rows[k]] if rows[k] >= 0 else 0.0
    return FleetLog(steps, ids, torch.as_tensor(grid, device=lake.device),
                    torch.as_tensor(value, dtype=torch.float32, device=lake.device),
                    torch.as_tensor(seen >= 0, device=lake.device))


def mission_log(td, mission: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """The log of one simulated mission of a rollout ``td`` (B, T): cells (T+1, N, 2) and measurements (T+1, N)."""
    cells = torch.cat((td.get(POSITION_KEY)[mission], td.get(("next", *POSITION_KEY))[mission, -1:]))
    values = torch.cat((td.get(("agents", "measurement"))[mission], td.get(("next", "agents", "measurement"))[mission, -1:]))
    return cells, values[..., 0]


def write_log(path: str | Path, cells: torch.Tensor, values: torch.Tensor, steps: list[int] | None = None,
              geo: Georeference | None = None) -> Path:
    """Write a log of T steps of N vehicles (cells (T, N, 2), values (T, N)) in the planner's format.

    With ``geo`` the cells are written as the ``lat,lon`` of their centres (9 decimals, well under a
    millimetre, so ``read_log`` with the same georeference reads back the same cells).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = list(range(cells.shape[0])) if steps is None else steps
    cells = np.asarray(torch.as_tensor(cells).cpu())
    where = cells if geo is None else geo.to_latlon(cells)
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["step", "vehicle", *(("row", "col") if geo is None else ("lat", "lon")), "value"])
        for t, s in enumerate(steps):
            for v in range(cells.shape[1]):
                at = [int(c) for c in where[t, v]] if geo is None else [f"{float(x):.9f}" for x in where[t, v]]
                out.writerow([s, v, *at, f"{float(values[t, v]):.9g}"])
    return path


# ------------------------------------------------------------------------------------------ planning
class FleetModel:
    """The mission state a policy sees, rebuilt from a log one step at a time, as a mission builds it."""

    def __init__(self, policy: PolicyState, n_vehicles: int):
        self.lake, self.trail, self.budget_steps = policy.lake, policy.trail, policy.budget_steps
        self.model = policy.new_model()
        self.gap = torch.full((1, self.lake.n_water), float("inf"), device=self.lake.device)
        self.track = torch.zeros(1, n_vehicles, self.trail + 1, 2, dtype=torch.long, device=self.lake.device)
        self.steps = 0

    def observe(self, cells: torch.Tensor, values: torch.Tensor, reported: torch.Tensor) -> None:
        """One step of the log: cells (N, 2), values (N,), reported (N,)."""
        if self.steps == 0:  # a mission's track starts filled with the start cells
            self.track[:] = cells[None, :, None]
        else:
            self.track = torch.cat((cells[None, :, None], self.track[:, :, :-1]), 2)
        if reported.any():  # the distance to the samples taken
            self.gap = torch.minimum(self.gap, self.lake.distances_to(cells[reported]).amin(0, keepdim=True))
        self.model.observe(cells[None], values[None], reported[None])
        self.steps += 1

    def state(self, track: torch.Tensor | None = None, ahead: int = 0) -> TensorDict:
        """The policy's input: the model maps, the sample gap and the fleet (at ``track``, default its own), and
        with a mission budget the fraction of it left ``ahead`` planned moves from now."""
        track = self.track if track is None else track
        positions = track[:, :, 0]
        n = positions.shape[1]
        agents = TensorDict(position=positions.clone(), track=track.clone(),
                            action_mask=on_water(self.lake, move_targets(positions, self.lake.moves)), batch_size=(1, n))
        out = TensorDict(agents=agents, model_mu=self.model.mu.clone(), model_sigma=self.model.sigma.clone(),
                         sample_gap=self.gap.clone(), batch_size=(1,))
        if self.budget_steps is not None:  # the env's: 1 at the start; the log's first step is the start
            moved = max(self.steps - 1, 0) + ahead
            out.set(BUDGET_KEY, torch.tensor([[max(0.0, 1 - moved / self.budget_steps)]], device=self.lake.device))
        return out


@torch.no_grad()
def next_moves(policy: PolicyState, fleet: FleetModel, steps: int = 1) -> list[dict]:
    """``steps`` moves of the fleet with the model held fixed: per step the actions, Q-values and cells.

    Each step is the policy's greedy action values, censored by the safe consensus, executed as
    the simulator executes them (a move onto another vehicle's final cell is rejected).
    """
    track = fleet.track
    out = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for ahead in range(steps):
            td = policy.policy(fleet.state(track, ahead))
            action = td.get(ACTION_KEY)
            new, valid = resolve_moves(fleet.lake, track[:, :, 0], action)
            out.append({"action": action[0].cpu(), "q_values": td.get(VALUE_KEY)[0].cpu(), "cells": new[0].cpu(),
                        "executed": valid[0].cpu()})
            track = torch.cat((new[:, :, None], track[:, :, :-1]), 2)
    return out


def rebuild(policy: PolicyState, log: FleetLog, upto: int | None = None) -> FleetModel:
    """The mission state after the first ``upto`` logged steps (all by default)."""
    fleet = FleetModel(policy, log.n_vehicles)
    for t in range(len(log) if upto is None else upto):
        fleet.observe(log.cells[t], log.values[t], log.reported[t])
    return fleet


def plan_moves(policy: PolicyState, log: FleetLog, steps: int = 1, geo: Georeference | None = None) -> dict:
    """The plan (as written to plan.json) for the fleet after the whole log, and the fleet's model."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    fleet = rebuild(policy, log)
    moves = next_moves(policy, fleet, steps)
    now = fleet.track[0, :, 0].cpu()
    vehicles = []
    for v, vid in enumerate(log.vehicles.tolist()):
        entry = {
            "vehicle": vid,
            "cell": now[v].tolist(),
            "next": [m["cells"][v].tolist() for m in moves],
            "move": [MOVE_NAMES[int(m["action"][v])] for m in moves],
            "executed": [bool(m["executed"][v]) for m in moves],
            "q_values": {MOVE_NAMES[a]: round(float(q), 6) for a, q in enumerate(moves[0]["q_values"][v])},
        }
        if geo is not None:
            entry["latlon"] = geo.to_latlon(now[v].numpy()).round(7).tolist()
            entry["next_latlon"] = geo.to_latlon(np.array(entry["next"])).round(7).tolist()
        vehicles.append(entry)
    cell_m = policy.lake.cell_m
    return {
        "policy": policy.path, "map": policy.map_name, "step": int(log.steps[-1]), "samples": log.n_samples,
        "planned_steps": steps, "cell_m": cell_m, "moves": {name: policy.lake.moves[a].tolist() for a, name in enumerate(MOVE_NAMES)},
        "vehicles": vehicles, "_fleet": fleet, "_moves": moves,
    }


def replay(policy: PolicyState, log: FleetLog) -> list[dict]:
    """Walk the whole log: at each step, what the policy would have done beside what was done next.

    One row per step (but the last) and vehicle: the cell, the logged next cell, the planned one.
    The model is rebuilt incrementally, so a whole log costs one pass.
    """
    fleet = FleetModel(policy, log.n_vehicles)
    rows = []
    for t in range(len(log) - 1):
        fleet.observe(log.cells[t], log.values[t], log.reported[t])
        planned = next_moves(policy, fleet, 1)[0]
        for v, vid in enumerate(log.vehicles.tolist()):
            done, plan = log.cells[t + 1, v].tolist(), planned["cells"][v].tolist()
            rows.append({"step": int(log.steps[t]), "vehicle": vid, "row": int(log.cells[t, v, 0]),
                         "col": int(log.cells[t, v, 1]), "done_row": done[0], "done_col": done[1],
                         "planned_row": plan[0], "planned_col": plan[1],
                         "planned_move": MOVE_NAMES[int(planned["action"][v])], "agree": done == plan})
    return rows


def _json(obj) -> str:
    """Indented JSON with lists of numbers (cells, coordinates) kept on one line."""
    text = json.dumps(obj, indent=2)
    return re.sub(r"\[\s+([-\d.eE,\s]+?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def plan_geojson(plan: dict) -> dict | None:
    """The plan as a WGS84 GeoJSON FeatureCollection, or None when it has no georeference.

    Per vehicle a Point at its current cell and a LineString from there through each planned cell
    (coordinates lon, lat, as GeoJSON orders them); plain JSON, so no GIS library is needed.
    """
    from lgpmarl.plots import vehicle_label

    vehicles = plan["vehicles"]
    if not vehicles or "latlon" not in vehicles[0]:
        return None
    lonlat = lambda p: [round(float(p[1]), 7), round(float(p[0]), 7)]  # noqa: E731
    features = []
    for v in vehicles:
        common = {"vehicle": v["vehicle"], "name": vehicle_label(v["vehicle"]), "step": plan["step"]}
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": lonlat(v["latlon"])},
                         "properties": {**common, "kind": "position", "cell": v["cell"]}})
        path = [lonlat(v["latlon"]), *(lonlat(p) for p in v["next_latlon"])]
        features.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": path},
                         "properties": {**common, "kind": "plan", "cells": [v["cell"], *v["next"]], "moves": v["move"],
                                        "executed": v["executed"]}})
    return {"type": "FeatureCollection", "features": features}


def write_plan(plan: dict, policy: PolicyState, log: FleetLog, out: str | Path) -> Path:
    """Write plan.json, model.npz (fused mean and sigma maps, the water mask) and plan.png to ``out``, and
    plan.geojson (the fleet and its planned paths in WGS84) when the plan has a georeference."""
    from lgpmarl import plots

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fleet: FleetModel = plan["_fleet"]
    (out / "plan.json").write_text(_json({k: v for k, v in plan.items() if not k.startswith("_")}))
    geojson = plan_geojson(plan)
    if geojson is not None:
        (out / "plan.geojson").write_text(_json(geojson))
    mu, sigma = (to_map(policy.lake, x)[0].cpu() for x in (fleet.model.mu, fleet.model.sigma))
    np.savez_compressed(out / "model.npz", mu=mu.numpy(), sigma=sigma.numpy(), water=policy.lake.nav.cpu().numpy(),
                        vehicles=log.vehicles, cells=fleet.track[0, :, 0].cpu().numpy())
    planned = torch.stack([m["cells"] for m in plan["_moves"]])  # (K, N, 2)
    title = f"{Path(policy.path).stem}: {log.n_vehicles} vehicle(s), {log.n_samples} samples, step {plan['step']}"
    plots.plan_figure(mu, sigma, policy.lake.nav.cpu(), log.cells.cpu(), planned, log.vehicles.tolist(),
                      out / "plan.png", title)
    return out


def write_replay(rows: list[dict], out: str | Path) -> Path:
    """Write replay.csv (see ``replay``) to ``out``; returns its path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "replay.csv"
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["step"])
        writer.writeheader()
        writer.writerows(rows)
    return path


def plan_georeference(policy: PolicyState, given) -> Georeference | None:
    """The georeference of the policy's mission grid: plan.py's ``benchmark.georef`` / ``origin`` (with its
    ``cell_m``, which must be the grid's), else the policy's own."""
    from lgpmarl.build import georeference

    if given.cell_m is not None and abs(given.cell_m - policy.lake.cell_m) > 1e-6 * policy.lake.cell_m:
        raise LogError(f"benchmark.cell_m = {given.cell_m:g} m, but the policy's mission grid has cells of "
                       f"{policy.lake.cell_m:g} m: omit benchmark.cell_m, or fly a policy trained on that grid")
    bench = dict(policy.config.get("benchmark") or {"map": "58x38"})
    if given.georef or given.origin is not None:
        bench.update(georef=given.georef, origin=given.origin)
    try:
        return georeference(bench)
    except Exception as err:  # a georef file the policy names that is not on this machine
        if isinstance(err, MapError) and not given.georef and bench.get("georef"):
            raise LogError(f"the policy's georeference {bench['georef']!r} cannot be read ({err}): give "
                           "benchmark.georef=<file> or benchmark.origin=[lat,lon]") from None
        raise


def run(cfg) -> str:
    """``plan.py``: plan (or replay) from ``cfg`` (a ``config.PlanConfig``); returns a one-line summary."""
    import time

    from lgpmarl.runtime import resolve_device

    start = time.perf_counter()
    lake_map = {k: getattr(cfg.benchmark, k) for k in ("map", "map_cell_m", "water")}
    policy = load_planner(cfg.policy, resolve_device(cfg.device), lake_map, cfg.budget_steps)
    geo = plan_georeference(policy, cfg.benchmark)
    log = read_log(cfg.samples, policy.lake, geo)
    if cfg.replay:
        rows = replay(policy, log)
        path = write_replay(rows, cfg.out)
        agree = sum(r["agree"] for r in rows)
        return (f"replayed {len(log)} steps of {log.n_vehicles} vehicle(s): the policy agrees with {agree} of "
                f"{len(rows)} logged moves -> {path} ({time.perf_counter() - start:.2f} s)")
    plan = plan_moves(policy, log, cfg.steps, geo)
    out = write_plan(plan, policy, log, cfg.out)
    moves = ", ".join(f"vehicle {v['vehicle']} {v['move'][0]} to {tuple(v['next'][0])}" for v in plan["vehicles"])
    return f"step {plan['step']}: {moves} -> {out / 'plan.json'} ({time.perf_counter() - start:.2f} s)"


def simulated_log(policy_path: str | Path, out: str | Path, steps: int = 20, seed: int = 0, agents: int | None = None,
                  benchmark: str | None = None, latlon: bool = False) -> Path:
    """Fly ``steps`` steps of one simulated mission with a policy and write its log (a planner's test input).

    The mission is held-out mission ``seed`` of evaluation (``evaluate.py seed=0``'s first mission by default).
    ``latlon`` writes each cell's ``lat,lon`` through the policy's georeference (as plan.py reads it).
    """
    from lgpmarl import build
    from lgpmarl.config import GeoreferenceConfig
    from lgpmarl.dqn import policy_from_state
    from lgpmarl.evaluation import SEED_STRIDE, TEST_SEED, run_missions

    planner = load_planner(policy_path)
    geo = plan_georeference(planner, GeoreferenceConfig()) if latlon else None
    if latlon and geo is None:
        raise LogError(f"{planner.path}: the policy's map has no georeference (benchmark.origin, benchmark.georef or "
                       "a GIS map), so its cells have no lat,lon: write the log without --latlon")
    cfg = planner.config
    bench = {**cfg["benchmark"], "name": benchmark or cfg["benchmark"]["name"], "max_steps": steps}
    env = build.config_env({**cfg, "benchmark": bench, "agents": agents or cfg["agents"]}, planner.lake, num_envs=1,
                         seed=0, trail=planner.trail)
    policy, _ = policy_from_state(checkpoint.load(planner.path), env)
    cells, values = mission_log(run_missions(env, policy, TEST_SEED + SEED_STRIDE * seed).td)
    return write_log(out, cells, values, geo=geo)


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description="Write the measurement log of a simulated mission (plan.py's input).")
    p.add_argument("policy", help="a shipped policy's name or file, a checkpoint or a run dir")
    p.add_argument("out", type=Path, help="the log to write (CSV: step,vehicle,row,col,value; lat,lon with --latlon)")
    p.add_argument("--steps", type=int, default=20, help="steps flown (the log holds steps + 1 rows per vehicle)")
    p.add_argument("--seed", type=int, default=0, help="held-out evaluation seed of the mission")
    p.add_argument("--agents", type=int, default=None, help="fleet size (default: the policy's)")
    p.add_argument("--latlon", action="store_true",
                   help="write lat,lon (the policy's georeference) in place of row,col")
    a = p.parse_args()
    try:
        print(f"wrote {simulated_log(a.policy, a.out, a.steps, a.seed, a.agents, latlon=a.latlon)}")
    except (checkpoint.CheckpointError, LogError, MapError) as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()


__all__ = ["run", "simulated_log", "Georeference", "FleetLog", "FleetModel", "LogError", "PolicyState", "MOVE_NAMES", "load_planner",
           "read_log", "mission_log", "write_log", "rebuild", "next_moves", "plan_moves", "replay", "plan_geojson", "write_plan",
           "write_replay"]
