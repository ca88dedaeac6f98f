"""The path-or-model replay: it flies evaluate.py's missions and reproduces each planner's online maps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import TEST_SEED, evaluate_policy
from lgpmarl.planners import make_planner
from lgpmarl.studies import swap

pytestmark = pytest.mark.usefixtures("one_thread")

POLICY = Path(__file__).resolve().parents[1] / "policies" / "wqp_paper_n1_mu_s0.pt"


def test_replay_reproduces_the_online_maps_and_scores_evaluates_missions(tmp_path, lake) -> None:
    out = tmp_path / "swap"
    summary = swap.main(["--checkpoint", str(POLICY), "--episodes", "4", "--batch", "4", "--out", str(out)])
    # Each planner's samples replayed into the model it flew with give its online maps exactly.
    assert summary["replay_gap"] == {"D-DQL (wqp_paper_n1_mu_s0.pt)": 0.0, "EG-PSO": 0.0}
    # EG-PSO scored on its own model is evaluate.py's EG-PSO on the same held-out missions.
    env = IPPEnv("wqp", scenario="paper", agents=1, num_envs=4, lake=lake, model="global")
    pso = evaluate_policy(env, make_planner("pso", env, seed=0), "EG-PSO", 4, TEST_SEED)
    for point in ("33%", "66%", "100%"):
        assert summary["nsor"]["EG-PSO | global GP"][point]["mean"] == pytest.approx(pso.at("nsor", point).mean(), abs=1e-6)
    # Every path in every model, each pair tested; the files hold the same.
    assert set(summary["nsor"]) == {f"{p} | {m}" for p in summary["replay_gap"] for m in swap.MODELS}
    pair = summary["paired"]["D-DQL (wqp_paper_n1_mu_s0.pt) | local GPs"]["EG-PSO | local GPs"]["100%"]
    assert set(pair) == {"p_value", "mean_difference"}
    assert json.loads((out / "summary.json").read_text()) == summary
    table = (out / "table.md").read_text()
    assert "| EG-PSO |" in table and table.count(" * |") == 2


def test_each_fusion_is_a_model_of_its_own(tmp_path) -> None:
    """--fusions replays into the local GPs once per fusion; the policy's own one comes first and
    reproduces its flight; the informed fusion maps one vehicle's smooth-field samples better."""
    summary = swap.main(["--checkpoint", str(POLICY), "--fusions", "informed", "--episodes", "4", "--batch", "4",
                         "--out", str(tmp_path / "swap")])
    assert summary["models"] == ["local GPs (paper)", "local GPs (informed)", "global GP"]
    assert summary["replay_gap"]["D-DQL (wqp_paper_n1_mu_s0.pt)"] == 0.0
    label = "D-DQL (wqp_paper_n1_mu_s0.pt)"
    paper, informed = (summary["nsor"][f"{label} | local GPs ({f})"]["33%"]["mean"] for f in ("paper", "informed"))
    assert informed < paper
    assert "| local GPs (paper) 33 / 66 / 100 % | local GPs (informed)" in (tmp_path / "swap" / "table.md").read_text()


def test_policies_of_different_benchmarks_are_refused_before_any_flight() -> None:
    from lgpmarl.checkpoint import load

    states = {str(p): load(p) for p in (POLICY, POLICY.with_name("algae_paper_n1_mu_s0.pt"))}
    with pytest.raises(ValueError, match="different benchmarks"):
        swap.fly(states, ["pso"], episodes=1, seed=0, batch=1)
