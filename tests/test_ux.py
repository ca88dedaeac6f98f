"""What a training run shows on the terminal: the progress bar's fields, a line per evaluation, torchrl's log."""

from __future__ import annotations

import io
import logging

import pytest

from lgpmarl.logger import library_logs_to_file
from lgpmarl.progress import Progress


def test_the_bar_shows_train_and_eval_nsor_apart_with_three_decimals(capsys):
    progress = Progress(8, enabled=True)
    progress.update(4, {"train/nsor": 0.9998, "eval/nsor": 0.71234, "train/loss": 0.0123, "train/epsilon": 0.5})
    assert progress.bar.postfix == "train_nsor=1.000, eval_nsor=0.712, loss=0.0123, eps=0.50"
    progress.update(4, {"train/nsor": 0.6543})  # no evaluation in this batch: the last one stays shown
    assert progress.bar.postfix.startswith("train_nsor=0.654, eval_nsor=0.712,")
    progress.close()


def test_without_the_bar_each_evaluation_prints_one_line(capsys):
    progress = Progress(8, enabled=False)
    progress.update(4, {"train/nsor": 0.9})
    progress.evaluation(4, 0.99981, 0.99981)
    progress.evaluation(8, 0.8125, 0.8125)
    progress.close()
    out = capsys.readouterr()
    assert out.out.splitlines() == ["4/8 missions: eval nSoR 1.000 (best 1.000)",
                                    "8/8 missions: eval nSoR 0.812 (best 0.812)"]
    assert out.err == ""


@pytest.fixture
def torchrl_logger():
    """torchrl's logger with its console handler writing to a buffer (not a terminal); restored afterwards."""
    import torchrl  # noqa: F401  (installs the handler)

    lib = logging.getLogger("torchrl")
    handlers = list(lib.handlers)
    (console,) = [h for h in handlers if type(h) is logging.StreamHandler]
    state = console.stream, console.level, console.formatter, lib.propagate
    console.setStream(buffer := io.StringIO())
    yield lib, buffer
    for h in list(lib.handlers):
        if h not in handlers:
            lib.removeHandler(h)
            h.close()
    console.setStream(state[0])
    console.setLevel(state[1])
    console.setFormatter(state[2])
    lib.propagate = state[3]


def test_torchrl_info_goes_to_the_run_log_and_warnings_to_the_terminal_without_colour(tmp_path, torchrl_logger):
    lib, terminal = torchrl_logger
    assert library_logs_to_file(tmp_path) == (tmp_path / "train.log").resolve()
    library_logs_to_file(tmp_path)  # a second call replaces the first's handler
    lib.info("Initialized LazyTensorStorage")
    lib.warning("a warning")
    for h in lib.handlers:
        h.flush()
    log = (tmp_path / "train.log").read_text().splitlines()
    assert len(log) == 2 and "[torchrl][INFO] - Initialized LazyTensorStorage" in log[0] and "a warning" in log[1]
    assert "\033[" not in terminal.getvalue() and terminal.getvalue().count("\n") == 1
    assert "a warning" in terminal.getvalue() and "Initialized" not in terminal.getvalue()
