"""Training on many generated lakes: named generated maps, the raster bank, the replay of many lakes and
fleets, each batch's draw, and train.py on benchmark.map=random (it trains, resumes, refuses bad configs)."""

import dataclasses

import numpy as np
import pytest
import torch
from runs import ROOT, evaluate, smoke, train

from lgpmarl import build, checkpoint, config, lakegen
from lgpmarl.config import BenchmarkConfig
from lgpmarl.defaults import WINDOW_M
from lgpmarl.keys import FLEET_KEY, LAKE_KEY
from lgpmarl.manylakes import ManyLakesCollector, TrainingLakes, generated, validation_fleets
from lgpmarl.maps import MapError
from lgpmarl.observation import Renderer, gap_scale, render_window
from lgpmarl.raster import Raster, RasterBank, window_side
from lgpmarl.replay import FleetReplay

LAKES = ROOT / "examples" / "lakes"
GENERALIST = ["benchmark.map=random", "benchmark.scale=auto", "observation=window", "model=window",
              "observation.budget=true", "lakes.count=4"]


def test_a_generated_lake_is_a_map_name_at_the_papers_proportions():
    lake = build.mission_grid(BenchmarkConfig(map="generated:11", scale="auto"))
    mask = lakegen.generate(11)
    assert build.scale(BenchmarkConfig(map="generated:11", scale="auto")) == pytest.approx(
        float(f"{np.sqrt(mask.sum() / 827):.2g}"))
    assert abs(lake.n_water - 827) < 0.1 * 827  # the paper's lake's water cells, whatever the shape
    assert lake.step == 2 and build.mission_steps(BenchmarkConfig(map="generated:11", scale="auto")) == 50
    same_kind = build.chart(BenchmarkConfig(map="generated:islands:11")).mask
    assert np.array_equal(same_kind, lakegen.generate(11, kind="islands"))
    for bad in ("generated:", "generated:x", "generated:-3", "generated:pond:3", "generated:1:2:3"):
        with pytest.raises(MapError, match="generated|kind"):
            build.chart(BenchmarkConfig(map=bad))


def _lakes(*names: str):
    return [build.mission_grid(BenchmarkConfig(map=name, scale=1.0 if "x" in name else "auto")) for name in names]


def test_the_bank_draws_every_lake_as_its_own_raster_does():
    """One batch of rows on four lakes (one pooled from a finer grid), fleets padded: frames equal to the bit
    to those each lake's raster draws for its own rows with its own fleet."""
    lakes = _lakes("generated:0", "58x38", "150x121", "generated:3")
    rasters = [Raster(lake) for lake in lakes]
    side = window_side(WINDOW_M, 290.0)
    bank = RasterBank(rasters, side)
    g = torch.Generator().manual_seed(0)
    ids, fleet, agent = torch.tensor([0, 1, 2, 3, 2, 0]), torch.tensor([3, 4, 2, 1, 4, 2]), torch.tensor([0, 1, 1, 0, 3, 1])
    maps = [[torch.rand(rasters[k].n_pixels, generator=g) for _ in range(3)] for k in ids.tolist()]
    track = torch.stack([lakes[k].water[torch.randint(lakes[k].n_water, (4, 4), generator=g)] for k in ids.tolist()])
    budget = torch.rand(len(ids), generator=g)
    padded = [torch.stack([bank.pad(k, m[i]) for k, m in zip(ids.tolist(), maps, strict=True)]) for i in range(3)]
    frames = render_window(bank, padded[0], padded[1], track, side, agent, padded[2], budget, ids, fleet)
    for row, k in enumerate(ids.tolist()):
        mu, sigma, gap = (m[None] for m in maps[row])
        own = render_window(rasters[k], mu, sigma, track[row: row + 1, : fleet[row]], side, agent[row: row + 1], gap,
                            budget[row: row + 1])
        assert torch.equal(frames[row], own[0]), row


def test_the_replay_of_many_lakes_keeps_each_batch_on_its_lake():
    """Batches of two lakes and fleets of 1 and 3 in one replay: each sampled row renders (bank) as the
    single-lake learner renders the same state of its own lake."""
    from lgpmarl.config import ObservationConfig
    from lgpmarl.env import IPPEnv

    lakes = _lakes("generated:1", "generated:2")
    obs = ObservationConfig(view="window", budget=True)
    side = window_side(obs.window_m, obs.pixel_m)
    bank = RasterBank([Raster(lake) for lake in lakes], side)
    replay = FleetReplay(1, 2000, 64, 0.6, 0.4, 1e-6, seed=0, trail=obs.trail, coverage=True, budget=True, bank=bank,
                         max_agents=3, gap_scales=[gap_scale(lake) for lake in lakes])
    with pytest.raises(ValueError, match="its lake"):
        replay.extend(torch.zeros(1), lake=None)
    from lgpmarl.consensus import random_fleet_policy

    for k, agents in ((0, 3), (1, 1)):
        env = IPPEnv("algae", agents=agents, num_envs=2, lake=lakes[k], max_steps=6, trail=obs.trail, seed=k)
        replay.extend(env.rollout(6, random_fleet_policy(k, lakes[k].moves), break_when_any_done=False), lake=k)
    assert len(replay) == 2 * 6 * 3 + 2 * 6 * 1
    batch = replay.sample()
    assert set(batch.get(LAKE_KEY)[:, 0].tolist()) == {0, 1}
    assert torch.equal(batch.get(FLEET_KEY)[:, 0], torch.where(batch.get(LAKE_KEY)[:, 0] == 0, 3, 1))
    drawn = Renderer(lakes[0], "window", obs.trail, True, observer="agent", budget=True, bank=bank)(batch.clone())
    for row in range(batch.shape[0]):
        k, n = int(batch.get(LAKE_KEY)[row, 0]), int(batch.get(FLEET_KEY)[row, 0])
        one = batch[row: row + 1].clone()
        p = bank.rasters[k].n_pixels
        for key in ("model_mu", "model_sigma", "sample_gap"):
            one.set(key, one.get(key)[:, :p])
        one.set("track", one.get("track")[:, :n])
        one.set("sample_gap", one.get("sample_gap") * gap_scale(lakes[k]))  # the single-lake learner scales it
        single = Renderer(lakes[k], "window", obs.trail, True, observer="agent", budget=True, pooled=True)(one)
        assert torch.allclose(drawn.get("observation")[row], single.get("observation")[0], atol=1e-6), row


def test_each_batch_draws_a_lake_fleet_and_budget_from_the_run_seed_alone():
    cfg = config.TrainConfig(benchmark=BenchmarkConfig(map="random", scale="auto"),
                             observation=config.ObservationConfig(view="window", budget=True),
                             lakes=config.LakesConfig(count=5, agents=[2, 4], budget=[0.5, 1.0]),
                             algo=config.AlgoConfig(num_envs=2))
    lakes = TrainingLakes(cfg)
    draws = [lakes.draw(i) for i in range(60)]
    assert draws == [TrainingLakes(cfg).draw(i) for i in range(60)]  # a resumed run flies the same batches
    assert {d.lake for d in draws} == set(range(5)) and {d.agents for d in draws} == {2, 3, 4}
    assert all(25 <= d.steps <= 50 for d in draws) and len({d.steps for d in draws}) > 5
    other = dataclasses.replace(cfg, seed=1)
    assert [TrainingLakes(other).draw(i) for i in range(60)] != draws
    collector = ManyLakesCollector(lakes, _net(lakes), None, first_batch=3, batches=2)
    shapes = [(data.shape, data.get(("agents", "action")).shape[-1], collector.lake) for data in collector]
    assert shapes == [((2, d.steps), d.agents, d.lake) for d in draws[3:5]]
    held_out = generated(cfg.benchmark, 7)
    assert held_out.map == "generated:7" and held_out.scale == "auto"


def _net(lakes):
    from lgpmarl import dqn

    renderer = dqn.make_renderer(lakes.lakes[0], lakes.cfg.observation)
    return dqn.make_qnet(renderer, lakes.cfg.model)


@pytest.fixture(scope="module")
def many_run(tmp_path_factory):
    """A smoke run on four generated lakes with fleets of 1 to 4, validated with 1 and 3 vehicles and keeping
    every evaluated network."""
    return smoke(tmp_path_factory.mktemp("many"), "run", *GENERALIST, "lakes.agents=[1,4]",
                 "lakes.validation_agents=[1,3]", "experiment.keep_evaluated=true")


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_a_run_on_many_lakes_trains_and_its_policy_flies_an_unseen_lake(many_run, tmp_path):
    state = checkpoint.load(many_run)
    assert state["counters"]["episodes"] == 8 and state["counters"]["updates"] > 0
    out = tmp_path / "eval"
    proc = evaluate("benchmark.map=generated:5", "benchmark.scale=auto", "benchmark.scenario=open", "agents=2",
                    "planners=[dqn,lmpp]", "episodes=4", f"checkpoint={many_run}", f"out={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "final.csv").exists()


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_a_validation_of_two_fleets_logs_each_and_keeps_each_evaluated_network(many_run, tmp_path):
    import csv

    from lgpmarl.studies import policies

    with open(many_run / "eval.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["missions"]) for r in rows] == [4, 8]
    for row in rows:  # the mean over the validation's envs: three lakes with each fleet
        assert float(row["nsor"]) == pytest.approx((float(row["nsor_n1"]) + float(row["nsor_n3"])) / 2, abs=1e-5)
    kept = checkpoint.load(many_run / "checkpoints" / "eval_000004.pt")
    assert kept["counters"]["episodes"] == 4 and "replay" not in kept
    shipped = policies.ship(many_run, folder=tmp_path / "policies", which="eval_000004.pt")
    assert checkpoint.load(shipped)["meta"]["missions_trained"] == 4


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_the_curve_on_training_lakes_repeats_the_runs_own_validation(many_run, tmp_path):
    import csv

    from lgpmarl.studies import generalist_curve

    result = generalist_curve.main([str(many_run), "--every", "4", "--lakes", "2", "--out", str(tmp_path)])
    with open(many_run / "eval.csv") as fh:
        logged = {int(r["missions"]): float(r["nsor"]) for r in csv.DictReader(fh)}
    assert [r["missions"] for r in result["rows"]] == [4, 8]
    for row in result["rows"]:  # the held-out lakes flown again give the run's own evaluation
        assert row["held-out"] == pytest.approx(logged[row["missions"]], abs=1e-5)
        assert 0 < row["training"] < 2
    assert result["lakes"]["training"] == [100_000, 100_001]
    assert (tmp_path / "curve.json").is_file()
    with pytest.raises(SystemExit):  # a run that kept no networks
        generalist_curve.main([str(tmp_path), "--out", str(tmp_path / "x")])


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_the_generalisation_table_and_the_shipped_entry(many_run, tmp_path):
    from lgpmarl.studies import generalist, policies

    shipped = policies.ship(many_run, folder=tmp_path / "policies")
    entry = policies.read_index(tmp_path / "policies")["generalist_algae"]
    assert shipped.name == "generalist_algae.pt" and entry["map"] == "any" and entry["agents"] == "1-4"
    rows = generalist.main(["--policy", str(shipped), "--lakes", "generated:2", str(LAKES / "ellipse40x30.csv"),
                            "--agents", "2", "--planners", "lmpp", "--episodes", "3", "--num-envs", "3",
                            "--prefer-new", "--out", str(tmp_path / "table")])
    assert [(r["lake"], r["agents"]) for r in rows] == [("generated:2", 2), (str(LAKES / "ellipse40x30.csv"), 2)]
    assert all(set(r["baselines"]) == {"LMPP"} and isinstance(r["won"], bool) for r in rows)
    written = (tmp_path / "table" / "table.md").read_text()
    assert "Won: " in written and "every planner under the consensus" in written
    with pytest.raises(SystemExit):  # a lake it trained on is no test of generalisation
        generalist.main(["--policy", str(shipped), "--lakes", "generated:100001", "--episodes", "1"])
    with pytest.raises(SystemExit):  # a policy of one lake is the transfer study's
        generalist.main(["--policy", str(ROOT / "policies" / "algae_paper_n3_mu_s0.pt"), "--episodes", "1"])


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_a_policy_of_many_lakes_plans_on_a_lake_it_is_given(many_run, tmp_path):
    from lgpmarl import planning
    from lgpmarl.consensus import random_fleet_policy
    from lgpmarl.env import IPPEnv

    lake_map = {"map": str(LAKES / "L50x60.csv"), "map_cell_m": 290.0}
    with pytest.raises(checkpoint.CheckpointError, match="benchmark.map"):
        planning.load_planner(many_run)
    with pytest.raises(checkpoint.CheckpointError, match="budget_steps"):
        planning.load_planner(many_run, lake_map=lake_map)
    planner = planning.load_planner(many_run, lake_map=lake_map, budget_steps=40)
    env = IPPEnv("algae", agents=3, num_envs=1, lake=planner.lake, max_steps=4, trail=planner.trail, seed=0)
    td = env.rollout(4, random_fleet_policy(0, planner.lake.moves), break_when_any_done=False)
    log = planning.read_log(planning.write_log(tmp_path / "log.csv", *planning.mission_log(td)), planner.lake)
    fleet = planning.rebuild(planner, log)
    assert fleet.state().get("budget_left").item() == pytest.approx(1 - 4 / 40)  # four moves after the start
    assert fleet.state(ahead=2).get("budget_left").item() == pytest.approx(1 - 6 / 40)
    plan = planning.plan_moves(planner, log, 2)
    assert len(plan["vehicles"]) == 3 and all(len(v["next"]) == 2 for v in plan["vehicles"])


@pytest.mark.slow  # trains on many lakes (make test-slow)
def test_a_killed_run_on_many_lakes_resumes_as_the_uninterrupted_one(tmp_path):
    common = [*GENERALIST, "experiment.episodes=16", "save_buffer=true", "buffer_every=4"]
    full = smoke(tmp_path, "full", *common)
    part = smoke(tmp_path, "part", *common, "experiment.stop_after=8")
    train(f"resume={part}", f"hydra.run.dir={tmp_path / 'session2'}", cwd=tmp_path)
    a, b = checkpoint.load(full), checkpoint.load(part)
    assert a["counters"] == b["counters"]
    for key, value in a["net"].items():
        assert torch.equal(value, b["net"][key]), key


@pytest.mark.parametrize("change, key", [
    ({"observation": config.ObservationConfig(view="centred")}, "observation.view"),
    ({"benchmark": BenchmarkConfig(map="random", scale=1.0)}, "benchmark.scale"),
    ({"algo": config.AlgoConfig(workers=2)}, "algo.workers"),
])
def test_bad_many_lakes_configs_are_refused(change, key):
    keys = {"benchmark": BenchmarkConfig(map="random", scale="auto"),
            "observation": config.ObservationConfig(view="window", budget=True)} | change
    with pytest.raises(config.ConfigError, match=key):
        config.TrainConfig(**keys)


@pytest.mark.parametrize("keys, key", [
    ({"agents": [3, 2]}, "lakes.agents"), ({"agents": [1, 300]}, "lakes.agents"),
    ({"validation": [100000]}, "lakes.validation"), ({"count": 40000}, "lakes.count"),
    ({"validation_agents": []}, "lakes.validation_agents"), ({"validation_agents": [0]}, "lakes.validation_agents"),
])
def test_bad_lakes_values_are_refused(keys, key):
    with pytest.raises(config.ConfigError, match=key):
        config.LakesConfig(**keys)


@pytest.mark.parametrize("fleets, flown", [([3], [3]), ([2, 3, 4], [2, 3, 4]), ([6, 1, 4], [4, 2])])
def test_the_validation_flies_its_fleets_within_the_trained_range(fleets, flown):
    cfg = config.TrainConfig(lakes=config.LakesConfig(agents=[2, 4], validation_agents=fleets))
    assert validation_fleets(cfg) == flown


def test_the_evaluations_file_has_a_column_per_validation_fleet(tmp_path):
    from train import EvalCSV

    result = {"nsor": 0.25, "return": 1.0, "collisions": 0, "nsor_n2": 0.3, "nsor_n4": 0.2}
    EvalCSV(tmp_path / "one.csv").write(8, 80, result)
    EvalCSV(tmp_path / "two.csv", [2, 4]).write(8, 80, result)
    assert (tmp_path / "one.csv").read_text().splitlines() == ["missions,frames,nsor,return,collisions", "8,80,0.25,1,0"]
    assert (tmp_path / "two.csv").read_text().splitlines()[1] == "8,80,0.25,1,0,0.3,0.2"


def test_a_bad_many_lakes_run_fails_at_start_up_naming_the_key(tmp_path):
    proc = train("experiment=smoke", *GENERALIST, "observation=centred", f"hydra.run.dir={tmp_path / 'r'}",
                 cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "observation.view" in proc.stderr + proc.stdout


def test_the_study_knows_the_lakes_a_policy_trained_on():
    from lgpmarl.studies.generalist import trained_on

    assert lakegen.parse_name("generated:12") == (None, 12) and lakegen.parse_name("generated:arms:3") == ("arms", 3)
    assert trained_on("generated:100001", 100_000, 4) and not trained_on("generated:100004", 100_000, 4)
    other = next(k for k in lakegen.KINDS if k != lakegen.kind_of(100_001))  # the seed, drawn as another kind
    assert trained_on(f"generated:{lakegen.kind_of(100_001)}:100001", 100_000, 4)
    assert not trained_on(f"generated:{other}:100001", 100_000, 4)
    with pytest.raises(MapError, match="generated:<seed>"):
        trained_on("generated:x", 100_000, 4)


def test_the_bound_table_sets_each_cell_beside_its_best_baseline_and_the_references():
    from lgpmarl.studies.generalist import bound_table

    def study(name, policy, won):
        return {"policy": name, "cells": [{"lake": "generated:0", "agents": 2, "policy": policy, "won": won,
                                           "baselines": {"LMPP": 0.2, "RHP": 0.05}}]}
    ref = {"wqp_n2": {"lake/local": {"mean": 0.04}, "truth/local": {"mean": 0.035}}}
    rows = bound_table([study("a.pt", 0.045, True), study("b.pt", 0.06, False)], {"generated:0": ref}, "wqp").splitlines()
    assert rows[0].startswith("| lake | vehicles | a | b | best baseline |")
    assert rows[2] == "| generated:0 | 2 | 0.045 | 0.060 (lost) | RHP 0.050 | 0.040 | 0.035 |"
    assert bound_table([study("a.pt", 0.045, True)], {}, "wqp").splitlines()[2].endswith("| - | - |")
    with pytest.raises(ValueError, match="cells differ"):
        other = study("b.pt", 0.06, False)
        other["cells"][0]["agents"] = 4
        bound_table([study("a.pt", 0.045, True), other], {}, "wqp")


def test_the_learning_curve_keeps_one_evaluation_per_step_and_the_best(tmp_path):
    from lgpmarl.studies.generalist import curve_table

    path = tmp_path / "eval.csv"
    path.write_text("missions,frames,nsor,return,collisions\n" + "".join(
        f"{m},0,{v},0,0\n" for m, v in ((208, 0.6), (1008, 0.4), (1200, 0.2), (2000, 0.3), (2208, 0.25))))
    rows = [line.split(" | ") for line in curve_table(path, 1000).splitlines()[2:]]
    assert [r[0].strip("| ") for r in rows] == ["208", "1008", "2000", "2208", "1200"]
    assert rows[-1][1] == "0.200 (best) |"
