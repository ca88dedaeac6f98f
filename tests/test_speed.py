"""The paired speed rows (``make bench-speed``): the env A/B flies the same missions on both checkouts."""

from __future__ import annotations

import shutil
from pathlib import Path

from lgpmarl.studies import bench, speed


def checkout_copy(tmp_path: Path) -> Path:
    """A baseline 'checkout' holding this one's local-GP algebra (all env_ab loads from it)."""
    root = tmp_path / "before"
    (root / "lgpmarl" / "gp").mkdir(parents=True)
    shutil.copy(bench.ROOT / "lgpmarl" / "gp" / "exact.py", root / "lgpmarl" / "gp" / "exact.py")
    return root


def test_env_ab_times_both_checkouts_on_the_same_missions(tmp_path):
    row = speed.env_ab(checkout_copy(tmp_path), batch=2, steps=4, missions=1)
    assert row["same_maps"]  # the same algebra: the same maps to the bit
    assert row["this"]["ms_per_step"] > 0 and row["baseline"]["ms_per_step"] > 0 and row["speedup"] > 0
    assert set(row["not_swapped"]) == set(speed.ENV_MODULES)  # the copy holds gp/exact.py only


def test_env_ab_tells_when_the_baseline_computes_other_maps(tmp_path):
    root = checkout_copy(tmp_path)
    path = root / "lgpmarl" / "gp" / "exact.py"
    text = path.read_text()
    assert "TIE_NLL = 1e-3" in text
    path.write_text(text.replace("JITTERS = (", "JITTERS = (1e-2, "))  # never used: factorisations succeed
    assert speed.env_ab(root, batch=2, steps=4, missions=1)["same_maps"]
    changed = text.replace("mean = (self.alpha.mT @ k_star)[:, 0]", "mean = (self.alpha.mT @ k_star)[:, 0] * 1.001")
    assert changed != text
    path.write_text(changed)  # a posterior mean 0.1 % off
    assert not speed.env_ab(root, batch=2, steps=4, missions=1)["same_maps"]


def test_the_speed_table_shows_each_side_and_the_ratio(tmp_path):
    row = speed.env_ab(checkout_copy(tmp_path), batch=2, steps=3, missions=1)
    results = {"date": "2026-12-25", "commit": "abc", "baseline": "def", "torch": "x", "env": {"2": row},
               "workers": {"0": {"frames_per_s": 400.0, "runs_frames_per_s": [390.0, 410.0], "collect_share": 0.3}}}
    text = speed.table(results)
    assert f"{row['this']['ms_per_step']:.2f} ({row['this']['steps_per_s']:.0f})" in text
    assert f"{row['speedup']:.2f}x" in text
    assert "| in the learner's process (`algo.workers=0`) | 400 (390 / 410) | 30 % |" in text


def test_alternated_runs_reverse_their_order_every_other_round():
    calls = []
    runs = speed.alternated({key: (lambda key=key: calls.append(key) or {"key": key}) for key in ("a", "b", "c")}, 3)
    assert calls == ["a", "b", "c", "c", "b", "a", "a", "b", "c"]
    assert runs == {key: [{"key": key}] * 3 for key in ("a", "b", "c")}
