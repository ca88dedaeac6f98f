"""Studies: experiments that run the library and write results, above it (nothing in the library imports them).

Each is a ``python -m lgpmarl.studies.<name>`` command with argparse options and a make target:
``reproduce`` (the paper's results grid from the shipped policies, ``make reproduce``), ``oracle``,
``figures``, ``swap``, ``resolution``, ``lakes`` (``make bench-lakes``), ``bench``, ``gp_compare``
(``make compare-gp``) and ``policies`` (ship a trained run into ``policies/``).
"""

from __future__ import annotations

import runpy
import sys
import warnings


def moved(old: str, new: str, main: bool) -> None:
    """The old module name ``old`` of study ``new``: run it (``main``) or warn on import, with a notice."""
    notice = f"{old} is now {new} (python -m {new})"
    if main:
        print(f"notice: {notice}", file=sys.stderr)
        runpy.run_module(new, run_name="__main__", alter_sys=True)
    else:
        warnings.warn(notice, DeprecationWarning, stacklevel=3)
