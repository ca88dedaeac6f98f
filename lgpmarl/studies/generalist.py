"""Generalisation: a policy trained on many generated lakes, flown on lakes and fleets it never saw.

    python -m lgpmarl.studies.generalist --policy policies/generalist_algae.pt \
        [--lakes generated:0 ... examples/lakes/L50x60.csv 58x38] [--agents 2 3 4] [--episodes 300] \
        [--seed 0] [--out results/generalist_algae]
    python -m lgpmarl.studies.generalist --speed 3     # training frames/s: many lakes against one, paired

Each lake x fleet size is one cell: evaluate.py's held-out missions (stream ``--seed``) on that lake at
``benchmark.scale=auto`` (a mask file's cells taken as 290 m; a shipped map of the paper's lake at scale 1,
where auto gives 1 as well), in the policy's scenario, the policy beside every baseline. A cell is won when
the policy's mean nSoR at 100 % of the budget is below each baseline's with a Wilcoxon signed-rank p < 0.05,
paired by mission. Writes one evaluate.py folder per cell, ``summary.json`` and ``table.md`` to ``--out``.
Generated lakes of seeds below the policy's ``lakes.first_seed`` were never trained on.
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

from lgpmarl import gis
from lgpmarl.checkpoint import load
from lgpmarl.config import RANDOM_MAP, BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate, paired_test, policy_label
from lgpmarl.lake import SHIPPED_CELL_M
from lgpmarl.lakegen import PREFIX, kind_of, parse_name
from lgpmarl.maps import MapError
from lgpmarl.runtime import apply_threads

#: The unseen lakes of the default table: six held-out generated lakes (one of each kind), two lakes of
#: ``examples/lakes/`` and both shipped maps of the paper's lake.
DEFAULT_LAKES = (*(f"{PREFIX}{seed}" for seed in range(6)), "examples/lakes/ellipse40x30.csv",
                 "examples/lakes/L50x60.csv", "58x38", "150x121")
BASELINES = ("lmpp", "rwpp", "pso", "rhp")
#: The cell size given to a mask file (the examples' lakes are of the paper's 290 m cells).
MASK_CELL_M = 290.0
#: A cell is won below this p-value.
ALPHA = 0.05


def lake_benchmark(trained: dict, lake: str, budget: float = 1.0, scenario: str | None = None) -> BenchmarkConfig:
    """The benchmark of a cell: ``lake`` in the trained benchmark and scenario (or ``scenario``), at ``budget`` times
    its budget."""
    bench = trained["benchmark"]
    sized = lake in SHIPPED_CELL_M or lake.startswith(PREFIX) or lake.lower().endswith(gis.SUFFIXES)
    return BenchmarkConfig(name=bench["name"], scenario=scenario or bench["scenario"], map=lake, scale="auto",
                           map_cell_m=None if sized else MASK_CELL_M,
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


def table(rows: list[dict], source: str, episodes: int, seed: int, budget: float, prefer_new: bool = False) -> str:
    names = list(rows[0]["baselines"])
    consensus = ("every planner under the consensus that takes an unsampled cell within one move" if prefer_new else
                 "the policy under the consensus it was trained with, the baselines under the paper's")
    head = (f"nSoR at 100 % of {'the' if budget == 1 else f'{budget:g} times the'} budget, mean over {episodes} "
            f"held-out missions (evaluation seed {seed}): `{source}` on lakes and fleets it never trained on, beside "
            f"each baseline; p: Wilcoxon signed-rank against the baseline, paired by mission; a cell is won when it is "
            f"below every baseline with p < {ALPHA:g}; {consensus}.")
    lines = [head, "", "| lake | vehicles | water cells | policy | " + " | ".join(names) + " | won |",
             "|---|---:|---:|---:|" + "---:|" * len(names) + "---|"]
    for r in rows:
        base = " | ".join(f"{r['baselines'][n]:.3f} (p {r['p_values'][n]:.1g})" for n in names)
        lines.append(f"| {r['lake']} | {r['agents']} | {r['water_cells']} | {r['policy']:.3f} | {base} | "
                     f"{'yes' if r['won'] else 'no'} |")
    won = sum(r["won"] for r in rows)
    lines += ["", f"Won: {won} of {len(rows)} cells ({won / len(rows):.0%})."]
    return "\n".join(lines) + "\n"


def bound_table(studies: list[dict], oracle: dict[str, dict], benchmark: str) -> str:
    """Each cell of one or more generalisation ``studies`` (their ``summary.json``, the same lakes and fleets),
    beside its best baseline and the path-free references of ``studies.oracle`` on the same missions
    (``oracle``: lake -> that lake's oracle ``summary.json``): an even survey of the lake and one of where the
    field is, each of as many distinct samples as the mission's budget allows."""
    names = [Path(s["policy"]).stem for s in studies]
    lines = ["| lake | vehicles | " + " | ".join(names) + " | best baseline | even survey | survey knowing the field |",
             "|---|---:|" + "---:|" * len(names) + "---|---:|---:|"]
    for cells in zip(*(s["cells"] for s in studies), strict=True):
        lake, agents = cells[0]["lake"], cells[0]["agents"]
        if any((c["lake"], c["agents"]) != (lake, agents) for c in cells):
            raise ValueError(f"the studies' cells differ: {[(c['lake'], c['agents']) for c in cells]}")
        best = min(cells[0]["baselines"].items(), key=lambda kv: kv[1])
        ref = oracle.get(lake, {}).get(f"{benchmark}_n{agents}")
        refs = " | ".join(f"{ref[f'{place}/local']['mean']:.3f}" if ref else "-" for place in ("lake", "truth"))
        policy = " | ".join(f"{c['policy']:.3f}{'' if c['won'] else ' (lost)'}" for c in cells)
        lines.append(f"| {lake} | {agents} | {policy} | {best[0]} {best[1]:.3f} | {refs} |")
    return "\n".join(lines) + "\n"


def every_so_often(missions: list[int], every: int) -> list[int]:
    """Of increasing ``missions``, the first at or past each multiple of ``every``, and the last."""
    kept, mark = [], 0
    for m in missions:
        if m >= mark or m == missions[-1]:
            kept.append(m)
            mark = (m // every + 1) * every
    return kept


def curve_table(eval_csv: Path, every: int = 2000) -> str:
    """A run's in-training evaluations on its held-out validation lakes (its ``eval.csv``), every ``every``
    missions and the best, as markdown."""
    import csv

    with open(eval_csv) as fh:
        rows = [(int(r["missions"]), float(r["nsor"])) for r in csv.DictReader(fh)]
    best = min(rows, key=lambda r: r[1])
    steps = every_so_often([m for m, _ in rows], every)
    kept = [row for row in rows if row[0] in steps]
    lines = ["| missions trained | nSoR on the validation lakes |", "|---:|---:|"]
    lines += [f"| {m} | {v:.3f}{' (best)' if (m, v) == best else ''} |" for m, v in kept]
    if best not in kept:
        lines.append(f"| {best[0]} | {best[1]:.3f} (best) |")
    return "\n".join(lines) + "\n"


#: Both sides of the training-speed pair: the generalist's inputs on many lakes against one 58x38 lake.
MANY_LAKES = ["benchmark.map=random", "benchmark.scale=auto", "benchmark.scenario=open", "observation=window",
              "model=window", "observation.budget=true"]
ONE_LAKE = ["benchmark.scenario=open", "observation=window", "model=window", "observation.budget=true"]


def training_pair(repeats: int, episodes: int = 96) -> dict:
    """Training frames/s (learning on, ``experiment=quick``'s learner) on many generated lakes against the 58x38
    window run with the same inputs, alternated ``repeats`` times (``speed.alternated``: either side first by turns),
    with each side's peak resident memory."""
    from lgpmarl.studies.lakes import train_run
    from lgpmarl.studies.speed import alternated

    runs = alternated({"many lakes": functools.partial(train_run, MANY_LAKES, "train_many_lakes", episodes=episodes),
                       "58x38 window": functools.partial(train_run, ONE_LAKE, "train_58x38_window", episodes=episodes)},
                      repeats)
    out = {name: {"frames_per_s": sum(r["frames_per_s"] for r in rows) / len(rows),
                  "runs_frames_per_s": [r["frames_per_s"] for r in rows], "peak_gb": max(r["peak_gb"] for r in rows)}
           for name, rows in runs.items()}
    pairs = [a["frames_per_s"] / b["frames_per_s"] for a, b in zip(runs["many lakes"], runs["58x38 window"], strict=True)]
    return out | {"ratio": out["many lakes"]["frames_per_s"] / out["58x38 window"]["frames_per_s"], "pairs": pairs,
                  "episodes": episodes}


def pair_table(r: dict) -> str:
    runs = lambda v: " / ".join(f"{x:.0f}" for x in v)  # noqa: E731
    lines = [f"| training run ({r['episodes']} missions, learning on) | frames/s (runs) | peak resident |",
             "|---|---:|---:|"]
    for name in ("many lakes", "58x38 window"):
        lines.append(f"| {name} | {r[name]['frames_per_s']:.0f} ({runs(r[name]['runs_frames_per_s'])}) | "
                     f"{r[name]['peak_gb']:.2f} GB |")
    pairs = ", ".join(f"{x:.2f}x" for x in r["pairs"])
    return "\n".join(lines) + f"\n\nMany lakes / 58x38 window: {r['ratio']:.2f}x the frames/s (pairs {pairs}).\n"


def trained_on(lake: str, first_seed: int, count: int) -> bool:
    """Whether generated lake ``lake`` is one of the training lakes ``generated:<first_seed>`` to
    ``generated:<first_seed + count - 1>`` (each of its seed's own kind)."""
    kind, seed = parse_name(lake)
    return first_seed <= seed < first_seed + count and kind in (None, kind_of(seed))


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, help="a policy trained on many lakes (benchmark.map=random)")
    p.add_argument("--lakes", nargs="+", default=list(DEFAULT_LAKES))
    p.add_argument("--agents", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--planners", nargs="+", default=list(BASELINES), choices=BASELINES, help="the baselines")
    p.add_argument("--budget", type=float, default=1.0, help="times each lake's budget (2: beyond the trained range)")
    p.add_argument("--scenario", choices=("open", "paper"), default=None, help="default: the policy's")
    p.add_argument("--prefer-new", action="store_true",
                   help="every planner under the consensus that takes an unsampled cell within one move (default: "
                        "the policy as it was trained, the baselines without it)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=25)
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, default=None, help="the table's folder (default: results/generalist_<benchmark>)")
    p.add_argument("--speed", type=int, default=0, metavar="REPEATS",
                   help="instead: training frames/s on many lakes against one 58x38 lake, alternated -> bench/generalist.json")
    a = p.parse_args(argv)
    if a.speed:
        r = training_pair(a.speed)
        path = Path(__file__).resolve().parents[2] / "bench" / "generalist.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(r, indent=2))
        print(pair_table(r) + f"wrote {path}")
        return [r]
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if a.policy is None:
        p.error("--policy is required (or --speed)")
    apply_threads(a.threads)
    trained = load(a.policy)["config"]
    if trained["benchmark"]["map"] != RANDOM_MAP:
        p.error(f"--policy {a.policy} was trained on map {trained['benchmark']['map']!r}, not on many lakes "
                "(benchmark.map=random); python -m lgpmarl.studies.transfer compares such a policy on other lakes")
    first, count = trained["lakes"]["first_seed"], trained["lakes"]["count"]
    try:
        seen = [lake for lake in a.lakes if lake.startswith(PREFIX) and trained_on(lake, first, count)]
    except MapError as err:
        p.error(str(err))
    if seen:
        p.error(f"{', '.join(seen)}: trained on (the policy's lakes are seeds {first} to {first + count - 1})")
    out = a.out or Path(f"results/generalist_{trained['benchmark']['name']}")
    label = policy_label()  # the one checkpoint of each evaluation
    rows = []
    for lake in a.lakes:
        for agents in a.agents:
            cell = out / f"{Path(lake.replace(':', '_')).stem}_n{agents}"
            cfg = EvalConfig(benchmark=lake_benchmark(trained, lake, a.budget, a.scenario), agents=agents,
                             planners=["dqn", *a.planners], checkpoint=[str(a.policy)], episodes=a.episodes,
                             num_envs=a.num_envs, seed=a.seed, device=a.device, out=str(cell),
                             prefer_new=True if a.prefer_new else None)
            summ = evaluate(cfg, pictures=False)
            rows.append(cell_row(lake, agents, summ, label))
            out.mkdir(parents=True, exist_ok=True)  # saved cell by cell: a late failure keeps the cells done
            (out / "summary.json").write_text(json.dumps({"policy": str(a.policy), "episodes": a.episodes, "seed": a.seed,
                                                          "budget": a.budget, "scenario": cfg.benchmark.scenario,
                                                          "prefer_new": a.prefer_new, "cells": rows}, indent=2))
            (out / "table.md").write_text(table(rows, a.policy.stem, a.episodes, a.seed, a.budget, a.prefer_new))
    print(table(rows, a.policy.stem, a.episodes, a.seed, a.budget, a.prefer_new))
    return rows


if __name__ == "__main__":
    main()
