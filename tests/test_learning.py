"""The learning check (slow, `make test-slow`): experiment=quick must beat the random wanderer.

Trains 3 agents on algae for ~15 minutes on 2 cores, then evaluates the greedy policy and the
random wanderer on the same 50 held-out missions.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_quick_training_beats_random_wanderer(tmp_path):
    run = tmp_path / "quick"
    subprocess.run([sys.executable, str(ROOT / "train.py"), "agents=3", "reward=mu", "benchmark=algae",
                    "experiment=quick", "logger=csv", "logger.progress=false", f"hydra.run.dir={run}"],
                   check=True, cwd=tmp_path, env=dict(os.environ), timeout=3600)
    summary = evaluate(EvalConfig(benchmark=BenchmarkConfig(name="algae"), agents=3, planners=["dqn", "rwpp"], checkpoint=str(run),
                                  episodes=50, out=str(tmp_path / "eval")))
    dqn = summary["planners"]["D-DQL"]["100%"]["nsor"]["mean"]
    rwpp = summary["planners"]["RWPP"]["100%"]["nsor"]["mean"]
    print(f"final nSoR on 50 held-out algae missions: D-DQL {dqn:.3f}, RWPP {rwpp:.3f}")
    assert dqn < rwpp
