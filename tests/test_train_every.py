"""The train_every study's verdict: tagged policies paired with their twins on the same missions."""

import csv

import numpy as np
import pytest

from lgpmarl.studies import train_every


def write_final(folder, rows: dict[str, np.ndarray]) -> None:
    folder.mkdir(parents=True)
    with open(folder / "final.csv", "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["planner", "mission", "nsor"])
        for label, values in rows.items():
            for i, v in enumerate(values):
                out.writerow([label, i, v])


def test_twin_drops_the_tag_and_ignores_other_planners():
    assert train_every.twin("D-DQL (algae_paper_n3_mu_te20_s1.pt)", "te20") == "algae_paper_n3_mu_s1.pt"
    assert train_every.twin("D-DQL (algae_paper_n3_mu_s1.pt)", "te20") is None
    assert train_every.twin("EG-PSO", "te20") is None


def test_verdict_pairs_each_seed_and_pools_the_two(tmp_path):
    rng = np.random.default_rng(0)
    old0, old1 = rng.uniform(0.1, 0.3, 40), rng.uniform(0.1, 0.3, 40)
    noise = rng.normal(0, 0.005, 40)
    write_final(tmp_path / "seed0", {
        "D-DQL (a_s0.pt)": old0, "D-DQL (a_te20_s0.pt)": old0 + 0.02 + noise,
        "D-DQL (a_s1.pt)": old1, "D-DQL (a_te20_s1.pt)": old1 + 0.04 - noise / 2, "EG-PSO": old0 + 1})
    r = train_every.verdict([tmp_path / "seed0"], "te20")["seeds"]["seed0"]
    assert [(p["policy"], p["twin"]) for p in r["pairs"]] == [("a_te20_s0.pt", "a_s0.pt"), ("a_te20_s1.pt", "a_s1.pt")]
    assert r["pairs"][0]["nsor"] - r["pairs"][0]["twin_nsor"] == pytest.approx(0.02 + noise.mean())
    assert r["pooled"]["difference"] == pytest.approx(0.03 + noise.mean() / 4)
    lo, hi = r["pooled"]["ci95"]
    assert lo < 0.03 < hi and r["pooled"]["p_value"] < 1e-6
    assert "a_te20_s1.pt" in train_every.table(train_every.verdict([tmp_path / "seed0"], "te20"))


def test_verdict_names_a_missing_twin(tmp_path):
    write_final(tmp_path / "seed0", {"D-DQL (a_te20_s0.pt)": np.ones(5), "D-DQL (b_s0.pt)": np.ones(5)})
    with pytest.raises(ValueError, match="no twin a_s0.pt"):
        train_every.verdict([tmp_path / "seed0"], "te20")
    with pytest.raises(ValueError, match="no policy named with _te40"):
        train_every.verdict([tmp_path / "seed0"], "te40")


def test_fps_table_gives_each_setting_its_rate_and_speedup():
    result = {"every": [10, 20], "configs": {"default": {
        "10": {"frames_per_s": 200.0, "runs": [190.0, 210.0], "speedup": 1.0, "learner_share": 0.7},
        "20": {"frames_per_s": 320.0, "runs": [310.0, 330.0], "speedup": 1.6, "learner_share": 0.55}}}}
    text = train_every.table(result)
    assert "| default | 200 frames/s (190 / 210), 1.00x; learner 70% | 320 frames/s (310 / 330), 1.60x; learner 55% |" in text
