"""Paired evaluation of fleet policies on held-out missions: rollouts, metrics, tables, statistics."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from lgpmarl.allocator import release_free_heap
from lgpmarl.defaults import KernelConfig
from lgpmarl.env import IPPEnv
from lgpmarl.keys import MU_KEY, POSITION_KEY, SIGMA_KEY
from lgpmarl.lake import Lake
from lgpmarl.metrics import (
    CHECKPOINTS,
    METRIC_KEYS,
    budget_checkpoints,
    error_by_sigma,
    mission_metrics,
    sigma_bands,
)

#: First mission seeds of the held-out streams. Evaluation mission i of seed s is drawn from
#: mission seed ``BASE + SEED_STRIDE * s + i``, never from a training env's generator.
TRAIN_EVAL_SEED = 1_000_003  # periodic evaluation during training
TEST_SEED = 50_000_003  # evaluate.py
SEED_STRIDE = 1_000_000  # missions per evaluation (or training) seed


@dataclass
class Missions:
    """A greedy rollout of B missions with the ground truths it ran on."""

    td: TensorDictBase  # (B, T) rollout
    fields: torch.Tensor  # (B, H, W)
    truth: torch.Tensor  # (B, n_water)


@torch.no_grad()
def run_missions(env: IPPEnv, policy, seed: int) -> Missions:
    """One greedy mission per env slot: the missions of mission seeds ``seed, ..., seed + B - 1``.

    Each mission (its ground truth and start cells) is drawn from its own seed, so it depends
    neither on the policy nor on the batch size: every planner sees the same missions, and
    mission s is the same whether it runs in a batch of 1 or of 50.
    """
    env.set_seed(seed)
    env.mission_seeds = seed + torch.arange(env.batch_size[0])
    try:
        td0 = env.reset()
    finally:
        env.mission_seeds = None
    fields, truth = env.fields.clone(), env.truth.clone()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(env.max_steps, policy, auto_reset=False, tensordict=td0, break_when_any_done=False)
    return Missions(td, fields, truth)


def in_batches(env: IPPEnv, policy, seed: int, episodes: int):
    """The ``episodes`` missions of mission seeds ``seed, seed + 1, ...``, ``env``'s batch at a time.

    Yields each batch's ``Missions`` and how many of its missions count (the last batch is trimmed).
    """
    b = env.batch_size[0]
    for i in range(math.ceil(episodes / b)):
        yield run_missions(env, policy, seed + i * b), min(b, episodes - i * b)


def summarise_missions(env: IPPEnv, policy, seed: int, episodes: int) -> tuple[dict[str, float], Missions]:
    """``summarise`` of the ``episodes`` missions of mission seeds ``seed, seed + 1, ...`` (``in_batches``),
    and the first mission. Only one batch's rollout is held at once: on a large lake a rollout of 50
    missions is ~0.4 GB."""
    totals, first, finals = {"nsor": 0.0, "return": 0.0, "collisions": 0.0}, None, []
    for missions, take in in_batches(env, policy, seed, episodes):
        part = summarise(missions.td[:take])
        totals = {k: v + part[k] * (1 if k == "collisions" else take) for k, v in totals.items()}
        finals.append(missions.td.get(("next", "nsor"))[:take, -1].double().cpu())
        if first is None:
            first = Missions(missions.td[:1].clone(), missions.fields[:1].clone(), missions.truth[:1].clone())
        del missions
    out = {k: v if k == "collisions" else v / episodes for k, v in totals.items()}
    finals = torch.cat(finals)
    out["nsor_se"] = float(finals.std() / math.sqrt(episodes)) if episodes > 1 else 0.0  # the mean's standard error
    return out, first


def rollout(env: IPPEnv, policy, seed: int) -> TensorDictBase:
    return run_missions(env, policy, seed).td


def summarise(td: TensorDictBase) -> dict[str, float]:
    """Mean final nSoR, mean per-agent return and total rejected moves of a rollout."""
    nxt = td.get("next")
    return {
        "nsor": nxt.get("nsor")[:, -1].mean().item(),
        "return": nxt.get(("agents", "reward")).sum(1).mean().item(),
        "collisions": nxt.get(("agents", "collisions"))[:, -1].sum().item(),
    }


def with_start(td: TensorDictBase, key) -> torch.Tensor:
    """(B, T+1, ...) values of ``key`` over rollouts ``td`` (B, T), the state before the first step included."""
    key = key if isinstance(key, tuple) else (key,)
    return torch.cat((td.get(key)[:, :1], td.get(("next", *key))), 1)


def paths(td: TensorDictBase, mission: int = 0) -> torch.Tensor:
    """(T+1, N, 2) positions of one mission, start included."""
    return with_start(td[mission:mission + 1], POSITION_KEY)[0]


def final_maps(td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, n_water) model mean and sigma at the end of each mission."""
    return td.get(("next", MU_KEY))[:, -1], td.get(("next", SIGMA_KEY))[:, -1]


def step_metrics(env: IPPEnv, missions: Missions) -> dict[str, torch.Tensor]:
    """Every metric at every step, start included: name -> (B, T+1)."""
    td = missions.td
    out = mission_metrics(env.lake, missions.truth, with_start(td, MU_KEY), with_start(td, SIGMA_KEY))
    return {k: v.cpu() for k, v in out.items()}


# ---------------------------------------------------------------------------------------- results
@dataclass
class PlannerResult:
    """Per-mission, per-step metrics of one planner over all evaluated missions."""

    label: str
    metrics: dict[str, np.ndarray]  # name -> (M, T+1)
    collisions: np.ndarray  # (M,) rejected moves per mission
    example: dict  # one mission's fields / paths / maps for the figures
    error_bands: dict[str, np.ndarray] = field(default_factory=dict)  # metrics.error_by_sigma at the end, all missions

    def at(self, name: str, point: str) -> np.ndarray:
        """(M,) values of metric ``name`` at budget checkpoint ``point`` ("33%", "66%" or "100%")."""
        t = budget_checkpoints(self.metrics[name].shape[1] - 1)[point]
        return self.metrics[name][:, t]


def write_step_csv(results: list[PlannerResult], path: Path, max_steps: int) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["planner", "mission", "step", "budget_fraction", *METRIC_KEYS])
        for r in results:
            m, t1 = r.metrics["nsor"].shape
            for i in range(m):
                for t in range(t1):
                    w.writerow([r.label, i, t, round(t / max_steps, 4),
                                *(f"{r.metrics[k][i, t]:.6g}" for k in METRIC_KEYS)])


def write_final_csv(results: list[PlannerResult], path: Path, append: bool = False) -> None:
    """Each mission's metrics at the end of its budget, per planner: the small file that ships with a result
    (``metrics.csv``, every step, stays out of the repository). ``append``: add the planners' lines to the file."""
    with open(path, "a" if append else "w", newline="") as fh:
        w = csv.writer(fh)
        if not append:
            w.writerow(["planner", "mission", *METRIC_KEYS])
        for r in results:
            for i in range(r.metrics["nsor"].shape[0]):
                w.writerow([r.label, i, *(f"{r.metrics[k][i, -1]:.6g}" for k in METRIC_KEYS)])


def read_final(path: Path, metric: str = "nsor") -> dict[str, np.ndarray]:
    """Per planner, each mission's final ``metric`` from a ``write_final_csv`` file, in mission order."""
    final: dict[str, dict[int, float]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            final.setdefault(row["planner"], {})[int(row["mission"])] = float(row[metric])
    return {label: np.array([v for _, v in sorted(m.items())]) for label, m in final.items()}


def summary(results: list[PlannerResult]) -> dict:
    """planner -> budget point -> metric -> {mean, std}; plus rejected moves."""
    out = {}
    for r in results:
        entry = {p: {k: {"mean": float(r.at(k, p).mean()), "std": float(r.at(k, p).std())} for k in METRIC_KEYS}
                 for p in CHECKPOINTS}
        entry["missions"] = int(r.metrics["nsor"].shape[0])
        if r.error_bands:
            entry["error_by_sigma"] = error_shares(r.error_bands)
        entry["collisions_total"] = int(r.collisions.sum())
        out[r.label] = entry
    return out


def error_shares(bands: dict[str, np.ndarray]) -> dict:
    """``error_by_sigma`` sums as shares: per sigma band, its part of the pooled final nSoR (``error``) and of
    the over-estimates (``over``), both over the total field, and its shares of the field and of the cells."""
    field_total, cells_total = bands["field"].sum(), bands["cells"].sum()
    out = {label: {"error": float(bands["error"][i] / field_total), "over": float(bands["over"][i] / field_total),
                   "field": float(bands["field"][i] / field_total), "cells": float(bands["cells"][i] / cells_total)}
           for i, label in enumerate(sigma_bands())}
    out["pooled_nsor"] = float(bands["error"].sum() / field_total)
    return out


def error_bands_markdown(planners: dict) -> str:
    """Where each planner's final error lies, by the model's final sigma, from ``summary``'s ``error_by_sigma``."""
    bands = sigma_bands()
    lines = ["Where the final error lies, by the model's final sigma, pooled over the missions: each band's share "
             "of sum |mu - f| / sum f (its over-estimates in brackets), then its share of the field and of the "
             "water cells.", "", "| planner | pooled nSoR | " + " | ".join(bands) + " |", "|---|---|" + "---|" * len(bands)]
    for label, entry in planners.items():
        if "error_by_sigma" not in entry:
            continue
        shares = entry["error_by_sigma"]
        cells = [f"{shares[b]['error']:.3f} ({shares[b]['over']:.3f}); field {shares[b]['field']:.2f}, "
                 f"cells {shares[b]['cells']:.2f}" for b in bands]
        lines.append(f"| {label} | {shares['pooled_nsor']:.3f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paired_tests(results: list[PlannerResult], metric: str = "nsor") -> dict:
    """Wilcoxon signed-rank tests, paired by mission, for every pair of planners at 33/66/100 %.

    ``out[a][b][point]`` = {"p_value", "mean_difference" (a - b; negative: a is lower)}.
    """
    out: dict = {}
    for i, a in enumerate(results):
        for b in results[i + 1:]:
            for point in CHECKPOINTS:
                out.setdefault(a.label, {}).setdefault(b.label, {})[point] = paired_wilcoxon(
                    a.at(metric, point), b.at(metric, point))
    return out


def paired_wilcoxon(a: np.ndarray, b: np.ndarray) -> dict:
    """The Wilcoxon signed-rank test of per-mission values ``a`` against ``b``: {"p_value", "mean_difference"
    (a - b)}; the p-value is NaN when the two are the same on every mission."""
    from scipy.stats import wilcoxon

    # In float64: scipy keeps the input's precision, and in float32 a p-value below
    # ~1e-45 (300 missions all one way) underflows to 0.
    diff = a.astype(np.float64) - b
    p = float("nan") if np.allclose(diff, 0) else float(wilcoxon(diff).pvalue)
    return {"p_value": p, "mean_difference": float(diff.mean())}


def paired_test(paired: dict, a: str, b: str) -> dict:
    """The tests of planners ``a`` and ``b`` by point from ``paired_tests``' output, whichever order they were run in
    (the test is symmetric)."""
    return paired.get(a, {}).get(b) or paired[b][a]


def best_against_others(finals: dict[str, np.ndarray], paired: dict, metric: str = "nsor") -> dict:
    """The best planner at 100 % of the budget against each other one, read from ``paired_tests``' output.
    ``finals``: planner -> (M,) final ``metric``."""
    best = min(finals, key=lambda k: finals[k].mean())
    tests = {}
    for label in finals:
        if label != best:
            pair = paired_test(paired, best, label)
            tests[label] = {"p_value": pair["100%"]["p_value"], "best_mean": float(finals[best].mean()),
                            "other_mean": float(finals[label].mean())}
    return {"metric": f"{metric} at 100%", "best": best, "against": tests}


def table_markdown(planners: dict, title: str = "") -> str:
    """The paper's comparison layout: nSoR at 33/66/100 % of the budget plus peak error and sigma, from
    ``summary``'s means and standard deviations."""
    cols = [("nsor", "33%"), ("nsor", "66%"), ("nsor", "100%"), ("peak_error_mean", "100%"),
            ("peak_error_max", "100%"), ("sigma_mean", "100%")]
    heads = ["nSoR 33 %", "nSoR 66 %", "nSoR 100 %", "peak err. mean", "peak err. max", "mean sigma"]
    means = {label: [entry[p][k]["mean"] for k, p in cols] for label, entry in planners.items()}
    stds = {label: [entry[p][k]["std"] for k, p in cols] for label, entry in planners.items()}
    best = [min(means[label][j] for label in means) for j in range(len(cols))]
    lines = ([f"**{title}**", ""] if title else []) + ["| planner | " + " | ".join(heads) + " |",
                                                       "|---|" + "---|" * len(heads)]
    for label in means:
        cells = []
        for j in range(len(cols)):
            text = f"{means[label][j]:.3f} ± {stds[label][j]:.3f}"
            cells.append(f"**{text}**" if math.isclose(means[label][j], best[j]) else text)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def results_markdown(summ: dict, title: str = "") -> str:
    """An evaluation folder's ``table.md``: the comparison table, the best planner's Wilcoxon tests and where
    the final error lies."""
    table = table_markdown(summ["planners"], title)
    tests = summ["wilcoxon"]
    if tests["against"]:  # one planner: nothing to test
        table += f"\nWilcoxon signed-rank, final nSoR, best = {tests['best']}:\n\n"
        for label, t in tests["against"].items():
            table += f"- vs {label}: p = {t['p_value']:.3g}\n"
    return table + "\n" + error_bands_markdown(summ["planners"])


def write_outputs(results: list[PlannerResult], out: Path, max_steps: int, lake, title: str = "",
                  cell_m: float | None = None, step: int | None = None, pictures: bool = True) -> dict:
    """Write the CSVs (every step; the end), summary.json, table.md, the Wilcoxon tests, the figures and
    mission.gif to ``out`` (without ``pictures``: only the error curves of the figures, and no gif)."""
    from lgpmarl import plots

    out.mkdir(parents=True, exist_ok=True)
    write_step_csv(results, out / "metrics.csv", max_steps)
    write_final_csv(results, out / "final.csv")
    paired = paired_tests(results)
    finals = {r.label: r.at("nsor", "100%") for r in results}
    summ = {"planners": summary(results), "wilcoxon": best_against_others(finals, paired), "paired": paired,
            "lake": {"water_cells": int(lake.n_water), "cell_m": cell_m}}
    (out / "summary.json").write_text(json.dumps(summ, indent=2))
    (out / "table.md").write_text(results_markdown(summ, title))
    plots.error_vs_distance(results, out / "error_vs_distance.png", max_steps, title=title, cell_m=cell_m,
                            step=lake.step if step is None else step)
    if pictures:
        plots.final_error_boxes(results, out / "final_error_box.png", title=title)
        plots.paths_per_planner(results, lake, out / "paths.png", title)
        plots.local_gp_panels(results[0].example, lake, out / "local_gp.png", title)
        plots.mission_animation(results, lake, out / "mission.gif", title)
    return summ


def join_outputs(results: list[PlannerResult], out: Path, title: str = "") -> dict:
    """Join planners flown later, on the same missions, to an evaluation folder ``write_outputs`` wrote.

    Their rows join ``summary.json`` and ``final.csv``; their Wilcoxon tests are taken among themselves at
    every budget point and against each earlier planner at 100 % of the budget (the earlier flight's
    per-step file stays out of the repository, so only its ends pair; they are stored from the joined
    planner to the earlier one); the best planner's tests and ``table.md`` are taken again over all of
    them. The figures stay the earlier flight's.
    """
    summ = json.loads((out / "summary.json").read_text())
    earlier = read_final(out / "final.csv")
    missions = {len(v) for v in earlier.values()} | {len(r.at("nsor", "100%")) for r in results}
    if clash := [r.label for r in results if r.label in earlier]:
        raise ValueError(f"{out}: already holds {', '.join(clash)}")
    if len(missions) != 1:
        raise ValueError(f"{out}: joined planners flew other missions ({sorted(missions)} missions)")
    paired = summ["paired"]
    paired.update(paired_tests(results))
    for r in results:
        for label, theirs in earlier.items():
            paired.setdefault(r.label, {})[label] = {"100%": paired_wilcoxon(r.at("nsor", "100%"), theirs)}
    summ["planners"].update(summary(results))
    finals = earlier | {r.label: r.at("nsor", "100%") for r in results}
    summ["wilcoxon"] = best_against_others(finals, paired)
    write_final_csv(results, out / "final.csv", append=True)
    (out / "summary.json").write_text(json.dumps(summ, indent=2))
    (out / "table.md").write_text(results_markdown(summ, title))
    return summ


def evaluate_policy(env: IPPEnv, policy, label: str, episodes: int, seed: int) -> PlannerResult:
    """Run the ``episodes`` missions of mission seeds ``seed, seed + 1, ...`` in batches of the env's size.

    Callers space their base seeds by ``SEED_STRIDE`` so different evaluation seeds never share a mission.
    """
    metrics: dict[str, list[torch.Tensor]] = {}
    collisions, example, bands = [], None, {}
    for missions, take in in_batches(env, policy, seed, episodes):
        for k, v in step_metrics(env, missions).items():
            metrics.setdefault(k, []).append(v[:take])
        collisions.append(missions.td.get(("next", "agents", "collisions"))[:take, -1].sum((-1, -2)).cpu())
        mu, sigma = final_maps(missions.td)
        for k, v in error_by_sigma(missions.truth[:take], mu[:take], sigma[:take]).items():
            bands[k] = bands.get(k, 0) + v.cpu().numpy()
        if example is None:
            first = missions.td[:1]
            example = {"field": missions.fields[0].cpu(), "paths": paths(missions.td).cpu(),
                       "mu": mu[0].cpu(), "sigma": sigma[0].cpu(), "label": label,
                       "mu_steps": with_start(first, MU_KEY)[0].cpu(),
                       "sigma_steps": with_start(first, SIGMA_KEY)[0].cpu(),
                       "start": missions.td.get(POSITION_KEY)[:, 0].cpu()}
            if hasattr(env.model, "centroids"):  # the local GPs this planner flew (none for the global GP)
                example.update(centroids=env.model.centroids.cpu(), radius=env.model.radius)
        del missions  # before the next batch's rollout: one rollout held at a time
        release_free_heap()
    return PlannerResult(label, {k: torch.cat(v).numpy() for k, v in metrics.items()},
                         torch.cat(collisions).numpy(), example, bands)


PLANNER_LABELS = {"lmpp": "LMPP", "rwpp": "RWPP", "pso": "EG-PSO", "rhp": "RHP"}
POLICY_LABEL = "D-DQL"


def policy_label(name: str | None = None) -> str:
    """A D-DQL policy's label in the tables: ``D-DQL`` alone, ``D-DQL (<name>)`` among several (``policy_name``)."""
    return POLICY_LABEL if name is None else f"{POLICY_LABEL} ({name})"


def policy_name(label: str) -> str | None:
    """The name in a ``policy_label``: '' for ``D-DQL`` alone, None for another planner's label."""
    if label == POLICY_LABEL:
        return ""
    name = label.removeprefix(f"{POLICY_LABEL} (")
    return name[:-1] if name != label and name.endswith(")") else None


def checkpoint_labels(paths: list[str]) -> dict[str, str]:
    """A distinct short name per checkpoint path: the fewest trailing path parts that tell them apart.

    ``[a/run, b/run]`` -> ``{"a/run": "a/run", "b/run": "b/run"}``; ``[x/s0, x/s1]`` -> ``s0``, ``s1``.
    """
    parts = {p: Path(p).parts for p in paths}
    for k in range(1, max((len(v) for v in parts.values()), default=1) + 1):
        names = {p: "/".join(v[-k:]) for p, v in parts.items()}
        if len(set(names.values())) == len(set(paths)):
            return names
    return {p: p for p in paths}


#: Water cells of one evaluation batch (missions x cells): 20 missions of the 150x121 map. A batch's
#: rollout holds every step's maps (20 missions x 47 steps x 6 636 cells: ~150 MB) beside its GPs' working
#: set: a 300-mission four-planner evaluation of 150x121 peaked at 3.24 GB with 50 at once, 2.15 GB with 20.
EVAL_BATCH_CELLS = 20 * 6636


def eval_batch(num_envs: int, episodes: int, water_cells: int) -> int:
    """Missions stepped at once: ``num_envs``, at most ``episodes``, and at most ``EVAL_BATCH_CELLS`` water cells.

    A mission's result does not depend on its batch (``run_missions``), so the cap changes memory only.
    """
    return max(1, min(num_envs, episodes, EVAL_BATCH_CELLS // water_cells))


def trained_differences(trained: dict, cfg) -> list[str]:
    """The settings (benchmark, scenario, map, budget) on which a checkpoint's config differs from the evaluation's."""
    from lgpmarl.build import grid_cell_m, mission_steps, move_cells
    from lgpmarl.config import RANDOM_MAP

    bench = trained.get("benchmark", {})
    any_lake = bench.get("map") == RANDOM_MAP  # trained on many lakes: flown on any, at its own units and budget
    keys = ("name", "scenario") if any_lake else ("name", "scenario", "map")
    ours = {k: getattr(cfg.benchmark, k) for k in keys}
    theirs = {k: bench.get(k) for k in keys}
    if bench and not any_lake:  # the resolved units and budget, so a config in metres compares with a migrated one
        for key, of in (("cell_m", grid_cell_m), ("move cells", move_cells), ("max_steps", mission_steps)):
            ours[key], theirs[key] = of(cfg.benchmark), of(bench)
    return [f"{'benchmark' if k == 'name' else k} {theirs[k]!r} (evaluated on {ours[k]!r})" for k in ours if theirs[k] is not None and theirs[k] != ours[k]]


def evaluate(cfg, flight: Flight | None = None, pictures: bool = True) -> dict:
    """Evaluate every planner (and every checkpoint) of an ``EvalConfig``; write ``cfg.out``.

    Checkpoints are loaded before any rollout, so a missing or incompatible one fails at once.
    Every planner of the table runs with the same local-GP settings (``fleet_planners``); a caller
    that adds planners of its own passes the ``flight`` it built from ``cfg``. A study that needs the
    numbers only skips the pictures (``write_outputs``).
    """
    flight = flight or fleet_planners(cfg)
    results = fly(cfg, flight)
    title = flight_title(cfg, flight)
    summ = write_outputs(results, Path(cfg.out), flight.local_env.max_steps, flight.lake.to("cpu"), title,
                         flight.lake.cell_m, pictures=pictures)
    print((Path(cfg.out) / "table.md").read_text())
    return summ


@dataclass
class Flight:
    """What ``evaluate`` flies: the lake, each planner's label -> (policy, env), the held-out missions' base seed."""

    lake: Lake
    planners: dict[str, tuple]
    base_seed: int
    kernel: KernelConfig | None
    local_env: IPPEnv


def fly(cfg, flight: Flight) -> list[PlannerResult]:
    """Each planner of ``flight`` on the ``cfg.episodes`` held-out missions of its base seed."""
    results = []
    for label, (policy, env) in flight.planners.items():
        print(f"evaluating {label} on {cfg.episodes} {cfg.benchmark.name} ({cfg.benchmark.scenario}) missions with {cfg.agents} agent(s)")
        results.append(evaluate_policy(env, policy, label, cfg.episodes, flight.base_seed))
    return results


def flight_title(cfg, flight: Flight) -> str:
    """The title of an evaluation's table and figures."""
    title = f"{cfg.benchmark.name} ({cfg.benchmark.scenario} scenario), {cfg.agents} agent(s), {cfg.episodes} missions"
    if flight.kernel is not None and flight.kernel.fusion != "paper":
        title += f", the local GPs' means fused '{flight.kernel.fusion}'"
    return title


def fleet_planners(cfg, kernel: KernelConfig | None = None) -> Flight:
    """The planners of an ``EvalConfig`` (its checkpoints' policies first), each with the env it flies.

    Every planner runs with the same local-GP settings: ``kernel`` when given (another flight's
    ``Flight.kernel``, so that a second set of planners flies the first's model), else the first
    checkpoint's (the defaults without one), so a table compares planners, not models; ``cfg.fusion``, when set, replaces their fusion
    of the means (a policy then flies on maps of a model it was not trained on). EG-PSO flies on the
    global GP's env. ``cfg.prefer_new``, when set, is every planner's consensus (``consensus.prefer_new``);
    unset, each policy flies the consensus it was trained with and the baselines the paper's.
    """
    import dataclasses
    import warnings

    from lgpmarl import build
    from lgpmarl.checkpoint import load, policy_file
    from lgpmarl.config import GPConfig
    from lgpmarl.dqn import policy_from_state
    from lgpmarl.planners import make_planner
    from lgpmarl.runtime import resolve_device

    device = resolve_device(cfg.device)
    lake = build.mission_grid(cfg.benchmark, device, verbose=True)
    print(build.units(cfg, lake))
    build.check_fleet(cfg.agents, lake)
    base_seed = TEST_SEED + SEED_STRIDE * cfg.seed

    states = {path: load(policy_file(path), map_location=device) for path in (cfg.checkpoints if "dqn" in cfg.planners else [])}
    # Resolved settings, so an older checkpoint that lacks a key later given a default compares equal.
    kernels = [build.kernel_config(s["config"]["gp"], lake) if s["config"].get("gp") else None for s in states.values()]
    if len(set(kernels)) > 1:
        warnings.warn(f"the checkpoints were trained with different GP settings {kernels}; the table uses the first's",
                      stacklevel=2)
    kernel = kernel or (kernels[0] if kernels else None)
    overrides = {key: value for key, value in (("fusion", cfg.fusion), ("optimizer", cfg.fit)) if value is not None}
    if overrides:  # for every planner, over the first checkpoint's (or the default) settings
        kernel = dataclasses.replace(kernel or build.kernel_config(GPConfig(), lake), **overrides)
    trail = max([s["config"]["observation"]["trail"] for s in states.values()], default=0)

    batch = eval_batch(cfg.num_envs, cfg.episodes, lake.n_water)
    if batch < min(cfg.num_envs, cfg.episodes):
        print(f"{lake.n_water} water cells: {batch} missions at a time (num_envs={cfg.num_envs}), to stay under "
              f"~{EVAL_BATCH_CELLS // 1000}k cells per batch; the missions and the results are the same")

    def env_for(model: str) -> IPPEnv:
        return build.config_env(cfg, lake, num_envs=batch, seed=base_seed, model=model,
                              kernel=kernel, trail=trail, device=device)

    local_env = env_for("local")
    policies = {}
    names = checkpoint_labels(list(states))
    for path, state in states.items():
        for diff in trained_differences(state["config"], cfg):
            warnings.warn(f"checkpoint {path} was trained on {diff}", stacklevel=2)
        policy, _ = policy_from_state(state, local_env, path, map_name=cfg.benchmark.map,
                                      prefer_new=cfg.prefer_new)
        label = policy_label(names[path] if len(states) > 1 else None)
        policies[label] = (policy, local_env)
    for p in cfg.planners:
        if p != "dqn":
            env = env_for("global") if p == "pso" else local_env
            settings = dataclasses.asdict(cfg.rhp) if p == "rhp" else {}
            policies[PLANNER_LABELS[p]] = (make_planner(p, env, seed=cfg.seed, prefer_new=bool(cfg.prefer_new),
                                                        **settings), env)

    return Flight(lake, policies, base_seed, kernel, local_env)
