"""Shipped policies: trained networks with their settings, small enough to live in the repository.

    python -m lgpmarl.studies.policies ship outputs/grid/algae_n3_mu_s0 [--name algae_paper_n3_mu_s0]
    python -m lgpmarl.studies.policies list
    python -m lgpmarl.studies.policies index   # rebuild policies/index.json from the files

A shipped policy is a checkpoint file (``checkpoint.load`` reads it, so ``evaluate.py
checkpoint=policies/<name>.pt`` works) holding the network and the whole training config
(benchmark, scenario, observation, model, seed...) and a ``meta`` record: missions trained, eval
nSoR, the commit it was trained at and its wall time. No optimiser, target network or buffer.
``<name>.eval.csv`` beside it is the run's in-training evaluation curve. ``policies/index.json`` lists
them, each with its ``changes``: the settings where it differs from its experiment preset (an
ablation's ``algo.n_steps=5``), and its ``recipe`` (``recipe()``: "seek" under ``consensus.prefer_new``,
else "paper"); ``studies.reproduce`` picks its cells from it by metadata.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lgpmarl import checkpoint, config
from lgpmarl.build import mission_steps
from lgpmarl.checkpoint import POLICY_DIR
from lgpmarl.dqn import code_commit, trained_prefer_new

ROOT = POLICY_DIR.parent
#: Policies that test one change against a grid cell's (e.g. ``observation.budget``), indexed the
#: same way; the grid reads only ``POLICY_DIR``, whose policies of a cell are its training seeds.
ABLATION_DIR = POLICY_DIR / "ablations"
#: The best recipe of the issue "Seek the blooms" (``recipe`` "seek"), one folder of grid cells beside
#: the paper's reproduction in ``POLICY_DIR`` (``reproduce --recipe seek``).
SEEK_DIR = POLICY_DIR / "seek"
#: Window policies trained on other lakes (``examples/lakes/``): the transfer study's trained-there policies.
LAKE_DIR = POLICY_DIR / "lakes"
INDEX = "index.json"
#: What a grid cell is made of: a policy is picked by these, never by its file name.
CELL_KEYS = ("benchmark", "scenario", "agents", "reward", "recipe", "seed")
PAPER_RECIPE = "paper"
#: The map of a policy trained on many lakes (``benchmark.map=random``) in the index: it flies on any.
ANY_MAP = "any"
#: Settings of where and how a run ran, not of what it learned: never listed as ``changes``.
RUN_KEYS = ("device", "threads", "resume", "save_buffer", "buffer_every", "logger", "experiment.stop_after")


def describe(cfg: dict) -> dict[str, Any]:
    """The cell of a (migrated, see ``checkpoint.migrate``) training config: benchmark, scenario, agents,
    reward, recipe, seed (plus map and budget)."""
    bench = cfg["benchmark"]
    if bench["map"] == config.RANDOM_MAP:  # trained on many lakes and fleets: flown on any
        smallest, largest = cfg["lakes"]["agents"]
        return {"benchmark": bench["name"], "scenario": bench["scenario"], "agents": f"{smallest}-{largest}",
                "reward": cfg["reward"]["kind"], "recipe": recipe(cfg), "seed": int(cfg["seed"]), "map": ANY_MAP,
                "max_steps": None}
    return {"benchmark": bench["name"], "scenario": bench["scenario"], "agents": int(cfg["agents"]),
            "reward": cfg["reward"]["kind"], "recipe": recipe(cfg), "seed": int(cfg["seed"]), "map": bench["map"],
            "max_steps": mission_steps(bench)}


def recipe(cfg: dict) -> str:
    """How a policy was trained, beside its reward: ``"seek"`` under ``consensus.prefer_new`` (the recipe
    of the issue "Seek the blooms"), else ``"paper"`` (the paper's consensus). It names the consensus
    only: a policy's other settings (on 150x121 the seek recipe's local-GP spacing) are its ``changes``."""
    return "seek" if trained_prefer_new(cfg) else PAPER_RECIPE


def _flat(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def preset_overrides(cfg: dict) -> list[str]:
    """The ``train.py`` command line of a config's cell and experiment preset, without its other changes."""
    cell = describe(cfg)
    preset = cfg["experiment"]["name"]
    overrides = [f"benchmark={cell['benchmark']}", f"benchmark.scenario={cell['scenario']}", f"agents={cfg['agents']}",
                 f"reward={cell['reward']}", f"seed={cell['seed']}"]
    if (ROOT / "conf" / "experiment" / f"{preset}.yaml").is_file():  # else compared with the default preset
        overrides.insert(0, f"experiment={preset}")
    return overrides


def changes(configs: list[dict]) -> list[dict[str, Any]]:
    """For each (migrated) training config, the settings where it differs from what ``preset_overrides``
    composes with today's conf/: ``{"algo.n_steps": 5}`` for an ablation, ``{}`` for a grid policy.
    Run settings (``RUN_KEYS``) are left out; a key today's conf/ lacks is listed with its value, and one
    the config lacks (added since, and ``checkpoint.migrate``'s business) is not a change."""
    config.register()
    out = []
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        for cfg in configs:
            preset = _flat(OmegaConf.to_container(compose("config", overrides=preset_overrides(cfg)), resolve=True))
            trained = _flat(cfg)
            out.append({key: value for key, value in sorted(trained.items()) if value != preset.get(key)
                        and not any(key == k or key.startswith(k + ".") for k in RUN_KEYS)})
    return out


def _entry(file: Path, state: dict, changed: dict[str, Any]) -> dict[str, Any]:
    """A policy's index entry: its file, its ``meta`` record and its ``changes``."""
    return {"file": file.name, **state["meta"], "recipe": recipe(state["config"]), "changes": changed}


def _write_index(folder: Path, index: dict[str, dict]) -> None:
    (folder / INDEX).write_text(json.dumps(dict(sorted(index.items())), indent=2) + "\n")


def reindex(folder: Path = POLICY_DIR) -> dict[str, dict]:
    """Rebuild ``folder/index.json`` from the policy files in it (a policy's name is its file's stem)."""
    folder = Path(folder)
    files = sorted(folder.glob("*.pt"))
    states = [checkpoint.load(f) for f in files]
    missing = [f.name for f, s in zip(files, states, strict=True) if "meta" not in s]
    if missing:
        raise checkpoint.CheckpointError(f"{', '.join(missing)} in {folder}: training checkpoints, not shipped "
                                         "policies (python -m lgpmarl.studies.policies ship <run> makes one)")
    changed = changes([s["config"] for s in states])
    index = {f.stem: _entry(f, s, c) for f, s, c in zip(files, states, changed, strict=True)}
    _write_index(folder, index)
    return index


def default_name(cell: dict) -> str:
    """``wqp_paper_n3_mu_s0``; a policy of another map than the paper's names it (``wqp_paper_n3_mu_150x121_s0``),
    and one of another recipe than the paper's too (``algae_paper_n3_mu_seek_s0``), so neither overwrites a
    grid policy of its cell; a policy trained on many lakes is ``generalist_<benchmark>``."""
    if cell.get("map") == ANY_MAP:  # a generalist: generalist_algae, generalist_algae_s1
        return f"generalist_{cell['benchmark']}" + ("" if cell["seed"] == 0 else f"_s{cell['seed']}")
    where = "" if cell.get("map", config.BenchmarkConfig.map) == config.BenchmarkConfig.map else f"_{Path(cell['map']).stem}"
    how = "" if cell.get("recipe", PAPER_RECIPE) == PAPER_RECIPE else f"_{cell['recipe']}"
    return f"{cell['benchmark']}_{cell['scenario']}_n{cell['agents']}_{cell['reward']}{where}{how}_s{cell['seed']}"


def read_index(folder: Path = POLICY_DIR) -> dict[str, dict]:
    """name -> entry of ``folder/index.json`` (empty when there is none)."""
    path = Path(folder) / INDEX
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise checkpoint.CheckpointError(f"{path} is not valid JSON: {err}") from None


def ship(run: str | Path, name: str | None = None, folder: Path = POLICY_DIR, which: str = "best.pt",
         commit: str | None = None) -> Path:
    """Write the ``which`` checkpoint of training run ``run`` as ``folder/<name>.pt`` and index it.

    The commit and training time are the run's own when it recorded them, else ``commit`` and
    the span between the run's config and its last checkpoint.
    """
    run = Path(run)
    path = checkpoint.resolve(run, which)
    state = checkpoint.load(path)
    last = checkpoint.load(checkpoint.resolve(run, "last.pt")) if which != "last.pt" else state
    cell = describe(state["config"])
    name = name or default_name(cell)
    recorded = last.get("meta", {})
    wall = recorded.get("train_seconds")
    if wall is None:
        started = run / ".hydra" / "config.yaml"
        ended = checkpoint.resolve(run, "last.pt")
        wall = ended.stat().st_mtime - started.stat().st_mtime if started.is_file() else None
    counters = state["counters"]
    meta = {
        **cell,
        "missions_trained": int(counters["episodes"]),
        "missions_total": int(state["config"]["experiment"]["episodes"]),
        "experiment": state["config"]["experiment"]["name"],
        "checkpoint": which,
        "eval_nsor": float(counters["final_nsor"]),
        "best_eval_nsor": float(counters["best_nsor"]),
        "commit": recorded.get("commit") or commit or code_commit(),
        "train_seconds": None if wall is None else round(float(wall)),
        "source": str(run),
    }
    if "versions" in recorded:  # the packages it was trained with (runs from before 2026-12-17 did not record them)
        meta["versions"] = recorded["versions"]
    folder = Path(folder)
    shipped = {"config": state["config"], "net": state["net"], "meta": meta}
    out = checkpoint.save(folder / f"{name}.pt", shipped)
    if (run / "eval.csv").is_file():  # the in-training evaluations, the policy's learning curve
        shutil.copyfile(run / "eval.csv", folder / f"{name}.eval.csv")
    index = read_index(folder)
    index[name] = _entry(out, shipped, changes([state["config"]])[0])
    _write_index(folder, index)
    return out


def find(folder: Path = POLICY_DIR, **cell) -> dict[str, Path]:
    """name -> file of the indexed policies whose metadata match every given key of ``CELL_KEYS``.

    An entry written before entries said their recipe has it read from its file's config."""
    unknown = set(cell) - set(CELL_KEYS) - {"map", "max_steps"}
    if unknown:
        raise ValueError(f"unknown policy keys {sorted(unknown)}; expected some of {CELL_KEYS}")
    folder = Path(folder)

    def value(entry: dict, key: str):
        if key == "recipe" and key not in entry:
            return recipe(checkpoint.load(folder / entry["file"])["config"])
        return entry.get(key)

    return {name: folder / entry["file"] for name, entry in read_index(folder).items()
            if all(value(entry, k) == v for k, v in cell.items())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("ship", help="copy a run's policy into policies/ and index it")
    s.add_argument("run", type=Path)
    s.add_argument("--name", default=None)
    s.add_argument("--which", default="best.pt",
                   help="the run's checkpoint to ship: best.pt, last.pt or, with experiment.keep_evaluated, eval_<missions>.pt")
    s.add_argument("--commit", default=None, help="the commit it was trained at, if the run did not record it")
    s.add_argument("--folder", type=Path, default=POLICY_DIR)
    ls = sub.add_parser("list", help="the indexed policies")
    ls.add_argument("--folder", type=Path, default=POLICY_DIR)
    ix = sub.add_parser("index", help="rebuild the folder's index.json from its policy files")
    ix.add_argument("--folder", type=Path, default=POLICY_DIR)
    a = p.parse_args()
    try:
        if a.command == "ship":
            out = ship(a.run, a.name, a.folder, a.which, a.commit)
            print(f"shipped {out} ({out.stat().st_size / 1e6:.1f} MB)")
        else:
            index = reindex(a.folder) if a.command == "index" else read_index(a.folder)
            for name, e in index.items():
                changed = " ".join(f"{k}={v}" for k, v in e.get("changes", {}).items())
                print(f"{name}: {e['missions_trained']} missions, eval nSoR {e['eval_nsor']:.3f}, "
                      f"commit {e['commit']}{'  ' + changed if changed else ''}")
    except checkpoint.CheckpointError as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
