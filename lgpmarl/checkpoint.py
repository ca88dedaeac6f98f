"""Atomic checkpoints with clear errors for corrupt or mismatched files."""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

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


def load(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint; a truncated, corrupt or foreign file raises ``CheckpointError``.

    An older checkpoint's config is migrated (``migrate``), so it resumes and evaluates on the
    observations it saw.
    """
    path = resolve(path)
    try:
        # Memory-mapped: a buffer checkpoint's rows are paged in as the buffer copies them, so a
        # resume does not hold the file's ~1 GB beside the buffer it fills.
        state = torch.load(path, map_location=map_location, weights_only=False, mmap=True)
    except (pickle.UnpicklingError, EOFError, RuntimeError, zipfile.BadZipFile, ValueError, OSError) as err:
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable: {err}") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an lgpmarl checkpoint (format {FORMAT!r} expected)")
    if isinstance(state.get("config"), dict):
        state["config"] = migrate(state["config"])
    return state


def migrate(cfg: dict) -> dict:
    """A checkpoint config in today's layout.

    The observation settings were first absent (the paper's observation), then filed under
    ``model``; they now have a group of their own, ``observation``. Checkpoints from before
    ``benchmark.scenario`` existed were trained on today's ``open`` generators; those from before
    ``observation.budget`` existed do not see the budget; those from before ``gp.backend`` existed
    fitted with the closed-form solver, then the only one; those from before ``gp.fusion`` existed
    fused the paper's way; those from before distances were metres are converted (``in_metres``);
    those from before the window view get its settings' defaults.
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
