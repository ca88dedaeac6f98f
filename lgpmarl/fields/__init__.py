"""Ground-truth generators: one call makes B fields (B, H, W) in [0, 1] over water, 0 on land.

Two scenarios per benchmark: ``paper`` (the generators behind the paper's tables, the default)
and ``open`` (the paper's text taken generally: 1-5 blooms anywhere at any stage of drift, WQP
peaks anywhere on the water).
"""

from __future__ import annotations

import torch

from lgpmarl.fields.algae import algae_fields
from lgpmarl.fields.paper import paper_algae_fields, paper_shekel_fields
from lgpmarl.fields.shekel import shekel_fields
from lgpmarl.lake import Lake

BENCHMARKS = ("wqp", "algae")
SCENARIOS = ("paper", "open")
GENERATORS = {
    ("wqp", "paper"): paper_shekel_fields,
    ("algae", "paper"): paper_algae_fields,
    ("wqp", "open"): shekel_fields,
    ("algae", "open"): algae_fields,
}


def make_fields(
    benchmark: str, lake: Lake, batch: int, seed: int | torch.Generator, scenario: str = "paper"
) -> torch.Tensor:
    """Sample ``batch`` ground truths of ``benchmark`` ('wqp' or 'algae') on the lake's device.

    ``seed`` is an int (fresh CPU generator: the same seed gives the same fields on any device)
    or a ``torch.Generator`` that is advanced.
    """
    if benchmark not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {benchmark!r}; expected one of {BENCHMARKS}")
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {SCENARIOS}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    gen = torch.Generator().manual_seed(seed) if isinstance(seed, int) else seed
    return GENERATORS[benchmark, scenario](lake, batch, gen)


__all__ = ["make_fields", "shekel_fields", "algae_fields", "paper_algae_fields", "paper_shekel_fields",
           "BENCHMARKS", "SCENARIOS"]
