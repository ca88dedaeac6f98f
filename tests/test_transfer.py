"""The transfer study: a window policy flown on a lake it was not trained on, beside one trained there."""

from __future__ import annotations

import json

import pytest
from runs import ROOT, smoke

from lgpmarl.studies import transfer

ELLIPSE = ["benchmark.map=" + str(ROOT / "examples" / "lakes" / "ellipse40x30.csv"), "benchmark.cell_m=290",
           "benchmark.scenario=open"]
SMALL = ["agents=2", "benchmark=wqp"]


def test_a_window_policy_flies_on_another_lake_beside_one_trained_there(tmp_path):
    source = smoke(tmp_path, "window", *SMALL, "observation=window", "model=window") / "checkpoints" / "best.pt"
    there = smoke(tmp_path, "ellipse", *SMALL, *ELLIPSE) / "checkpoints" / "best.pt"
    out = tmp_path / "transfer"
    rows = transfer.main(["--policy", str(source), "--lake", str(there), "--episodes", "3", "--num-envs", "3",
                          "--threads", "1", "--out", str(out)])
    (r,) = rows
    assert r["lake"] == "ellipse40x30 (open)" and r["cell_m"] == 290 and r["water_cells"] > 100
    assert len(r["trained_there"]) == len(r["transferred"]) == 3
    assert r["gap"] == pytest.approx((r["transferred"][2] - r["trained_there"][2]) / r["trained_there"][2])
    assert r["best_baseline"] in ("EG-PSO", "LMPP")
    assert json.loads((out / "summary.json").read_text())["lakes"] == rows
    assert "| ellipse40x30 (open) |" in (out / "table.md").read_text()
    # Both flew the trained-there lake's missions: its folder holds both and the baselines.
    summary = json.loads((out / "ellipse40x30_wqp_open" / "summary.json").read_text())
    assert len([label for label in summary["planners"] if label.startswith("D-DQL")]) == 2

    with pytest.raises(SystemExit):  # a centred policy is tied to its map
        transfer.main(["--policy", str(there), "--lake", str(there), "--out", str(tmp_path / "no")])
