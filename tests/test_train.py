"""train.py through the real CLI: smoke training, checkpoints, resume, bad configs, sweeps, logging."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lgpmarl import checkpoint
from lgpmarl.dqn import load_policy
from lgpmarl.env import make_env
from lgpmarl.evaluation import rollout, summarise

ROOT = Path(__file__).resolve().parents[1]


def train(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ, WANDB_MODE="offline", HYDRA_FULL_ERROR="1")
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"train.py {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """One complete smoke run with the default (wandb offline) logger."""
    out = tmp_path_factory.mktemp("smoke")
    train("experiment=smoke", f"hydra.run.dir={out / 'run'}", cwd=out)
    return out / "run"


def test_smoke_run_writes_checkpoints_and_figures(smoke_run):
    state = checkpoint.load(smoke_run)
    assert state["counters"]["episodes"] == 8
    assert state["counters"]["updates"] > 0
    assert (smoke_run / "checkpoints" / "best.pt").is_file()
    assert list((smoke_run / "figures").glob("eval_mission_*.png"))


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


def test_checkpoint_from_before_the_observation_settings_reads_as_the_papers(tmp_path, smoke_run):
    state = checkpoint.load(smoke_run)
    for key in checkpoint.PAPER_OBSERVATION:
        del state["config"]["model"][key]
    checkpoint.save(tmp_path / "old.pt", state)
    model = checkpoint.load(tmp_path / "old.pt")["config"]["model"]
    assert {k: model[k] for k in checkpoint.PAPER_OBSERVATION} == {"view": "map", "trail": 0, "coverage": False}
    with pytest.raises(checkpoint.CheckpointError, match="trained on observations"):
        load_policy(tmp_path / "old.pt", make_env("algae", agents=3, num_envs=2))  # the smoke net saw more


def test_corrupt_checkpoint_fails_clearly(tmp_path, smoke_run):
    bad = tmp_path / "run" / "checkpoints"
    bad.mkdir(parents=True)
    (bad / "last.pt").write_bytes((smoke_run / "checkpoints" / "last.pt").read_bytes()[:1000])
    proc = train(f"resume={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 's'}", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "corrupt" in proc.stderr
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nowhere")


def test_mismatched_checkpoint_fails_clearly(smoke_run):
    state = checkpoint.load(smoke_run)
    with pytest.raises(checkpoint.CheckpointError, match="model"):
        checkpoint.check_compatible(state["config"], {**state["config"], "model": {"name": "paper"}})
    wrong_map = make_env("algae", agents=3, num_envs=2, map_name="150x121")
    with pytest.raises(checkpoint.CheckpointError, match="does not fit"):
        load_policy(smoke_run, wrong_map)


def test_policy_needs_the_observations_it_was_trained_on(smoke_run):
    kinds = ({"trail": 0}, {"view": "map"}, {"coverage": False})
    for env in (make_env("algae", agents=3, num_envs=2, **kind) for kind in kinds):
        with pytest.raises(checkpoint.CheckpointError, match="trained on observations"):
            load_policy(smoke_run, env)


@pytest.mark.parametrize("override, key", [
    ("agents=0", "agents"), ("algo.lr=-1", "algo.lr"), ("reward=foo", "reward"),
    ("algo.gamma=2", "algo.gamma"), ("algo.typo=1", "typo"),
])
def test_bad_config_fails_at_start_up(tmp_path, override, key):
    proc = train("experiment=smoke", override, f"hydra.run.dir={tmp_path}", cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert key in proc.stderr, proc.stderr[-2000:]
    assert not (tmp_path / "checkpoints").exists()


def test_policy_runs_other_fleet_sizes(smoke_run):
    """Egocentric observations + shared network: a 3-agent policy drives 1 or 5 vehicles."""
    for n in (1, 5):
        env = make_env("algae", agents=n, num_envs=4, max_steps=10)
        policy, cfg = load_policy(smoke_run, env)
        assert cfg["agents"] == 3
        result = summarise(rollout(env, policy, seed=123))
        assert result["collisions"] == 0 and 0 < result["nsor"] < 2


def test_joblib_multirun(tmp_path):
    train("-m", "hydra/launcher=joblib_local", "experiment=smoke", "logger=csv", "experiment.episodes=4",
          "agents=1,2", f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    done = sorted(p.parent.parent.name for p in (tmp_path / "sweep").glob("*/checkpoints/last.pt"))
    assert len(done) == 2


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
