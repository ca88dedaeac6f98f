"""train.py through the real CLI: smoke training, checkpoints, resume, bad configs, sweeps, logging."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from runs import ROOT, smoke, train

from lgpmarl import checkpoint, runtime
from lgpmarl.build import make_env
from lgpmarl.dqn import load_policy, policy_from_state
from lgpmarl.evaluation import rollout, summarise


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """One complete smoke run with the default (wandb offline) logger."""
    out = tmp_path_factory.mktemp("smoke")
    proc = train("experiment=smoke", f"hydra.run.dir={out / 'run'}", cwd=out)
    (out / "terminal.txt").write_text(proc.stdout + proc.stderr)  # what the run showed (no terminal: a pipe)
    return out / "run"


def test_smoke_run_writes_checkpoints_and_figures(smoke_run):
    state = checkpoint.load(smoke_run)
    assert state["counters"]["episodes"] == 8
    assert state["counters"]["updates"] > 0
    assert state["meta"]["lake"] == {"scale": 1.0, "cell_m": 290.0, "step": 2}  # the scale it trained at
    assert (smoke_run / "checkpoints" / "best.pt").is_file()
    assert list((smoke_run / "figures").glob("eval_mission_*.png"))


def test_smoke_run_prints_each_evaluation_and_logs_torchrl_to_its_file(smoke_run):
    """The bar is off in experiment=smoke: one line per evaluation; torchrl's INFO lines only in train.log."""
    terminal = (smoke_run.parent / "terminal.txt").read_text()
    evals = re.findall(r"^(\d+)/8 missions: eval nSoR (\d\.\d{3}) \(best (\d\.\d{3})\)$", terminal, re.M)
    rows = [line.split(",") for line in (smoke_run / "eval.csv").read_text().splitlines()[1:]]
    assert [(m, f"{float(nsor):.3f}") for m, _, nsor, *_ in rows] == [(m, nsor) for m, nsor, _ in evals]
    assert [m for m, *_ in evals] == ["4", "8"]
    assert "torchrl" not in terminal and "\033[" not in terminal
    log = (smoke_run / "train.log").read_text()
    assert "[torchrl][INFO] - Initialized LazyTensorStorage" in log and "\033[" not in log


def wandb_scalars(run_file: Path) -> dict[str, list[float]]:
    """Scalars of an offline .wandb file: its history items are (key, JSON value) protobuf fields.

    Each item is ``0x12 <len> key 0x82 0x01 <len> value``; the lengths delimit key and value.
    """
    data = run_file.read_bytes()
    out: dict[str, list[float]] = {}
    for m in re.finditer(rb"\x12(.)((?:train|eval|time)/[a-z_]+)\x82\x01(.)", data, re.S):
        if m.group(1)[0] != len(m.group(2)):
            continue
        start = m.end()
        value = data[start:start + m.group(3)[0]]
        out.setdefault(m.group(2).decode(), []).append(float(value))
    return out


def test_wandb_offline_files_hold_scalars(smoke_run):
    runs = list((smoke_run / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    scalars = wandb_scalars(next(runs[0].glob("*.wandb")))
    for key in ("train/nsor", "train/loss", "train/epsilon", "eval/nsor", "time/frames_per_s"):
        assert key in scalars, key
    assert len(dict.fromkeys(scalars["train/nsor"])) == 2  # one value per collected batch (history + summary)
    assert all(0 < v < 2 for v in scalars["eval/nsor"])


def test_resume_continues_counters_and_schedules_exactly(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    common = ["experiment=smoke", "logger=csv", "experiment.episodes=12"]
    train(*common, f"hydra.run.dir={full}", cwd=tmp_path)
    train(*common, "experiment.stop_after=4", f"hydra.run.dir={part}", cwd=tmp_path)
    assert checkpoint.load(part)["counters"]["episodes"] == 4
    train(f"resume={part}", f"hydra.run.dir={tmp_path / 'resumed_session'}", cwd=tmp_path)
    a, b = checkpoint.load(full), checkpoint.load(part)
    assert a["counters"]["frames"] == b["counters"]["frames"]
    assert a["counters"]["updates"] == b["counters"]["updates"]
    assert a["counters"]["episodes"] == b["counters"]["episodes"] == 12
    assert torch.equal(a["exploration"]["frames"], b["exploration"]["frames"])
    rows = (part / "csv" / "scalars.csv").read_text().splitlines()
    episodes = [float(r.split(",")[2]) for r in rows if ",train/episodes," in r]
    assert episodes == [4.0, 8.0, 12.0]  # the log continues where the killed session stopped


@pytest.mark.slow  # launches worker processes, each importing torch (make test-slow)
def test_collector_workers_train_stop_and_resume(tmp_path):
    """algo.workers=2: two collector processes of two missions each; a stopped run resumes with them
    and ends with the uninterrupted run's counters."""
    run = tmp_path / "run"
    common = ["experiment=smoke", "logger=csv", "algo.workers=2", "experiment.episodes=12"]
    train(*common, "experiment.stop_after=4", f"hydra.run.dir={run}", cwd=tmp_path)
    assert checkpoint.load(run)["counters"]["episodes"] == 4
    train(f"resume={run}", f"hydra.run.dir={tmp_path / 'resumed_session'}", cwd=tmp_path)
    state = checkpoint.load(run)
    assert state["counters"]["episodes"] == 12 and state["counters"]["updates"] > 0
    assert state["config"]["algo"]["workers"] == 2
    assert int(state["exploration"]["frames"]) == 12 * 10  # missions x steps: epsilon advanced by every batch


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_collector_workers_feed_a_gpu_learner(tmp_path):
    """The learner on CUDA, two CPU workers: the batches reach it and the weights come back."""
    run = tmp_path / "run"
    train("experiment=smoke", "logger=csv", "algo.workers=2", "device=cuda", f"hydra.run.dir={run}", cwd=tmp_path)
    state = checkpoint.load(run)
    assert state["counters"]["episodes"] == 8 and state["counters"]["updates"] > 0


def test_killed_run_resumed_with_its_buffer_repeats_the_uninterrupted_run(tmp_path):
    """SIGKILL at whatever batch it reaches, resume with save_buffer=true: the same weights, counters, evaluation."""
    full, part = tmp_path / "full", tmp_path / "part"
    common = ["experiment=smoke", "logger=csv", "experiment.episodes=24", "save_buffer=true", "buffer_every=4"]
    train(*common, f"hydra.run.dir={full}", cwd=tmp_path)
    env = dict(os.environ, WANDB_MODE="offline")
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *common, f"hydra.run.dir={part}"], cwd=tmp_path,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = part / "checkpoints" / "last.pt"
    for _ in range(6000):
        if last.exists() or proc.poll() is not None:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = checkpoint.load(part)["counters"]["episodes"]
    out = train(f"resume={part}", f"hydra.run.dir={tmp_path / 'session2'}", cwd=tmp_path).stdout
    assert f"at {killed_at} missions with its replay buffer" in out
    a, b = checkpoint.load(full), checkpoint.load(part)
    assert a["counters"] == b["counters"]
    for key, value in a["net"].items():
        assert torch.equal(value, b["net"][key]), key
    assert (full / "eval.csv").read_text().splitlines()[-1] == (part / "eval.csv").read_text().splitlines()[-1]


def test_buffer_checkpoint_holds_only_the_filled_rows(tmp_path):
    """The rows written are the filled ones (a view of the live storage, so a save copies nothing)."""
    train("experiment=smoke", "logger=csv", "save_buffer=true", f"hydra.run.dir={tmp_path / 'r'}", cwd=tmp_path)
    state = checkpoint.load(tmp_path / "r")
    rows = state["replay"]["buffer"]["rows"]["slot"].shape[0]  # the rows are saved as a plain dict of tensors
    assert rows == 8 * 10 * 3 < 5000  # 8 missions x 10 steps x 3 agents, not the 5000 allocated


def test_old_checkpoints_migrate_their_observation_settings(tmp_path, smoke_run):
    """First no observation settings (the paper's), then under ``model``; now a group of their own."""
    state = checkpoint.load(smoke_run)
    observation = state["config"].pop("observation")
    assert observation["budget"] is False
    legacy = {k: observation[k] for k in checkpoint.OBSERVATION_KEYS}  # those checkpoints had no budget key
    nested = {**state, "config": {**state["config"], "model": {**state["config"]["model"], **legacy}}}
    checkpoint.save(tmp_path / "nested.pt", nested)
    assert checkpoint.load(tmp_path / "nested.pt")["config"]["observation"] == observation
    assert "view" not in checkpoint.load(tmp_path / "nested.pt")["config"]["model"]
    checkpoint.save(tmp_path / "without_budget.pt", {**state, "config": {**state["config"], "observation": legacy}})
    assert checkpoint.load(tmp_path / "without_budget.pt")["config"]["observation"] == observation
    checkpoint.save(tmp_path / "oldest.pt", state)
    assert checkpoint.load(tmp_path / "oldest.pt")["config"]["observation"] == \
        {"view": "map", "trail": 0, "coverage": False, "budget": False, "window_m": 5800.0, "pixel_m": 290.0}
    gp = {k: v for k, v in state["config"]["gp"].items() if k != "backend"}  # from before gp.backend existed
    checkpoint.save(tmp_path / "without_backend.pt", {**state, "config": {**state["config"], "gp": gp}})
    assert checkpoint.load(tmp_path / "without_backend.pt")["config"]["gp"]["backend"] == "closed_form"
    assert checkpoint.load(tmp_path / "without_backend.pt")["config"]["gp"]["fusion"] == "paper"  # nor gp.fusion
    policy, _ = load_policy(tmp_path / "nested.pt", make_env("algae", agents=3, num_envs=2))
    with pytest.raises(checkpoint.CheckpointError, match="does not fit"):  # the smoke net saw more than the paper's
        load_policy(tmp_path / "oldest.pt", make_env("algae", agents=3, num_envs=2))


def test_corrupt_checkpoint_fails_clearly(tmp_path, smoke_run):
    bad = tmp_path / "run" / "checkpoints"
    bad.mkdir(parents=True)
    (bad / "last.pt").write_bytes((smoke_run / "checkpoints" / "last.pt").read_bytes()[:1000])
    proc = train(f"resume={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 's'}", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "corrupt" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: checkpoint") and "Traceback" not in proc.stderr
    assert not (tmp_path / "s").exists()
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nowhere")


def test_mismatched_checkpoint_fails_clearly(smoke_run):
    state = checkpoint.load(smoke_run)
    with pytest.raises(checkpoint.CheckpointError, match="model"):
        checkpoint.check_compatible(state["config"], {**state["config"], "model": {"name": "paper"}})
    wrong_map = make_env("algae", agents=3, num_envs=2, map_name="150x121")
    with pytest.raises(checkpoint.CheckpointError, match="does not fit"):
        load_policy(smoke_run, wrong_map)


def test_policy_needs_the_track_it_draws(smoke_run):
    with pytest.raises(checkpoint.CheckpointError, match="trail >= 10"):
        load_policy(smoke_run, make_env("algae", agents=3, num_envs=2, trail=3))


@pytest.mark.parametrize("override, key", [
    ("agents=0", "agents"), ("algo.lr=-1", "algo.lr"), ("reward=foo", "reward"),
    ("algo.gamma=2", "algo.gamma"), ("algo.typo=1", "typo"), ("benchmark.scenario=calm", "benchmark.scenario"),
    ("gp.backend=sklearn", "gp.backend"), ("threads=-1", "threads"), ("reward.threshold=2", "reward.threshold"),
    ("algo.workers=3", "algo.workers"), ("algo.workers=-1", "algo.workers"),
])
def test_bad_config_fails_at_start_up(tmp_path, override, key):
    proc = train("experiment=smoke", override, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert key in proc.stderr, proc.stderr[-2000:]
    assert not (tmp_path / "run").exists()  # no run folder left behind


@pytest.mark.parametrize("reward", ["interest", "error"])
def test_the_reward_levers_train_and_their_checkpoint_records_them(tmp_path, reward):
    run = smoke(tmp_path, reward, f"reward={reward}", "reward.threshold=0.5")
    saved = checkpoint.load(run / "checkpoints" / "last.pt")
    assert saved["config"]["reward"] == {"kind": reward, "beta": 1.0, "threshold": 0.5}
    rows = (run / "csv" / "scalars.csv").read_text()
    assert "train/reward" in rows


def test_the_prefer_new_lever_trains_and_flies_as_it_was_trained(tmp_path):
    """consensus.prefer_new is recorded in the checkpoint; load_policy and evaluate.py's prefer_new honour it."""
    from lgpmarl.consensus import SafeConsensus

    run = smoke(tmp_path, "fresh", "consensus.prefer_new=true")
    assert checkpoint.load(run)["config"]["consensus"] == {"prefer_new": True}
    env = make_env("algae", agents=3, num_envs=2, max_steps=4, seed=0, trail=10)
    consensus = lambda policy: next(m for m in policy.module if isinstance(m, SafeConsensus))  # noqa: E731
    assert consensus(load_policy(run, env)[0]).cell_index is not None
    assert consensus(policy_from_state(checkpoint.load(run), env, prefer_new=False)[0]).cell_index is None


def test_threads_key_sets_the_process_threads():
    before = torch.get_num_threads()
    try:
        runtime.apply_threads(1)
        assert torch.get_num_threads() == 1
        runtime.apply_threads(0)  # 0 leaves the current setting alone
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("override, message", [
    ("agents=0", "error: config key 'agents'"),
    ("agents=28", "error: config key 'agents' = 28 is invalid: expected at most 27"),
    ("benchmark.map=nowhere.csv", "error: map 'nowhere.csv'"),
])
def test_user_errors_are_one_line_without_traceback(tmp_path, override, message):
    proc = train("experiment=smoke", override, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1].startswith(message), proc.stderr[-1500:]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "run").exists()


def test_unknown_group_option_lists_only_real_options(tmp_path):
    proc = train("reward=foo", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path, check=False)
    assert "Could not find 'reward/foo'" in proc.stderr
    listed = proc.stderr.split("Available options in 'reward':")[1].split("Config search path")[0]
    assert listed.split() == ["error", "interest", "mu", "sigma"]


def test_policy_runs_other_fleet_sizes(smoke_run):
    """Egocentric observations + shared network: a 3-agent policy drives 1 or 5 vehicles."""
    for n in (1, 5):
        env = make_env("algae", agents=n, num_envs=4, max_steps=10)
        policy, cfg = load_policy(smoke_run, env)
        assert cfg["agents"] == 3
        result = summarise(rollout(env, policy, seed=123))
        assert result["collisions"] == 0 and 0 < result["nsor"] < 2


def test_gpytorch_backend_trains(tmp_path):
    """The gp group: gp=gpytorch trains with GPyTorch's exact inference and records it."""
    run = tmp_path / "run"
    train("experiment=smoke", "logger=csv", "experiment.episodes=4", "gp=gpytorch", "benchmark.scenario=open",
          f"hydra.run.dir={run}", cwd=tmp_path)
    cfg = checkpoint.load(run)["config"]
    assert cfg["gp"]["backend"] == "gpytorch" and cfg["benchmark"]["scenario"] == "open"


@pytest.mark.slow  # launches worker processes, each importing torch (make test-slow)
def test_joblib_multirun(tmp_path):
    train("-m", "hydra/launcher=joblib_local", "experiment=smoke", "logger=csv", "experiment.episodes=4",
          "agents=1,2", f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    done = sorted(p.parent.parent.name for p in (tmp_path / "sweep").glob("*/checkpoints/last.pt"))
    assert len(done) == 2


@pytest.mark.slow  # launches worker processes, each importing torch (make test-slow)
def test_submitit_local_launcher(tmp_path):
    """The SLURM launcher's code path through submitit's local executor (no cluster here)."""
    train("-m", "hydra/launcher=submitit_local_cpu", "experiment=smoke", "logger=csv", "experiment.episodes=4",
          "agents=1", f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    assert list((tmp_path / "sweep").glob("*/checkpoints/last.pt"))


def test_resume_refuses_to_change_the_experiment(tmp_path, smoke_run):
    for override in ("reward.kind=sigma", "agents=5", "benchmark=wqp"):
        proc = train(f"resume={smoke_run}", override, f"hydra.run.dir={tmp_path / 's'}", cwd=tmp_path, check=False)
        assert proc.returncode != 0
        assert "cannot be changed when resuming" in proc.stderr, proc.stderr[-1500:]


def test_buffer_smaller_than_a_batch_is_refused(tmp_path):
    proc = train("experiment=smoke", "algo.buffer_size=10", f"hydra.run.dir={tmp_path}", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "algo.buffer_size" in proc.stderr


@pytest.mark.slow  # ~2 min: trains, evaluates four planners and plans through the CLI (make test-slow)
def test_a_lake_of_ones_own_trains_evaluates_and_plans(tmp_path, smoke_run):
    """A 5 m obstacle mask (1 = land, semicolons, an island) resampled to 10 m cells with zones chosen on
    water: train, evaluate with all four planners, plan; the 58x38 policy refuses it."""
    fine = np.ones((60, 80), dtype=int)
    fine[4:-4, 6:-6] = 0
    fine[24:32, 36:48] = 1  # an island
    path = tmp_path / "pond.csv"
    np.savetxt(path, fine, fmt="%d", delimiter=";")
    lake = [f"benchmark.map={path}", "benchmark.water=0", "benchmark.map_cell_m=5", "benchmark.cell_m=10",
            "benchmark.move_m=20", "benchmark.zone_m=30", "benchmark.field_cell_m=20", "agents=2"]
    gp = ["gp.spacing_m=70", "gp.offset_m=30", "gp.lengthscale_m=100", "gp.lengthscale_min_m=5", "gp.lengthscale_max_m=100"]
    run = tmp_path / "run"
    out = train("experiment=smoke", "logger=csv", *lake, *gp, f"hydra.run.dir={run}", cwd=tmp_path).stdout
    assert "mission grid 30x40 cells (" in out and "1 islands" in out and "deployment zones chosen on water" in out
    res = tmp_path / "res"
    proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *lake, "benchmark.max_steps=10",
                           "planners=[dqn,lmpp,rwpp,pso]", f"checkpoint={run}", "episodes=2", "num_envs=2", f"out={res}"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    table = (res / "table.md").read_text()
    assert all(name in table for name in ("D-DQL", "LMPP", "RWPP", "EG-PSO"))
    log = tmp_path / "log.csv"
    subprocess.run([sys.executable, "-m", "lgpmarl.planning", str(run), str(log), "--steps", "4"], cwd=tmp_path,
                   check=True, capture_output=True, timeout=300)
    proc = subprocess.run([sys.executable, str(ROOT / "plan.py"), f"policy={run}", f"samples={log}",
                           f"out={tmp_path / 'plan'}"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and (tmp_path / "plan" / "plan.json").is_file(), proc.stderr[-3000:]
    proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *lake, "planners=[dqn]",
                           f"checkpoint={smoke_run}", "episodes=2", "num_envs=2", f"out={tmp_path / 'x'}"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "gp.spacing_m" in proc.stderr  # its local GPs, 2 km apart, do not fit a 400 m pond
