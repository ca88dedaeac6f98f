"""Mission metrics of a field model against the ground truth, batched over missions.

All inputs are per water cell: truth f, model mean mu and std sigma, each (B, n_water) on
``lake.water``. Peaks are found on the (H, W) grid (``lgpmarl.gp.to_map``), land excluded.
"""

from __future__ import annotations

from itertools import pairwise

import torch
import torch.nn.functional as F

from lgpmarl.gp import to_map
from lgpmarl.keys import MU_KEY, SIGMA_KEY
from lgpmarl.lake import Lake

#: Fractions of the distance budget at which the paper reports its metrics.
CHECKPOINTS = {"33%": 0.33, "66%": 0.66, "100%": 1.0}
PEAK_WINDOW = 5  # cells on the paper's grid (1.45 km); ``peak_window`` scales it to a lake's
PEAK_PROMINENCE = 0.1
METRIC_KEYS = ("sor", "nsor", "peak_error_mean", "peak_error_max", "sigma_mean")


def sor(truth: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """(B,) sum of absolute errors over the water cells."""
    return (mu - truth).abs().sum(-1)


def nsor(truth: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    """(B,) SoR normalised by the field's total, sum |mu - f| / sum f."""
    return sor(truth, mu) / truth.sum(-1).clamp_min(1e-12)


def cells_of_interest(mu: torch.Tensor, sigma: torch.Tensor, beta: float, threshold: float) -> torch.Tensor:
    """(B, n_water) float weights of the cells of interest, ``mu + beta sigma >= threshold``: 1 there, 0
    elsewhere; a mission with none left weighs every cell 1 (the RHP's acquisition, ``reward=interest``)."""
    interest = (mu + beta * sigma >= threshold).float()
    return torch.where(interest.any(-1, keepdim=True), interest, 1.0)


def peak_window(lake: Lake) -> int:
    """The peak neighbourhood's side in ``lake``'s cells: the paper's 5 x 5 px (1.45 km), odd."""
    return 2 * max(1, round(PEAK_WINDOW // 2 * lake.ref_cells)) + 1


def find_peaks(
    lake: Lake, truth: torch.Tensor, window: int | None = None, prominence: float = PEAK_PROMINENCE
) -> torch.Tensor:
    """(B, n_water) bool: the peaks of each field.

    A water cell is a peak when it equals the maximum of its ``window`` x ``window`` neighbourhood
    (default ``peak_window(lake)``)
    and that neighbourhood's max - min exceeds ``prominence``, both over the water cells of the
    neighbourhood only. A field without such a cell gets its global argmax as its only peak.
    """
    nav = lake.nav
    window = peak_window(lake) if window is None else window
    pad = window // 2
    field = to_map(lake, truth.float())[:, None]  # (B, 1, H, W)
    hi = F.max_pool2d(torch.where(nav, field, -torch.inf), window, stride=1, padding=pad)
    lo = -F.max_pool2d(torch.where(nav, -field, -torch.inf), window, stride=1, padding=pad)
    peak = nav & (field == hi) & (hi - lo > prominence)  # (B, 1, H, W)
    peak = peak[:, 0, lake.water[:, 0], lake.water[:, 1]]  # (B, n_water)
    fallback = F.one_hot(truth.argmax(-1), truth.shape[-1]).bool()
    return torch.where(peak.any(-1, keepdim=True), peak, fallback)


def peak_errors(lake: Lake, truth: torch.Tensor, mu: torch.Tensor, **kwargs) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and max of |mu - f| over the peaks of f (see ``find_peaks``): (B,) each for ``truth`` and
    ``mu`` (B, n_water); (B, T) for ``mu`` (B, T, n_water), T maps of each mission's one field."""
    peaks = find_peaks(lake, truth, **kwargs)
    if mu.dim() == 3:  # the peaks of each field once, not once per map
        truth, peaks = truth[:, None], peaks[:, None]
    err = (mu - truth).abs()
    mean = (err * peaks).sum(-1) / peaks.sum(-1).clamp_min(1)
    top = torch.where(peaks, err, -torch.inf).amax(-1)
    return mean, top


def mission_metrics(lake: Lake, truth: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> dict[str, torch.Tensor]:
    """Metrics of B missions: sor, nsor, peak_error_mean, peak_error_max, sigma_mean, each (B,); each (B, T)
    when ``mu`` and ``sigma`` are (B, T, n_water), T maps of each mission against its ``truth`` (B, n_water)."""
    truth, mu, sigma = truth.float(), mu.float(), sigma.float()
    mean, top = peak_errors(lake, truth, mu)
    field = truth[:, None] if mu.dim() == 3 else truth
    return {
        "sor": sor(field, mu),
        "nsor": nsor(field, mu),
        "peak_error_mean": mean,
        "peak_error_max": top,
        "sigma_mean": sigma.mean(-1),
    }


#: Edges of the bands of the model's final sigma in ``error_by_sigma``: cells at a sample, between
#: samples, far from them, and unseen water (sigma near its prior of 1).
SIGMA_EDGES = (0.05, 0.2, 0.5)


def sigma_bands(edges: tuple[float, ...] = SIGMA_EDGES) -> list[str]:
    """Labels of the bands of ``error_by_sigma``: ``["sigma < 0.05", "0.05-0.2", ..., "sigma >= 0.5"]``."""
    inner = [f"{lo:g}-{hi:g}" for lo, hi in pairwise(edges)]
    return [f"sigma < {edges[0]:g}", *inner, f"sigma >= {edges[-1]:g}"]


def error_by_sigma(truth: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor,
                   edges: tuple[float, ...] = SIGMA_EDGES) -> dict[str, torch.Tensor]:
    """Where a model's error lies: sums over all missions and water cells, per band of its sigma.

    Returns (len(edges) + 1,) float64 tensors: ``error`` (sum |mu - f|), ``over`` (sum of the
    over-estimates, (mu - f)+), ``field`` (sum f) and ``cells``. ``error`` over the total field is each
    band's share of the pooled nSoR (sum |mu - f| / sum f over all missions).
    """
    band = torch.bucketize(sigma.float().contiguous(), torch.tensor(edges, device=sigma.device), right=True).flatten()

    def per_band(x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(len(edges) + 1, dtype=torch.float64, device=x.device).index_add_(
            0, band, x.flatten().double())

    diff = mu.double() - truth.double()
    return {"error": per_band(diff.abs()), "over": per_band(diff.clamp_min(0)), "field": per_band(truth),
            "cells": per_band(torch.ones_like(truth))}


def budget_checkpoints(max_steps: int) -> dict[str, int]:
    """Step indices of the 33 %, 66 % and 100 % checkpoints of a mission of ``max_steps`` steps."""
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    return {name: min(max_steps, max(1, round(frac * max_steps))) for name, frac in CHECKPOINTS.items()}


def checkpoint_metrics(lake: Lake, truth: torch.Tensor, rollout, max_steps: int | None = None) -> dict[str, dict[str, torch.Tensor]]:
    """Metrics at every budget checkpoint of a (B, T) rollout of ``IPPEnv`` with T = max_steps.

    ``truth`` (B, n_water) must be the ground truth of the rollout's missions: ``env.truth`` right
    after ``env.rollout(env.max_steps, ...)`` is (TorchRL does not auto-reset after the last
    step), after a longer rollout it is not. The model after step k is
    ``rollout["next", "model_mu"][:, k - 1]``.
    """
    nxt = rollout.get("next")
    t = nxt.get(MU_KEY).shape[1]
    steps = budget_checkpoints(max_steps or t)
    return {name: mission_metrics(lake, truth, nxt.get(MU_KEY)[:, k - 1], nxt.get(SIGMA_KEY)[:, k - 1])
            for name, k in steps.items()}


__all__ = ["sor", "nsor", "find_peaks", "peak_errors", "mission_metrics", "budget_checkpoints",
           "checkpoint_metrics", "CHECKPOINTS", "METRIC_KEYS"]
