"""The paper's full comparison grid: both benchmarks x 1-3 agents x all planners, one combined table.

    python -m lgpmarl.grid --checkpoints outputs/ --episodes 300 --out results/grid

``--checkpoints`` is searched recursively for run directories (``checkpoints/best.pt``); a run is
used for the (benchmark, agents) it was trained on. Cells without a checkpoint evaluate the
baselines only. Writes one folder per cell (see evaluate.py) and ``table.md`` next to the paper's
numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lgpmarl import checkpoint
from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import evaluate

#: The paper's final nSoR (mean over 300 missions): D-DQL 33/66/100 %, PSO, LMPP, RWPP at 100 %.
PAPER = {
    ("wqp", 1): ((0.62, 0.48, 0.44), 0.40, 0.63, 0.66),
    ("wqp", 2): ((0.53, 0.39, 0.34), 0.34, 0.54, 0.47),
    ("wqp", 3): ((0.40, 0.27, 0.24), 0.33, 0.41, 0.39),
    ("algae", 1): ((0.47, 0.27, 0.20), 0.38, 0.30, 0.36),
    ("algae", 2): ((0.23, 0.10, 0.07), 0.38, 0.14, 0.16),
    ("algae", 3): ((0.13, 0.06, 0.04), 0.35, 0.10, 0.09),
}


def find_checkpoints(folder: Path | None) -> dict[tuple[str, int], Path]:
    """(benchmark, agents) -> best checkpoint of the most recent matching run under ``folder``."""
    found: dict[tuple[str, int], Path] = {}
    if folder is None:
        return found
    for best in sorted(Path(folder).rglob("checkpoints/best.pt")):
        try:
            cfg = checkpoint.load(best)["config"]
        except checkpoint.CheckpointError as err:
            print(f"skipping {best}: {err}")
            continue
        found[(cfg["benchmark"]["name"], int(cfg["agents"]))] = best
    return found


def _cell(summary: dict, label: str, point: str) -> str:
    entry = summary["planners"].get(label)
    return "-" if entry is None else f"{entry[point]['nsor']['mean']:.2f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoints", type=Path, default=None, help="folder with training runs")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--benchmarks", nargs="+", default=["wqp", "algae"])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--device", default="auto")
    p.add_argument("--out", type=Path, default=Path("results/grid"))
    a = p.parse_args()
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    ckpts = find_checkpoints(a.checkpoints)
    rows = ["| benchmark | N | D-DQL 33/66/100 % | EG-PSO | LMPP | RWPP | paper D-DQL 33/66/100 % | paper PSO | paper LMPP | paper RWPP |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for bench in a.benchmarks:
        for n in a.agents:
            ck = ckpts.get((bench, n))
            planners = (["dqn"] if ck else []) + ["lmpp", "rwpp", "pso"]
            cfg = EvalConfig(benchmark=BenchmarkConfig(name=bench), agents=n, planners=planners, checkpoint=str(ck) if ck else None,
                             episodes=a.episodes, num_envs=a.num_envs, device=a.device,
                             out=str(a.out / f"{bench}_n{n}"))
            s = evaluate(cfg)
            dqn = "/".join(_cell(s, "D-DQL", q) for q in ("33%", "66%", "100%")) if ck else "-"
            paper = PAPER.get((bench, n))
            ours = [dqn] + [_cell(s, lab, "100%") for lab in ("EG-PSO", "LMPP", "RWPP")]
            ref = ["/".join(f"{v:.2f}" for v in paper[0]), *(f"{v:.2f}" for v in paper[1:])] if paper else ["-"] * 4
            rows.append(f"| {bench} | {n} | " + " | ".join(ours + ref) + " |")
            (a.out / "table.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))
    (a.out / "checkpoints.json").write_text(json.dumps({f"{k[0]}_n{k[1]}": str(v) for k, v in ckpts.items()}, indent=2))


if __name__ == "__main__":
    main()
