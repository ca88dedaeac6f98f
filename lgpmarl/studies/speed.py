"""Training at the speed of the hardware: this checkout against another, paired in one run.

    python -m lgpmarl.studies.speed --baseline ../before       # make bench-speed

``--baseline`` is another checkout (``git worktree add ../before <commit>``, the commit before a
change). Every row runs both, interleaved, since this machine's speed drifts by 2x within minutes:

- env steps/s at B = 1 / 16 / 64 / 256, one thread: two envs on the same missions step in lockstep,
  one on this checkout's local-GP algebra (``lgpmarl.gp.exact``), one on the baseline's loaded beside
  it, each step of the one timed next to the same step of the other (the maps they compute are the
  same, ``tests/test_golden.py``);
- training frames/s of the default and the window configs: short train.py runs of each checkout,
  alternated (``bench.training_fps``);
- the learner's gradient step, part by part (``bench.learner_ms``), alternated;
- this checkout's training frames/s with collection in 0 (the learner's process), 1 and 2 worker
  processes (``algo.workers``), alternated.

Writes ``bench/speed.json``; docs/performance.md reads it (``report:speed``).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import statistics
import time
from datetime import date
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from lgpmarl.consensus import random_fleet_policy
from lgpmarl.keys import MU_KEY, SIGMA_KEY
from lgpmarl.studies import bench

#: The training configs timed (train.py overrides): the default and the window view.
CONFIGS = {"default": [], "window": ["observation=window", "model=window"]}


def load_module(root: Path, relative: str, name: str):
    """The module file ``relative`` of checkout ``root``, loaded under ``name`` (beside this checkout's)."""
    spec = importlib.util.spec_from_file_location(name, root / relative)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def env_ab(baseline: Path, batch: int, steps: int = 50, missions: int = 2) -> dict:
    """Env steps of this checkout's local-GP algebra against ``baseline``'s, step by step, one thread.

    Two envs of the same seed fly the same random safe moves; ``gp.local`` calls ``gp.exact`` by
    module, so each env's step runs with one checkout's module in place. ``missions`` whole missions,
    the order of the two alternating every step. Returns each side's median ms per step, steps/s
    (B over the summed step times), the median of the per-step ratios with its quartiles,
    ``same_maps``: whether the two envs ended with the same maps to the bit, and ``not_swapped``: the
    env's other modules that differ in ``baseline`` (run from this checkout on both sides).
    """
    from lgpmarl.gp import exact as ours
    from lgpmarl.gp import local

    theirs = load_module(baseline, "lgpmarl/gp/exact.py", "baseline_gp_exact")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        sides = {"this": ours, "baseline": theirs}
        envs = {who: bench.bench_env(batch, "cpu", steps) for who in sides}
        policies = {who: random_fleet_policy(seed=1, moves=envs[who].lake.moves) for who in sides}
        timed: dict[str, list[float]] = {who: [] for who in sides}

        def step(who: str, td):
            local.exact = sides[who]
            t0 = time.perf_counter()
            td = step_mdp(envs[who].step(policies[who](td)))
            return td, time.perf_counter() - t0

        def reset(who: str):
            local.exact = sides[who]
            return envs[who].reset()

        with torch.no_grad():
            for mission in range(missions + 1):  # the first mission warms both up, untimed
                tds = {who: reset(who) for who in sides}
                for i in range(steps):
                    for who in (("this", "baseline") if (i + mission) % 2 == 0 else ("baseline", "this")):
                        tds[who], dt = step(who, tds[who])
                        if mission:
                            timed[who].append(dt)
        same = all(torch.equal(tds["this"].get(key), tds["baseline"].get(key)) for key in (MU_KEY, SIGMA_KEY))
    finally:
        local.exact = ours
        torch.set_num_threads(threads)
    ratios = [b / a for a, b in zip(timed["this"], timed["baseline"], strict=True)]
    out = {who: {"ms_per_step": 1000 * statistics.median(t), "steps_per_s": batch * len(t) / sum(t)}
           for who, t in timed.items()}
    return out | {"speedup": statistics.median(ratios), "quartiles": statistics.quantiles(ratios, n=4)[::2],
                  "same_maps": same, "not_swapped": not_swapped(baseline)}


#: The env's other modules: ``env_ab`` runs the baseline's ``gp/exact.py`` beside this checkout's copies of them.
ENV_MODULES = ("lgpmarl/gp/local.py", "lgpmarl/gp/core.py", "lgpmarl/env.py", "lgpmarl/fields/algae.py")


def not_swapped(baseline: Path) -> list[str]:
    """The env modules (``ENV_MODULES``) that differ in ``baseline``: ``env_ab`` times this checkout's
    versions of them on both sides, so its ratio is of ``gp/exact.py`` alone (empty: the whole env's)."""
    return [m for m in ENV_MODULES
            if not (baseline / m).is_file() or (baseline / m).read_bytes() != (bench.ROOT / m).read_bytes()]


def alternated(runners: dict, repeats: int) -> dict[object, list[dict]]:
    """Each runner's results over ``repeats`` rounds, the runners' order reversed every other round
    (this machine's speed drifts within minutes: neither side always runs first)."""
    order = list(runners)
    runs: dict[object, list[dict]] = {key: [] for key in order}
    for i in range(repeats):
        for key in (order if i % 2 == 0 else order[::-1]):
            runs[key].append(runners[key]())
    return runs


def fps_summary(rows: list[dict]) -> dict:
    """The median frames/s of ``bench.training_fps`` runs, each run's, and the median learner share."""
    return {"frames_per_s": statistics.median(r["frames_per_s"] for r in rows),
            "runs_frames_per_s": [r["frames_per_s"] for r in rows],
            "learner_share": statistics.median(r["learner_share"] for r in rows)}


def training_ab(baseline: Path, overrides: list[str], repeats: int = 3, episodes: int = 96) -> dict:
    """Training frames/s of this checkout and ``baseline`` at ``overrides``, alternated ``repeats`` times."""
    runs = alternated({who: functools.partial(bench.training_fps, "cpu", episodes=episodes, root=root, overrides=overrides)
                       for who, root in (("this", bench.ROOT), ("baseline", baseline))}, repeats)
    out = {who: fps_summary(rows) for who, rows in runs.items()}
    pairs = [a["frames_per_s"] / b["frames_per_s"] for a, b in zip(runs["this"], runs["baseline"], strict=True)]
    return out | {"speedup": out["this"]["frames_per_s"] / out["baseline"]["frames_per_s"], "pairs": pairs}


def learner_ab(baseline: Path, overrides: list[str], repeats: int = 3) -> dict:
    """ms per gradient step of this checkout and ``baseline`` (``bench.learner_ms``), alternated."""
    runs = alternated({who: functools.partial(bench.learner_ms, overrides, root)
                       for who, root in (("this", bench.ROOT), ("baseline", baseline))}, repeats)
    out = {}
    for who, rows in runs.items():
        best = min(rows, key=lambda r: r["ms_per_update"])  # the least disturbed run, with its parts
        out[who] = {"median_ms": statistics.median(r["ms_per_update"] for r in rows),
                    "runs_ms": [r["ms_per_update"] for r in rows], "parts_ms_fastest": best["parts_ms"]}
    return out | {"speedup": out["baseline"]["median_ms"] / out["this"]["median_ms"]}


def workers_fps(counts: list[int], repeats: int = 3, episodes: int = 96) -> dict:
    """Training frames/s of this checkout's default config with ``algo.workers`` = each of ``counts``,
    the settings alternated ``repeats`` times (0: the in-process collector)."""
    runs = alternated({w: functools.partial(bench.training_fps, "cpu", episodes=episodes, overrides=[f"algo.workers={w}"])
                       for w in counts}, repeats)
    out = {}
    for w, rows in runs.items():
        summary = fps_summary(rows)
        out[w] = {"frames_per_s": summary["frames_per_s"], "runs_frames_per_s": summary["runs_frames_per_s"],
                  "collect_share": 1 - summary["learner_share"]}
    return out


def table(r: dict) -> str:
    """The paired rows of ``bench/speed.json`` as markdown: each side's figure and the speed-up."""
    this, base = f"this checkout ({r['commit']})", f"baseline ({r['baseline']})"
    lines = [f"`make bench-speed` of {r['date']} (torch {r['torch']}); each row's two sides measured in turn.", "",
             f"| what | {this} | {base} | speed-up |", "|---|---:|---:|---:|"]
    hybrid = sorted({m for row in r["env"].values() for m in row.get("not_swapped", [])})
    if hybrid:
        lines.append(f"| env rows: `gp/exact.py` alone (the baseline's {', '.join(hybrid)} differ; both sides ran this "
                     "checkout's) | | | |")
    for b, row in r["env"].items():
        q = row["quartiles"]
        lines.append(f"| env, B = {b}, one thread: ms per step (steps/s) | {row['this']['ms_per_step']:.2f} "
                     f"({row['this']['steps_per_s']:.0f}) | {row['baseline']['ms_per_step']:.2f} "
                     f"({row['baseline']['steps_per_s']:.0f}) | {row['speedup']:.2f}x ({q[0]:.2f}-{q[1]:.2f}) |")
    runs = lambda v: " / ".join(f"{x:.0f}" if x > 50 else f"{x:.1f}" for x in v)  # noqa: E731
    for name, row in r.get("learner", {}).items():
        lines.append(f"| learner, one gradient step, {name} config: ms (runs) | {row['this']['median_ms']:.1f} "
                     f"({runs(row['this']['runs_ms'])}) | {row['baseline']['median_ms']:.1f} "
                     f"({runs(row['baseline']['runs_ms'])}) | {row['speedup']:.2f}x |")
    for name, row in r.get("training", {}).items():
        lines.append(f"| training frames/s, {name} config, 96 missions (runs) | {row['this']['frames_per_s']:.0f} "
                     f"({runs(row['this']['runs_frames_per_s'])}) | {row['baseline']['frames_per_s']:.0f} "
                     f"({runs(row['baseline']['runs_frames_per_s'])}) | {row['speedup']:.2f}x |")
    if r.get("workers"):
        lines += ["", "| collection (this checkout, default config) | training frames/s (runs) | collection's share |",
                  "|---|---:|---:|"]
        for w, row in r["workers"].items():
            what = "in the learner's process (`algo.workers=0`)" if int(w) == 0 else f"`algo.workers={w}`"
            lines.append(f"| {what} | {row['frames_per_s']:.0f} ({runs(row['runs_frames_per_s'])}) | "
                         f"{100 * row['collect_share']:.0f} % |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--baseline", type=Path, required=True, help="the checkout to compare with")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    p.add_argument("--repeats", type=int, default=3, help="alternated training runs and learner timings per side")
    p.add_argument("--skip-training", action="store_true", help="the env rows alone")
    p.add_argument("--workers", type=int, nargs="*", default=[0, 1, 2],
                   help="algo.workers settings timed on this checkout (none: skip those rows)")
    p.add_argument("--out", type=Path, default=bench.ROOT / "bench" / "speed.json")
    a = p.parse_args()
    a.baseline = a.baseline.resolve()  # the learner's script reads its config by absolute path
    if not (a.baseline / "lgpmarl").is_dir():
        p.error(f"--baseline {a.baseline} is not a checkout of this project (no lgpmarl/ in it)")
    results: dict = {"date": str(date.today()), "baseline": bench.learner_meta(a.baseline)["baseline_commit"],
                     "commit": bench.learner_meta(bench.ROOT)["baseline_commit"], "torch": torch.__version__}
    a.out.parent.mkdir(parents=True, exist_ok=True)

    def save(what: str, row) -> None:  # each row as it is measured: a failure later keeps the earlier ones
        print(f"{what}: {json.dumps(row)}")
        a.out.write_text(json.dumps(results, indent=2))

    results["env"] = {}
    for b in a.batches:
        results["env"][b] = env_ab(a.baseline, b)
        save(f"env B={b}", results["env"][b])
    if not a.skip_training:
        results["training"], results["learner"] = {}, {}
        for name, overrides in CONFIGS.items():
            results["learner"][name] = learner_ab(a.baseline, overrides, a.repeats)
            save(f"learner {name}", results["learner"][name])
            results["training"][name] = training_ab(a.baseline, overrides, a.repeats)
            save(f"training {name}", results["training"][name])
        if a.workers:
            results["workers"] = workers_fps(a.workers, a.repeats)
            save("workers", results["workers"])
    print(table(results) + f"wrote {a.out}")


if __name__ == "__main__":
    main()
