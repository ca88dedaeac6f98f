"""Run logging: wandb (offline by default) or CSV, with figures, behind one small interface."""

from __future__ import annotations

import csv
import logging
import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

#: Libraries that print INFO lines of their own to the terminal (torchrl: coloured, on stdout, not propagated).
LIBRARY_LOGGERS = ("torchrl",)

#: The log file's line format (Hydra's), without colour codes.
PLAIN = logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")


def library_logs_to_file(run_dir: str | Path) -> Path:
    """Send the libraries' INFO lines to ``<run_dir>/train.log`` and only their warnings to the terminal.

    torchrl installs its own console handler with an ANSI colour formatter; it is kept for warnings, with
    colour only where its stream is a terminal. The file is Hydra's job log where Hydra writes it, so a
    run dir holds one log; a resumed run appends to its own. Calling again replaces what a call installed.
    """
    path = (Path(run_dir) / "train.log").resolve()
    shared = next((h for h in logging.getLogger().handlers
                   if isinstance(h, logging.FileHandler) and Path(h.baseFilename).resolve() == path), None)
    for name in LIBRARY_LOGGERS:
        lib = logging.getLogger(name)
        for h in list(lib.handlers):
            if getattr(h, "_lgpmarl_file", False):
                lib.removeHandler(h)
                if h not in logging.getLogger().handlers:  # ours, not Hydra's
                    h.close()
            elif type(h) is logging.StreamHandler:  # the library's console handler
                h.setLevel(max(h.level, logging.WARNING))
                isatty = getattr(h.stream, "isatty", None)
                if not (isatty and isatty()):
                    h.setFormatter(PLAIN)
        if shared is not None:
            handler = shared
        else:
            handler = logging.FileHandler(path, delay=True)  # no file until a line is written
            handler.setFormatter(PLAIN)
        handler._lgpmarl_file = True
        lib.addHandler(handler)
        lib.propagate = False
    return path


class RunLogger:
    """Scalars under train/, eval/, time/ and figures, to wandb or to ``<run_dir>/csv``.

    Figures are always also saved as PNG under ``<run_dir>/figures``.
    """

    def __init__(self, run_dir: str | Path, backend: str = "wandb", mode: str = "offline",
                 project: str = "lgpmarl", group: str | None = None, name: str | None = None,
                 config: dict[str, Any] | None = None, resume_id: str | None = None):
        self.run_dir = Path(run_dir)
        self.backend = backend
        self.figures = self.run_dir / "figures"
        self.figures.mkdir(parents=True, exist_ok=True)
        self.run = None
        self.run_id = resume_id
        if backend == "wandb":
            import wandb

            os.environ.setdefault("WANDB_SILENT", "true")
            self.run = wandb.init(project=project, group=group, name=name, dir=str(self.run_dir), mode=mode,
                                  config=config, id=resume_id, resume="allow" if resume_id else None,
                                  settings=wandb.Settings(console="off", x_disable_stats=True))
            self.run_id = self.run.id
        else:
            (self.run_dir / "csv").mkdir(parents=True, exist_ok=True)
            self.csv_path = self.run_dir / "csv" / "scalars.csv"
            new = not self.csv_path.exists()
            self._fh = open(self.csv_path, "a", newline="")
            self._csv = csv.writer(self._fh)
            if new:
                self._csv.writerow(["step", "key", "value"])

    def log(self, scalars: dict[str, float], step: int) -> None:
        if self.run is not None:
            self.run.log(dict(scalars), step=step)
        else:
            for k, v in scalars.items():
                self._csv.writerow([step, k, float(v)])
            self._fh.flush()

    def log_figure(self, key: str, fig: plt.Figure, step: int, name: str | None = None) -> Path:
        """Save ``fig`` as ``figures/<key>_<name or step>.png`` (and log it to wandb at ``step``)."""
        path = self.figures / f"{key.replace('/', '_')}_{name or f'{step:09d}'}.png"
        fig.savefig(path, dpi=80, bbox_inches="tight")
        if self.run is not None:
            import wandb

            self.run.log({key: wandb.Image(str(path))}, step=step)
        plt.close(fig)
        return path

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()
        else:
            self._fh.close()
