"""Checkpoints build tensors and plain containers only: a crafted file is refused at every entry point,
in one line and without running anything; the shipped policies and older buffer checkpoints still load."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import pytest
import torch
from runs import train
from test_cli import assert_one_line, leftovers, run
from torchrl._torchrl import MinSegmentTreeFp32, SumSegmentTreeFp32

from lgpmarl import checkpoint
from lgpmarl.replay import TREES, as_rows

REFUSED = "refused, nothing was run"


class Touch:
    """Unpickling it creates ``path``: the stand-in for whatever code a crafted checkpoint would run."""

    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return Path.touch, (self.path,)


def crafted(folder: Path, write=torch.save) -> tuple[Path, Path]:
    """A checkpoint with the lgpmarl format key whose unpickling would create a file; (checkpoint, that file)."""
    marker = folder / "pwned"
    path = folder / "crafted.pt"
    state = {"format": checkpoint.FORMAT, "config": {"agents": 3}, "net": Touch(marker)}
    with open(path, "wb") as fh:
        write(state, fh)
    return path, marker


def unsafe_globals(path: Path) -> list[str]:
    """The globals a file asks for beyond torch's own (libraries' allowlists left out)."""
    with checkpoint.only_these_globals([]):
        return torch.serialization.get_unsafe_globals_in_checkpoint(path)


def test_the_crafted_checkpoint_runs_its_payload_when_unpickled_unsafely(tmp_path):
    """What the refusals below prevent: the old ``weights_only=False`` load ran the payload."""
    path, marker = crafted(tmp_path)
    torch.load(path, weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("write", [torch.save, pickle.dump], ids=["torch.save", "pickle"])
def test_load_refuses_a_crafted_checkpoint_and_runs_nothing(tmp_path, write):
    path, marker = crafted(tmp_path, write)
    before = torch.serialization.get_safe_globals()
    with pytest.raises(checkpoint.CheckpointError, match=str(path)) as err:
        checkpoint.load(path)
    assert not marker.exists()
    assert "\n" not in str(err.value) and "weights_only=False" not in str(err.value)
    if write is torch.save:
        assert REFUSED in str(err.value) and "pathlib" in str(err.value)  # what it asked to build
    assert set(map(str, torch.serialization.get_safe_globals())) == set(map(str, before))  # tensordict's kept


class Borrowed:
    """Calls tensordict's ``_make_td`` (allowlisted by tensordict itself) on another class than its TensorDict."""

    def __reduce__(self):
        from tensordict._reductions import _make_td
        return _make_td, (torch.Size, {"__class__": dict})


def test_the_names_of_old_buffer_checkpoints_build_nothing_else(tmp_path):
    """tensordict's names load as stand-ins that take a TensorDict's tensors, nothing else."""
    path = tmp_path / "borrowed.pt"
    torch.save({"format": checkpoint.FORMAT, "net": Borrowed()}, path)
    with pytest.raises(checkpoint.CheckpointError, match=REFUSED):
        checkpoint.load(path)


def test_train_refuses_to_resume_a_crafted_checkpoint(tmp_path):
    path, marker = crafted(tmp_path)
    proc = run("train.py", f"resume={path}", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert_one_line(proc, f"checkpoint {path} holds Python objects", REFUSED)
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_evaluate_refuses_a_crafted_checkpoint(tmp_path):
    path, marker = crafted(tmp_path)
    proc = run("evaluate.py", f"checkpoint={path}", "planners=[dqn]", "episodes=2", f"out={tmp_path / 'res'}",
               cwd=tmp_path)
    assert_one_line(proc, f"checkpoint {path} holds Python objects", REFUSED)
    assert not marker.exists() and leftovers(tmp_path) == ["crafted.pt"]


def test_plan_refuses_a_crafted_policy(tmp_path):
    path, marker = crafted(tmp_path)
    (tmp_path / "log.csv").write_text("step,vehicle,row,col,value\n0,0,20,10,0.1\n")
    proc = run("plan.py", f"policy={path}", f"samples={tmp_path / 'log.csv'}", f"out={tmp_path / 'plan'}",
               cwd=tmp_path)
    assert_one_line(proc, f"checkpoint {path} holds Python objects", REFUSED)
    assert not marker.exists() and not (tmp_path / "plan").exists()


def test_every_shipped_policy_loads_with_torchs_own_types_only():
    files = sorted(checkpoint.POLICY_DIR.rglob("*.pt"))
    assert len(files) >= 30 and any("ablations" in f.parts for f in files) and any("lakes" in f.parts for f in files)
    for f in files:
        assert unsafe_globals(f) == [], f
        state = checkpoint.load(f)
        assert isinstance(state["config"], dict) and "observation" in state["config"], f
        assert state["net"] and all(isinstance(v, torch.Tensor) for v in state["net"].values()), f


def as_legacy(state: dict) -> dict:
    """A buffer checkpoint's state as they were written before they were plain: TensorDict rows, torchrl's trees."""
    replay = {}
    for name, store in state["replay"].items():
        sampler = dict(store["sampler"])
        for key, kind in zip(TREES, (SumSegmentTreeFp32, MinSegmentTreeFp32), strict=True):
            if key in sampler:
                leaves = sampler[key]
                sampler[key] = kind(leaves.numel())
                sampler[key].update(torch.arange(leaves.numel()), leaves)
        rows = store["rows"]
        replay[name] = {**store, "rows": None if rows is None else as_rows(rows).clone(), "sampler": sampler}
    return {**state, "replay": replay}


@pytest.fixture(scope="module")
def resumed(tmp_path_factory) -> dict:
    """A smoke run stopped after 4 of 12 missions with its buffer, resumed from its checkpoint as written
    (``fresh``) and from the same state in the old layout (``legacy``)."""
    tmp = tmp_path_factory.mktemp("buffer")
    stopped = tmp / "stopped"
    train("experiment=smoke", "logger=csv", "save_buffer=true", "experiment.episodes=12", "experiment.stop_after=4",
          f"hydra.run.dir={stopped}", cwd=tmp)
    out = {}
    for name in ("fresh", "legacy"):
        shutil.copytree(stopped, tmp / name)
        last = tmp / name / "checkpoints" / "last.pt"
        if name == "legacy":
            checkpoint.save(last, as_legacy(checkpoint.load(last)))
        out[f"{name}_globals"] = unsafe_globals(last)
        out[f"{name}_stdout"] = train(f"resume={tmp / name}", f"hydra.run.dir={tmp / (name + '_session')}", cwd=tmp).stdout
        out[name] = tmp / name
    return out


def test_a_fresh_buffer_checkpoint_holds_only_plain_types_and_resumes(resumed):
    assert resumed["fresh_globals"] == []
    assert "at 4 missions with its replay buffer" in resumed["fresh_stdout"]
    state = checkpoint.load(resumed["fresh"])
    assert state["counters"]["episodes"] == 12 and unsafe_globals(checkpoint.resolve(resumed["fresh"])) == []
    assert isinstance(state["replay"]["buffer"]["rows"], dict)
    assert state["replay"]["buffer"]["sampler"]["_sum_tree"].dtype == torch.float32


def test_an_old_buffer_checkpoint_resumes_as_the_fresh_one(resumed):
    """TensorDict rows and torchrl's segment trees (pickled objects) load as today's tensors: the same run."""
    assert {"tensordict._reductions._make_td", "torchrl._torchrl.SumSegmentTreeFp32"} <= set(resumed["legacy_globals"])
    assert "at 4 missions with its replay buffer" in resumed["legacy_stdout"]
    a, b = checkpoint.load(resumed["fresh"]), checkpoint.load(resumed["legacy"])
    assert a["counters"] == b["counters"]
    for key, value in a["net"].items():
        assert torch.equal(value, b["net"][key]), key


def test_a_run_directory_flies_its_best_checkpoint(tmp_path):
    """evaluate.py and plan.py read a run dir's best.pt (the run's last line names it); resume reads last.pt."""
    from lgpmarl.checkpoint import policy_file, resolve

    ckpts = tmp_path / "checkpoints"
    ckpts.mkdir()
    (ckpts / "last.pt").write_bytes(b"x")
    assert policy_file(tmp_path) == ckpts / "last.pt"  # stopped before its first evaluation
    (ckpts / "best.pt").write_bytes(b"x")
    assert policy_file(tmp_path) == ckpts / "best.pt" and resolve(tmp_path) == ckpts / "last.pt"
    assert policy_file(ckpts / "last.pt") == ckpts / "last.pt"
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        policy_file(tmp_path / "nothing")
