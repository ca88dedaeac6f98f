"""The fit study: the authors' fit in this code is scikit-learn's, and the comparison's paths are safe."""

from __future__ import annotations

import json

import torch

from lgpmarl.lake import make_lake
from lgpmarl.navigation import on_water
from lgpmarl.studies import gp_fit
from lgpmarl.studies.gp_compare import PATHS


def test_both_path_kinds_stay_on_water_and_move_one_step_at_a_time():
    lake = make_lake()
    for make_paths in PATHS.values():
        paths = make_paths(lake, 4, 3, 30, seed=5)
        assert paths.shape == (31, 4, 3, 2)
        assert on_water(lake, paths).all()
        assert ((paths[1:] - paths[:-1]).abs().amax(-1) <= lake.step).all()
        assert torch.equal(paths, make_paths(lake, 4, 3, 30, seed=5))  # seeded


def test_the_authors_fit_gives_scikit_learns_maps():
    """Every touched GP refitted from lengthscale 5 with L-BFGS: scikit-learn's maps at every step."""
    out = gp_fit.sklearn_check(missions=1, steps=8, seed=3)
    for bench in ("wqp", "algae"):
        assert out[bench]["max_step_mean_abs_dmu"] < 1e-8  # the same optimiser, start and parametrisation


def test_the_study_writes_every_cell_with_its_test_against_the_authors(tmp_path, monkeypatch):
    monkeypatch.setattr(gp_fit, "env_steps_per_second", lambda kernel: 100.0)  # the cost rows: not under test
    results = gp_fit.main(["--missions", "3", "--steps", "6", "--test-seeds", "1", "--threads", "1",
                           "--out", str(tmp_path)])
    assert set(results["cells"]) == {f"{b}/{k}/{s}" for b in ("wqp", "algae") for k in ("bouncing", "random")
                                     for s in (0, 1)}
    for cell in results["cells"].values():
        assert cell["authors"]["vs_authors"] == 0 and cell["authors"]["not_worse"]
        d = cell["default"]
        assert d["not_worse"] == (d["vs_authors"] <= 0 or d["p_value"] is None or d["p_value"] >= 0.05)
    assert json.loads((tmp_path / "results.json").read_text())["cells"] == results["cells"]
    assert "(tuned on)" in (tmp_path / "table.md").read_text()
