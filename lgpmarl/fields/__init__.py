"""Ground-truth generators: one call makes B fields (B, H, W) in [0, 1] over water, 0 on land.

Two scenarios per benchmark: ``paper`` (the generators behind the paper's tables, the default)
and ``open`` (the paper's text taken generally: 1-5 blooms anywhere at any stage of drift, WQP
peaks anywhere on the water).

The algae generators are defined on the paper's pixels (290 m: bloom spreads, drift, smoothing and
the particles' occupancy are counted in them). On a grid of another cell size the blooms are
drawn on the lake resampled to that pixel and interpolated to the grid's cells, so a bloom is the
same in metres at any resolution. The Shekel fields are analytic on the map's frame (the paper's
[0, 10] box), so they are evaluated at the grid's own cells.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F

from lgpmarl.defaults import BENCHMARKS, REFERENCE_CELL_M, SCENARIOS
from lgpmarl.fields.algae import algae_fields
from lgpmarl.fields.paper import paper_algae_fields, paper_shekel_fields
from lgpmarl.fields.shekel import shekel_fields
from lgpmarl.lake import Lake, grid_lake
from lgpmarl.maps import MapError, resample

GENERATORS = {
    ("wqp", "paper"): paper_shekel_fields,
    ("algae", "paper"): paper_algae_fields,
    ("wqp", "open"): shekel_fields,
    ("algae", "open"): algae_fields,
}


def make_fields(
    benchmark: str, lake: Lake, batch: int, seed: int | torch.Generator, scenario: str = "paper",
    pixel_m: float = REFERENCE_CELL_M,
) -> torch.Tensor:
    """Sample ``batch`` ground truths of ``benchmark`` ('wqp' or 'algae') on the lake's device.

    ``seed`` is an int (fresh CPU generator: the same seed gives the same fields on any device)
    or a ``torch.Generator`` that is advanced. ``pixel_m`` is the algae generators' pixel in metres
    (the paper's 290 m; a smaller one draws smaller blooms, for a small lake).
    """
    if benchmark not in BENCHMARKS:
        raise ValueError(f"unknown benchmark {benchmark!r}; expected one of {BENCHMARKS}")
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {SCENARIOS}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    gen = torch.Generator().manual_seed(seed) if isinstance(seed, int) else seed
    if benchmark == "wqp" or abs(lake.cell_m - pixel_m) <= 1e-9 * pixel_m:
        return GENERATORS[benchmark, scenario](lake, batch, gen)
    coarse = pixel_lake(lake, pixel_m)
    f = to_grid(GENERATORS[benchmark, scenario](coarse, batch, gen), lake, pixel_m)
    if scenario == "open":  # the open blooms are normalised by their maximum, on the grid they are sampled on
        f = f / f.amax((-2, -1), keepdim=True).clamp_min(1e-12)
    return f.clamp(0, 1)


def pixel_lake(lake: Lake, pixel_m: float) -> Lake:
    """``lake`` resampled to square cells of ``pixel_m`` metres (cached per lake and pixel)."""
    nav = lake.nav.cpu().numpy()
    return _pixel_lake(nav.tobytes(), nav.shape, float(lake.cell_m), float(pixel_m)).to(lake.device)


@lru_cache(maxsize=8)
def _pixel_lake(nav: bytes, shape: tuple[int, int], cell_m: float, pixel_m: float) -> Lake:
    grid = np.frombuffer(nav, dtype=bool).reshape(shape)
    coarse = resample(grid, (cell_m, cell_m), pixel_m)
    if coarse.sum() < 2:
        raise MapError(f"the algae blooms are drawn on pixels of {pixel_m:g} m and this lake holds fewer than two of "
                       "them: set benchmark.field_cell_m smaller (blooms shrink with it), or benchmark.scale=auto (every "
                       "distance scaled to the lake's size)")
    return grid_lake(coarse, pixel_m)


def to_grid(fields: torch.Tensor, lake: Lake, pixel_m: float) -> torch.Tensor:
    """Fields (B, h, w) on ``pixel_m`` cells, bilinearly interpolated at ``lake``'s cell centres, 0 on land."""
    h, w = lake.shape
    hc, wc = fields.shape[-2:]
    dev = fields.device
    rows = ((torch.arange(h, device=dev) + 0.5) * lake.cell_m / pixel_m) / hc * 2 - 1
    cols = ((torch.arange(w, device=dev) + 0.5) * lake.cell_m / pixel_m) / wc * 2 - 1
    r, c = torch.meshgrid(rows, cols, indexing="ij")
    where = torch.stack((c, r), -1)[None].expand(fields.shape[0], h, w, 2)  # grid_sample wants (x=col, y=row)
    out = F.grid_sample(fields[:, None].float(), where.float(), mode="bilinear", padding_mode="zeros",
                        align_corners=False)[:, 0]
    return out * lake.nav.to(dev)


__all__ = ["make_fields", "shekel_fields", "algae_fields", "paper_algae_fields", "paper_shekel_fields",
           "BENCHMARKS", "SCENARIOS"]
