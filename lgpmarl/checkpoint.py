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
        state = torch.load(path, map_location=map_location, weights_only=False)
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
    fused the paper's way.
    """
    from dataclasses import asdict

    from lgpmarl.config import PAPER_OBSERVATION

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
    return cfg


def check_compatible(saved_cfg: dict, cfg: dict, keys: tuple[str, ...] = MUST_MATCH) -> None:
    """Raise if the run's config differs from the checkpoint's on a key that shapes the state."""
    for key in keys:
        if saved_cfg.get(key) != cfg.get(key):
            raise CheckpointError(
                f"checkpoint was trained with {key}={saved_cfg.get(key)!r}, this run has {key}={cfg.get(key)!r}"
            )


def to_device(state: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """Move the network and optimiser tensors of a loaded checkpoint to ``device`` (RNG states stay)."""
    def move(x):
        if isinstance(x, torch.Tensor):
            return x.to(device)
        if isinstance(x, dict):
            return {k: move(v) for k, v in x.items()}
        if isinstance(x, list):
            return [move(v) for v in x]
        return x
    return {k: (move(v) if k in ("loss", "net", "optim", "exploration") else v) for k, v in state.items()}
