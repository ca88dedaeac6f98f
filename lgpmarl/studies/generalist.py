"""Generalisation: a policy trained on many generated lakes, flown on lakes and fleets it never saw.

    python -m lgpmarl.studies.generalist --policy policies/generalist_algae.pt \
        [--lakes generated:0 ... examples/lakes/L50x60.csv 58x38] [--agents 2 3 4] [--episodes 300] \
        [--seed 0] [--out results/generalist_algae]

Each lake x fleet size is one cell: evaluate.py's held-out missions (stream ``--seed``) on that lake at
``benchmark.scale=auto`` (a mask file's cells taken as 290 m; a shipped map of the paper's lake at scale 1,
where auto gives 1 as well), in the policy's scenario, the policy beside every baseline. A cell is won when
the policy's mean nSoR at 100 % of the budget is below each baseline's with a Wilcoxon signed-rank p < 0.05,
paired by mission. Writes one evaluate.py folder per cell, ``summary.json`` and ``table.md`` to ``--out``.
Generated lakes of seeds below the policy's ``lakes.first_seed`` were never trained on.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lgpmarl.checkpoint import load
from lgpmarl.config import RANDOM_MAP, BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate, paired_test, policy_label
from lgpmarl.lake import SHIPPED_CELL_M
from lgpmarl.lakegen import PREFIX
from lgpmarl.runtime import apply_threads

#: The unseen lakes of the default table: six held-out generated lakes (one of each kind), two lakes of
#: ``examples/lakes/`` and both shipped maps of the paper's lake.
DEFAULT_LAKES = (*(f"{PREFIX}{seed}" for seed in range(6)), "examples/lakes/ellipse40x30.csv",
                 "examples/lakes/L50x60.csv", "58x38", "150x121")
BASELINES = ("lmpp", "rwpp", "pso", "rhp")
#: A cell is won below this p-value.
ALPHA = 0.05


def lake_benchmark(trained: dict, lake: str, budget: float = 1.0) -> BenchmarkConfig:
    """The benchmark of a cell: ``lake`` in the trained benchmark and scenario, at ``budget`` times its budget."""
    bench = trained["benchmark"]
    shipped = lake in SHIPPED_CELL_M
    return BenchmarkConfig(name=bench["name"], scenario=bench["scenario"], map=lake, scale="auto",
                           map_cell_m=None if shipped or lake.startswith(PREFIX) else 290.0,
                           budget_km=bench["budget_km"] * budget)


def cell_row(lake: str, agents: int, summ: dict, label: str) -> dict:
    """One cell's numbers: the policy's and each baseline's nSoR at 100 %, the tests, whether it is won."""
    planners, paired = summ["planners"], summ["paired"]
    mean = {name: planners[name]["100%"]["nsor"]["mean"] for name in planners}
    tests = {name: paired_test(paired, label, name)["100%"] for name in planners if name != label}
    won = all(t["mean_difference"] < 0 and t["p_value"] < ALPHA for t in tests.values())
    return {"lake": lake, "agents": agents, "water_cells": summ["lake"]["water_cells"], "policy": mean[label],
            "baselines": {k: v for k, v in mean.items() if k != label}, "p_values": {k: t["p_value"] for k, t in tests.items()},
            "won": won}


def table(rows: list[dict], source: str, episodes: int, seed: int, budget: float) -> str:
    names = list(rows[0]["baselines"])
    head = (f"nSoR at 100 % of {'the' if budget == 1 else f'{budget:g} times the'} budget, mean over {episodes} "
            f"held-out missions (evaluation seed {seed}): `{source}` on lakes and fleets it never trained on, beside "
            f"each baseline; p: Wilcoxon signed-rank against the baseline, paired by mission; a cell is won when it is "
            f"below every baseline with p < {ALPHA:g}.")
    lines = [head, "", "| lake | vehicles | water cells | policy | " + " | ".join(names) + " | won |",
             "|---|---:|---:|---:|" + "---:|" * len(names) + "---|"]
    for r in rows:
        base = " | ".join(f"{r['baselines'][n]:.3f} (p {r['p_values'][n]:.1g})" for n in names)
        lines.append(f"| {r['lake']} | {r['agents']} | {r['water_cells']} | {r['policy']:.3f} | {base} | "
                     f"{'yes' if r['won'] else 'no'} |")
    won = sum(r["won"] for r in rows)
    lines += ["", f"Won: {won} of {len(rows)} cells ({won / len(rows):.0%})."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="a policy trained on many lakes (benchmark.map=random)")
    p.add_argument("--lakes", nargs="+", default=list(DEFAULT_LAKES))
    p.add_argument("--agents", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--planners", nargs="+", default=list(BASELINES), choices=BASELINES, help="the baselines")
    p.add_argument("--budget", type=float, default=1.0, help="times each lake's budget (2: beyond the trained range)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=25)
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, default=None, help="default: results/generalist_<benchmark>")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    apply_threads(a.threads)
    trained = load(a.policy)["config"]
    if trained["benchmark"]["map"] != RANDOM_MAP:
        p.error(f"--policy {a.policy} was trained on map {trained['benchmark']['map']!r}, not on many lakes "
                "(benchmark.map=random); python -m lgpmarl.studies.transfer compares such a policy on other lakes")
    out = a.out or Path(f"results/generalist_{trained['benchmark']['name']}")
    label = policy_label()  # the one checkpoint of each evaluation
    rows = []
    for lake in a.lakes:
        for agents in a.agents:
            cell = out / f"{Path(lake.replace(':', '_')).stem}_n{agents}"
            cfg = EvalConfig(benchmark=lake_benchmark(trained, lake, a.budget), agents=agents,
                             planners=["dqn", *a.planners], checkpoint=[str(a.policy)], episodes=a.episodes,
                             num_envs=a.num_envs, seed=a.seed, device=a.device, out=str(cell))
            summ = evaluate(cfg, pictures=False)
            rows.append(cell_row(lake, agents, summ, label))
            out.mkdir(parents=True, exist_ok=True)  # saved cell by cell: a late failure keeps the cells done
            (out / "summary.json").write_text(json.dumps({"policy": str(a.policy), "episodes": a.episodes, "seed": a.seed,
                                                          "budget": a.budget, "cells": rows}, indent=2))
            (out / "table.md").write_text(table(rows, a.policy.stem, a.episodes, a.seed, a.budget))
    print(table(rows, a.policy.stem, a.episodes, a.seed, a.budget))
    return rows


if __name__ == "__main__":
    main()
