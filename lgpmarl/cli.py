"""What every entry point (train.py, evaluate.py, plan.py) does with bad input: one line, exit code 2.

A bad config value, map, checkpoint or log stops the command with ``error: <what and where>`` on
stderr and exit code 2, with no traceback and without leaving an empty output folder behind. Hydra's
own errors (an override of the wrong type, ``agents=abc``; an unknown group option) are reported
the same way; ``HYDRA_FULL_ERROR=1`` still gives Hydra's full report.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

EXIT_USER = 2
MAX_MESSAGE = 400


def user_errors() -> tuple[type[BaseException], ...]:
    """The exception types that mean bad input, not a bug."""
    from lgpmarl.checkpoint import CheckpointError
    from lgpmarl.config import ConfigError
    from lgpmarl.maps import MapError
    from lgpmarl.planning import LogError

    return ConfigError, MapError, CheckpointError, LogError


def one_line(text: str) -> str:
    """``text`` on one line (blank lines dropped, the rest joined by '; '), cut to ``MAX_MESSAGE``."""
    parts = [p.strip() for p in str(text).strip().splitlines() if p.strip()]
    line = "; ".join(parts)
    return line if len(line) <= MAX_MESSAGE else line[: MAX_MESSAGE - 3] + "..."


def fail(message: str) -> NoReturn:
    print(f"error: {one_line(message)}", file=sys.stderr)
    raise SystemExit(EXIT_USER)


def remove_if_only_hydra(folder: Path, stop: Path | None = None) -> None:
    """Remove ``folder`` when it holds only Hydra's own files (``.hydra/``, its logs), then its parents
    that this leaves empty, up to (not including) ``stop``. A folder with any result in it is kept."""
    folder = Path(folder).resolve()
    if not folder.is_dir() or not all(p.name == ".hydra" or p.suffix == ".log" for p in folder.iterdir()):
        return
    shutil.rmtree(folder, ignore_errors=True)
    stop = (Path(stop) if stop is not None else Path.cwd()).resolve()
    parent = folder.parent
    while parent != stop and stop in parent.parents and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def guarded(body: Callable[[], object], cleanup: Callable[[], None] | None = None):
    """Run ``body``; bad input ends the command as ``fail`` does, after ``cleanup``."""
    try:
        return body()
    except user_errors() as err:
        if cleanup is not None:
            cleanup()
        fail(str(err))


def _hydra_message(ex: BaseException) -> str:
    cause = ex.__cause__
    key = getattr(cause, "full_key", None) or getattr(ex, "full_key", None)
    head = one_line(str(cause if cause is not None else ex).split("\n    full_key")[0])
    if key:
        return f"config key '{key}': {head.splitlines()[0]}"
    first = one_line(str(ex).split("Config search path")[0])
    return first if cause is None else f"{first}: {head}"


def report_hydra_errors() -> None:
    """Report Hydra's composition errors (``agents=abc``, ``benchmark=nope``) as one line with exit code 2."""
    from hydra._internal import utils
    from hydra.errors import CompactHydraException
    from omegaconf.errors import OmegaConfBaseException

    if getattr(utils.run_and_report, "_lgpmarl", False):
        return
    original = utils.run_and_report

    def run_and_report(func):
        def compact():
            try:
                return func()
            except (CompactHydraException, OmegaConfBaseException) as ex:
                if os.environ.get("HYDRA_FULL_ERROR") == "1":
                    raise
                fail(_hydra_message(ex))
        return original(compact)

    run_and_report._lgpmarl = True  # type: ignore[attr-defined]
    utils.run_and_report = run_and_report
