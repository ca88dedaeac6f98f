"""The entry points run as a user runs them, in a subprocess: shared by the tests that train."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def train(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    """``train.py *args`` (wandb offline); with ``check``, a failure raises with the run's output."""
    env = dict(os.environ, WANDB_MODE="offline", HYDRA_FULL_ERROR="1")
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"train.py {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def evaluate(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``evaluate.py *args``, its output captured (the caller checks its return code)."""
    return subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env=dict(os.environ, HYDRA_FULL_ERROR="1"))


def smoke(tmp_path: Path, name: str, *args: str) -> Path:
    """A csv-logged ``experiment=smoke`` run with ``args`` in ``tmp_path / name``; returns its run dir."""
    run = tmp_path / name
    train("experiment=smoke", "logger=csv", *args, f"hydra.run.dir={run}", cwd=tmp_path)
    return run


def respaced_policy(name: str, folder: Path, spacing_m: float = 1450.0) -> Path:
    """``folder`` (made) holding the seek policy ``name`` as ``spacing.pt``, its local GPs every ``spacing_m``
    (a policy of another model than the defaults), indexed."""
    from lgpmarl import checkpoint
    from lgpmarl.studies import policies

    folder.mkdir()
    state = checkpoint.load(policies.SEEK_DIR / f"{name}.pt")
    state["config"]["gp"]["spacing_m"] = spacing_m
    checkpoint.save(folder / "spacing.pt", state)
    policies.reindex(folder)
    return folder
