"""The lever study (``lgpmarl.studies.levers``): a folder of policies flown beside the baselines on two seeds."""

from __future__ import annotations

import json
import shutil

import pytest

from lgpmarl.studies import levers, policies

pytestmark = pytest.mark.usefixtures("one_thread")


def test_a_lever_is_its_reward_and_its_changes():
    assert levers.lever({"reward": "interest", "changes": {}, "prefer_new": True}) == "reward=interest (prefer_new)"
    assert levers.lever({"reward": "mu", "changes": {"algo.n_steps": 5, "algo.lr": 1e-4, "consensus.prefer_new": False},
                         "prefer_new": False}) == "reward=mu algo.lr=0.0001 algo.n_steps=5 (paper consensus)"
    assert levers.lever({"reward": "mu", "changes": {}, "prefer_new": False}, flown_new=True) == \
        "reward=mu (paper consensus, flown with prefer_new)"
    window = {"benchmark.map": "150x121", "model.name": "window", "model.convs": [[16, 3, 2]], "observation.view": "window"}
    assert levers.lever({"reward": "mu", "changes": window, "prefer_new": True}) == \
        "reward=mu model=window observation.view=window (prefer_new)"


def test_two_policies_on_two_seeds_end_to_end(tmp_path):
    """Two shipped 3-vehicle algae policies as a lever folder: rows per policy and seed, baselines, oracle."""
    folder = tmp_path / "levers"
    folder.mkdir()
    for name in ("algae_paper_n3_mu_s0", "algae_paper_n3_sigma_s0"):
        shutil.copy(policies.POLICY_DIR / f"{name}.pt", folder / f"{name}.pt")
    policies.reindex(folder)
    out = tmp_path / "out"
    results = levers.main(["--policies", str(folder), "--episodes", "2", "--num-envs", "2", "--seeds", "0", "1",
                           "--baselines", "lmpp", "rhp", "--fly-prefer-new", "--threads", "1", "--out", str(out)])
    cell = results["algae_n3"]
    flown = [f"{name} flown with prefer_new" for name in ("algae_paper_n3_mu_s0", "algae_paper_n3_sigma_s0")]
    assert list(cell["policies"]) == ["algae_paper_n3_mu_s0", "algae_paper_n3_sigma_s0", *flown]  # by lever
    assert cell["policies"]["algae_paper_n3_sigma_s0"]["lever"] == "reward=sigma gp.optimizer=adam (paper consensus)"
    assert cell["policies"][flown[1]]["lever"] == "reward=sigma gp.optimizer=adam (paper consensus, flown with prefer_new)"
    rows = cell["policies"]
    assert all(rows[f]["nsor"] != rows[f.split()[0]]["nsor"] for f in flown)  # flown otherwise, other paths
    for row in [*cell["policies"].values(), *cell["baselines"].values()]:
        nsor = row["nsor"] if "nsor" in row else row
        assert set(nsor) == {"0", "1"} and all(0 < v < 5 for v in nsor.values())
    assert set(cell["baselines"]) == {"LMPP", "RHP", "LMPP + prefer_new", "RHP + prefer_new"}
    assert set(cell["oracle"]) == {"even survey", "on the blooms"}  # from results/oracle
    assert json.loads((out / "summary.json").read_text()) == results
    text = (out / "table.md").read_text()
    assert "| D-DQL `algae_paper_n3_sigma_s0` | reward=sigma gp.optimizer=adam (paper consensus) | 0 |" in text and "| RHP + prefer_new |" in text and "| oracle: on the blooms" in text
    assert (out / "seed1" / "summary.json").is_file()


def test_an_empty_cell_is_refused(tmp_path):
    (tmp_path / "index.json").write_text("{}")
    with pytest.raises(SystemExit):
        levers.main(["--policies", str(tmp_path), "--out", str(tmp_path / "out")])
