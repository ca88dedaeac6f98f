"""Transfer: a window policy flown on lakes it was not trained on, beside a policy trained there.

    python -m lgpmarl.studies.transfer --policy policies/ablations/wqp_paper_n3_mu_window_s0.pt \
        --lake policies/wqp_paper_n3_mu_150x121_s0.pt --lake <policy trained on another lake> ... \
        [--episodes 300] [--seed 0] [--num-envs 10] [--out results/transfer]

A window policy (``observation=window``) sees frames of one size on any lake, so it flies on a lake
it has never seen. Each ``--lake`` names a policy trained on the target lake: its benchmark (map,
cell size, scenario, budget) sets the missions, and both policies fly the same held-out missions
(evaluate.py's stream ``--seed``) beside the lawn mower and EG-PSO, with the trained-there policy's
GP settings. The gap is (transferred - trained there) / trained there at 100 % of the budget,
Wilcoxon signed-rank paired by mission. Writes one evaluate.py folder per lake, ``summary.json``
and ``table.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lgpmarl.checkpoint import load
from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import checkpoint_labels, evaluate, paired_test, policy_label
from lgpmarl.metrics import CHECKPOINTS
from lgpmarl.runtime import apply_threads

BASELINES = ("EG-PSO", "LMPP")


def lake_name(bench: dict) -> str:
    """The target's short name: the shipped map's name or the mask file's stem."""
    return Path(bench["map"]).stem


def row(lake: str, cells: int, cell_m: float, summ: dict, here: str, moved: str) -> dict:
    """One lake's numbers from an evaluation's summary: both policies, the gap, its test, the best baseline."""
    planners, paired = summ["planners"], summ["paired"]
    nsor = {label: [planners[label][q]["nsor"]["mean"] for q in CHECKPOINTS] for label in (here, moved)}
    test = paired_test(paired, here, moved)["100%"]
    base = {b: planners[b]["100%"]["nsor"]["mean"] for b in BASELINES if b in planners}
    best = min(base, key=base.get)
    return {"lake": lake, "water_cells": cells, "cell_m": cell_m, "trained_there": nsor[here], "transferred": nsor[moved],
            "gap": (nsor[moved][2] - nsor[here][2]) / nsor[here][2], "p_value": test["p_value"],
            "best_baseline": best, "best_baseline_nsor": base[best]}


def table(rows: list[dict], source: str, episodes: int, seed: int) -> str:
    lines = [f"nSoR, mean over {episodes} held-out missions (evaluation seed {seed}) at 33 / 66 / 100 % of the budget: "
             f"`{source}` flown without retraining beside a policy trained on the lake. gap = (transferred - trained "
             "there) / trained there at 100 %; p: Wilcoxon signed-rank, paired by mission.", "",
             "| lake | water cells | cell | trained there | transferred | gap at 100 % | p | best baseline at 100 % |",
             "|---|---:|---:|---|---|---:|---:|---|"]
    for r in rows:
        three = lambda v: " / ".join(f"{x:.3f}" for x in v)  # noqa: E731
        lines.append(f"| {r['lake']} | {r['water_cells']} | {r['cell_m']:g} m | {three(r['trained_there'])} | "
                     f"{three(r['transferred'])} | {r['gap']:+.0%} | {r['p_value']:.2g} | "
                     f"{r['best_baseline']} {r['best_baseline_nsor']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="the window policy to transfer")
    p.add_argument("--lake", type=Path, action="append", required=True,
                   help="a policy trained on a target lake (repeat per lake)")
    p.add_argument("--agents", type=int, default=None, help="fleet size (default: the trained-there policy's)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=10, help="missions at once (memory grows with it on large lakes)")
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, default=Path("results/transfer"))
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    apply_threads(a.threads)
    source = load(a.policy)["config"]
    if source["observation"]["view"] != "window":
        p.error(f"--policy {a.policy} has the {source['observation']['view']!r} view, tied to its map: "
                "only a window policy flies on another lake")
    rows = []
    for there in a.lake:
        trained = load(there)["config"]
        bench = trained["benchmark"]
        scenario = bench.get("scenario", "paper")
        out = a.out / f"{lake_name(bench)}_{bench['name']}_{scenario}"  # one lake may come in both scenarios
        cfg = EvalConfig(benchmark=BenchmarkConfig(**bench), agents=a.agents or int(trained["agents"]),
                         planners=["dqn", "lmpp", "pso"], checkpoint=[str(there), str(a.policy)], episodes=a.episodes,
                         num_envs=a.num_envs, seed=a.seed, device=a.device, out=str(out))
        summ = evaluate(cfg)
        names = checkpoint_labels([str(there), str(a.policy)])
        here, moved = (policy_label(names[str(path)]) for path in (there, a.policy))
        rows.append(row(f"{lake_name(bench)} ({scenario})", summ["lake"]["water_cells"], summ["lake"]["cell_m"], summ, here, moved))
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "summary.json").write_text(json.dumps({"policy": str(a.policy), "episodes": a.episodes,
                                                        "seed": a.seed, "lakes": rows}, indent=2))
        (a.out / "table.md").write_text(table(rows, a.policy.stem, a.episodes, a.seed))
    print(table(rows, a.policy.stem, a.episodes, a.seed))
    return rows


if __name__ == "__main__":
    main()
