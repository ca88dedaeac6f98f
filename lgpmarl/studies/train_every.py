"""Fewer gradient steps per collected frame (``algo.train_every``): how much faster, and what it costs.

    python -m lgpmarl.studies.train_every fps --out bench/train_every/fps.json
    python -m lgpmarl.studies.train_every verdict --tag te20 --out results/ablations/train_every \
        results/ablations/train_every/algae_paper_n3_seed0 results/ablations/train_every/algae_paper_n3_seed1

``fps``: short train.py runs (``--missions`` missions, learning from the 16th) of each config of
``CONFIGS`` at each ``--every``, alternated ``--repeats`` times, so the shared machine's drift falls on
every setting alike: training frames/s per setting and the speed-up over the first ``--every``.

``verdict``: evaluate.py folders (one per evaluation seed, every policy on the same held-out missions);
each policy whose file name carries ``_<tag>`` is paired with its twin, the same name without it (the
same recipe and training seed at the default ``train_every``): the final nSoR of both, their paired
Wilcoxon p, and, pooled over the training seeds, the mission-by-mission difference of the two means
with its 95 % interval: the figure that says whether fewer gradient steps end at the same nSoR.
"""

from __future__ import annotations

import argparse
import json
import math
from datetime import date
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from lgpmarl.evaluation import policy_name, read_final
from lgpmarl.studies.bench import ROOT, training_fps

#: The configs of the ``fps`` rows (train.py overrides): the default (centred) view and the window view.
CONFIGS = {"default": [], "window": ["observation=window", "model=window"]}


def fps(every: list[int], repeats: int, missions: int) -> dict:
    """Training frames/s of each config at each ``train_every``, the runs alternated ``repeats`` times."""
    runs: dict[str, dict[int, list[dict]]] = {name: {e: [] for e in every} for name in CONFIGS}
    for _ in range(repeats):
        for name, overrides in CONFIGS.items():
            for e in every:
                run = training_fps("cpu", missions, overrides=[*overrides, f"algo.train_every={e}"])
                runs[name][e].append(run)
                print(f"{name} train_every={e}: {run['frames_per_s']:.1f} frames/s, learner "
                      f"{run['learner_share']:.0%} of the loop", flush=True)
    out: dict = {"date": str(date.today()), "missions": missions, "repeats": repeats, "every": every, "configs": {}}
    for name, by_every in runs.items():
        rates = {e: [r["frames_per_s"] for r in done] for e, done in by_every.items()}
        base = float(np.mean(rates[every[0]]))
        out["configs"][name] = {str(e): {"frames_per_s": float(np.mean(rates[e])), "runs": rates[e],
                                         "speedup": float(np.mean(rates[e])) / base,
                                         "learner_share": float(np.mean([r["learner_share"] for r in done]))}
                                for e, done in by_every.items()}
    return out


def twin(label: str, tag: str) -> str | None:
    """The file name of ``label``'s policy without ``_<tag>`` (its default-``train_every`` twin), or None."""
    name = policy_name(label)
    if not name or f"_{tag}" not in name:
        return None
    return name.replace(f"_{tag}", "")


def verdict(folders: list[Path], tag: str) -> dict:
    """Per evaluation folder: each tagged policy against its twin, and the two pooled over training seeds."""
    seeds = {}
    for folder in folders:
        final = read_final(folder / "final.csv")
        by_name = {policy_name(label): label for label in final if policy_name(label)}
        pairs, news, olds = [], [], []
        for name, label in by_name.items():
            other = twin(label, tag)
            if other is None:
                continue
            if other not in by_name:
                raise ValueError(f"{folder}: {label} has no twin {other} among {sorted(by_name)}")
            new, old = final[label], final[by_name[other]]
            news.append(new)
            olds.append(old)
            pairs.append({"policy": name, "twin": other, "nsor": float(new.mean()),
                          "twin_nsor": float(old.mean()), "p_value": float(wilcoxon(new, old).pvalue)})
        if not pairs:
            raise ValueError(f"{folder}: no policy named with _{tag}")
        new, old = np.mean(news, 0), np.mean(olds, 0)
        d = new - old
        half = 1.96 * d.std(ddof=1) / math.sqrt(d.size)
        seeds[folder.name] = {"missions": int(d.size), "pairs": pairs, "pooled": {
            "nsor": float(new.mean()), "twin_nsor": float(old.mean()), "difference": float(d.mean()),
            "ci95": [float(d.mean() - half), float(d.mean() + half)], "p_value": float(wilcoxon(new, old).pvalue)}}
    return {"tag": tag, "seeds": seeds}


def fps_table(r: dict) -> str:
    every = r["every"]
    rows = ["| config | " + " | ".join(f"train_every={e}" for e in every) + " |", "|---|" + "---:|" * len(every)]
    for name, by_every in r["configs"].items():
        cells = []
        for e in every:
            row = by_every[str(e)]
            runs = " / ".join(f"{v:.0f}" for v in row["runs"])
            cells.append(f"{row['frames_per_s']:.0f} frames/s ({runs}), {row['speedup']:.2f}x; "
                         f"learner {row['learner_share']:.0%}")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def verdict_table(r: dict) -> str:
    rows = [f"| held-out missions | policy ({r['tag']}) | its nSoR | twin | twin's nSoR | Wilcoxon p |",
            "|---|---|---:|---|---:|---:|"]
    for seed, s in r["seeds"].items():
        for p in s["pairs"]:
            rows.append(f"| {seed} | {p['policy']} | {p['nsor']:.3f} | {p['twin']} | {p['twin_nsor']:.3f} | {p['p_value']:.2g} |")
        pooled = s["pooled"]
        lo, hi = pooled["ci95"]
        rows.append(f"| {seed} | **both training seeds** (mission means) | {pooled['nsor']:.3f} | | {pooled['twin_nsor']:.3f} | "
                    f"{pooled['p_value']:.2g}; difference {pooled['difference']:+.4f} (95 %: {lo:+.4f} to {hi:+.4f}) |")
    return "\n".join(rows) + "\n"


def table(r: dict) -> str:
    """The markdown of a ``fps`` or a ``verdict`` result (``report:train_every``)."""
    return fps_table(r) if "configs" in r else verdict_table(r)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fps", help="training frames/s per config and train_every, alternated runs")
    f.add_argument("--every", type=int, nargs="+", default=[10, 20])
    f.add_argument("--repeats", type=int, default=3)
    f.add_argument("--missions", type=int, default=96)
    f.add_argument("--out", type=Path, default=ROOT / "bench" / "train_every" / "fps.json")
    v = sub.add_parser("verdict", help="tagged policies against their twins on the same held-out missions")
    v.add_argument("folders", type=Path, nargs="+", help="evaluate.py output folders, one per evaluation seed")
    v.add_argument("--tag", default="te20")
    v.add_argument("--out", type=Path, required=True, help="folder for summary.json")
    a = p.parse_args(argv)
    if a.command == "fps":
        result, path = fps(a.every, a.repeats, a.missions), a.out
    else:
        result, path = verdict(a.folders, a.tag), a.out / "summary.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(table(result), end="")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
