"""Atomic checkpoints with clear errors for corrupt, mismatched or unsafe files.

A checkpoint holds tensors and plain containers only (dicts, lists, tuples, numbers, strings,
None) and loads with ``torch.load(weights_only=True)``: policies are files people exchange, and a
file that asks to build any other Python object is refused before anything in it runs.
"""

from __future__ import annotations

import os
import pickle
import re
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import torch

FORMAT = "lgpmarl-checkpoint-v1"
#: Config keys that must match for a checkpoint to be resumed.
MUST_MATCH = ("observation", "model")
#: Observation settings that older checkpoints filed under ``model``.
OBSERVATION_KEYS = ("view", "trail", "coverage")
#: The shipped policies (``lgpmarl.studies.policies`` ships them; plan.py finds them by name here).
POLICY_DIR = Path(__file__).resolve().parents[1] / "policies"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable or does not fit the run."""


def save(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (temp file, fsync, rename): a kill never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save({"format": FORMAT, **state}, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def resolve(path: str | Path, name: str = "last.pt") -> Path:
    """A checkpoint file from a file path or a run directory (``<run>/checkpoints/<name>``)."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoints" / name if (path / "checkpoints").is_dir() else path / name
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    return path


#: What a run directory stands for when its policy is flown (evaluate.py, plan.py): the checkpoint of
#: its best in-training evaluation, the one its last line names; a resume reads ``last.pt``.
POLICY_FILE = "best.pt"


def policy_file(path: str | Path) -> Path:
    """The checkpoint a policy path names: a file as it is, a run directory's ``best.pt`` (its ``last.pt``
    when it has none, as a run stopped before its first evaluation)."""
    path = Path(path)
    if path.is_dir():
        for name in (POLICY_FILE, "last.pt"):
            with suppress(CheckpointError):
                return resolve(path, name)
    return resolve(path)


#: What the stand-ins of ``LEGACY_GLOBALS`` say of anything but what an old checkpoint held.
NOT_OURS = "not what an lgpmarl checkpoint holds"


class _LegacyTensorDict:
    """What an old buffer checkpoint names ``tensordict._td.TensorDict`` loads as: a marker, never built."""


def _legacy_make_td(cls: type, state: dict) -> dict:
    """``tensordict._reductions._make_td`` of an old buffer checkpoint: the rows as today's plain nested dict.

    The real one sets every attribute the file names on the object it builds; this one only reads
    the tensors (a nested TensorDict arrives already as its dict).
    """
    if cls is not _LegacyTensorDict or not isinstance(state, dict) or not isinstance(state.get("_tensordict"), dict):
        raise pickle.UnpicklingError(f"a tensordict other than a TensorDict of tensors: {NOT_OURS}")
    return dict(state["_tensordict"])


class _LegacyTree:
    """What an old buffer checkpoint names torchrl's CPU segment tree loads as: its leaves (``leaves``)."""

    leaves: torch.Tensor | None = None

    def __setstate__(self, state: tuple) -> None:
        # the tree pickles as (its leaves as a float32 numpy array,)
        if not (isinstance(state, tuple) and len(state) == 1 and isinstance(state[0], np.ndarray)
                and state[0].dtype == np.float32 and state[0].ndim == 1):
            raise pickle.UnpicklingError(f"a segment tree whose state is not its leaves: {NOT_OURS}")
        self.leaves = torch.from_numpy(state[0].copy())


_RECONSTRUCT = np.empty(0).__reduce__()[0]  # numpy's array constructor, wherever this numpy keeps it
#: The globals of checkpoints saved with the replay buffer before it was saved as plain tensors: its
#: rows (TensorDicts) and its sampler's segment trees (numpy arrays of their leaves). The names of
#: tensordict and torchrl load as the stand-ins above, so no code of theirs runs; numpy's are its
#: array constructors, which build data only (torch's documented way to load numpy arrays).
LEGACY_GLOBALS = [
    (_legacy_make_td, "tensordict._reductions._make_td"),
    (_LegacyTensorDict, "tensordict._td.TensorDict"),
    (_LegacyTree, "torchrl._torchrl.SumSegmentTreeFp32"),
    (_LegacyTree, "torchrl._torchrl.MinSegmentTreeFp32"),
    (_RECONSTRUCT, "numpy._core.multiarray._reconstruct"),
    (_RECONSTRUCT, "numpy.core.multiarray._reconstruct"),  # its name under numpy < 2
    np.ndarray,
    np.dtype,
    type(np.dtype(np.float32)),  # numpy 2 builds a dtype as its own class: the trees' leaves are float32
]


@contextmanager
def only_these_globals(allowed: list) -> Iterator[None]:
    """While it lasts, torch's weights-only load builds its own types and ``allowed``, nothing else.

    Libraries allowlist their own types when imported (tensordict does: its TensorDict, and a
    ``_make_td`` that sets whatever the file says on any allowlisted class); ``safe_globals`` would
    only add to theirs.
    """
    theirs = torch.serialization.get_safe_globals()
    torch.serialization.clear_safe_globals()
    torch.serialization.add_safe_globals(allowed)
    try:
        yield
    finally:
        torch.serialization.clear_safe_globals()
        torch.serialization.add_safe_globals(theirs)


#: What torch's weights-only unpickler says when a file asks for more than tensors and plain containers.
UNSAFE = re.compile(r"GLOBAL (\S+) (?:was not an allowed global|whose module)|unrecognized function|Can only "
                    r"(?:create new object|build)|" + NOT_OURS)


def load(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint; a truncated, corrupt, foreign or unsafe file raises ``CheckpointError``.

    Only tensors and plain containers are built (``torch.load(weights_only=True)``): a file that
    asks for other Python objects is refused and nothing in it runs. An older checkpoint's config is
    migrated (``migrate``), so it resumes and evaluates on the observations it saw; its buffer's rows
    and segment trees come back as today's plain tensors (``LEGACY_GLOBALS``).
    """
    path = resolve(path)
    try:
        # Memory-mapped: a buffer checkpoint's rows are paged in as the buffer copies them, so a
        # resume does not hold the file's ~1 GB beside the buffer it fills.
        with only_these_globals(LEGACY_GLOBALS):
            state = torch.load(path, map_location=map_location, weights_only=True, mmap=True)
    except pickle.UnpicklingError as err:
        if UNSAFE.search(str(err)):
            raise CheckpointError(f"checkpoint {path} holds Python objects other than tensors and plain "
                                  f"containers ({_unsafe_globals(path, err)}): refused, nothing was run") from None
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable: {_reason(err)}") from None
    except Exception as err:  # whatever a damaged (or crafted) file makes torch's own unpickler raise
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable: {_reason(err)}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an lgpmarl checkpoint (format {FORMAT!r} expected)")
    state = _today(state, path)
    if isinstance(state.get("config"), dict):
        state["config"] = migrate(state["config"])
    return state


def _unsafe_globals(path: Path, err: Exception) -> str:
    """The names a refused file asks for (read from its pickle's opcodes, nothing run), else the unpickler's word."""
    try:
        with only_these_globals(LEGACY_GLOBALS):
            names = torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception:  # a file too damaged to list: the unpickler's own message names the first
        names = []
    return ", ".join(sorted(names)) if names else _reason(err)


def _reason(err: Exception) -> str:
    """The first line of what torch says went wrong, without its advice to load with ``weights_only=False``
    (exactly what not to do with such a file)."""
    text = str(err).split("WeightsUnpickler error:", 1)[-1]
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith("Check the doc")]
    return lines[0] if lines else type(err).__name__


def _today(x: Any, path: Path) -> Any:
    """``x`` with an old buffer checkpoint's segment trees as the tensors of their leaves (today's layout).

    Containers are changed in place, so a state dict keeps its type and metadata; a stand-in of
    ``LEGACY_GLOBALS`` that the file built but never filled is refused.
    """
    if isinstance(x, _LegacyTree) and x.leaves is not None:
        return x.leaves
    if isinstance(x, (_LegacyTree, _LegacyTensorDict)):
        raise CheckpointError(f"checkpoint {path} holds Python objects other than tensors and plain containers "
                              f"(a tensordict or segment tree without its data: {NOT_OURS}): refused, nothing was run")
    if isinstance(x, dict):
        for key, value in x.items():
            x[key] = _today(value, path)
    elif isinstance(x, list):
        x[:] = [_today(v, path) for v in x]
    elif isinstance(x, tuple) and type(x) is tuple:
        x = tuple(_today(v, path) for v in x)
    return x


def migrate(cfg: dict) -> dict:
    """A checkpoint config in today's layout.

    The observation settings were first absent (the paper's observation), then filed under
    ``model``; they now have a group of their own, ``observation``. Checkpoints from before
    ``benchmark.scenario`` existed were trained on today's ``open`` generators; those from before
    ``observation.budget`` existed do not see the budget; those from before ``gp.backend`` existed
    fitted with the closed-form solver, then the only one; those from before ``gp.fusion`` existed
    fused the paper's way; those from before distances were metres are converted (``in_metres``);
    those from before the window view get its settings' defaults; those from before ``benchmark.scale`` scale 1.
    """
    from dataclasses import asdict

    from lgpmarl.config import PAPER_OBSERVATION, ObservationConfig

    cfg = dict(cfg)
    if "observation" not in cfg and isinstance(cfg.get("model"), dict):
        model = dict(cfg["model"])
        old = {k: model.pop(k) for k in OBSERVATION_KEYS if k in model}
        cfg["observation"], cfg["model"] = {**asdict(PAPER_OBSERVATION), **old}, model
    if isinstance(cfg.get("observation"), dict) and "budget" not in cfg["observation"]:
        cfg["observation"] = {**cfg["observation"], "budget": False}
    if isinstance(cfg.get("benchmark"), dict) and "scenario" not in cfg["benchmark"]:
        cfg["benchmark"] = {**cfg["benchmark"], "scenario": "open"}
    if isinstance(cfg.get("gp"), dict) and "backend" not in cfg["gp"]:
        cfg["gp"] = {**cfg["gp"], "backend": "closed_form"}
    if isinstance(cfg.get("gp"), dict) and "fusion" not in cfg["gp"]:
        cfg["gp"] = {**cfg["gp"], "fusion": "paper"}
    if isinstance(cfg.get("gp"), dict) and "optimizer" not in cfg["gp"]:
        cfg["gp"] = {**cfg["gp"], "optimizer": "adam"}  # the only fit before "scoring" became the default
    if isinstance(cfg.get("benchmark"), dict) and "move_m" not in cfg["benchmark"]:
        cfg = in_metres(cfg)
    if isinstance(cfg.get("benchmark"), dict) and "scale" not in cfg["benchmark"]:
        cfg["benchmark"] = {**cfg["benchmark"], "scale": 1.0}  # the method's distances as given, then the only way
    if isinstance(cfg.get("benchmark"), dict) and "field_cell_m" not in cfg["benchmark"]:
        cfg["benchmark"] = {**cfg["benchmark"], "field_cell_m": 290.0}  # the paper's pixel, then the only one
    if isinstance(cfg.get("observation"), dict) and "window_m" not in cfg["observation"]:
        # from before the window view: its settings at their defaults (unused by the other views)
        window = {k: v for k, v in asdict(ObservationConfig()).items() if k in ("window_m", "pixel_m")}
        cfg["observation"] = {**cfg["observation"], **window}
    return cfg


#: The settings that were in cells (px) before the config was in metres, and their values in cells then.
PIXEL_SETTINGS = {"move_m": 2, "zone_m": 3, "spacing_m": 7, "offset_m": 3}


def in_metres(cfg: dict) -> dict:
    """A config from before distances were metres (all in cells of its map) in today's keys.

    Such a run moved 2 cells per step, deployed on 3x3 zones and fitted its GPs in cells; its cell
    size is its ``benchmark.cell_m``, its shipped map's, or the paper's 290 m (a px was a px).
    """
    from lgpmarl.defaults import REFERENCE_CELL_M
    from lgpmarl.lake import cell_size

    bench = dict(cfg["benchmark"])
    cell = cell_size(bench.get("map", "58x38"), bench.get("cell_m"))
    if cell is None:  # a map of its own without a cell size: its cells were the paper's pixels
        bench["cell_m"] = cell = REFERENCE_CELL_M
    # The budget that gives its steps exactly (so a 58x38 run reads as today's defaults, max_steps unset).
    steps = int(bench.pop("max_steps", 50))
    bench.update(move_m=PIXEL_SETTINGS["move_m"] * cell, zone_m=PIXEL_SETTINGS["zone_m"] * cell,
                 budget_km=steps * PIXEL_SETTINGS["move_m"] * cell / 1000, max_steps=None)
    out = {**cfg, "benchmark": bench}
    if isinstance(cfg.get("gp"), dict):
        gp = dict(cfg["gp"])
        for key in ("lengthscale", "lengthscale_min", "lengthscale_max"):
            if key in gp:
                gp[f"{key}_m"] = gp.pop(key) * cell
        gp.setdefault("spacing_m", PIXEL_SETTINGS["spacing_m"] * cell)
        gp.setdefault("offset_m", PIXEL_SETTINGS["offset_m"] * cell)
        out["gp"] = gp
    return out


def check_compatible(saved_cfg: dict, cfg: dict, keys: tuple[str, ...] = MUST_MATCH) -> None:
    """Raise if the run's config differs from the checkpoint's on a key that shapes the state."""
    for key in keys:
        if saved_cfg.get(key) != cfg.get(key):
            raise CheckpointError(
                f"checkpoint was trained with {key}={saved_cfg.get(key)!r}, this run has {key}={cfg.get(key)!r}"
            )


def to_device(state: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """Copy the network and optimiser tensors of a loaded checkpoint to ``device`` (RNG states stay).

    Copies even on the same device: a checkpoint loads memory-mapped, and the optimiser keeps the
    tensors it is given, which would keep the file mapped for the whole run.
    """
    def move(x):
        if isinstance(x, torch.Tensor):
            return x.to(device, copy=True)
        if isinstance(x, dict):
            return {k: move(v) for k, v in x.items()}
        if isinstance(x, list):
            return [move(v) for v in x]
        return x
    return {k: (move(v) if k in ("loss", "net", "optim", "exploration") else v) for k, v in state.items()}
