"""evaluate.py end to end, pairing of missions across planners, and bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from runs import evaluate

from lgpmarl.config import ModelConfig, ObservationConfig
from lgpmarl.dqn import make_fleet_policy, make_qnet, make_renderer
from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import (
    TEST_SEED,
    PlannerResult,
    checkpoint_labels,
    eval_batch,
    paired_tests,
    policy_label,
    policy_name,
    read_final,
    run_missions,
    summarise,
    summarise_missions,
    write_final_csv,
)
from lgpmarl.metrics import METRIC_KEYS
from lgpmarl.planners import make_planner

ROOT = Path(__file__).resolve().parents[1]


def test_every_planner_gets_the_same_missions():
    fields, starts = [], []
    for name, model in (("lmpp", "local"), ("rwpp", "local"), ("pso", "global")):
        env = IPPEnv("wqp", agents=2, num_envs=3, max_steps=4, model=model, seed=TEST_SEED)
        m = run_missions(env, make_planner(name, env, seed=0), TEST_SEED + 5)
        fields.append(m.fields)
        starts.append(m.td["agents", "position"][:, 0])
    for f, s in zip(fields[1:], starts[1:], strict=True):
        assert torch.equal(f, fields[0]) and torch.equal(s, starts[0])


@pytest.mark.parametrize("benchmark", ["wqp", "algae"])
def test_held_out_missions_do_not_depend_on_the_batch_size(benchmark):
    """Mission seed s draws the same field and start cells in a batch of 2 or of 5."""
    def missions(num_envs: int, first: int):
        env = IPPEnv(benchmark, agents=3, num_envs=num_envs, max_steps=2, seed=0)
        m = run_missions(env, make_planner("lmpp", env, seed=0), first)
        return m.fields, m.td["agents", "position"][:, 0]

    five = missions(5, TEST_SEED)
    pairs = [missions(2, TEST_SEED), missions(2, TEST_SEED + 2)]
    for i, (fields, starts) in enumerate(pairs):
        assert torch.equal(fields, five[0][2 * i:2 * i + 2]) and torch.equal(starts, five[1][2 * i:2 * i + 2])
    assert not torch.equal(five[0][0], five[0][1])


def test_an_evaluation_in_batches_summarises_the_same_missions():
    """The in-training evaluation: 5 missions, 2 at a time, as one batch of 5 (fields, nSoR, returns)."""
    def env(num_envs: int) -> IPPEnv:
        return IPPEnv("algae", agents=2, num_envs=num_envs, max_steps=4, seed=0)

    whole, small = env(5), env(2)
    renderer = make_renderer(whole.lake, ObservationConfig())
    greedy = make_fleet_policy(renderer, make_qnet(renderer, ModelConfig()))  # an untrained net: deterministic
    one = run_missions(whole, greedy, TEST_SEED)
    result, first = summarise_missions(small, greedy, TEST_SEED, 5)
    expected = summarise(one.td)
    final = one.td.get(("next", "nsor"))[:, -1].double()
    assert result.pop("nsor_se") == pytest.approx(float(final.std() / 5 ** 0.5), rel=1e-6)
    assert result.keys() == expected.keys()
    for k, v in expected.items():
        assert result[k] == pytest.approx(v, rel=1e-5, abs=1e-6), k
    assert first.td.shape[0] == 1 and torch.equal(first.fields[0], one.fields[0])


def test_checkpoint_labels_are_distinct_and_short():
    assert checkpoint_labels(["/x/a/run", "/x/b/run"]) == {"/x/a/run": "a/run", "/x/b/run": "b/run"}
    assert checkpoint_labels(["/x/s0", "/x/s1"]) == {"/x/s0": "s0", "/x/s1": "s1"}
    assert checkpoint_labels(["/x/run/checkpoints/best.pt", "/x/run/checkpoints/last.pt"]) == {
        "/x/run/checkpoints/best.pt": "best.pt", "/x/run/checkpoints/last.pt": "last.pt"}


def test_a_policy_label_reads_back_its_name():
    assert policy_label() == "D-DQL" and policy_label("a/run (2)") == "D-DQL (a/run (2))"
    for name in ("", "s0", "best.pt", "a/run (2)"):
        assert policy_name(policy_label(name or None)) == name
    assert [policy_name(label) for label in ("EG-PSO", "LMPP", "D-DQL(s0)", "D-DQL (s0")] == [None] * 4


def test_evaluate_end_to_end_writes_every_file(tmp_path):
    out = tmp_path / "res"
    proc = evaluate("benchmark=wqp", "agents=2", "planners=[lmpp,rwpp,pso]", "episodes=6", "num_envs=3",
                    "benchmark.max_steps=6", f"out={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("metrics.csv", "final.csv", "summary.json", "table.md", "error_vs_distance.png", "final_error_box.png",
                 "paths.png", "local_gp.png", "mission.gif"):
        assert (out / name).is_file(), name
    from PIL import Image

    with Image.open(out / "mission.gif") as gif:  # one frame per step, the start included
        assert gif.n_frames == 7
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["planners"]) == {"LMPP", "RWPP", "EG-PSO"}
    assert summary["planners"]["LMPP"]["missions"] == 6
    assert summary["planners"]["LMPP"]["collisions_total"] == 0
    assert set(summary["wilcoxon"]["against"]) | {summary["wilcoxon"]["best"]} == {"LMPP", "RWPP", "EG-PSO"}
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 6 * 7  # header + planners x missions x (steps + start)
    assert "**" in (out / "table.md").read_text()
    # where the final error lies: the bands add up to the pooled final nSoR of the missions in metrics.csv
    final = [r.split(",") for r in rows[1:] if r.split(",")[0] == "LMPP" and r.split(",")[2] == "6"]
    sor, nsor = (np.array([float(r[4 + METRIC_KEYS.index(k)]) for r in final]) for k in ("sor", "nsor"))
    np.testing.assert_allclose(read_final(out / "final.csv")["LMPP"], nsor)  # final.csv: the last step's rows
    shares = summary["planners"]["LMPP"]["error_by_sigma"]
    assert shares["pooled_nsor"] == pytest.approx(sor.sum() / (sor / nsor).sum(), rel=1e-4)
    bands = [v for k, v in shares.items() if k != "pooled_nsor"]
    assert sum(b["error"] for b in bands) == pytest.approx(shares["pooled_nsor"])
    assert sum(b["cells"] for b in bands) == pytest.approx(1) and sum(b["field"] for b in bands) == pytest.approx(1)
    assert "Where the final error lies" in (out / "table.md").read_text()


@pytest.mark.parametrize("args, message", [
    (["planners=[dqn]", "checkpoint=/nowhere"], "no checkpoint"),
    (["planners=[dqn]"], "checkpoint"),
    (["planners=[astar]"], "planners"),
    (["episodes=0"], "episodes"),
    (["fusion=mean"], "fusion"),
    (["fit=newton"], "fit"),
])
def test_bad_input_fails_before_any_work(tmp_path, args, message):
    proc = evaluate(*args, f"out={tmp_path / 'res'}", cwd=tmp_path)
    assert proc.returncode != 0
    assert message in proc.stderr + proc.stdout
    assert not (tmp_path / "res" / "metrics.csv").exists()


def test_grid_holds_the_papers_cells():
    from lgpmarl.studies.reproduce import PAPER

    assert set(PAPER) == {(b, n) for b in ("wqp", "algae") for n in (1, 2, 3)}


def test_a_grid_run_of_some_cells_keeps_the_other_cells_of_its_folder(tmp_path):
    """Rerunning the 3-vehicle cells updates them in the folder's table; cells of other settings go,
    and an unreadable summary is kept aside, not lost. A cell run before RHP joined the baselines
    shows "-" in its column, the other columns in line."""
    from lgpmarl.studies.reproduce import BASELINES, earlier_cells, merge_cells, table

    settings = {"scenario": "open", "reward": "mu", "episodes": 300, "seed": 0, "num_envs": 50}
    other = {**settings, "seed": 1}

    def cell(mean: float, s: dict, flown: tuple[str, ...] = BASELINES) -> dict:
        return {"settings": s, "policies": [], "verdict": {}, "planners": {b: {"100%": {"nsor": {"mean": mean}}}
                                                                           for b in flown}}

    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"algae_n3": cell(0.9, settings), "wqp_n1": cell(0.1, settings, BASELINES[:3]),
                                "algae_n1": cell(0.5, other), "wqp_n2": {"planners": {}}}))
    earlier = earlier_cells(path, settings)
    assert set(earlier) == {"algae_n3", "wqp_n1"}
    merged = merge_cells(earlier, {"algae_n3": cell(0.3, settings), "wqp_n3": cell(0.2, settings)})
    assert list(merged) == ["wqp_n1", "wqp_n3", "algae_n3"]
    head, rule, *rows = table(merged).splitlines()
    assert head.split(" | ")[4:8] == list(BASELINES)
    assert rows == ["| wqp | 1 | - | - | 0.10 | 0.10 | 0.10 | - | - | - | - | - | - |",
                    "| wqp | 3 | - | - | 0.20 | 0.20 | 0.20 | 0.20 | - | - | - | - | - |",
                    "| algae | 3 | - | - | 0.30 | 0.30 | 0.30 | 0.30 | - | - | - | - | - |"]
    assert {line.count("|") for line in (head, rule, *rows)} == {14}

    path.write_text("{ truncated")
    assert earlier_cells(path, settings) == {}
    assert (tmp_path / "summary.json.bad").read_text() == "{ truncated"


@pytest.mark.parametrize("folder", sorted(p.parent.name for p in (ROOT / "results").glob("grid*/summary.json")))
def test_each_committed_grid_table_is_its_summary_rendered(folder):
    """``make reproduce``'s tables come from their cells' data, so a committed folder's table.md is its summary's."""
    from lgpmarl.studies.reproduce import header, table

    cells = json.loads((ROOT / "results" / folder / "summary.json").read_text())
    rendered = header(next(iter(cells.values()))["settings"]) + table(cells)
    assert rendered == (ROOT / "results" / folder / "table.md").read_text()


def test_policies_with_the_same_gp_settings_do_not_warn(tmp_path, recwarn):
    """A checkpoint saved before ``gp.backend`` existed has the same GP settings as one with its default."""
    from lgpmarl.config import BenchmarkConfig, EvalConfig
    from lgpmarl.evaluation import evaluate as run_evaluation

    old, new = (ROOT / "policies" / f"algae_paper_n3_{r}_s0.pt" for r in ("mu", "sigma"))
    assert "backend" not in torch.load(old, weights_only=False)["config"]["gp"]
    assert "backend" in torch.load(new, weights_only=False)["config"]["gp"]
    run_evaluation(EvalConfig(benchmark=BenchmarkConfig(name="algae", max_steps=4), agents=3, planners=["dqn"],
                              checkpoint=[str(old), str(new)], episodes=2, out=str(tmp_path)))
    assert not [w for w in recwarn if "GP settings" in str(w.message)]


def test_fusion_override_changes_the_local_gps_only(tmp_path):
    """``fusion=informed`` flies the policy and the lawn mower on the informed fusion; EG-PSO's global
    GP has no fusion and keeps its row; the table says which fusion it used."""
    from lgpmarl.config import BenchmarkConfig, EvalConfig
    from lgpmarl.evaluation import evaluate as run_evaluation

    runs = {}
    for fusion in (None, "informed"):
        out = tmp_path / str(fusion)
        runs[fusion] = run_evaluation(EvalConfig(
            benchmark=BenchmarkConfig(name="wqp", max_steps=8), agents=1, planners=["dqn", "lmpp", "pso"],
            checkpoint=str(ROOT / "policies" / "wqp_paper_n1_mu_s0.pt"), episodes=3, fusion=fusion, out=str(out)))
        runs[fusion]["table"] = (out / "table.md").read_text().splitlines()[0]
    nsor = {f: {p: r["planners"][p]["100%"]["nsor"]["mean"] for p in ("D-DQL", "LMPP", "EG-PSO")} for f, r in runs.items()}
    assert nsor["informed"]["EG-PSO"] == nsor[None]["EG-PSO"]
    assert nsor["informed"]["D-DQL"] != nsor[None]["D-DQL"] and nsor["informed"]["LMPP"] != nsor[None]["LMPP"]
    assert "fused 'informed'" in runs["informed"]["table"] and "fused" not in runs[None]["table"]


def test_reward_table_holds_one_row_per_policy_beside_the_papers_sigma(tmp_path):
    from lgpmarl.config import BenchmarkConfig, EvalConfig
    from lgpmarl.evaluation import evaluate as run_evaluation
    from lgpmarl.studies import policies
    from lgpmarl.studies.figures import reward_table, reward_verdicts

    index = policies.read_index(ROOT / "policies")
    names = ["algae_paper_n3_mu_s0", "algae_paper_n3_sigma_s0"]
    summary = run_evaluation(EvalConfig(benchmark=BenchmarkConfig(name="algae", max_steps=4), agents=3,
                                        planners=["dqn"], episodes=6, out=str(tmp_path),
                                        checkpoint=[str(ROOT / "policies" / index[n]["file"]) for n in names]))
    rows = [r for r in reward_table({"algae_paper_n3": (names, summary)}, index).splitlines() if r.startswith("| algae")]
    assert [r.split(" | ")[1] for r in rows] == names
    assert [r.split(" | ")[-1] for r in rows] == ["0.235 |", "0.104 |"]  # the paper's table of final uncertainty
    best = summary["wilcoxon"]["best"]
    assert sum(" | best | " in r for r in rows) == 1 and names[0 if "mu" in best else 1] in next(r for r in rows if " | best | " in r)
    (verdict,) = [r.split(" | ") for r in reward_verdicts({0: {"algae_paper_n3": (names, summary)}}, index).splitlines()
                  if r.startswith("| algae")]
    labels = list(summary["planners"])
    p = summary["paired"][labels[0]][labels[1]]["100%"]
    mu_lower = p["p_value"] < 0.05 and p["mean_difference"] < 0
    assert verdict[1:3] == ["algae_paper_n3_mu_s0", f"algae_paper_n3_sigma_s0 ({index[names[1]]['missions_total']})"]
    assert verdict[-2:] == ["mu ~50 % lower (p < 0.05)", "yes |" if mu_lower else "no |"]  # the paper's verdict, and ours beside it


def test_a_reward_verdict_stands_only_where_every_evaluation_stream_gives_it():
    from lgpmarl.studies import policies
    from lgpmarl.studies.figures import reward_verdicts

    index = policies.read_index(ROOT / "policies")
    names = ["wqp_paper_n2_mu_s0", "wqp_paper_n2_sigma_s0"]  # the paper: no significant difference

    def stream(mu: float, sigma: float, p: float) -> dict:
        planners = {"D-DQL (mu)": {"100%": {"nsor": {"mean": mu}}}, "D-DQL (sigma)": {"100%": {"nsor": {"mean": sigma}}}}
        paired = {"D-DQL (sigma)": {"D-DQL (mu)": {"100%": {"p_value": p, "mean_difference": sigma - mu}}}}
        return {"wqp_paper_n2": (names, {"planners": planners, "paired": paired})}

    def row(streams: dict) -> list[str]:
        (line,) = [r for r in reward_verdicts(streams, index).splitlines() if r.startswith("| wqp")]
        return line.strip("| ").split(" | ")

    both = row({0: stream(0.075, 0.071, 0.009), 1: stream(0.078, 0.070, 0.001)})
    assert both[3:] == ["0.075 / 0.071 (-6 %), p 0.009", "0.078 / 0.070 (-11 %), p 0.001", "sigma lower",
                        "no significant difference", "no"]
    split = row({0: stream(0.075, 0.071, 0.009), 1: stream(0.072, 0.073, 0.8)})
    assert split[5:] == ["differs: sigma lower / no significant difference", "no significant difference", "on 1 of 2 seeds"]
    level = row({0: stream(0.072, 0.073, 0.8), 1: stream(0.074, 0.073, 0.3)})
    assert level[5:] == ["no significant difference", "no significant difference", "yes"]


def test_the_reward_comparison_compares_both_rewards_at_the_papers_budget_and_can_take_sigma_from_elsewhere(tmp_path):
    from lgpmarl.studies import policies
    from lgpmarl.studies.figures import reward_pair, reward_policies

    index, files = reward_policies(policies.POLICY_DIR)
    assert {(e["benchmark"], e["agents"], e["reward"]) for e in index.values()} == {
        (b, n, r) for b in ("wqp", "algae") for n in (1, 2, 3) for r in ("mu", "sigma")}
    assert {e["missions_total"] for e in index.values()} == {10000}  # the paper's budget, for both rewards
    cell = sorted(n for n in index if n.startswith("wqp_paper_n3_"))  # mu seeds 0-2, sigma seed 0
    assert reward_pair(cell, index) == ("wqp_paper_n3_mu_s0", "wqp_paper_n3_sigma_s0")  # the same training seed

    name = "wqp_paper_n1_sigma_s0"
    shutil.copyfile(files[name], tmp_path / files[name].name)
    policies.reindex(tmp_path)
    index, files = reward_policies(policies.POLICY_DIR, tmp_path)
    assert [n for n, e in index.items() if e["reward"] == "sigma"] == [name] and files[name].parent == tmp_path
    assert all(files[n].parent == policies.POLICY_DIR for n, e in index.items() if e["reward"] == "mu")


def test_a_paired_test_of_300_missions_all_one_way_keeps_its_tiny_p_value() -> None:
    # float32 metrics, as the rollouts give them: the p-value (~5e-51) must not underflow to 0.
    rng = np.random.default_rng(0)
    low = rng.uniform(0.1, 0.2, (300, 4)).astype(np.float32)
    results = [PlannerResult(label, {"nsor": x}, np.zeros(300), {}) for label, x in (("a", low), ("b", low + 0.5))]
    p = paired_tests(results)["a"]["b"]["100%"]["p_value"]
    assert 0 < p < 1e-45


def test_final_csv_gives_each_missions_last_step(tmp_path):
    rng = np.random.default_rng(0)
    results = [PlannerResult(label, {k: rng.random((4, 6)) for k in METRIC_KEYS}, np.zeros(4), {})
               for label in ("D-DQL", "LMPP")]
    write_final_csv(results, tmp_path / "final.csv")
    for key in METRIC_KEYS:
        final = read_final(tmp_path / "final.csv", key)
        for r in results:
            np.testing.assert_allclose(final[r.label], r.metrics[key][:, -1], rtol=1e-5)


def test_a_large_lake_evaluates_fewer_missions_at_once():
    assert eval_batch(50, 300, 827) == 50  # the paper's map: num_envs
    assert eval_batch(50, 300, 6636) == 20  # 150x121: capped by the water cells
    assert eval_batch(50, 7, 827) == 7 and eval_batch(50, 300, 10**7) == 1
