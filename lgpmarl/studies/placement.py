"""Where the samples go: each planner's share of samples on the blooms, on their rim and in clear water.

    python -m lgpmarl.studies.placement --agents 1 2 3 --episodes 300 --out results/placement
    python -m lgpmarl.studies.placement --map 150x121 --agents 3 --num-envs 20 --episodes 300 --out results/placement_150x121
    python -m lgpmarl.studies.placement --policies policies/seek --prefer-new --map 150x121 --agents 3 --num-envs 20 \
        --episodes 300 --out results/placement_150x121_seek

On the held-out missions of ``make reproduce`` (same seeds, same fields), every planner of an algae
cell (its shipped D-DQL policies, EG-PSO, LMPP, RWPP and RHP) is flown, and the distinct water cells
it sampled are counted by where they lie in the mission's ground truth (``--prefer-new``: every
planner under ``consensus.prefer_new``, as the seek recipe's policies are trained; else each policy
under its own consensus and the baselines under the paper's):

- ``bloom``: the field is above ``oracle.SUPPORT`` there;
- ``rim``: within ``oracle.RIM_M`` of a bloom cell (one step of the paper's vehicles), not on it;
- ``clear``: the rest of the water.

Beside them, the two placements of ``lgpmarl.studies.oracle``: the ``even survey`` (the same number
of samples spread evenly over the lake, blind: its shares are about the water's own) and ``on the
blooms`` (spread over the blooms and their rim, knowing the field), with the final nSoR on them of
the local GPs the planners fly (the first policy's; ``make oracle``'s figures for the grid's). A planner that seeks the blooms
puts more of its samples there than the even survey, and more as the mission goes on: ``bloom by
third`` is the share on the blooms of the new cells sampled in each third of the mission.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, EvalConfig, GPConfig
from lgpmarl.evaluation import fleet_planners, in_batches, with_start
from lgpmarl.keys import POSITION_KEY
from lgpmarl.lake import Lake
from lgpmarl.runtime import apply_threads
from lgpmarl.studies import policies
from lgpmarl.studies.oracle import (
    RIM_M,
    SUPPORT,
    farthest_point_cells,
    held_out_fields,
    placed_nsor,
)
from lgpmarl.studies.reproduce import cell_benchmark, cell_policies

ZONES = ("bloom", "rim", "clear")
THIRDS = 3
REFERENCES = ("even survey", "on the blooms")


def zones(lake: Lake, truth: torch.Tensor) -> torch.Tensor:
    """(B, n_water) long zone of every water cell (0 bloom, 1 rim, 2 clear) from the ground truth (B, n_water)."""
    bloom = truth > SUPPORT
    near = lake.distances() <= lake.cells(RIM_M)
    rim = ((bloom.float() @ near.float()) > 0) & ~bloom
    return torch.where(bloom, 0, torch.where(rim, 1, 2))


def first_visits(lake: Lake, positions: torch.Tensor) -> torch.Tensor:
    """(B, T+1, N) bool: the vehicle's cell at that step had not been sampled before in its mission.

    ``positions`` (B, T+1, N, 2) grid cells, the start included; vehicles of a step are read in order,
    so two vehicles on one cell count it once."""
    b, steps, n = positions.shape[:3]
    cell = lake.cell_index[positions[..., 0], positions[..., 1]].reshape(b, steps * n)  # time-major per mission
    seen = torch.zeros(b, lake.n_water + 1, dtype=torch.bool, device=cell.device)
    first = torch.zeros_like(cell, dtype=torch.bool)
    rows = torch.arange(b, device=cell.device)
    for j in range(cell.shape[1]):
        c = cell[:, j].clamp_min(0)  # a vehicle is always on water; clamp guards the index only
        first[:, j] = ~seen[rows, c]
        seen[rows, c] = True
    return first.reshape(b, steps, n)


def shares(lake: Lake, zone: torch.Tensor, positions: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per mission: the share of its distinct samples in each zone, and on the blooms by third of the mission.

    Returns ``bloom``/``rim``/``clear`` (B,) (summing to 1), ``bloom by third`` (B, THIRDS) (nan for
    a third without a new cell) and ``distinct`` (B,): the distinct cells over the samples taken."""
    b, steps, n = positions.shape[:3]
    first = first_visits(lake, positions)
    cell = lake.cell_index[positions[..., 0], positions[..., 1]].clamp_min(0)  # (B, T+1, N)
    where = torch.gather(zone, 1, cell.reshape(b, -1)).reshape(b, steps, n)
    count = first.sum((1, 2)).clamp_min(1)
    out = {name: ((where == z) & first).sum((1, 2)) / count for z, name in enumerate(ZONES)}
    third = (torch.arange(steps, device=cell.device) * THIRDS) // steps  # (T+1,) which third a step is in
    by_third = []
    for k in range(THIRDS):
        in_k = first & (third == k)[None, :, None]
        by_third.append(((where == 0) & in_k).sum((1, 2)) / in_k.sum((1, 2)))
    out["bloom by third"] = torch.stack(by_third, 1)
    out["distinct"] = first.sum((1, 2)) / (steps * n)
    return out


def placed_shares(zone: torch.Tensor, cells: torch.Tensor) -> dict[str, torch.Tensor]:
    """``shares``'s zones for placed samples: water-cell indices (B, S), all distinct."""
    where = torch.gather(zone, 1, cells)
    return {name: (where == z).float().mean(1) for z, name in enumerate(ZONES)} | {"distinct": torch.ones(len(cells))}


def summarise(values: dict[str, torch.Tensor]) -> dict:
    """Mission means (nan-aware for the thirds)."""
    out = {}
    for key, v in values.items():
        v = v.double()
        out[key] = v.nanmean(0).tolist() if v.ndim > 1 else v.mean().item()
    return out


def fly_cell(bench: BenchmarkConfig, agents: int, checkpoints: list[str], episodes: int, seed: int,
             num_envs: int, device: str, prefer_new: bool | None = None) -> dict:
    """Every planner's shares and final nSoR on one cell's held-out missions, and the references'."""
    cfg = EvalConfig(benchmark=bench, agents=agents, planners=(["dqn"] if checkpoints else []) + ["lmpp", "rwpp", "pso", "rhp"],
                     checkpoint=checkpoints or None, episodes=episodes, num_envs=num_envs, seed=seed, device=device,
                     prefer_new=prefer_new)
    flight = fleet_planners(cfg)
    lake = flight.lake
    rows = {}
    for label, (policy, env) in flight.planners.items():
        print(f"flying {label} on {episodes} missions with {agents} vehicle(s)", flush=True)
        parts: dict[str, list[torch.Tensor]] = {}
        for missions, take in in_batches(env, policy, flight.base_seed, episodes):
            zone = zones(lake, missions.truth)[:take]
            positions = with_start(missions.td, POSITION_KEY)[:take]
            found = shares(lake, zone, positions)
            found["nsor"] = missions.td.get(("next", "nsor"))[:take, -1].reshape(-1)
            for key, v in found.items():
                parts.setdefault(key, []).append(v.cpu())
            del missions
        rows[label] = summarise({k: torch.cat(v) for k, v in parts.items()})
    # The oracle's placements of the same budget on the same fields (oracle.py), and the water's own shares.
    fields = held_out_fields(bench, lake.to("cpu"), episodes, seed)
    cpu_lake = lake.to("cpu")
    zone = zones(cpu_lake, fields[:, cpu_lake.nav])
    count = agents * (flight.local_env.max_steps + 1)
    candidates = {"even survey": torch.ones_like(zone, dtype=torch.bool), "on the blooms": zone < 2}
    model = flight.kernel or build.kernel_config(GPConfig(), cpu_lake)  # the local GPs the planners fly
    for name in REFERENCES:
        cells = farthest_point_cells(cpu_lake, candidates[name], count)
        placed = placed_shares(zone, cells) | {"nsor": placed_nsor("local", cpu_lake, fields, cells, agents,
                                                                   kernel=model)}
        rows[name] = summarise(placed)
    water = {name: (zone == z).float().mean(1) for z, name in enumerate(ZONES)}
    return {"planners": rows, "water": summarise(water), "samples": count, "map": bench.map,
            "water_cells": lake.n_water, "episodes": episodes, "seed": seed, **({"prefer_new": True} if prefer_new else {})}


def table(results: dict) -> str:
    """One table per cell: each planner's shares (and final nSoR) beside the references."""
    out = []
    for cell, r in results.items():
        water = r["water"]
        flown = ", every planner under prefer_new" if r.get("prefer_new") else ""
        out.append(f"### {cell.replace('_n', ', ')} vehicle(s) ({r['map']}, {r['episodes']} missions, seed {r['seed']}{flown}): "
                   f"the water is {water['bloom']:.0%} bloom, {water['rim']:.0%} rim\n")
        out.append("| planner | distinct cells / samples | on the blooms | rim | clear water | on the blooms by third "
                   "of the mission | final nSoR |")
        out.append("|---|---|---|---|---|---|---|")
        for label, row in r["planners"].items():
            thirds = " / ".join(f"{v:.0%}" for v in row["bloom by third"]) if "bloom by third" in row else ""
            nsor = f"{row['nsor']:.3f}" if "nsor" in row else ""
            out.append(f"| {label} | {row['distinct']:.0%} | {row['bloom']:.0%} | {row['rim']:.0%} | {row['clear']:.0%} "
                       f"| {thirds} | {nsor} |")
        out.append("")
    return "\n".join(out)


def bar_names(labels: list[str]) -> list[str]:
    """The bars' names: "D-DQL s1" for "D-DQL (algae_paper_n3_mu_seek_s1.pt)" (the tables give the whole
    name), the policy's file name where two policies of one training seed would share one."""
    def policy(label: str) -> str | None:
        return label[len("D-DQL ("):-len(".pt)")] if label.startswith("D-DQL (") and label.endswith(".pt)") else None

    seeds = [f"D-DQL {name.rsplit('_', 1)[-1]}" if (name := policy(lab)) else lab for lab in labels]
    if len(set(seeds)) == len(seeds):
        return seeds
    return [policy(lab) or lab for lab in labels]


def figure(results: dict, path: Path) -> None:
    """Stacked bars of every cell's planners and references: bloom, rim and clear water shares."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4.6 * len(results), 4.2), squeeze=False, layout="constrained")
    colours = {"bloom": "#2e7d32", "rim": "#9ccc65", "clear": "#90caf9"}
    for ax, (cell, r) in zip(axes[0], results.items(), strict=True):
        labels = list(r["planners"])
        left = [0.0] * len(labels)
        for name in ZONES:
            widths = [r["planners"][lab][name] for lab in labels]
            ax.barh(bar_names(labels), widths, left=left, color=colours[name], label=name)
            left = [a + b for a, b in zip(left, widths, strict=True)]
        ax.axvline(r["water"]["bloom"], color="k", lw=0.8, ls="--")  # the water's own share of bloom
        flown = ", prefer_new" if r.get("prefer_new") else ""
        ax.set_title(f"{cell.replace('_n', ', N = ')} ({r['map']}{flown})", fontsize=10)
        ax.set_xlim(0, 1)
        ax.invert_yaxis()
        ax.set_xlabel("share of the distinct samples")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncols=len(ZONES), fontsize=8, frameon=False)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", type=Path, default=policies.POLICY_DIR, help="folder with index.json")
    p.add_argument("--benchmark", default="algae", choices=["algae", "wqp"])
    p.add_argument("--scenario", default="paper", choices=["paper", "open"])
    p.add_argument("--reward", default="mu", choices=["mu", "sigma"])
    p.add_argument("--agents", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--map", default=BenchmarkConfig.map)
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream")
    p.add_argument("--prefer-new", action="store_true", help="every planner under consensus.prefer_new")
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0: one per core)")
    p.add_argument("--out", type=Path, default=Path("results/placement"))
    a = p.parse_args(argv)
    if a.episodes < 1 or min(a.agents) < 1:
        p.error("--episodes and --agents must be >= 1")
    apply_threads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for n in a.agents:
        found = cell_policies(a.policies, a.benchmark, a.scenario, n, a.reward, a.map)
        bench = cell_benchmark(found, a.benchmark, a.scenario, a.map)
        checkpoints = [str(a.policies / e["file"]) for e in found.values()]
        results[f"{a.benchmark}_n{n}"] = fly_cell(bench, n, checkpoints, a.episodes, a.seed, a.num_envs, a.device,
                                                  a.prefer_new or None)
        (a.out / "summary.json").write_text(json.dumps(results, indent=2))
    (a.out / "table.md").write_text(table(results))
    figure(results, a.out / "placement.png")
    print(table(results))
    return results


if __name__ == "__main__":
    main()
