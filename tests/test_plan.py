"""The mission planner: a log of a simulated mission gives the moves the simulator executed."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lgpmarl import checkpoint, config, maps, planning
from lgpmarl.build import kernel_config, mission_grid, mission_steps
from lgpmarl.config import ModelConfig, ObservationConfig
from lgpmarl.dqn import make_qnet, make_renderer, policy_from_state
from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import run_missions
from lgpmarl.lake import make_lake
from lgpmarl.navigation import MOVES
from lgpmarl.studies.policies import POLICY_DIR, read_index

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = POLICY_DIR / next(iter(read_index().values()))["file"]


def pond(tmp_path: Path) -> tuple[Path, list[list[int]]]:
    """A 30x40 comma-separated lake with an island, and two deployment zones on it."""
    grid = np.zeros((30, 40), dtype=int)
    grid[2:-2, 3:-3] = 1
    grid[12:16, 18:24] = 0
    path = tmp_path / "pond.csv"
    np.savetxt(path, grid, fmt="%d", delimiter=",")
    return path, [[6, 8], [22, 8]]


def pond_policy(tmp_path: Path) -> Path:
    """A policy for the pond: the shipped policy's settings with a freshly initialised network of the pond's size."""
    state = checkpoint.load(SHIPPED)
    cfg = copy.deepcopy(state["config"])
    path, zones = pond(tmp_path)
    cfg["benchmark"].update(map=str(path), zones=zones, cell_m=290.0)
    renderer = make_renderer(make_lake(path, zones), ObservationConfig(**cfg["observation"]))
    torch.manual_seed(3)
    net = make_qnet(renderer, ModelConfig(**cfg["model"]))
    return checkpoint.save(tmp_path / "pond.pt", {"config": cfg, "net": net.state_dict()})


def simulate(policy_file: Path, agents: int, seed: int = 11):
    """One greedy mission of the policy in the simulator: (rollout (T,), env)."""
    state = checkpoint.load(policy_file)
    bench = state["config"]["benchmark"]
    lake = mission_grid(bench)
    env = IPPEnv(bench["name"], agents=agents, num_envs=1, lake=lake, max_steps=mission_steps(bench),
                 kernel=kernel_config(state["config"]["gp"], lake), trail=state["config"]["observation"]["trail"])
    policy, _ = policy_from_state(state, env)
    return run_missions(env, policy, seed).td[0], env


@pytest.mark.parametrize("where", ["shipped", "pond"])
def test_plan_from_a_simulated_log_matches_the_simulator(tmp_path, where):
    """At several steps of a mission, the planner's model and next cells equal the simulator's."""
    policy_file = SHIPPED if where == "shipped" else pond_policy(tmp_path)
    agents = 3 if where == "shipped" else 2
    td, env = simulate(policy_file, agents)
    cells, values = planning.mission_log(td[None])
    planner = planning.load_planner(policy_file)
    executed = td.get(("next", "agents", "position"))
    for t in (1, 9, env.max_steps // 2, env.max_steps):  # t logged steps: the state before step t
        log_file = planning.write_log(tmp_path / f"log{t}.csv", cells[:t], values[:t])
        log = planning.read_log(log_file, planner.lake)
        fleet = planning.rebuild(planner, log)
        assert torch.equal(fleet.model.mu, td.get("model_mu")[t - 1][None])
        assert torch.equal(fleet.model.sigma, td.get("model_sigma")[t - 1][None])
        assert torch.equal(fleet.gap, td.get("sample_gap")[t - 1][None])
        assert torch.equal(fleet.track, td.get(("agents", "track"))[t - 1][None])
        if t < env.max_steps:
            plan = planning.plan_moves(planner, log)
            assert [v["next"][0] for v in plan["vehicles"]] == executed[t - 1].tolist()


def test_replay_of_the_policys_own_mission_agrees_everywhere(tmp_path):
    td, env = simulate(SHIPPED, 3, seed=5)
    cells, values = planning.mission_log(td[None])
    planner = planning.load_planner(SHIPPED)
    log = planning.read_log(planning.write_log(tmp_path / "log.csv", cells, values), planner.lake)
    rows = planning.replay(planner, log)
    assert len(rows) == env.max_steps * 3
    assert all(r["agree"] for r in rows)
    # A log the policy did not fly disagrees somewhere.
    other = cells.clone()
    other[1:, 0] = other[:1, 0]  # vehicle 0 never moved
    log = planning.read_log(planning.write_log(tmp_path / "other.csv", other, values), planner.lake)
    assert not all(r["agree"] for r in planning.replay(planner, log))


def test_planning_ahead_moves_one_legal_step_at_a_time(tmp_path):
    td, _ = simulate(SHIPPED, 3)
    cells, values = planning.mission_log(td[None])
    planner = planning.load_planner(SHIPPED)
    log = planning.read_log(planning.write_log(tmp_path / "log.csv", cells[:20], values[:20]), planner.lake)
    one, four = planning.plan_moves(planner, log, 1), planning.plan_moves(planner, log, 4)
    nav, moves = planner.lake.nav, {tuple(m) for m in MOVES.tolist()} | {(0, 0)}
    for a, b in zip(one["vehicles"], four["vehicles"], strict=True):
        assert b["next"][0] == a["next"][0] and len(b["next"]) == 4 and len(b["move"]) == 4
        path = [b["cell"], *b["next"]]
        for p, q in zip(path[:-1], path[1:], strict=True):
            assert (q[0] - p[0], q[1] - p[1]) in moves and nav[q[0], q[1]]
        assert set(a["q_values"]) == set(planning.MOVE_NAMES)
    finals = [tuple(v["next"][-1]) for v in four["vehicles"]]
    assert len(set(finals)) == len(finals)  # never two vehicles on one cell


def test_georeferenced_logs_plan_like_cell_logs(tmp_path):
    td, _ = simulate(SHIPPED, 3)
    cells, values = planning.mission_log(td[None])
    planner = planning.load_planner(SHIPPED)
    geo = maps.Georeference((-25.25, -57.40), 290.0)
    assert np.array_equal(geo.to_cells(*geo.to_latlon(cells[:12].reshape(-1, 2).numpy()).T), cells[:12].reshape(-1, 2))
    by_cell = planning.read_log(planning.write_log(tmp_path / "cells.csv", cells[:12], values[:12]), planner.lake)
    latlon = geo.to_latlon(cells[:12].numpy())
    rows = ["step,vehicle,lat,lon,value"] + [f"{t},{v},{latlon[t, v, 0]:.7f},{latlon[t, v, 1]:.7f},{float(values[t, v]):.9g}"
                                             for t in range(12) for v in range(3)]
    (tmp_path / "geo.csv").write_text("\n".join(rows) + "\n")
    by_geo = planning.read_log(tmp_path / "geo.csv", planner.lake, geo)
    assert torch.equal(by_geo.cells, by_cell.cells)
    plan = planning.plan_moves(planner, by_geo, 1, geo)
    assert plan["vehicles"][0]["next_latlon"][0] == pytest.approx(geo.to_latlon(np.array(plan["vehicles"][0]["next"][0])))
    with pytest.raises(planning.LogError, match="no georeference"):
        planning.read_log(tmp_path / "geo.csv", planner.lake)


BAD_LOGS = {
    "land": ("0,0,0,0,0.5", "line 2 .* cell \\(0, 0\\) is on land"),
    "outside": ("0,0,99,3,0.5", "line 2 .* outside the 58x38 map"),
    "jump": ("0,0,20,10,0.1\n1,0,26,10,0.2", "line 3 .* a step is one move of 2 cells .* cannot shift it by \\(6, 0\\)"),
    "one-cell step": ("0,0,20,10,0.1\n1,0,21,10,0.2",
                      r"line 3 \(step 1, vehicle 0\): moved from \(20, 10\) at step 0 to \(21, 10\): a step is one move"),
    "missing at the last step": ("0,0,20,10,0.1\n0,1,30,10,0.1\n1,0,22,10,0.2", "vehicle 1 has no row at the last step 1"),
    "non-finite": ("0,0,20,10,nan", "line 2: value = 'nan' is not finite"),
    "non-numeric": ("0,0,20,ten,0.1", "line 2: col = 'ten' is not a number"),
    "duplicate": ("0,0,20,10,0.1\n0,0,20,10,0.1", "line 3 .* a second row"),
    "fractional cell": ("0,0,20.5,10,0.1", "line 2: .* whole cells"),
    "too many vehicles": ("\n".join(f"0,{v},{20 + v % 5},{10 + v // 5 * 2},0.1" for v in range(28)),
                          "28 vehicles; .* at most 27"),
}


@pytest.mark.parametrize("case", BAD_LOGS)
def test_bad_logs_are_refused_naming_the_row(tmp_path, lake, case):
    body, message = BAD_LOGS[case]
    (tmp_path / "log.csv").write_text("step,vehicle,row,col,value\n" + body + "\n")
    with pytest.raises(planning.LogError, match=message):
        planning.read_log(tmp_path / "log.csv", lake)


def test_a_missing_column_is_named(tmp_path, lake):
    (tmp_path / "log.csv").write_text("step,vehicle,row,value\n0,0,20,0.1\n")
    with pytest.raises(planning.LogError, match="missing column\\(s\\) col"):
        planning.read_log(tmp_path / "log.csv", lake)


def test_a_vehicle_that_skips_steps_keeps_its_cell(tmp_path, lake):
    (tmp_path / "log.csv").write_text("step,vehicle,row,col,value\n0,0,20,10,0.1\n0,1,30,10,0.1\n"
                                      "1,0,22,10,0.2\n2,0,24,10,0.3\n2,1,32,12,0.4\n")
    log = planning.read_log(tmp_path / "log.csv", lake)
    assert log.cells[:, 1].tolist() == [[30, 10], [30, 10], [32, 12]]
    assert log.reported.tolist() == [[True, True], [True, False], [True, True]] and log.n_samples == 5


def test_plan_py_writes_the_plan_and_refuses_bad_logs_in_one_line(tmp_path):
    td, _ = simulate(SHIPPED, 3)
    cells, values = planning.mission_log(td[None])
    log = planning.write_log(tmp_path / "log.csv", cells[:15], values[:15])
    out = tmp_path / "plan"
    proc = subprocess.run([sys.executable, str(ROOT / "plan.py"), f"policy={SHIPPED}", f"samples={log}", f"out={out}",
                           "steps=2"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    plan = json.loads((out / "plan.json").read_text())
    assert [len(v["next"]) for v in plan["vehicles"]] == [2, 2, 2] and plan["step"] == 14 and plan["samples"] == 45
    maps = np.load(out / "model.npz")
    assert maps["mu"].shape == maps["sigma"].shape == (58, 38) and (out / "plan.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv", "plan"]  # nothing else left behind

    (tmp_path / "bad.csv").write_text("step,vehicle,row,col,value\n0,0,0,0,0.5\n")
    proc = subprocess.run([sys.executable, str(ROOT / "plan.py"), f"policy={SHIPPED}", f"samples={tmp_path / 'bad.csv'}",
                           f"out={tmp_path / 'x'}"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and proc.stderr.startswith("error: ")
    assert "on land" in proc.stderr and not (tmp_path / "x").exists()
    proc = subprocess.run([sys.executable, str(ROOT / "plan.py"), f"policy={SHIPPED}"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip() == "error: config key 'samples' is required: add samples=..."


def test_a_policy_that_reads_the_budget_is_refused_clearly(tmp_path):
    """A fleet's log has no mission budget: such a policy cannot plan from it, and says so."""
    state = checkpoint.load(SHIPPED)
    cfg = copy.deepcopy(state["config"])
    cfg["observation"]["budget"] = True
    path = checkpoint.save(tmp_path / "budget.pt", {"config": cfg, "net": state["net"]})
    with pytest.raises(checkpoint.CheckpointError, match="remaining budget"):
        planning.load_planner(path)


def test_a_policy_on_a_georeferenced_fine_mask_plans_from_lat_lon(tmp_path):
    """A 1 m obstacle mask with its per-cell lat,lon grid (rotated, cells not square in metres), resampled to
    5 m cells: a lat,lon log lands on the mission cells the georeference gives, and the plan reads it."""
    from test_maps import fine_lake, latlon_grid, write

    from lgpmarl.build import georeference

    mask = fine_lake(150, 100)
    write(tmp_path / "lake_1m.csv", ~mask, ";")
    (tmp_path / "grid.txt").write_text(latlon_grid(150, 100, row_m=2.0, col_m=1.0, heading=20.0))
    bench = {"map": str(tmp_path / "lake_1m.csv"), "water": 0, "georef": str(tmp_path / "grid.txt"),
             "cell_m": 5.0, "move_m": 10.0, "zone_m": 15.0}
    lake = mission_grid(bench)
    assert lake.shape == (60, 20)  # 150 rows of 2 m and 100 cols of 1 m, in 5 m cells
    state = checkpoint.load(SHIPPED)
    cfg = copy.deepcopy(state["config"])
    cfg["benchmark"].update(bench)
    cfg["gp"].update(spacing_m=35.0, offset_m=15.0, lengthscale_m=50.0, lengthscale_min_m=2.5, lengthscale_max_m=50.0)
    torch.manual_seed(3)
    net = make_qnet(make_renderer(lake, ObservationConfig(**cfg["observation"])), ModelConfig(**cfg["model"]))
    policy = planning.load_planner(checkpoint.save(tmp_path / "geo.pt", {"config": cfg, "net": net.state_dict()}))
    geo = planning.plan_georeference(policy, config.GeoreferenceConfig())
    assert geo == georeference(bench) and geo.heading == pytest.approx(20.0, abs=1e-3)
    start = lake.zones[0, 0]
    cells = np.array([start.tolist(), (start + lake.moves[2]).tolist()])
    latlon = geo.to_latlon(cells)
    rows = ["step,vehicle,lat,lon,value"] + [f"{t},0,{latlon[t, 0]:.9f},{latlon[t, 1]:.9f},0.5" for t in range(2)]
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    log = planning.read_log(tmp_path / "log.csv", policy.lake, geo)
    assert log.cells[:, 0].tolist() == cells.tolist()
    plan = planning.plan_moves(policy, log, 1, geo)
    assert len(plan["vehicles"]) == 1 and plan["cell_m"] == 5.0


def test_plan_json_plan_png_and_the_printed_line_name_the_vehicles_alike(tmp_path, monkeypatch):
    """Every output names a vehicle by its id in the log (here not 0..N-1), with the same cell and move."""
    import re

    from lgpmarl import plots

    td, _ = simulate(SHIPPED, 3)
    cells, values = planning.mission_log(td[None])
    log = planning.write_log(tmp_path / "log.csv", cells[:8], values[:8])
    ids = {"0": "3", "1": "5", "2": "8"}
    rows = log.read_text().splitlines()
    log.write_text("\n".join([rows[0]] + [",".join([r.split(",")[0], ids[r.split(",")[1]], *r.split(",")[2:]])
                                          for r in rows[1:]]) + "\n")
    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    line = planning.run(config.PlanConfig(policy=str(SHIPPED), samples=str(log), out=str(tmp_path / "plan")))
    printed = [(int(v), m, [int(r), int(c)]) for v, m, r, c in
               re.findall(r"vehicle (\d+) ([NSEW]+) to \((\d+), (\d+)\)", line)]
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert printed == [(v["vehicle"], v["move"][0], v["next"][0]) for v in plan["vehicles"]]
    assert [v for v, _, _ in printed] == [3, 5, 8]
    (figure,) = figures
    legend = [t.get_text() for t in figure.axes[0].get_legend().get_texts()]
    assert legend == [plots.vehicle_label(v["vehicle"]) for v in plan["vehicles"]] == ["vehicle 3", "vehicle 5", "vehicle 8"]


def test_plan_geojson_holds_the_fleet_and_its_paths_in_wgs84(tmp_path, monkeypatch):
    """Beside plan.json on a georeferenced map: a Point per vehicle at its cell and a LineString through its
    planned cells, lon,lat in GeoJSON's order; no plan.geojson without a georeference."""
    from lgpmarl import plots

    monkeypatch.setattr(plots.plt, "close", lambda fig: None)
    td, _ = simulate(SHIPPED, 3)
    cells, values = planning.mission_log(td[None])
    planner = planning.load_planner(SHIPPED)
    geo = maps.Georeference((-25.25, -57.40), 290.0)
    written = planning.write_log(tmp_path / "geo.csv", cells[:10], values[:10], geo=geo)
    assert written.read_text().splitlines()[0] == "step,vehicle,lat,lon,value"
    log = planning.read_log(written, planner.lake, geo)
    assert torch.equal(log.cells, cells[:10])  # lat,lon read back to the very cells
    plan = planning.plan_moves(planner, log, 3, geo)
    planning.write_plan(plan, planner, log, tmp_path / "plan")
    collection = json.loads((tmp_path / "plan" / "plan.geojson").read_text())
    assert collection["type"] == "FeatureCollection" and len(collection["features"]) == 6
    for v in plan["vehicles"]:
        mine = [f for f in collection["features"] if f["properties"]["vehicle"] == v["vehicle"]]
        point, line = (next(f["geometry"] for f in mine if f["geometry"]["type"] == kind) for kind in ("Point", "LineString"))
        lat, lon = geo.to_latlon(np.array(v["cell"]))
        assert point["coordinates"] == pytest.approx([lon, lat], abs=1e-7)
        path = np.array(line["coordinates"])  # (1 + steps, 2) lon, lat
        assert len(path) == 4 and path[0].tolist() == point["coordinates"]
        assert geo.to_cells(path[:, 1], path[:, 0]).tolist() == [v["cell"], *v["next"]]
    (tmp_path / "plain").mkdir()
    planning.write_plan(planning.plan_moves(planner, log, 1), planner, log, tmp_path / "plain")
    assert (tmp_path / "plain" / "plan.json").is_file() and not (tmp_path / "plain" / "plan.geojson").exists()


def test_a_simulated_log_in_lat_lon_reads_back_to_its_cells(tmp_path):
    """``python -m lgpmarl.planning --latlon`` writes lat,lon through the policy's georeference; read_log with
    that georeference gives the cells of the same mission logged as row,col."""
    state = checkpoint.load(SHIPPED)
    cfg = copy.deepcopy(state["config"])
    cfg["benchmark"]["origin"] = [-25.25, -57.40]
    policy = checkpoint.save(tmp_path / "geo.pt", {"config": cfg, "net": state["net"]})
    proc = subprocess.run([sys.executable, "-m", "lgpmarl.planning", str(policy), str(tmp_path / "latlon.csv"),
                           "--steps", "6", "--latlon"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "latlon.csv").read_text().splitlines()[0] == "step,vehicle,lat,lon,value"
    by_cell = planning.simulated_log(policy, tmp_path / "cells.csv", steps=6)
    planner = planning.load_planner(policy)
    geo = planning.plan_georeference(planner, config.GeoreferenceConfig())
    by_latlon = planning.read_log(tmp_path / "latlon.csv", planner.lake, geo)
    cells = planning.read_log(by_cell, planner.lake)
    assert len(by_latlon) == 7 and torch.equal(by_latlon.cells, cells.cells) and torch.equal(by_latlon.values, cells.values)
    with pytest.raises(planning.LogError, match="no georeference .* without --latlon"):
        planning.simulated_log(SHIPPED, tmp_path / "x.csv", steps=2, latlon=True)
