"""The learner rows of ``make bench`` run end to end (their figures are read on the docs' performance page)."""

from __future__ import annotations

import pytest

from lgpmarl.studies import bench


def test_the_learner_is_timed_part_by_part_and_paired_against_a_checkout():
    timed = bench.learner_ms(["algo.num_envs=2"], updates=2)
    assert set(timed["parts_ms"]) == {"sample", "loss", "backward", "clip and step", "target and priority"}
    assert timed["ms_per_update"] == pytest.approx(sum(timed["parts_ms"].values()))
    assert all(v > 0 for v in timed["parts_ms"].values())
    ab = bench.renderer_ab(bench.ROOT, ["algo.num_envs=2"], pairs=2)  # against itself: the same renderers
    for what in ("update", "act"):
        assert ab[what]["this_ms"] > 0 and ab[what]["baseline_ms"] > 0 and ab[what]["speedup"] > 0
