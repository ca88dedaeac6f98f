"""The placed-sample reference: even spreading over the candidates, the models it feeds, its table."""

from __future__ import annotations

import json

import pytest
import torch

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig
from lgpmarl.evaluation import SEED_STRIDE, TEST_SEED
from lgpmarl.fields import make_fields
from lgpmarl.gp import LocalGPs
from lgpmarl.studies import oracle

pytestmark = pytest.mark.usefixtures("one_thread")


def test_farthest_points_are_distinct_fill_the_candidates_first_and_spread(lake) -> None:
    cand = torch.zeros(2, lake.n_water, dtype=torch.bool)
    cand[0, :40] = True  # the northern tip
    cand[1] = True
    cells = oracle.farthest_point_cells(lake, cand, 60)
    assert cells.shape == (2, 60)
    for row in cells:
        assert row.unique().numel() == 60
    assert cand[0, cells[0, :40]].all() and not cand[0, cells[0, 40:]].any()
    # Over the whole lake the samples spread: no two closer than 2 px, where 60 random cells of
    # the 827 would almost surely hold a pair of neighbours.
    xy = lake.water[cells[1]].float()
    d = torch.cdist(xy, xy) + torch.eye(60) * 1e9
    assert d.min() >= 2.0
    with pytest.raises(ValueError, match="do not fit"):
        oracle.farthest_point_cells(lake, cand, lake.n_water + 1)


def test_every_cell_sampled_gives_a_near_exact_map(lake) -> None:
    # Not exact: each local GP also predicts (and is fused) on cells it was not trained on.
    fields = make_fields("wqp", lake, 2, 3)
    every = torch.arange(lake.n_water).expand(2, -1)
    err = oracle.placed_nsor(LocalGPs, lake, fields, every, agents=lake.n_water // 4)
    assert err.shape == (2,) and (err < 0.02).all()
    few = oracle.placed_nsor(LocalGPs, lake, fields, every[:, ::40], agents=3)
    assert (few > 10 * err).all()


def test_held_out_fields_are_the_evaluation_missions(lake) -> None:
    fields = oracle.held_out_fields(BenchmarkConfig(name="algae"), lake, 3, seed=1)
    g = torch.Generator().manual_seed(TEST_SEED + SEED_STRIDE + 2)
    assert torch.equal(fields[2], make_fields("algae", lake, 1, g, "paper")[0])


def test_main_writes_a_table_beside_the_grid_numbers(tmp_path, monkeypatch, capsys) -> None:
    """The grid's numbers stand beside the placements, re-read when the grid is rerun (``--references-only``,
    no sample placed again); a grid of other missions is refused."""
    grid = tmp_path / "grid"
    grid.mkdir()
    settings = {"scenario": "paper", "reward": "mu", "episodes": 2, "seed": 0, "num_envs": 50}

    def write_grid(means: dict[str, float], flown: dict = settings) -> None:
        final = {name: {"100%": {"nsor": {"mean": v}}} for name, v in means.items()}
        (grid / "summary.json").write_text(json.dumps({"algae_n1": {"planners": final, "settings": flown}}))

    write_grid({"D-DQL": 0.4, "EG-PSO": 0.5, "LMPP": 0.6})
    out = tmp_path / "oracle"
    base = ["--benchmark", "algae", "--agents", "1", "--episodes", "2", "--max-steps", "4", "--out", str(out)]
    run = [*base, "--grid", str(grid)]
    res = oracle.main(run)
    row = res["algae_n1"]
    assert row["samples"] == 5 and row["D-DQL"] == [0.4] and row["baseline"] == "EG-PSO"
    assert all(0 < row[f"{p}/{m}"]["mean"] < float("inf") for p in oracle.PLACEMENTS for m in oracle.MODELS)
    table = (out / "table.md").read_text()
    assert "| algae_n1 | 5 |" in table and "0.500 (EG-PSO)" in table
    assert json.loads((out / "summary.json").read_text()) == res

    write_grid({"D-DQL": 0.3, "EG-PSO": 0.5, "LMPP": 0.6, "RHP": 0.45})
    with monkeypatch.context() as m:  # no sample is placed again
        m.setattr(oracle, "placed_nsor", lambda *a, **k: pytest.fail("--references-only placed samples"))
        again = oracle.main([*run, "--references-only"])
        with pytest.raises(SystemExit, match="not on --map 150x121"):
            oracle.main([*base, "--grid", str(tmp_path / "none"), "--references-only", "--map", "150x121"])
    assert again["algae_n1"] == {**row, "D-DQL": [0.3], "best baseline": 0.45, "baseline": "RHP"}
    assert "0.450 (RHP)" in (out / "table.md").read_text()

    write_grid({"D-DQL": 0.3}, {**settings, "seed": 1})  # a grid of other missions: refused when given
    with pytest.raises(SystemExit) as refused:
        oracle.main(run)
    assert refused.value.code == 2 and "other missions" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)  # the default results/grid of other missions: the table goes without it
    (tmp_path / "results").mkdir()
    grid.rename(tmp_path / "results" / "grid")
    plain = oracle.main(base)
    assert "baseline" not in plain["algae_n1"] and "other missions" in capsys.readouterr().out


def test_a_large_map_takes_its_own_budget_and_grid(tmp_path) -> None:
    # 150x121: 47 steps of 6 cells (614 m; cells of 102.4 m), so 48 samples per vehicle on 6 636 water cells.
    grid = tmp_path / "grid"
    grid.mkdir()
    settings = {"scenario": "paper", "reward": "mu", "episodes": 2, "seed": 0, "num_envs": 20, "map": "150x121"}
    final = {name: {"100%": {"nsor": {"mean": v}}} for name, v in [("D-DQL", 0.05), ("LMPP", 0.07), ("RWPP", 0.08)]}
    (grid / "summary.json").write_text(json.dumps({"wqp_n1": {"planners": final, "settings": settings}}))
    res = oracle.main(["--map", "150x121", "--benchmark", "wqp", "--agents", "1", "--episodes", "2",
                       "--grid", str(tmp_path / "grid"), "--out", str(tmp_path / "oracle")])
    row = res["wqp_n1"]
    assert row["D-DQL"] == [0.05] and row["baseline"] == "LMPP"  # a 150x121 grid of these missions is read
    assert row["samples"] == 48 and row["map"] == "150x121" and row["water_cells"] == 6636
    assert "on the 150x121 map" in (tmp_path / "oracle" / "table.md").read_text()


def test_local_gp_variants_are_rows_of_their_own(tmp_path) -> None:
    """``--gp``: each variant's local GPs on the same placed samples, the default row as before."""
    run = ["--benchmark", "algae", "--agents", "1", "--episodes", "2", "--max-steps", "6", "--grid", str(tmp_path / "none")]
    plain = oracle.main([*run, "--models", "local", "--out", str(tmp_path / "plain")])
    res = oracle.main([*run, "--models", "local", "--gp", "default", "spacing_m=1450,fusion=informed",
                       "--out", str(tmp_path / "variants")])
    assert list(res) == ["algae_n1", "algae_n1 gp.spacing_m=1450 gp.fusion=informed"]
    assert res["algae_n1"] == plain["algae_n1"] and "lake/global" not in res["algae_n1"]
    variant = res["algae_n1 gp.spacing_m=1450 gp.fusion=informed"]
    assert variant["gp"] == {"spacing_m": 1450.0, "fusion": "informed"}
    assert variant["lake/local"]["mean"] != plain["algae_n1"]["lake/local"]["mean"]  # other GPs, other maps
    table = (tmp_path / "variants" / "table.md").read_text()
    assert "| algae_n1 gp.spacing_m=1450 gp.fusion=informed | 7 |" in table and "lake/global" not in table


@pytest.mark.parametrize("bad", ["spacing=1450", "spacing_m", "spacing_m=-5", "fusion=blend"])
def test_a_bad_local_gp_variant_is_refused(tmp_path, bad) -> None:
    with pytest.raises(SystemExit):
        oracle.main(["--gp", bad, "--out", str(tmp_path / "oracle")])


def test_a_generated_lake_at_scale_auto_is_the_generalisation_studys_grid(tmp_path) -> None:
    """``--scale auto`` places the samples on the grid the generalisation study flies (lake_benchmark's)."""
    from lgpmarl.studies.generalist import lake_benchmark

    res = oracle.main(["--map", "generated:3", "--scale", "auto", "--benchmark", "wqp", "--scenario", "open",
                       "--agents", "1", "--episodes", "2", "--models", "local", "--out", str(tmp_path / "oracle")])
    trained = {"benchmark": {"name": "wqp", "scenario": "open", "budget_km": 29.0}}
    lake = build.mission_grid(lake_benchmark(trained, "generated:3"))
    row = res["wqp_n1"]
    assert row["water_cells"] == lake.n_water and row["samples"] == build.mission_steps(lake_benchmark(trained, "generated:3")) + 1
    with pytest.raises(SystemExit):
        oracle.main(["--scale", "big", "--out", str(tmp_path / "bad")])
