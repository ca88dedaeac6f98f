"""Where the samples go (``lgpmarl.studies.placement``): the counting on hand-made paths, and a real run."""

from __future__ import annotations

import json

import pytest
import torch

from lgpmarl.studies import placement

pytestmark = pytest.mark.usefixtures("one_thread")


def test_first_visits_counts_each_cell_once_per_mission(lake):
    a, b = lake.water[0], lake.water[5]
    # Mission 0: two vehicles on one cell, then one stays and one moves; mission 1: always apart.
    positions = torch.stack([
        torch.stack([torch.stack([a, a]), torch.stack([a, b]), torch.stack([b, b])]),
        torch.stack([torch.stack([a, b]), torch.stack([b, a]), torch.stack([a, b])]),
    ])  # (B=2, T+1=3, N=2, 2)
    first = placement.first_visits(lake, positions)
    assert first.tolist() == [[[True, False], [False, True], [False, False]],
                              [[True, True], [False, False], [False, False]]]


def test_shares_split_the_distinct_samples_by_zone(lake):
    truth = torch.zeros(1, lake.n_water)
    bloom = lake.cell_index[lake.water[0, 0], lake.water[0, 1]]
    truth[0, bloom] = 1.0
    zone = placement.zones(lake, truth)
    assert zone[0, bloom] == 0 and (zone == 1).any() and (zone == 2).any()
    far = (zone[0] == 2).nonzero()[0, 0]
    rim = (zone[0] == 1).nonzero()[0, 0]
    cells = lake.water[torch.tensor([bloom, rim, far, far])]  # the last sample revisits a cell
    positions = cells[None, :, None]  # one vehicle, 4 samples
    out = placement.shares(lake, zone, positions)
    assert [out[z].item() for z in placement.ZONES] == pytest.approx([1 / 3, 1 / 3, 1 / 3])
    assert out["distinct"].item() == pytest.approx(0.75)
    thirds = out["bloom by third"][0]
    # Thirds of 4 steps: (0, 1) bloom and rim, (2) the clear cell, (3) a revisit only: no new cell.
    assert thirds[0].item() == 0.5 and thirds[1].item() == 0.0 and torch.isnan(thirds[2])


def test_a_cell_flown_end_to_end(tmp_path):
    """Every planner of the 1-vehicle algae cell, the shipped policy included, on two missions."""
    out = placement.main(["--agents", "1", "--episodes", "2", "--num-envs", "2", "--threads", "1", "--out", str(tmp_path)])
    cell = out["algae_n1"]
    labels = list(cell["planners"])
    assert labels[0].startswith("D-DQL") and {"EG-PSO", "LMPP", "RWPP", "RHP", *placement.REFERENCES} <= set(labels)
    for row in cell["planners"].values():
        assert sum(row[z] for z in placement.ZONES) == pytest.approx(1.0)
        assert 0 < row["distinct"] <= 1 and 0 < row["nsor"] < 5
    assert cell["planners"]["on the blooms"]["clear"] < cell["planners"]["even survey"]["clear"]
    assert json.loads((tmp_path / "summary.json").read_text()).keys() == out.keys()
    assert (tmp_path / "placement.png").stat().st_size > 0 and "| RHP |" in (tmp_path / "table.md").read_text()


def test_the_references_are_placed_on_the_planners_model(tmp_path, monkeypatch):
    """A policy trained on other local GPs (``gp.spacing_m=1450``) and flown under ``--prefer-new``: the
    even survey and the bloom placement are scored on those local GPs, not on the defaults."""
    from runs import respaced_policy

    folder = respaced_policy("algae_paper_n1_mu_seek_s0", tmp_path / "policies")
    scored = []
    real = placement.placed_nsor
    monkeypatch.setattr(placement, "placed_nsor", lambda *a, kernel=None, **k: scored.append(kernel) or real(
        *a, kernel=kernel, **k))
    out = placement.main(["--policies", str(folder), "--prefer-new", "--agents", "1", "--episodes", "2",
                          "--num-envs", "2", "--threads", "1", "--out", str(tmp_path / "out")])
    assert [k.spacing for k in scored] == [5, 5]  # 1 450 m of 290 m cells, for both references
    assert out["algae_n1"]["prefer_new"] is True and "every planner under prefer_new" in (
        tmp_path / "out" / "table.md").read_text()


def test_bars_are_named_by_training_seed_unless_two_policies_share_one():
    seeds = ["D-DQL (algae_paper_n3_mu_seek_s0.pt)", "D-DQL (algae_paper_n3_mu_seek_s1.pt)", "RHP"]
    assert placement.bar_names(seeds) == ["D-DQL s0", "D-DQL s1", "RHP"]
    shared = ["D-DQL (quick_fresh_s0.pt)", "D-DQL (quick_mu_s0.pt)", "EG-PSO"]
    assert placement.bar_names(shared) == ["quick_fresh_s0", "quick_mu_s0", "EG-PSO"]
