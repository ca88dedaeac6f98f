"""The levers of "seek the blooms": policies of one training protocol beside the baselines and the oracle.

    python -m lgpmarl.studies.levers --policies policies/levers --agents 3 --seeds 0 1 --episodes 300 \
        --fly-prefer-new --out results/levers/quick_algae_n3
    ... --add    # later: fly only the policies shipped since, on the same missions, and join them

Every policy of ``--policies`` trained on the cell (benchmark, scenario, fleet size, map) is flown
with the baselines on the held-out missions of each evaluation seed: one ``evaluate`` per seed, so
the Wilcoxon tests pair the same missions. A policy's lever is its reward and the settings where it
differs from its preset (the index's ``changes``); its row gives the final nSoR per evaluation seed
and over both, and whether it wins at 100 % of the budget (lower than every baseline with p < 0.05 on
every seed). With ``--fly-prefer-new``, each policy trained without ``consensus.prefer_new`` is flown
with it as well (a lever that needs no training). Beside them, the oracle's two references for the cell (``make oracle``: the same number
of samples placed with no path, evenly over the lake or on the blooms, in the local GPs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from lgpmarl import checkpoint, dqn
from lgpmarl.config import BenchmarkConfig, EvalConfig, GPConfig
from lgpmarl.evaluation import (
    evaluate,
    fleet_planners,
    flight_title,
    fly,
    join_outputs,
    policy_label,
)
from lgpmarl.runtime import apply_threads
from lgpmarl.studies import policies
from lgpmarl.studies.oracle import variant_name
from lgpmarl.studies.reproduce import BASELINES, cell_benchmark, peak_gb, verdict

POINT = "100%"
#: The name suffix of a policy flown with ``consensus.prefer_new`` though trained without it (``--fly-prefer-new``).
FLOWN_NEW = " flown with prefer_new"
#: The label suffix of a baseline flown with the ``prefer_new`` consensus.
NEW_BASELINE = " + prefer_new"
ORACLE = {"lake/local": "even survey", "truth/local": "on the blooms"}


#: Settings that say which cell a policy flies (its table says them), not what it changes.
CELL_SETTINGS = ("consensus.prefer_new", "benchmark.map")


def lever(entry: dict, flown_new: bool = False) -> str:
    """A policy's lever: its reward, what else it changes from its preset, and its consensus (trained with,
    or flown with, ``prefer_new``; else the paper's). A changed model is named by its preset
    (``model=window``, not its layers). ``entry["prefer_new"]``: as ``dqn.trained_prefer_new``."""
    changes = dict(entry.get("changes", {}))
    if "model.name" in changes:
        changes = {k: v for k, v in changes.items() if not k.startswith("model.")} | {"model": changes["model.name"]}
    changed = [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(changes.items()) if k not in CELL_SETTINGS]
    consensus = ("paper consensus, flown with prefer_new" if flown_new else
                 "prefer_new" if entry.get("prefer_new") else "paper consensus")
    return " ".join([f"reward={entry['reward']}", *changed]) + f" ({consensus})"


def trained_model(config: dict) -> GPConfig:
    """The local-GP settings a policy was trained with (its checkpoint's ``config``), which every planner of
    its table flies."""
    return GPConfig(**config["gp"]) if config.get("gp") else GPConfig()


def flight(cfg: EvalConfig, entries: dict[str, dict], folder: Path, fly_new: bool):
    """The planners of ``cfg``; with ``fly_new``, each policy trained without ``prefer_new`` and each
    baseline flown with it too. The policies come first (the Wilcoxon tests are stored from the
    earlier planner to the later), each labelled by its file, even when it is the only one."""
    out = fleet_planners(cfg)
    planned = list(out.planners.items())
    dqn = {policy_label(e["file"]): pair for e, (_, pair) in zip(entries.values(), planned, strict=False)}
    baselines = dict(planned[len(entries):])
    without = {name: e for name, e in entries.items() if not e["prefer_new"]}
    if fly_new and (without or baselines):
        extra = fleet_planners(dataclasses.replace(  # on the first flight's model, whatever its checkpoints
            cfg, prefer_new=True, checkpoint=[str(folder / e["file"]) for e in without.values()] or None,
            planners=(["dqn"] if without else []) + [p for p in cfg.planners if p != "dqn"]), kernel=out.kernel)
        extra_planned = list(extra.planners.items())
        for entry, (_, pair) in zip(without.values(), extra_planned, strict=False):
            dqn[policy_label(entry["file"] + FLOWN_NEW)] = pair
        baselines.update({label + NEW_BASELINE: pair for label, pair in extra_planned[len(without):]})
    out.planners = {**dqn, **baselines}
    return out


def join(cfg: EvalConfig, entries: dict[str, dict], folder: Path, fly_new: bool, earlier: dict) -> dict:
    """Fly the policies of ``entries`` that the evaluation ``earlier`` (``cfg.out``'s summary) lacks, on its
    missions, and join them to it (``evaluation.join_outputs``); its summary, with them."""
    flown = set(earlier["planners"])
    missing = {name: e for name, e in entries.items() if policy_label(e["file"]) not in flown}
    if not missing:
        return earlier
    cfg = dataclasses.replace(cfg, planners=["dqn"], checkpoint=[str(folder / e["file"]) for e in missing.values()])
    planned = flight(cfg, missing, folder, fly_new)
    return join_outputs(fly(cfg, planned), Path(cfg.out), flight_title(cfg, planned))


def cell_entries(folder: Path, bench: str, scenario: str, agents: int, map_name: str,
                 reward: str | None = None) -> dict[str, dict]:
    """name -> index entry of every policy of the cell in ``folder`` (of one ``reward``), by lever then training seed."""
    index = policies.read_index(folder)
    cell = {"benchmark": bench, "scenario": scenario, "agents": agents, "map": map_name}
    found = policies.find(folder, **cell, **({"reward": reward} if reward else {}))
    configs = {name: checkpoint.load(folder / index[name]["file"])["config"] for name in found}
    entries = {name: {**index[name], "prefer_new": dqn.trained_prefer_new(config), "model": trained_model(config)}
               for name, config in configs.items()}
    return dict(sorted(entries.items(), key=lambda item: (lever(item[1]), item[1]["seed"])))


def oracle_references(path: Path, cell: str, model: GPConfig | None = None) -> dict[str, float]:
    """The oracle's final nSoR for the cell (``results/oracle/summary.json``), or nothing when it has none.

    For policies trained on other local-GP settings than the defaults (``model``; the fit aside, the
    oracle's own ``--fit``), the row of that variant (``oracle --gp``), so the references use the model the
    table's planners fly."""
    if not path.is_file():
        return {}
    if model is not None:
        default = dataclasses.asdict(GPConfig())
        changed = {k: v for k, v in dataclasses.asdict(model).items() if v != default[k] and k != "optimizer"}
        cell = f"{cell} {variant_name(changed)}" if changed else cell
    row = json.loads(path.read_text()).get(cell, {})
    return {label: row[key]["mean"] for key, label in ORACLE.items() if key in row}


def summarise(entries: dict[str, dict], per_seed: dict[int, dict], oracle: dict[str, float]) -> dict:
    """Rows per policy (and per policy flown with ``prefer_new``) and per baseline: final nSoR per
    evaluation seed, the mean over seeds, the verdict."""
    seeds = sorted(per_seed)
    first = per_seed[seeds[0]]["planners"]
    baseline_labels = tuple(b + suffix for suffix in ("", NEW_BASELINE) for b in BASELINES if b + suffix in first)
    rows = {}
    flown = [(name + suffix, entry, suffix == FLOWN_NEW) for suffix in ("", FLOWN_NEW) for name, entry in entries.items()]
    for name, entry, flown_new in flown:
        label = policy_label(entry["file"] + (FLOWN_NEW if flown_new else ""))
        if label not in first:
            continue
        verdicts = {s: verdict(per_seed[s], [label], baseline_labels, points=(POINT,))[label] for s in seeds}
        nsor = {s: per_seed[s]["planners"][label][POINT]["nsor"]["mean"] for s in seeds}
        rows[name] = {"lever": lever(entry, flown_new), "seed": entry["seed"], "missions_trained": entry["missions_trained"],
                      "train_seconds": entry.get("train_seconds"), "nsor": nsor,
                      "sigma_mean": {s: per_seed[s]["planners"][label][POINT]["sigma_mean"]["mean"] for s in seeds},
                      "wins": all(v["wins"][POINT] for v in verdicts.values()),
                      "margin": {s: verdicts[s]["margin"][POINT] for s in seeds}}
    baselines = {b: {s: per_seed[s]["planners"][b][POINT]["nsor"]["mean"] for s in seeds} for b in baseline_labels}
    return {"policies": rows, "baselines": baselines, "oracle": oracle, "seeds": seeds}


def _mean(values: dict) -> float:
    return sum(values.values()) / len(values)


def table(results: dict) -> str:
    """The lever table of a study's summary: one row per policy, then the baselines and the oracle."""
    lines = []
    for cell, r in results.items():
        seeds = r["seeds"]
        s = r["settings"]
        lines += [f"### {cell.replace('_n', ', N = ')} ({s['map']}, {s['episodes']} missions per evaluation seed, "
                  f"seeds {', '.join(map(str, seeds))})", "",
                  "| planner | lever | training seed | missions trained (its best.pt) | final nSoR per evaluation seed | mean | "
                  "mean sigma at the end | beats every baseline (p < 0.05, each seed) |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, p in r["policies"].items():
            per = " / ".join(f"{p['nsor'][str(e)]:.3f}" for e in seeds)
            lines.append(f"| D-DQL `{name}` | {p['lever']} | {p['seed']} | {p['missions_trained']} | {per} | "
                         f"{_mean(p['nsor']):.3f} | {_mean(p['sigma_mean']):.2f} | {'yes' if p['wins'] else 'no'} |")
        for b, v in r["baselines"].items():
            per = " / ".join(f"{v[str(e)]:.3f}" for e in seeds)
            lines.append(f"| {b} | | | | {per} | {_mean(v):.3f} | | |")
        for label, v in r["oracle"].items():
            lines.append(f"| oracle: {label} (local GPs, seed 0) | | | | | {v:.3f} | | |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", type=Path, default=policies.POLICY_DIR / "levers", help="folder with index.json")
    p.add_argument("--benchmark", default="algae", choices=["algae", "wqp"])
    p.add_argument("--scenario", default="paper", choices=["paper", "open"])
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--map", default=BenchmarkConfig.map)
    p.add_argument("--reward", default=None, help="only the policies of this reward (default: every one)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="held-out mission streams")
    p.add_argument("--baselines", nargs="+", default=["lmpp", "rwpp", "pso", "rhp"], choices=["lmpp", "rwpp", "pso", "rhp"])
    p.add_argument("--fly-prefer-new", action="store_true",
                   help="also fly each policy trained without consensus.prefer_new with it (rows of their own)")
    p.add_argument("--reuse", action="store_true",
                   help="summarise the per-seed evaluations already in --out (seed<s>/summary.json) instead of flying them again")
    p.add_argument("--add", action="store_true",
                   help="fly only the cell's policies that --out's per-seed evaluations lack, on the same missions, and "
                        "join them there (their tests against the earlier planners at 100 %% of the budget)")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--oracle", type=Path, default=Path("results/oracle/summary.json"))
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    if a.episodes < 1 or a.agents < 1:
        p.error("--episodes and --agents must be >= 1")
    apply_threads(a.threads)
    entries = cell_entries(a.policies, a.benchmark, a.scenario, a.agents, a.map, a.reward)
    if not entries:
        p.error(f"no {a.benchmark} ({a.scenario}) policy of {a.agents} vehicle(s) on {a.map} in {a.policies}")
    models = {dataclasses.astuple(e["model"]) for e in entries.values()}
    if len(models) > 1:  # a table's planners all fly its first policy's model: one table per model
        p.error(f"the {a.benchmark} policies of {a.agents} vehicle(s) on {a.map} in {a.policies} were trained on "
                f"{len(models)} local-GP settings ({', '.join(entries)}): a lever of the model needs a folder "
                "of its own, so that its baselines fly the same model")
    bench = cell_benchmark(entries, a.benchmark, a.scenario, a.map)
    t0 = time.perf_counter()
    per_seed = {}
    for seed in a.seeds:
        cfg = EvalConfig(benchmark=bench, agents=a.agents, planners=["dqn", *a.baselines],
                         checkpoint=[str(a.policies / e["file"]) for e in entries.values()], episodes=a.episodes,
                         num_envs=a.num_envs, seed=seed, device=a.device, out=str(a.out / f"seed{seed}"))
        done = a.out / f"seed{seed}" / "summary.json"
        if a.add and done.is_file():
            per_seed[seed] = join(cfg, entries, a.policies, a.fly_prefer_new, json.loads(done.read_text()))
        elif a.reuse and done.is_file():
            per_seed[seed] = json.loads(done.read_text())
        else:
            per_seed[seed] = evaluate(cfg, flight(cfg, entries, a.policies, a.fly_prefer_new), pictures=False)
    cell = f"{a.benchmark}_n{a.agents}"
    summary = summarise(entries, per_seed, oracle_references(a.oracle, cell, next(iter(entries.values()))["model"]))
    summary = json.loads(json.dumps(summary))  # the seeds as the summary file holds them (strings)
    summary["settings"] = {"map": a.map, "scenario": a.scenario, "episodes": a.episodes,
                           "seconds": round(time.perf_counter() - t0), "peak_resident_gb": peak_gb()}
    before = a.out / "summary.json"
    if (a.reuse or a.add) and before.is_file():  # the cost of the evaluations, not of summarising them again
        earlier = json.loads(before.read_text()).get(cell, {}).get("settings", {})
        if a.reuse:
            summary["settings"].update({k: earlier[k] for k in ("seconds", "peak_resident_gb") if k in earlier})
        else:  # the earlier flights' cost and this one's
            summary["settings"]["seconds"] += earlier.get("seconds", 0)
            summary["settings"]["peak_resident_gb"] = max(summary["settings"]["peak_resident_gb"],
                                                          earlier.get("peak_resident_gb", 0))
    results = {cell: summary}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "summary.json").write_text(json.dumps(results, indent=2))
    (a.out / "table.md").write_text(table(results))
    print(table(results))
    return results


if __name__ == "__main__":
    main()
