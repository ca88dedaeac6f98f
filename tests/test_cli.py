"""Bad input at every entry point: one line on stderr, exit code 2, no traceback, no folder left behind."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lgpmarl.cli import EXIT_USER

ROOT = Path(__file__).resolve().parents[1]


def run(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["WANDB_MODE"] = "offline"
    return subprocess.run([sys.executable, str(ROOT / script), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def assert_one_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    assert proc.returncode == EXIT_USER, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if "pond" not in p.name)


def test_a_negative_seed_stops_train_at_start_up(tmp_path):
    proc = run("train.py", "experiment=smoke", "seed=-5", cwd=tmp_path)
    assert_one_line(proc, "config key 'seed' = -5")
    assert leftovers(tmp_path) == []  # no outputs/<date>/<time>_... folder


@pytest.mark.parametrize("override, needle", [
    ("seed=-60", "config key 'seed' = -60"),
    ("episodes=0", "config key 'episodes' = 0"),
    ("agents=0", "config key 'agents' = 0"),
    ("agents=abc", "config key 'agents'"),
    ("benchmark=nope", "benchmark/nope"),
])
def test_evaluate_refuses_bad_config_in_one_line(tmp_path, override, needle):
    proc = run("evaluate.py", override, f"out={tmp_path / 'res'}", cwd=tmp_path)
    assert_one_line(proc, needle)
    assert leftovers(tmp_path) == []  # no <out>/.hydra_run


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_evaluate_on_a_missing_cuda_device(tmp_path):
    proc = run("evaluate.py", "device=cuda", "episodes=2", f"out={tmp_path / 'res'}", cwd=tmp_path)
    assert_one_line(proc, "CUDA is not available")
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("body, needle", [
    ("0 0 0 0\n0 1 1 0\n0 1 1\n0 0 0 0\n", "line 3: 3 values where line 1 has 4"),
    ("0 0 0 0 0\n0 0 0 0 0\n0 0 1 0 0\n0 0 0 0 0\n0 0 0 0 0\n", "no water cell has a move"),
])
def test_evaluate_refuses_a_bad_map_in_one_line(tmp_path, body, needle):
    (tmp_path / "pond.csv").write_text(body)
    proc = run("evaluate.py", f"benchmark.map={tmp_path / 'pond.csv'}", "benchmark.cell_m=290",
               f"out={tmp_path / 'res'}", cwd=tmp_path)
    line = assert_one_line(proc, needle)
    assert "[[2, 2]]" not in line and "[[2,2]]" not in line  # no zone hint that fails the same way
    assert leftovers(tmp_path) == []


def test_a_pond_without_its_scale_names_the_key(tmp_path):
    """The fleet's pond flown at the paper's distances (580 m moves on 2 m cells): one line naming scale=auto."""
    fleet = ROOT / "examples" / "fleet"
    pond = [f"benchmark.map={fleet / 'pond_obstacles_94x215.csv'}", "benchmark.water=0",
            f"benchmark.georef={fleet / 'pond_latlon_95x216.csv'}"]
    for script in ("train.py", "evaluate.py"):
        extra = ["experiment=smoke"] if script == "train.py" else [f"out={tmp_path / 'res'}"]
        proc = run(script, *pond, *extra, cwd=tmp_path)
        assert_one_line(proc, "no water is left on cells of 290 m", "benchmark.scale=auto")
    assert leftovers(tmp_path) == []


def test_auto_scale_without_the_files_cell_size_names_the_keys(tmp_path):
    grid = np.zeros((20, 20), dtype=int)
    grid[2:-2, 2:-2] = 1
    np.savetxt(tmp_path / "pond.csv", grid, fmt="%d")
    proc = run("train.py", f"benchmark.map={tmp_path / 'pond.csv'}", "benchmark.scale=auto", "experiment=smoke",
               cwd=tmp_path)
    assert_one_line(proc, "benchmark.scale=auto needs the size of map", "benchmark.map_cell_m", "benchmark.georef")
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("script", ["train.py", "evaluate.py", "plan.py"])
def test_a_mistyped_value_is_one_line_with_the_same_exit_code(tmp_path, script):
    proc = run(script, "agents=abc" if script != "plan.py" else "steps=abc", cwd=tmp_path)
    assert_one_line(proc, "config key")
    assert leftovers(tmp_path) == []


def test_plan_refuses_a_one_cell_step(tmp_path):
    (tmp_path / "log.csv").write_text("step,vehicle,row,col,value\n0,0,20,10,0.1\n1,0,19,10,0.2\n")
    proc = run("plan.py", "policy=algae_paper_n1_mu_s0", f"samples={tmp_path / 'log.csv'}",
               f"out={tmp_path / 'plan'}", cwd=tmp_path)
    line = assert_one_line(proc, "from (20, 10) at step 0 to (19, 10)", "one move of 2 cells")
    assert "np.int64" not in line
    assert not (tmp_path / "plan").exists()


@pytest.mark.slow  # trains a smoke run through the CLI (make test-slow)
def test_resuming_leaves_no_session_folder(tmp_path):
    """A resumed run writes to its own folder: Hydra's session folder (outputs/<date>/...) goes away,
    also when the run is already complete."""
    run_dir = tmp_path / "run"
    proc = run("train.py", "experiment=smoke", "logger=csv", "experiment.episodes=4", f"hydra.run.dir={run_dir}",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = run("train.py", f"resume={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0 and "already complete" in proc.stdout, proc.stderr[-2000:]
    assert not (tmp_path / "outputs").exists()
    proc = run("train.py", f"resume={run_dir}", "reward=sigma", cwd=tmp_path)  # a refused resume
    assert_one_line(proc, "cannot be changed when resuming")
    assert not (tmp_path / "outputs").exists()
