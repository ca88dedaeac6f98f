"""The learning check (slow, `make test-slow`): `make train`'s recipe must beat the best baseline.

Trains 3 agents on algae as `make train` does (experiment=quick, ~10 minutes on 2 cores), then flies
the run's policy (its best.pt) and every baseline on the same 100 held-out missions: the policy's mean
final nSoR must be lower than each baseline's, with a Wilcoxon signed-rank p < 0.05.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ("LMPP", "RWPP", "EG-PSO", "RHP")


@pytest.mark.slow
def test_quick_training_beats_every_baseline(tmp_path):
    run = tmp_path / "quick"
    subprocess.run([sys.executable, str(ROOT / "train.py"), "agents=3", "reward=mu", "benchmark=algae",
                    "experiment=quick", "logger=csv", "logger.progress=false", f"hydra.run.dir={run}"],
                   check=True, cwd=tmp_path, env=dict(os.environ), timeout=3600)
    summary = evaluate(EvalConfig(benchmark=BenchmarkConfig(name="algae"), agents=3,
                                  planners=["dqn", "lmpp", "rwpp", "pso", "rhp"], checkpoint=str(run),
                                  episodes=100, out=str(tmp_path / "eval")))
    final = {label: row["100%"]["nsor"]["mean"] for label, row in summary["planners"].items()}
    print("final nSoR on 100 held-out algae missions: " + ", ".join(f"{k} {v:.3f}" for k, v in final.items()))
    for baseline in BASELINES:
        test = summary["paired"]["D-DQL"][baseline]["100%"]
        assert test["mean_difference"] < 0 and test["p_value"] < 0.05, (baseline, final, test)
