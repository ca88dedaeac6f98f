"""How much of a lake its local GPs cover: the water cells within some local GP's training radius.

    python -m lgpmarl.studies.coverage --maps 58x38 150x121 --spacing 2030 1450 --lattice grid cover --episodes 300 --out results/coverage

A sample on a cell outside every local GP's radius (sqrt(2) D / 2 of its centroid, D the spacing)
trains none of them: the model there is the fused prediction of GPs centred farther away. The
centroids lie every ``gp.spacing_m`` from ``gp.offset_m``, rounded to the map's cells, and only those
on water are kept, so the share of the water left out depends on the lake's shape and its grid, not
on the spacing in metres alone. For each map and spacing: the local GPs, the water cells each
trains on, and the share of the water and of the held-out missions' bloom cells (algae, the field
above ``oracle.SUPPORT``) that no local GP covers. ``gp.lattice=cover`` adds centroids until none is
left out (``gp.local.centroids``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, GPConfig
from lgpmarl.defaults import LATTICES
from lgpmarl.gp.core import KernelConfig
from lgpmarl.gp.local import centroids, gp_radius
from lgpmarl.lake import Lake
from lgpmarl.studies.oracle import SUPPORT, held_out_fields


def members(lake: Lake, kernel: KernelConfig) -> torch.Tensor:
    """(K, n_water) bool: the water cells each local GP of ``kernel`` trains on (as ``LocalGPs.member``)."""
    return torch.cdist(centroids(lake, kernel).double(), lake.water.double()) <= gp_radius(kernel.spacing)


def cover(map_name: str, spacing_m: float, episodes: int, seed: int = 0, lattice: str = GPConfig.lattice,
          offset_m: float = GPConfig.offset_m) -> dict:
    """The local GPs of ``map_name`` at ``spacing_m`` from ``offset_m`` on ``lattice`` (the other settings the
    defaults) and what they leave out."""
    bench = BenchmarkConfig(name="algae", map=map_name)
    lake = build.mission_grid(bench)
    kernel = build.kernel_config(GPConfig(spacing_m=spacing_m, offset_m=offset_m, lattice=lattice), lake)
    inside = members(lake, kernel)
    uncovered = ~inside.any(0)
    bloom = held_out_fields(bench, lake, episodes, seed)[:, lake.nav] > SUPPORT  # (episodes, n_water)
    bloom_out = (bloom & uncovered).sum(1) / bloom.sum(1).clamp_min(1)
    return {"map": map_name, "spacing_m": spacing_m, "lattice": lattice, "offset_m": offset_m, "spacing_cells": kernel.spacing,
            "offset_cells": kernel.offset, "cell_m": lake.cell_m,
            "local_gps": inside.shape[0], "water_cells": lake.n_water,
            "cells_per_gp": inside.sum(1).double().mean().item(), "uncovered": int(uncovered.sum()),
            "uncovered_share": uncovered.double().mean().item(), "bloom_uncovered_share": bloom_out.double().mean().item(),
            "episodes": episodes, "seed": seed}


def table(rows: list[dict]) -> str:
    lines = ["| map | spacing | first centroid | lattice | local GPs | water cells each trains on (mean) | water no GP covers | "
             "bloom cells no GP covers (algae, mean over missions) |", "|---|---|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['map']} ({r['cell_m']:g} m cells) | {r['spacing_m']:g} m ({r['spacing_cells']} cells) | "
                     f"{r['offset_m']:g} m ({r['offset_cells']} cells) | {r['lattice']} | "
                     f"{r['local_gps']} | {r['cells_per_gp']:.0f} | {r['uncovered']} of {r['water_cells']} "
                     f"({r['uncovered_share']:.1%}) | {r['bloom_uncovered_share']:.1%} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--maps", nargs="+", default=["58x38", "150x121"])
    p.add_argument("--spacing", nargs="+", type=float, default=[GPConfig.spacing_m, 1450.0], help="gp.spacing_m values")
    p.add_argument("--lattice", nargs="+", default=["grid"], choices=LATTICES, help="gp.lattice values")
    p.add_argument("--offset", nargs="+", type=float, default=[GPConfig.offset_m], help="gp.offset_m values")
    p.add_argument("--episodes", type=int, default=300, help="held-out algae missions for the bloom share")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed (the held-out stream)")
    p.add_argument("--out", type=Path, default=Path("results/coverage"))
    a = p.parse_args(argv)
    if a.episodes < 1 or min(a.spacing) <= 0 or min(a.offset) < 0:
        p.error("--episodes must be >= 1, --spacing > 0 and --offset >= 0")
    rows = [cover(m, s, a.episodes, a.seed, lat, off) for m in a.maps for s in a.spacing for off in a.offset
            for lat in a.lattice]
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "summary.json").write_text(json.dumps(rows, indent=1))
    (a.out / "table.md").write_text(table(rows))
    print(table(rows))
    return rows


if __name__ == "__main__":
    main()
