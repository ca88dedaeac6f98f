"""The paper's comparison grid from the shipped policies: `make reproduce` or

    python -m lgpmarl.studies.reproduce [--scenario paper] [--reward mu] [--episodes 300] [--seed 0] [--out results/grid]
    python -m lgpmarl.studies.reproduce --map 150x121 --agents 3 --num-envs 20 --out results/grid_150x121
    python -m lgpmarl.studies.reproduce --recipe seek --benchmarks algae --out results/grid_seek

For every (benchmark, fleet size) cell, the policies of ``policies/index.json`` trained on that
benchmark, scenario, fleet size and reward (every training seed) are evaluated with the four
baselines (the paper's three and RHP, the receding-horizon planner) on the same held-out missions, on the map and budget they were trained on. Cells
without a policy evaluate the baselines only. ``--recipe seek`` flies the best recipe's cells instead
(``policies/seek/``, trained under ``consensus.prefer_new``), every baseline under that consensus too. Writes one folder per cell (see evaluate.py),
``table.md`` (ours beside the paper's numbers and relative margins) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import time
from pathlib import Path

from lgpmarl.build import mission_steps
from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate, policy_name
from lgpmarl.metrics import CHECKPOINTS
from lgpmarl.runtime import apply_threads
from lgpmarl.studies import policies

#: The paper's final nSoR (mean over 300 missions): D-DQL 33/66/100 %, PSO, LMPP, RWPP at 100 %.
PAPER = {
    ("wqp", 1): ((0.62, 0.48, 0.44), 0.40, 0.63, 0.66),
    ("wqp", 2): ((0.53, 0.39, 0.34), 0.34, 0.54, 0.47),
    ("wqp", 3): ((0.40, 0.27, 0.24), 0.33, 0.41, 0.39),
    ("algae", 1): ((0.47, 0.27, 0.20), 0.38, 0.30, 0.36),
    ("algae", 2): ((0.23, 0.10, 0.07), 0.38, 0.14, 0.16),
    ("algae", 3): ((0.13, 0.06, 0.04), 0.35, 0.10, 0.09),
}
BASELINES = ("EG-PSO", "LMPP", "RWPP", "RHP")
#: Each recipe's folder of shipped policies (``policies.recipe``), and its cells' ``EvalConfig.prefer_new``:
#: None, each policy under its own consensus and the baselines under the paper's; True, every planner
#: under ``consensus.prefer_new``.
RECIPES = {"paper": (policies.POLICY_DIR, None), "seek": (policies.SEEK_DIR, True)}


def paper_margin(bench: str, n: int) -> float:
    """The paper's relative margin of D-DQL over its best baseline at 100 % of the budget."""
    dqn, *base = PAPER[bench, n]
    return (min(base) - dqn[2]) / min(base)


def cell_policies(folder: Path, bench: str, scenario: str, n: int, reward: str,
                  map_name: str = BenchmarkConfig.map, recipe: str | None = None) -> dict[str, dict]:
    """name -> index entry of the shipped policies of one cell (on ``map_name``; of ``recipe`` when
    given), ordered by training seed."""
    index = policies.read_index(folder)
    cell = {"benchmark": bench, "scenario": scenario, "agents": n, "reward": reward, "map": map_name}
    found = policies.find(folder, **cell, **({"recipe": recipe} if recipe else {}))
    return {name: index[name] for name in sorted(found, key=lambda name: index[name]["seed"])}


def cell_benchmark(entries: dict[str, dict], bench: str, scenario: str,
                   map_name: str = BenchmarkConfig.map) -> BenchmarkConfig:
    """The map and budget the cell's policies (their index entries) were trained on; they must agree.

    With no policy: ``map_name`` and its budget.
    """
    setups = {(e["map"], e["max_steps"]) for e in entries.values()}
    if len(setups) > 1:
        raise ValueError(f"the {bench} policies {list(entries)} were trained on different maps or budgets: {setups}")
    map_name, steps = setups.pop() if setups else (map_name, mission_steps(BenchmarkConfig(map=map_name)))
    return BenchmarkConfig(name=bench, scenario=scenario, map=map_name, max_steps=steps)


def verdict(summ: dict, labels: list[str], baselines: tuple[str, ...] = BASELINES,
            points: tuple[str, ...] = tuple(CHECKPOINTS)) -> dict:
    """Per D-DQL label: its nSoR at each budget point of ``points``, the best baseline's, the margin and
    whether it wins.

    It wins a point when its mean is lower than every baseline's (of ``baselines`` flown) with
    Wilcoxon p < 0.05 each.
    """
    planners, paired = summ["planners"], summ["paired"]
    out = {}
    for label in labels:
        row = {"nsor": {}, "best_baseline": {}, "margin": {}, "wins": {}}
        for point in points:
            ours = planners[label][point]["nsor"]["mean"]
            base = {b: planners[b][point]["nsor"]["mean"] for b in baselines if b in planners}
            best = min(base.values())
            tests = [paired[label][b][point] for b in base]
            row["nsor"][point] = ours
            row["best_baseline"][point] = best
            row["margin"][point] = (best - ours) / best
            row["wins"][point] = all(t["mean_difference"] < 0 and t["p_value"] < 0.05 for t in tests)
        out[label] = row
    return out


def peak_gb() -> float:
    """This process's peak resident memory so far, GB (Linux reports KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9, 3)


def _fmt(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recipe", default="paper", choices=list(RECIPES),
                   help="the paper's reproduction (policies/) or the best recipe (policies/seek/)")
    p.add_argument("--policies", type=Path, default=None,
                   help="folder with index.json (default: the recipe's); its policies of --recipe fly")
    p.add_argument("--scenario", default="paper", choices=["paper", "open"])
    p.add_argument("--reward", default="mu", choices=["mu", "sigma"])
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream")
    p.add_argument("--benchmarks", nargs="+", default=["wqp", "algae"])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--map", default=BenchmarkConfig.map, help="the cells' lake: the policies trained on it")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, default=Path("results/grid"))
    a = p.parse_args()
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if a.threads < 0:
        p.error("--threads must be >= 0")
    apply_threads(a.threads)
    folder, prefer_new = RECIPES[a.recipe]
    folder = a.policies or folder
    a.out.mkdir(parents=True, exist_ok=True)
    settings = {"scenario": a.scenario, "reward": a.reward, "episodes": a.episodes, "seed": a.seed,
                "num_envs": a.num_envs}
    if a.map != BenchmarkConfig.map:  # the paper's map is implied (the folders written before said nothing)
        settings["map"] = a.map
    if a.recipe != "paper":  # likewise
        settings["recipe"] = a.recipe
    earlier = earlier_cells(a.out / "summary.json", settings)
    results = {}
    for bench in a.benchmarks:
        for n in a.agents:
            found = cell_policies(folder, bench, a.scenario, n, a.reward, a.map, a.recipe)
            if not found and (others := cell_policies(folder, bench, a.scenario, n, a.reward, a.map)):
                print(f"{folder} holds {bench} policies of {n} vehicle(s) of another recipe than {a.recipe} "
                      f"({', '.join(others)}): this cell flies the baselines only (--recipe picks the policies)")
            names = list(found)
            cfg = EvalConfig(benchmark=cell_benchmark(found, bench, a.scenario, a.map), agents=n,
                             planners=(["dqn"] if found else []) + ["lmpp", "rwpp", "pso", "rhp"],
                             checkpoint=[str(folder / e["file"]) for e in found.values()] or None, episodes=a.episodes,
                             prefer_new=prefer_new,
                             num_envs=a.num_envs, seed=a.seed, device=a.device, out=str(a.out / f"{bench}_n{n}"))
            t0 = time.perf_counter()
            summ = evaluate(cfg)
            labels = [lab for lab in summ["planners"] if policy_name(lab) is not None]
            cell = verdict(summ, labels) if labels else {}
            results[f"{bench}_n{n}"] = {"policies": names, "planners": summ["planners"], "verdict": cell,
                                        "settings": settings,
                                        "seconds": round(time.perf_counter() - t0), "peak_resident_gb": peak_gb()}
            merged = merge_cells(earlier, results)
            (a.out / "table.md").write_text(header(settings) + table(merged))
            (a.out / "summary.json").write_text(json.dumps(merged, indent=2))
    print(header(settings) + table(merge_cells(earlier, results)))


def cell_rows(cell: str, record: dict, baselines: list[str]) -> list[str]:
    """One table row per policy of a cell (one row of baselines when it has none), with a column per
    name of ``baselines``: "-" where the cell flew no such planner (a folder's cells run before RHP joined)."""
    bench, n = cell.rsplit("_n", 1)
    n = int(n)
    planners, verdicts = record["planners"], record["verdict"]
    base = [_fmt(planners[b]["100%"]["nsor"]["mean"]) if b in planners else "-" for b in baselines]
    paper = PAPER.get((bench, n)) if record["settings"]["scenario"] == "paper" else None  # its tables are of its own fields
    ref = (["/".join(f"{v:.2f}" for v in paper[0]), " / ".join(f"{v:.2f}" for v in paper[1:]),
            f"{paper_margin(bench, n):.0%}"] if paper else ["-"] * 3)
    rows = []
    for label, name in zip(verdicts, record["policies"], strict=True) if verdicts else [(None, "-")]:
        v = verdicts.get(label)
        ours = "/".join(_fmt(v["nsor"][q]) for q in CHECKPOINTS) if v else "-"
        margin = f"{v['margin']['100%']:.0%}" if v else "-"
        wins = "/".join("yes" if v["wins"][q] else "no" for q in CHECKPOINTS) if v else "-"
        rows.append(f"| {bench} | {n} | {name} | {ours} | " + " | ".join(base) + f" | {margin} | {wins} | "
                    + " | ".join(ref) + " |")
    return rows


def table(cells: dict) -> str:
    """The grid's markdown table from its cells' summaries, a column per baseline any cell flew."""
    base = [b for b in BASELINES if any(b in c["planners"] for c in cells.values())]
    head = ["| benchmark | N | policy | D-DQL 33/66/100 % | " + " | ".join(base) + " | margin | wins 33/66/100 % "
            "| paper D-DQL 33/66/100 % | paper PSO / LMPP / RWPP | paper margin |",
            "|---" * (9 + len(base)) + "|"]
    return "\n".join(head + [row for cell, c in cells.items() for row in cell_rows(cell, c, base)]) + "\n"


def earlier_cells(path: Path, settings: dict) -> dict:
    """The cells an earlier run wrote to the same folder under the same settings, which this run keeps.

    A run of some cells (``--agents 3``) so updates the folder's table instead of replacing it. Cells
    evaluated under other settings (missions, seed, scenario, reward) are dropped, with a notice; an
    unreadable summary is kept aside as ``summary.json.bad``, never silently lost.
    """
    if not path.is_file():
        return {}
    try:
        cells = json.loads(path.read_text())
        if not isinstance(cells, dict):
            raise ValueError("not a mapping of cells")
    except ValueError as e:  # json.JSONDecodeError is a ValueError
        path.replace(path.with_name(path.name + ".bad"))
        print(f"{path} is unreadable ({e}); kept aside as {path.name}.bad, starting a new table")
        return {}
    kept = {c: r for c, r in cells.items() if isinstance(r, dict) and r.get("settings") == settings
            and {"policies", "planners", "verdict"} <= set(r)}
    if dropped := sorted(set(cells) - set(kept)):
        print(f"{path}: dropping cells evaluated under other settings than {settings}: {dropped}")
    return kept


def merge_cells(earlier: dict, current: dict) -> dict:
    """The earlier cells updated by this run's, in the paper's order (WQP before algae, then fleet size)."""
    order = {"wqp": 0, "algae": 1}

    def key(cell: str) -> tuple:
        bench, n = cell.rsplit("_n", 1)
        return order.get(bench, len(order)), bench, int(n)

    return dict(sorted({**earlier, **current}.items(), key=lambda item: key(item[0])))


def header(settings: dict) -> str:
    """The line above a grid's table, from its cells' settings."""
    where = f"map {settings['map']}, " if "map" in settings else ""
    if "recipe" in settings:
        where += f"the {settings['recipe']} recipe (every planner under consensus.prefer_new), "
    return (f"nSoR, mean over {settings['episodes']} held-out missions (evaluation seed {settings['seed']}), {where}"
            f"{settings['scenario']} scenario, {settings['reward']} reward. margin = (best baseline - D-DQL) / best "
            "baseline at 100 %; wins = lower than every baseline with Wilcoxon p < 0.05.\n\n")


if __name__ == "__main__":
    main()
