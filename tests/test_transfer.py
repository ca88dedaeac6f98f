"""The transfer study: a window policy flown on a lake it was not trained on, beside one trained there."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lgpmarl.studies import transfer

ROOT = Path(__file__).resolve().parents[1]
ELLIPSE = ["benchmark.map=" + str(ROOT / "examples" / "lakes" / "ellipse40x30.csv"), "benchmark.cell_m=290",
           "benchmark.scenario=open"]


def smoke(tmp_path: Path, name: str, *args: str) -> Path:
    run = tmp_path / name
    env = dict(os.environ, WANDB_MODE="offline", HYDRA_FULL_ERROR="1")
    subprocess.run([sys.executable, str(ROOT / "train.py"), "experiment=smoke", "logger=csv", "agents=2",
                    "benchmark=wqp", *args, f"hydra.run.dir={run}"], cwd=tmp_path, env=env, check=True,
                   capture_output=True, timeout=600)
    return run / "checkpoints" / "best.pt"


def test_a_window_policy_flies_on_another_lake_beside_one_trained_there(tmp_path):
    source = smoke(tmp_path, "window", "observation=window", "model=window")
    there = smoke(tmp_path, "ellipse", *ELLIPSE)
    out = tmp_path / "transfer"
    rows = transfer.main(["--policy", str(source), "--lake", str(there), "--episodes", "3", "--num-envs", "3",
                          "--threads", "1", "--out", str(out)])
    (r,) = rows
    assert r["lake"] == "ellipse40x30" and r["cell_m"] == 290 and r["water_cells"] > 100
    assert len(r["trained_there"]) == len(r["transferred"]) == 3
    assert r["gap"] == pytest.approx((r["transferred"][2] - r["trained_there"][2]) / r["trained_there"][2])
    assert r["best_baseline"] in ("EG-PSO", "LMPP")
    assert json.loads((out / "summary.json").read_text())["lakes"] == rows
    assert "| ellipse40x30 |" in (out / "table.md").read_text()
    # Both flew the trained-there lake's missions: its folder holds both and the baselines.
    summary = json.loads((out / "ellipse40x30_wqp" / "summary.json").read_text())
    assert len([label for label in summary["planners"] if label.startswith("D-DQL")]) == 2

    with pytest.raises(SystemExit):  # a centred policy is tied to its map
        transfer.main(["--policy", str(there), "--lake", str(there), "--out", str(tmp_path / "no")])
