"""Shipped policies: shipping a run, the index, picking by metadata, and every policy in policies/."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torchrl
from runs import ROOT, smoke

from lgpmarl import checkpoint
from lgpmarl.build import kernel_config, mission_steps, saved_env
from lgpmarl.dqn import policy_from_state
from lgpmarl.evaluation import run_missions
from lgpmarl.studies import policies
from lgpmarl.studies.reproduce import cell_benchmark, cell_policies, paper_margin


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> Path:
    """Two smoke runs (seeds 0 and 1, 2 agents, wqp) shipped into one folder, seed 1 first."""
    tmp = tmp_path_factory.mktemp("policies")
    folder = tmp / "policies"
    for seed in (1, 0):
        run = smoke(tmp, f"s{seed}", "agents=2", "benchmark=wqp", f"seed={seed}")
        policies.ship(run, folder=folder)
    return folder


def test_ship_keeps_the_network_and_settings_only(shipped):
    index = policies.read_index(shipped)
    assert set(index) == {"wqp_paper_n2_mu_seek_s0", "wqp_paper_n2_mu_seek_s1"}
    entry = index["wqp_paper_n2_mu_seek_s0"]
    assert entry["benchmark"] == "wqp" and entry["scenario"] == "paper" and entry["agents"] == 2
    assert entry["seed"] == 0 and entry["reward"] == "mu" and entry["missions_total"] == 8
    assert 0 < entry["missions_trained"] <= 8  # best.pt: the weights of the best periodic evaluation
    assert entry["train_seconds"] is not None and entry["train_seconds"] >= 0
    assert entry["commit"]
    assert entry["versions"]["torch"] == torch.__version__.split("+")[0]  # the packages it was trained with
    assert entry["versions"]["torchrl"] == torchrl.__version__ and entry["versions"]["python"] == sys.version.split()[0]
    state = checkpoint.load(shipped / entry["file"])
    assert set(state) == {"format", "config", "net", "meta"}  # no optimiser, target network or buffer
    assert state["config"]["benchmark"]["scenario"] == "paper"
    assert (shipped / "wqp_paper_n2_mu_seek_s0.eval.csv").read_text().startswith("missions,")
    assert entry["changes"] == {}  # experiment=smoke as it stands; logger and run directory are run settings


def test_an_entry_names_what_differs_from_its_preset(shipped):
    """``changes`` lists the settings an ablation changed, not where it ran; the index rebuilds from the files."""
    cfg = checkpoint.load(shipped / "wqp_paper_n2_mu_seek_s0.pt")["config"]
    ablation = {**cfg, "threads": 1, "device": "cuda", "algo": {**cfg["algo"], "n_steps": 5},
                "observation": {**cfg["observation"], "budget": True}}
    assert policies.changes([cfg, ablation]) == [{}, {"algo.n_steps": 5, "observation.budget": True}]
    older = {**cfg, "reward": {"kind": cfg["reward"]["kind"]}}  # trained before reward.beta / threshold existed
    assert policies.changes([older]) == [{}]
    unknown = {**cfg, "experiment": {**cfg["experiment"], "name": "mine"}}  # not a preset: compared with the default
    assert set(policies.changes([unknown])[0]) == {  # every setting of experiment=smoke but logger's
        "experiment.name", "experiment.episodes", "experiment.eval_every", "experiment.eval_episodes",
        "algo.num_envs", "algo.learning_starts", "algo.buffer_size", "algo.batch_size", "benchmark.max_steps"}
    before = policies.read_index(shipped)
    (shipped / policies.INDEX).unlink()
    assert policies.reindex(shipped) == before


def test_policies_are_picked_by_metadata_not_by_name(shipped):
    found = cell_policies(shipped, "wqp", "paper", 2, "mu")
    assert list(found) == ["wqp_paper_n2_mu_seek_s0", "wqp_paper_n2_mu_seek_s1"]  # ordered by training seed
    assert cell_policies(shipped, "wqp", "open", 2, "mu") == {}
    assert cell_policies(shipped, "algae", "paper", 2, "mu") == {}
    assert cell_benchmark(found, "wqp", "paper").max_steps == 10  # the smoke budget it trained on
    with pytest.raises(ValueError, match="unknown policy keys"):
        policies.find(shipped, fleet=2)


def test_a_policy_of_another_map_is_a_cell_of_its_own(shipped, tmp_path):
    """A 150x121 policy is named with its map and joins only the 150x121 cell (``reproduce --map``)."""
    folder = tmp_path / "policies"
    shutil.copytree(shipped, folder)
    index = policies.read_index(folder)
    entry = {**index["wqp_paper_n2_mu_seek_s1"], "map": "150x121", "max_steps": 47}
    name = policies.default_name(entry)
    assert name == "wqp_paper_n2_mu_150x121_seek_s1"
    (folder / policies.INDEX).write_text(json.dumps({**index, name: entry}))
    assert list(cell_policies(folder, "wqp", "paper", 2, "mu")) == ["wqp_paper_n2_mu_seek_s0", "wqp_paper_n2_mu_seek_s1"]
    found = cell_policies(folder, "wqp", "paper", 2, "mu", "150x121")
    assert list(found) == [name]
    assert cell_benchmark(found, "wqp", "paper", "150x121").map == "150x121"
    empty = cell_benchmark({}, "algae", "paper", "150x121")  # a cell with no policy: its map's budget
    assert (empty.map, empty.max_steps) == ("150x121", 47)


def test_evaluate_reads_a_shipped_policy(shipped, tmp_path):
    out = tmp_path / "res"
    policy = shipped / "wqp_paper_n2_mu_seek_s0.pt"
    proc = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), "benchmark=wqp", "benchmark.max_steps=10",
                           "agents=2", "planners=[dqn]", f"checkpoint={policy}", "episodes=3", "num_envs=3",
                           f"out={out}"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    table = (out / "table.md").read_text()
    assert "D-DQL" in table and "Wilcoxon" not in table  # one planner: no empty test section


def test_an_entry_says_its_recipe_and_a_grid_picks_by_it(shipped, tmp_path):
    """Trained under ``consensus.prefer_new`` (the default since) is the seek recipe, named so, under the
    paper's consensus the paper's; an index written before entries said has it read from the files."""
    cfg = checkpoint.load(shipped / "wqp_paper_n2_mu_seek_s0.pt")["config"]
    assert policies.recipe(cfg) == "seek"
    assert policies.recipe({**cfg, "consensus": {**cfg["consensus"], "prefer_new": False}}) == "paper"
    assert policies.recipe({k: v for k, v in cfg.items() if k != "consensus"}) == "paper"
    assert {e["recipe"] for e in policies.read_index(shipped).values()} == {"seek"}
    assert list(cell_policies(shipped, "wqp", "paper", 2, "mu", recipe="seek")) == ["wqp_paper_n2_mu_seek_s0",
                                                                                   "wqp_paper_n2_mu_seek_s1"]
    assert cell_policies(shipped, "wqp", "paper", 2, "mu", recipe="paper") == {}
    older = tmp_path / "older"
    shutil.copytree(shipped, older)
    index = {name: {k: v for k, v in e.items() if k != "recipe"} for name, e in policies.read_index(older).items()}
    (older / policies.INDEX).write_text(json.dumps(index))
    assert cell_policies(older, "wqp", "paper", 2, "mu", recipe="paper") == {}
    assert len(cell_policies(older, "wqp", "paper", 2, "mu", recipe="seek")) == 2
    assert policies.default_name(policies.describe(cfg)) == "wqp_paper_n2_mu_seek_s0"
    assert policies.default_name({**policies.describe(cfg), "recipe": "paper"}) == "wqp_paper_n2_mu_s0"


def test_paper_margins():
    assert paper_margin("wqp", 3) == pytest.approx((0.33 - 0.24) / 0.33)
    assert paper_margin("algae", 3) == pytest.approx((0.09 - 0.04) / 0.09)


FOLDERS = (policies.POLICY_DIR, policies.SEEK_DIR, policies.ABLATION_DIR, policies.LAKE_DIR)
SHIPPED = {(folder, name): entry for folder in FOLDERS for name, entry in policies.read_index(folder).items()}


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_the_index_lists_every_shipped_file(folder):
    files = {p.name for p in folder.glob("*.pt")}
    assert files == {e["file"] for (f, _), e in SHIPPED.items() if f == folder}


#: What a shipped generalist may change of its preset: its length, and how its best checkpoint is picked (the
#: validation's fleets, missions and interval, the networks kept); the training draws are the preset's.
GENERALIST_CHANGES = {"experiment.episodes", "experiment.eval_every", "experiment.eval_episodes",
                      "experiment.keep_evaluated", "lakes.validation_agents"}


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_the_index_states_each_policys_changes(folder):
    """The committed entries' ``changes`` are their files' (grid policies: the preset as it stands, but for
    the local GPs' Adam fit, the default until 2026-12-19)."""
    entries = {name: e for (f, name), e in SHIPPED.items() if f == folder}
    computed = policies.changes([checkpoint.load(folder / e["file"])["config"] for e in entries.values()])
    assert {name: e["changes"] for name, e in entries.items()} == dict(zip(entries, computed, strict=True))
    if folder == policies.POLICY_DIR:  # the grid's: the preset; a large lake's: its map and the window view
        for entry, changed in zip(entries.values(), computed, strict=True):
            allowed = {"gp.optimizer"} if entry["map"] == "58x38" else GENERALIST_CHANGES if entry["map"] == "any" else {
                "gp.optimizer", "benchmark.map", "observation.view", "model.name", "model.convs"}
            assert set(changed) <= allowed and changed.get("gp.optimizer", "adam") == "adam", (entry["file"], changed)


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_the_paper_reproduction_and_the_best_recipe_are_folders_of_their_own(folder):
    """policies/ holds the paper's recipe only and policies/seek/ the seek recipe only, as their files say; a
    generalist (map "any", in no cell of the grid) sits in policies/ with the recipe it was trained with."""
    entries = {name: e for (f, name), e in SHIPPED.items() if f == folder}
    for entry in entries.values():
        assert entry["recipe"] == policies.recipe(checkpoint.load(folder / entry["file"])["config"]), entry["file"]
    wanted = {policies.POLICY_DIR: {"paper"}, policies.SEEK_DIR: {"seek"}}.get(folder)
    if wanted:
        assert {e["recipe"] for e in entries.values() if e["map"] != "any"} == wanted


@pytest.mark.parametrize("folder, name", sorted(SHIPPED), ids=lambda x: getattr(x, "name", x))
def test_every_shipped_policy_loads_and_flies(folder, name):
    """Each policy in policies/ (and policies/ablations/) loads on its own map and runs a short mission safely;
    a generalist (map "any") on a generated lake it never trained on."""
    entry = SHIPPED[folder, name]
    state = checkpoint.load(folder / entry["file"])
    saved = state["config"]
    bench = {**saved["benchmark"], "max_steps": 5}  # a short mission
    if entry["map"] == "any":
        bench = {**bench, "map": "generated:0", "scale": "auto", "zones": None}
    env = saved_env({**saved, "benchmark": bench}, 2)
    assert env.model.kernel == kernel_config(saved["gp"], env.lake)  # its own GP settings (fusion included)
    # Trained when distances were pixels: converted to metres and back, its settings are exactly the pixels.
    kernel = env.model.kernel
    if entry["map"] == "58x38":
        assert (kernel.lengthscale, kernel.lengthscale_bounds, kernel.spacing, kernel.offset) == (10.0, (0.5, 10.0), 7, 3)
        assert (env.lake.step, env.lake.cell_m, mission_steps(saved["benchmark"])) == (2, 290.0, 50)
    elif entry["map"] != "any":  # trained in metres on its own grid
        assert mission_steps(saved["benchmark"]) == entry["max_steps"]
    policy, cfg = policy_from_state(state, env, name)
    assert cfg["seed"] == entry["seed"]
    td = run_missions(env, policy, 7).td
    assert td.get(("next", "agents", "collisions")).sum() == 0
    assert torch.isfinite(td.get(("next", "nsor"))).all()


def test_the_figures_fly_a_shipped_policy_on_its_saved_env():
    """``figures.policy_missions``: the held-out missions of a policy, its paths on water, its online error,
    and the fit it was trained with (so the study replays its samples into the same local GPs)."""
    from lgpmarl.studies.figures import policy_missions

    name = "wqp_paper_n1_mu_s0"
    entry = SHIPPED[policies.POLICY_DIR, name]
    fields, paths, lake, online, fit = policy_missions(entry, policies.POLICY_DIR, missions=2, seed=0)
    assert fit == "adam"
    steps = entry["max_steps"]
    assert fields.shape == (2, *lake.shape) and paths.shape == (steps + 1, 2, 1, 2)
    assert online.shape == (2, steps + 1) and (online[:, -1] < online[:, 0]).all()  # it learns the field
    rows, cols = paths[..., 0].long(), paths[..., 1].long()
    assert lake.nav[rows, cols].all()
