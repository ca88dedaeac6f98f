"""The lever study (``lgpmarl.studies.levers``): a folder of policies flown beside the baselines on two seeds."""

from __future__ import annotations

import json
import shutil

import pytest
from runs import respaced_policy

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


def test_a_policy_joined_later_scores_as_if_flown_with_the_rest(tmp_path):
    """``--add`` flies only the missing policy on the same missions: its row, its tests against the baselines
    at 100 % and the best planner's tests come out as in one flight of everything."""
    folder = tmp_path / "levers"
    folder.mkdir()
    names = ("algae_paper_n3_mu_s0", "algae_paper_n3_sigma_s0")
    shutil.copy(policies.POLICY_DIR / f"{names[0]}.pt", folder / f"{names[0]}.pt")
    policies.reindex(folder)
    run = ["--policies", str(folder), "--episodes", "4", "--num-envs", "2", "--seeds", "0", "--baselines", "lmpp",
           "--threads", "1"]
    levers.main([*run, "--out", str(tmp_path / "joined")])
    shutil.copy(policies.POLICY_DIR / f"{names[1]}.pt", folder / f"{names[1]}.pt")
    policies.reindex(folder)
    joined = levers.main([*run, "--add", "--out", str(tmp_path / "joined")])["algae_n3"]
    whole = levers.main([*run, "--out", str(tmp_path / "whole")])["algae_n3"]
    assert list(joined["policies"]) == list(whole["policies"]) == list(names)
    for name in names:
        for key in ("nsor", "sigma_mean", "wins"):
            assert joined["policies"][name][key] == pytest.approx(whole["policies"][name][key], rel=1e-5)
    assert joined["baselines"] == whole["baselines"]
    seed0 = {k: json.loads((tmp_path / k / "seed0" / "summary.json").read_text()) for k in ("joined", "whole")}
    label = f"D-DQL ({names[1]}.pt)"
    for other in (f"D-DQL ({names[0]}.pt)", "LMPP"):
        ours, theirs = seed0["joined"]["paired"][label][other]["100%"], evaluation_pair(seed0["whole"], label, other)
        assert ours["p_value"] == pytest.approx(theirs["p_value"], rel=1e-4)
        assert ours["mean_difference"] == pytest.approx(theirs["mean_difference"], abs=1e-5)
    assert seed0["joined"]["wilcoxon"]["best"] == seed0["whole"]["wilcoxon"]["best"]
    lines = (tmp_path / "joined" / "seed0" / "final.csv").read_text().splitlines()
    assert len(lines) == 1 + 3 * 4 and sum(line.startswith(label) for line in lines) == 4
    assert f"| {label} |" in (tmp_path / "joined" / "seed0" / "table.md").read_text()
    again = levers.main([*run, "--add", "--out", str(tmp_path / "joined")])["algae_n3"]  # nothing left to fly
    assert again["policies"] == joined["policies"]


def evaluation_pair(summ: dict, a: str, b: str) -> dict:
    """The 100 % test of ``a`` against ``b`` (a - b) from one flight's tests, whichever order it stored them in."""
    if b in summ["paired"].get(a, {}):
        return summ["paired"][a][b]["100%"]
    t = summ["paired"][b][a]["100%"]
    return {"p_value": t["p_value"], "mean_difference": -t["mean_difference"]}


def test_policies_of_two_models_are_refused_in_one_table(tmp_path):
    """Every planner of a table flies its first policy's local GPs: a policy of other GP settings would be
    compared on a model it was not trained on, or its baselines on one they were not given."""
    folder = tmp_path / "levers"
    folder.mkdir()
    from lgpmarl import checkpoint

    shutil.copy(policies.POLICY_DIR / "algae_paper_n3_mu_s0.pt", folder / "a.pt")
    state = checkpoint.load(folder / "a.pt")
    state["config"]["gp"]["spacing_m"] = 1450.0
    checkpoint.save(folder / "b.pt", state)
    policies.reindex(folder)
    with pytest.raises(SystemExit):
        levers.main(["--policies", str(folder), "--episodes", "2", "--out", str(tmp_path / "out")])


def test_the_oracle_references_are_the_model_the_table_flies(tmp_path):
    from lgpmarl.config import GPConfig

    refs = {"algae_n3": {"lake/local": {"mean": 0.25}, "truth/local": {"mean": 0.2}},
            "algae_n3 gp.spacing_m=1450": {"lake/local": {"mean": 0.23}, "truth/local": {"mean": 0.12}}}
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(refs))
    assert levers.oracle_references(path, "algae_n3", GPConfig(optimizer="adam")) == {"even survey": 0.25, "on the blooms": 0.2}
    assert levers.oracle_references(path, "algae_n3", GPConfig(spacing_m=1450.0)) == {"even survey": 0.23, "on the blooms": 0.12}
    assert levers.oracle_references(path, "algae_n3", GPConfig(spacing_m=1160.0)) == {}  # not measured: none


def test_the_baselines_flown_with_prefer_new_fly_the_policies_model(tmp_path):
    """A folder of policies all trained under ``prefer_new`` on other local GPs (the spacing lever): the
    baselines flown with ``prefer_new`` fly those local GPs too, as the baselines beside them do."""
    from lgpmarl.config import EvalConfig

    folder = respaced_policy("algae_paper_n3_mu_seek_s0", tmp_path / "levers")
    entries = levers.cell_entries(folder, "algae", "paper", 3, "58x38")
    cfg = EvalConfig(agents=3, planners=["dqn", "lmpp", "rhp"], checkpoint=[str(folder / "spacing.pt")], episodes=2,
                     num_envs=2)
    flown = levers.flight(cfg, entries, folder, fly_new=True)
    assert set(flown.planners) == {"D-DQL (spacing.pt)", "LMPP", "RHP", "LMPP + prefer_new", "RHP + prefer_new"}
    assert {env.model.kernel.spacing for _, env in flown.planners.values()} == {5}  # 1 450 m of 290 m cells
