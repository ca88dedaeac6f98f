"""Path or model? Every planner's samples fed to both models, on the same held-out missions.

    python -m lgpmarl.studies.swap --checkpoint policies/wqp_paper_n1_mu_s0.pt [--checkpoint ...] \
        [--planners pso] [--fusions paper informed] [--episodes 300] [--seed 0] [--out results/swap/wqp_paper_n1]

A table of evaluate.py compares planners each scored on its own model: D-DQL and the lawn mower
and the wanderer on the local GPs, EG-PSO on its global GP. This tool separates the two parts of
a difference. The D-DQL policies (on the local GPs, as trained) and the baselines (EG-PSO on the
global GP) fly the first ``--episodes`` missions of evaluate.py's held-out stream ``--seed`` (the
missions of its tables); then each planner's samples are replayed, step by step, into the local
GPs (the first checkpoint's settings) and into the global GP (EG-PSO's: warm-started, 3 Adam steps
per step), and nSoR is read at 33 / 66 / 100 % of the budget. Same path, two models: the model's
share; same model, two paths: the path's. Wilcoxon signed-rank, paired by mission, for every pair.
Replaying a planner into the model it flew with reproduces its online maps (checked; the gap is
written as ``replay_gap``). ``--fusions`` replays into the local GPs once per fusion of their means
(``gp.fusion``), each a model of its own, "local GPs (<fusion>)"; the flights are unchanged.

Writes ``summary.json`` (means, std, every paired test) and ``table.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import torch

from lgpmarl.build import kernel_config, mission_grid, saved_env
from lgpmarl.checkpoint import load
from lgpmarl.defaults import FUSIONS
from lgpmarl.dqn import policy_from_state
from lgpmarl.evaluation import (
    PLANNER_LABELS,
    SEED_STRIDE,
    TEST_SEED,
    PlannerResult,
    checkpoint_labels,
    paired_tests,
    policy_label,
    run_missions,
    with_start,
)
from lgpmarl.gp import GlobalGP, LocalGPs
from lgpmarl.metrics import CHECKPOINTS, nsor
from lgpmarl.planners import make_planner

LOCAL, GLOBAL = "local GPs", "global GP"
MODELS = (LOCAL, GLOBAL)


def local_models(fusions: list[str] | None, own: str) -> dict[str, str]:
    """The local-GP models replayed into, name -> fusion: one per fusion when ``fusions`` is given.

    ``own`` is the fusion the policies flew with; its model comes first.
    """
    if not fusions:
        return {LOCAL: own}
    return {f"{LOCAL} ({f})": f for f in sorted(set(fusions) | {own}, key=lambda f: (f != own, f))}


def flies_on(label: str, models: list[str]) -> str:
    """The model a planner of the tables flies with and is scored on, as in evaluate.py: EG-PSO its global
    GP, the others the local GPs as the policies were trained (the first of ``models``, the run's list)."""
    return GLOBAL if label == PLANNER_LABELS["pso"] else models[0]


@torch.no_grad()
def replay(model, fields: torch.Tensor, paths: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """(M, T+1) nSoR of ``model`` fed the samples of ``paths`` (M, T+1, N, 2) one step at a time."""
    rows = torch.arange(fields.shape[0])[:, None]
    out = []
    for t in range(paths.shape[1]):
        cells = paths[:, t]
        model.observe(cells, fields[rows, cells[..., 0], cells[..., 1]])
        out.append(nsor(truth, model.mu))
    return torch.stack(out, 1)


def fly(states: dict, planners: list[str], episodes: int, seed: int, batch: int,
        fusions: list[str] | None = None) -> tuple[dict, dict]:
    """Every planner on the held-out missions; each path replayed into every model (``local_models``, global GP).

    Returns ({planner: {model: (M, T+1) nSoR}}, {planner: max |online - replayed| nSoR in its own model}).
    """
    first = next(iter(states.values()))["config"]
    bench = first["benchmark"]
    cells = {(s["config"]["benchmark"]["name"], s["config"]["benchmark"]["scenario"], s["config"]["benchmark"]["map"])
             for s in states.values()}
    if len(cells) > 1:
        raise ValueError(f"the checkpoints were trained on different benchmarks {sorted(cells)}; give one cell's policies")
    lake = mission_grid(bench)
    kernel = kernel_config(first["gp"], lake)
    trail = max(s["config"]["observation"]["trail"] for s in states.values())
    b = min(batch, episodes)

    local = local_models(fusions, kernel.fusion)
    models = [*local, GLOBAL]
    kernels = {m: dataclasses.replace(kernel, fusion=f) for m, f in local.items()}
    makers = {m: (lambda n, k=k: LocalGPs(lake, n, k)) for m, k in kernels.items()}
    makers[GLOBAL] = lambda n: GlobalGP(lake, n)
    envs = {m: saved_env(first, b, model=kind, lake=lake, trail=trail) for m, kind in ((models[0], "local"), (GLOBAL, "global"))}
    names = checkpoint_labels(list(states))
    flyers = {policy_label(names[p]): policy_from_state(s, envs[models[0]], p)[0] for p, s in states.items()}
    for p in planners:  # the same planner seeds as evaluate.py's
        flyers[PLANNER_LABELS[p]] = make_planner(p, envs[flies_on(PLANNER_LABELS[p], models)], seed=seed)

    curves: dict = {label: {m: [] for m in models} for label in flyers}
    gaps = {}
    base = TEST_SEED + SEED_STRIDE * seed
    for label, policy in flyers.items():
        own, gap = flies_on(label, models), 0.0
        for i in range(math.ceil(episodes / b)):
            missions = run_missions(envs[own], policy, base + i * b)
            take = min(b, episodes - i * b)
            paths = with_start(missions.td, ("agents", "position"))
            online = with_start(missions.td, "nsor")[..., 0]
            for m in models:
                replayed = replay(makers[m](b), missions.fields, paths, missions.truth)
                if m == own:
                    gap = max(gap, float((replayed - online).abs().max()))
                curves[label][m].append(replayed[:take].cpu())
        gaps[label] = gap
        print(f"{label}: flown and replayed (replay gap in its own model {gap:.1e})")
    return {k: {m: torch.cat(v).numpy() for m, v in by.items()} for k, by in curves.items()}, gaps


def summarise(curves: dict, gaps: dict, meta: dict) -> dict:
    results = [PlannerResult(f"{label} | {m}", {"nsor": c}, np.zeros(c.shape[0]), {})
               for label, by in curves.items() for m, c in by.items()]
    cells = {r.label: {point: {"mean": float(r.at("nsor", point).mean()), "std": float(r.at("nsor", point).std())}
                       for point in CHECKPOINTS} for r in results}
    return {**meta, "nsor": cells, "paired": paired_tests(results), "replay_gap": gaps}


def markdown(summary: dict) -> str:
    planners = list(summary["replay_gap"])
    models = summary.get("models", list(MODELS))
    head = " | ".join(f"{m} 33 / 66 / 100 %" for m in models)
    lines = [f"nSoR of each planner's samples in each model, {summary['benchmark']} ({summary['scenario']}), "
             f"{summary['agents']} vehicle(s), {summary['episodes']} held-out missions (evaluation seed "
             f"{summary['seed']}); the model a planner flew with is marked *.", "",
             f"| planner's path | {head} | local vs global (p at 33 / 66 / 100 %) |", "|---" * (len(models) + 2) + "|"]
    for label in planners:
        own = flies_on(label, models)
        vals = []
        for m in models:
            cell = summary["nsor"][f"{label} | {m}"]
            vals.append(" / ".join(f"{cell[p]['mean']:.3f}" for p in CHECKPOINTS) + (" *" if m == own else ""))
        pair = summary["paired"][f"{label} | {models[0]}"][f"{label} | {GLOBAL}"]
        tests = " / ".join(f"{pair[p]['p_value']:.2g}" for p in CHECKPOINTS)
        lines.append(f"| {label} | {' | '.join(vals)} | {tests} |")
    lines += ["", "Same model, different paths (p at 33 / 66 / 100 %; mean difference a - b, negative: a lower):", ""]
    for m in models:
        for i, a in enumerate(planners):
            for b in planners[i + 1:]:
                pair = summary["paired"][f"{a} | {m}"][f"{b} | {m}"]
                cells = " / ".join(f"{pair[p]['p_value']:.2g} ({pair[p]['mean_difference']:+.3f})" for p in CHECKPOINTS)
                lines.append(f"- {m}: {a} vs {b}: {cells}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", action="append", required=True, help="a D-DQL checkpoint (repeat for more)")
    ap.add_argument("--planners", nargs="*", default=["pso"], choices=sorted(PLANNER_LABELS), help="baselines")
    ap.add_argument("--fusions", nargs="+", choices=FUSIONS, default=None,
                    help="replay into the local GPs with each of these fusions of the means (default: the policies' own)")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="held-out mission stream (evaluate.py's seed)")
    ap.add_argument("--batch", type=int, default=50, help="missions flown at once (evaluate.py's num_envs)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.batch < 1:
        ap.error("--episodes and --batch must be >= 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    states = {p: load(p, map_location="cpu") for p in args.checkpoint}
    cfg = next(iter(states.values()))["config"]
    curves, gaps = fly(states, args.planners, args.episodes, args.seed, args.batch, args.fusions)
    meta = {"benchmark": cfg["benchmark"]["name"], "scenario": cfg["benchmark"]["scenario"], "agents": int(cfg["agents"]),
            "episodes": args.episodes, "seed": args.seed, "checkpoints": args.checkpoint}
    if args.fusions:
        meta["models"] = list(next(iter(curves.values())))
    summary = summarise(curves, gaps, meta)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    (args.out / "table.md").write_text(markdown(summary))
    print(markdown(summary))
    return summary


if __name__ == "__main__":
    main()
