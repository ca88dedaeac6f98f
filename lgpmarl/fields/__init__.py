"""Ground-truth generators: one call makes B fields (B, H, W) in [0, 1] over water, 0 on land."""

from __future__ import annotations

import torch

from lgpmarl.fields.algae import algae_fields
from lgpmarl.fields.shekel import shekel_fields
from lgpmarl.lake import Lake

GENERATORS = {"wqp": shekel_fields, "shekel": shekel_fields, "algae": algae_fields}
BENCHMARKS = ("wqp", "algae")


def make_fields(
    benchmark: str, lake: Lake, batch: int, seed: int | torch.Generator
) -> torch.Tensor:
    """Sample ``batch`` ground truths of ``benchmark`` ('wqp' or 'algae') on the lake's device.

    ``seed`` is an int (fresh CPU generator: the same seed gives the same fields on any device)
    or a ``torch.Generator`` that is advanced.
    """
    if benchmark not in GENERATORS:
        raise ValueError(f"unknown benchmark {benchmark!r}; expected one of {BENCHMARKS}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    gen = torch.Generator().manual_seed(seed) if isinstance(seed, int) else seed
    return GENERATORS[benchmark](lake, batch, gen)


__all__ = ["make_fields", "shekel_fields", "algae_fields", "BENCHMARKS"]
