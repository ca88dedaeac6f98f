"""Studies: experiments that run the library and write results, above it (nothing in the library imports them).

Each is a ``python -m lgpmarl.studies.<name>`` command with argparse options and a make target:
``reproduce`` (the paper's results grid from the shipped policies, ``make reproduce``), ``oracle``,
``figures``, ``swap``, ``resolution``, ``lakes`` (``make bench-lakes``), ``bench``, ``gp_compare``
(``make compare-gp``) and ``policies`` (ship a trained run into ``policies/``).
"""
