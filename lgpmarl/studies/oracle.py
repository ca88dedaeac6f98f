"""What the model makes of a mission's sample budget when the samples are placed, not driven.

    python -m lgpmarl.studies.oracle --benchmark algae --agents 1 2 3 --episodes 300 --out results/oracle
    python -m lgpmarl.studies.oracle --map 150x121 --agents 3 --grid results/grid_150x121 --out results/oracle_150x121

A mission of N vehicles takes at most N * (max_steps + 1) samples (one at the start, one per step).
Here that many distinct cells are chosen without any path: by farthest-point sampling (each new
sample at the cell farthest from the samples so far, so they spread evenly) over

- ``lake``: all the water, knowing nothing of the field: an even, path-free survey;
- ``truth``: the cells within ``RIM_M`` metres (the paper's 2 px) of where the mission's field is above ``SUPPORT`` (the
  blooms and their rim, or nearly all the water on WQP), knowing the answer; when those run out,
  the rest of the water. The rim matters: without it no sample says where a bloom ends, and the
  local GPs carry its values out into clear water (on 20 algae missions with 3 vehicles, 0.25
  without a rim, 0.14-0.16 with one of 1.5-3 px).

The samples are fed to the model in ``max_steps + 1`` rounds of N, as a mission would feed them,
and the final nSoR is reported for the local GPs (the method's model) and the global GP (EG-PSO's
model), with their default settings on the map's grid, on the held-out missions of ``evaluate.py`` / ``studies.reproduce`` (same seeds, same fields).
Beside them, from ``--grid``'s ``summary.json`` when it holds the cell: D-DQL's and the best
baseline's final nSoR on the same missions. ``truth`` on the local GPs is a reference, not a bound:
the samples of a planner that knew the field, spread evenly over it (a planner could still do
better by sampling the bloom's edges more densely than its inside); a real path also revisits
cells and must first reach the field, so it takes fewer distinct samples than these.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, GPConfig
from lgpmarl.defaults import OPTIMIZERS, REFERENCE_CELL_M, KernelConfig
from lgpmarl.evaluation import SEED_STRIDE, TEST_SEED, policy_name
from lgpmarl.fields import make_fields
from lgpmarl.gp import GlobalGP, LocalGPs
from lgpmarl.lake import Lake
from lgpmarl.metrics import nsor

SUPPORT = 0.05  # field value above which a cell counts as part of the field's support
RIM_M = 2 * REFERENCE_CELL_M  # metres around the support also sampled by ``truth`` (a vehicle's step)
PLACEMENTS = ("lake", "truth")
MODELS = ("local", "global")
#: The local GPs' fit of the shipped policies, and so of the grid's tables the oracle stands beside.
SHIPPED_FIT = "adam"


def held_out_fields(bench: BenchmarkConfig, lake: Lake, episodes: int, seed: int) -> torch.Tensor:
    """(episodes, H, W) ground truths of the held-out missions of evaluation seed ``seed``."""
    base = TEST_SEED + SEED_STRIDE * seed
    return torch.cat([make_fields(bench.name, lake, 1, torch.Generator().manual_seed(base + i), bench.scenario,
                                  bench.field_cell_m) for i in range(episodes)])


def farthest_point_cells(lake: Lake, candidates: torch.Tensor, count: int) -> torch.Tensor:
    """(B, count) water-cell indices spread evenly over each mission's ``candidates`` (B, n_water) bool.

    The first sample is the candidate nearest the candidates' centroid; each next one the cell
    farthest from those chosen, among the candidates while any is left, then among all the water.
    """
    if count > lake.n_water:
        raise ValueError(f"{count} distinct samples do not fit on {lake.n_water} water cells")
    water = lake.water.float()
    dist = lake.distances()
    b = candidates.shape[0]
    weights = candidates.float() / candidates.float().sum(1, keepdim=True).clamp_min(1)
    centre = weights @ water  # (B, 2)
    gap = torch.cdist(centre[:, None], water[None].expand(b, -1, -1))[:, 0]  # (B, n_water)
    chosen = torch.zeros_like(candidates)
    picks = []
    for i in range(count):
        free = ~chosen
        pool = free & candidates
        pool = torch.where(pool.any(1, keepdim=True), pool, free)
        # First pick: nearest the centroid; then farthest from the chosen samples.
        score = -gap if i == 0 else gap
        pick = torch.where(pool, score, -torch.inf).argmax(1)
        picks.append(pick)
        chosen[torch.arange(b), pick] = True
        gap = dist[pick] if i == 0 else torch.minimum(gap, dist[pick])
    return torch.stack(picks, 1)


def parse_variant(text: str) -> dict[str, object]:
    """``gp`` settings (``GPConfig``'s keys, in metres) from ``KEY=VALUE[,KEY=VALUE...]``; ``default``: none."""
    if text == "default":
        return {}
    names = {f.name: f.type for f in dataclasses.fields(GPConfig)}
    out: dict[str, object] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.removeprefix("gp.")
        if not sep or key not in names:
            raise ValueError(f"--gp {text!r}: expected KEY=VALUE with KEY one of {', '.join(names)}")
        out[key] = value if names[key] == "str" else int(value) if names[key] == "int" else float(value)
    return out


def variant_name(settings: dict[str, object]) -> str:
    return " ".join(f"gp.{k}={v:g}" if isinstance(v, float) else f"gp.{k}={v}" for k, v in settings.items())


def make_model(name: str, lake: Lake, batch: int, fit: str, gp: dict[str, object] | None = None,
               kernel: KernelConfig | None = None):
    """The ``local`` GPs of ``kernel`` (in ``lake``'s cells) when given, else with the fit ``fit``
    (``gp.optimizer``) and the ``gp`` settings (``GPConfig``'s, in metres; none: the defaults), or the
    ``global`` GP (its own fit)."""
    if name == "global":
        return GlobalGP(lake, batch)
    return LocalGPs(lake, batch, kernel or build.kernel_config(GPConfig(**{"optimizer": fit, **(gp or {})}), lake))


def placed_nsor(model: str, lake: Lake, fields: torch.Tensor, cells: torch.Tensor, agents: int,
                batch: int = 50, fit: str = SHIPPED_FIT, gp: dict[str, object] | None = None,
                kernel: KernelConfig | None = None) -> torch.Tensor:
    """(B,) final nSoR of ``model`` (see MODELS) fed the water cells ``cells`` (B, S) in rounds of ``agents``
    (the local GPs: ``make_model``'s)."""
    out = []
    for start in range(0, fields.shape[0], batch):
        f, c = fields[start:start + batch], cells[start:start + batch]
        model_ = make_model(model, lake, f.shape[0], fit, gp, kernel)
        rc = lake.water[c]  # (b, S, 2)
        values = f[torch.arange(f.shape[0])[:, None], rc[..., 0], rc[..., 1]]
        for k in range(0, c.shape[1], agents):
            model_.observe(rc[:, k:k + agents], values[:, k:k + agents])
        truth = f[:, lake.nav]
        out.append(nsor(truth, model_.mu))
    return torch.cat(out)


def grid_reference(grid: dict, cell: str) -> dict:
    """D-DQL's (each policy's) and the best baseline's final nSoR of ``cell`` in a grid's summary, if there."""
    planners = grid.get(cell, {}).get("planners", {})
    final = {name: p["100%"]["nsor"]["mean"] for name, p in planners.items()}
    if not final:
        return {}
    ddql = {k: v for k, v in final.items() if policy_name(k) is not None}
    base = {k: v for k, v in final.items() if policy_name(k) is None}
    ref = {"D-DQL": list(ddql.values())} if ddql else {}  # one per policy (training seed) of the cell
    if base:
        best = min(base, key=base.get)
        ref.update({"best baseline": base[best], "baseline": best})
    return ref


def run(benchmark: str, scenario: str, agents: list[int], episodes: int, seed: int, max_steps: int | None,
        grid: dict, map_name: str = "58x38", fit: str = SHIPPED_FIT, models: tuple[str, ...] = MODELS,
        variants: tuple[dict[str, object], ...] = ({},), scale: float | str = 1.0) -> dict:
    """Per cell (and per local-GP variant of ``variants``, after the first: ``<cell> <variant>``), the final
    nSoR of each placement in each of ``models``, beside the grid's numbers."""
    bench = BenchmarkConfig(name=benchmark, scenario=scenario, map=map_name, max_steps=max_steps, scale=scale)
    lake = build.mission_grid(bench)
    max_steps = build.mission_steps(bench)
    fields = held_out_fields(bench, lake, episodes, seed)
    truth = fields[:, lake.nav]
    near = lake.distances() <= lake.cells(RIM_M)
    candidates = {"lake": torch.ones_like(truth, dtype=torch.bool),
                  "truth": ((truth > SUPPORT).float() @ near.float()) > 0}
    results = {}
    for n in agents:
        count = n * (max_steps + 1)
        cells = {place: farthest_point_cells(lake, candidates[place], count) for place in PLACEMENTS}
        for gp in variants:
            row = {"samples": count, "map": map_name, "water_cells": lake.n_water}
            label = f"{benchmark}_n{n}" + (f" {variant_name(gp)}" if gp else "")
            for place in PLACEMENTS:
                for name in models:
                    e = placed_nsor(name, lake, fields, cells[place], n, fit=fit, gp=gp if name == "local" else None)
                    row[f"{place}/{name}"] = {"mean": e.mean().item(), "std": e.std().item()}
                    print(f"{label} {place:5s} {name:6s}: nSoR {e.mean():.3f} +- {e.std():.3f}", flush=True)
            if gp:
                row["gp"] = gp
            row.update(grid_reference(grid, f"{benchmark}_n{n}"))
            results[label] = row
    return results


def with_references(path: Path, grid: dict, map_name: str) -> dict:
    """An oracle summary (``path``, of ``map_name``) with each row's grid numbers replaced by ``grid``'s of its cell."""
    if not path.is_file():
        raise SystemExit(f"error: {path} does not exist: run the oracle without --references-only first")
    results = json.loads(path.read_text())
    if maps := {row.get("map", "58x38") for row in results.values()} - {map_name}:
        raise SystemExit(f"error: {path} holds placements on {sorted(maps)}, not on --map {map_name}")
    for label, row in results.items():
        for key in ("D-DQL", "best baseline", "baseline"):
            row.pop(key, None)
        row.update(grid_reference(grid, label.split(" ", 1)[0]))  # "algae_n3 spacing_m=1450": cell algae_n3
    return results


def markdown(results: dict, episodes: int, seed: int, scenario: str) -> str:
    cols = [f"{p}/{m}" for p in PLACEMENTS for m in MODELS if any(f"{p}/{m}" in row for row in results.values())]
    maps = {row.get("map", "58x38") for row in results.values()}
    where = "" if maps == {"58x38"} else f" on the {', '.join(sorted(maps))} map"
    lines = [f"Final nSoR, mean +- std over {episodes} held-out missions (evaluation seed {seed}), {scenario} "
             f"scenario{where}, with the mission's sample budget placed by farthest-point sampling over the lake "
             f"or over the field's support and a {RIM_M:g} m rim (the paper's 2 px; `truth`), fed to the local or the "
             "global GP. D-DQL and the best baseline: the grid's numbers on the same missions.", "",
             "| cell | samples | " + " | ".join(cols) + " | D-DQL | best baseline |",
             "|---|---|" + "---|" * (len(cols) + 2)]
    for cell, row in results.items():
        vals = [f"{row[c]['mean']:.3f} +- {row[c]['std']:.3f}" if c in row else "-" for c in cols]
        ddql = " / ".join(f"{v:.3f}" for v in row["D-DQL"]) if "D-DQL" in row else "-"
        base = f"{row['best baseline']:.3f} ({row['baseline']})" if "baseline" in row else "-"
        lines.append(f"| {cell} | {row['samples']} | " + " | ".join(vals) + f" | {ddql} | {base} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--benchmark", nargs="+", default=["wqp", "algae"], choices=["wqp", "algae"])
    ap.add_argument("--agents", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--scenario", default="paper", choices=["paper", "open"])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed (the held-out stream)")
    ap.add_argument("--max-steps", type=int, default=None, help="steps per mission (default: the map's budget)")
    ap.add_argument("--map", default="58x38", help="a map (benchmark.map): its grid, budget and held-out missions")
    ap.add_argument("--scale", default="1", help="benchmark.scale: a number, or auto (a generated lake at the paper's "
                                                 "proportions, as the generalisation study flies it)")
    ap.add_argument("--grid", type=Path, default=None,
                    help="a grid folder flown on the same missions to read D-DQL's numbers from (default: results/grid "
                         "when it was)")
    ap.add_argument("--fit", default=SHIPPED_FIT, choices=OPTIMIZERS,
                    help="the local GPs' fit (gp.optimizer; default: the shipped policies', as in the grid)")
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--gp", nargs="+", default=["default"], metavar="KEY=VALUE[,KEY=VALUE]",
                    help="local-GP variants, each a row of its own: gp settings in metres (spacing_m=1450,"
                         "fusion=informed), 'default' for none")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("results/oracle"))
    ap.add_argument("--references-only", action="store_true",
                    help="re-read D-DQL's and the best baseline's numbers from --grid into --out's summary (after "
                         "the grid was rerun), placing no samples: the placements' figures do not depend on the grid; "
                         "give the oracle run's own --map, --episodes, --seed and --scenario")
    args = ap.parse_args(argv)
    try:
        args.scale = args.scale if args.scale == "auto" else float(args.scale)
        variants = tuple(parse_variant(v) for v in args.gp)
        for v in variants:
            GPConfig(**v)
    except (ValueError, TypeError) as err:
        ap.error(str(err))
    if args.episodes < 2 or min(args.agents) < 1 or (args.max_steps is not None and args.max_steps < 1):
        ap.error("--episodes must be >= 2, --agents and --max-steps >= 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    summary = (args.grid or Path("results/grid")) / "summary.json"
    grid = json.loads(summary.read_text()) if summary.is_file() else {}
    mine = {"episodes": args.episodes, "seed": args.seed, "scenario": args.scenario, "map": args.map}
    for cell, record in grid.items():
        settings = record.get("settings", {}) if isinstance(record, dict) else {}
        theirs = {k: settings.get(k, "58x38" if k == "map" else None) for k in mine}
        if theirs == mine:
            continue
        if args.grid is not None:
            ap.error(f"{summary}'s {cell} was flown on other missions ({theirs}) than these ({mine}): give --grid "
                     "a grid of these missions (reproduce with the same --map, --episodes, --seed, --scenario)")
        print(f"{summary} is of other missions ({theirs}) than these: the table leaves the grid's numbers out")
        grid = {}
        break
    if args.references_only:
        results = with_references(args.out / "summary.json", grid, args.map)
    else:
        results = {}
        for b in args.benchmark:
            results.update(run(b, args.scenario, args.agents, args.episodes, args.seed, args.max_steps, grid, args.map,
                               args.fit, tuple(args.models), variants, args.scale))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(results, indent=1))
    table = markdown(results, args.episodes, args.seed, args.scenario)
    (args.out / "table.md").write_text(table)
    print(table)
    return results


if __name__ == "__main__":
    main()
