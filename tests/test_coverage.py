"""Which water the local GPs cover (``lgpmarl.studies.coverage``): the same members as the model's, and the maps' figures."""

from __future__ import annotations

import json

import pytest
import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, ConfigError, GPConfig
from lgpmarl.gp.local import LocalGPs, centroid_grid, centroids
from lgpmarl.studies import coverage


def test_members_are_the_local_gps_own(lake) -> None:
    for spacing_m in (GPConfig.spacing_m, 1450.0):
        kernel = build.kernel_config(GPConfig(spacing_m=spacing_m), lake)
        assert torch.equal(coverage.members(lake, kernel), LocalGPs(lake, 1, kernel).member)


def test_the_large_grid_leaves_more_water_out_at_the_default_spacing(tmp_path) -> None:
    """The same metres on two grids: the 150x121 map's centroids, rounded to its cells, leave an eighth of
    its water out of every local GP at the paper's 2 030 m; at 1 450 m a thirtieth, as 58x38 does."""
    rows = coverage.main(["--episodes", "2", "--out", str(tmp_path)])
    share = {(r["map"], r["spacing_m"]): r["uncovered_share"] for r in rows}
    assert share["58x38", 2030.0] < 0.05 and share["150x121", 1450.0] < 0.05 < 0.1 < share["150x121", 2030.0]
    small = next(r for r in rows if r["map"] == "58x38" and r["spacing_m"] == 2030.0)
    assert (small["local_gps"], small["uncovered"], small["water_cells"]) == (18, 30, 827)
    assert 0 <= min(r["bloom_uncovered_share"] for r in rows) <= max(r["bloom_uncovered_share"] for r in rows) < 1
    assert json.loads((tmp_path / "summary.json").read_text()) == rows
    assert "| 150x121 (102.4 m cells) | 2030 m (20 cells) | 870 m (8 cells) | grid | 14 |" in (tmp_path / "table.md").read_text()


def test_the_covering_lattice_leaves_no_water_out_and_keeps_the_papers_centroids(tmp_path) -> None:
    """``gp.lattice=cover``: the paper's lattice first, then centroids on water until every water cell is in
    some GP's radius; "grid" is the paper's lattice as before; an unknown lattice is refused."""
    rows = coverage.main(["--episodes", "1", "--lattice", "grid", "cover", "--out", str(tmp_path)])
    for grid, cover in zip(rows[::2], rows[1::2], strict=True):
        assert (grid["lattice"], cover["lattice"]) == ("grid", "cover") and cover["uncovered"] == 0
        assert cover["local_gps"] > grid["local_gps"] or grid["uncovered"] == 0
    lake = build.mission_grid(BenchmarkConfig(name="algae", map="150x121"))
    paper = build.kernel_config(GPConfig(), lake)
    covering = build.kernel_config(GPConfig(lattice="cover"), lake)
    first = centroids(lake, paper)
    assert torch.equal(first, centroid_grid(lake, paper.spacing, paper.offset))
    more = centroids(lake, covering)
    assert torch.equal(more[: len(first)], first) and bool(lake.nav[more[:, 0], more[:, 1]].all())
    with pytest.raises(ConfigError, match="gp.lattice"):
        GPConfig(lattice="hexagonal")
