"""Generated lakes: seeded masks of many shapes, for policies that must fly lakes they never saw.

    python -m lgpmarl.lakegen --seeds 0 1 2 --shape 58 38 --out lakes/   # lakes/lake_<kind>_<seed>.csv

A lake is drawn from a seed alone: a kind (a round or oval blob, an elongated lake, a bent one, two
basins joined by a channel, a lake of several arms, a blob with islands; the seeds take them in turn
unless one is asked for), a skeleton of that kind (a point, a segment, a curve, arms from a centre)
widened into water, and a shore made rough by a smooth random field. The mask is then tidied as a
map file is (one water body; every water cell can be left by a move), so each generated lake is one
that ``make_lake`` and every planner accept.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lgpmarl.maps import MapError, describe, tidy

KINDS = ("blob", "elongated", "bent", "channel", "arms", "islands")
#: The smallest map side a lake is generated on (cells): below it no shape keeps its kind.
MIN_SIDE = 16
#: A generated lake covers this share of its map or more (else it is drawn again from the same seed's stream).
MIN_WATER = 0.15
#: A map name of a generated lake (``benchmark.map=generated:<seed>`` or ``generated:<kind>:<seed>``): drawn on
#: the paper's 58x38 frame of 290 m cells, so with ``benchmark.scale=auto`` it has the paper's proportions.
PREFIX = "generated:"
#: The frame a named generated lake is drawn on (the paper's map's).
FRAME = (58, 38)
#: Draws tried per seed before giving up (none has been needed past the third on the shapes tested).
ATTEMPTS = 20


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) distance of each point to the segment a-b."""
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(P,) distance of each point to the polyline through ``vertices`` (one vertex: to that point)."""
    vertices = vertices if len(vertices) > 1 else np.repeat(vertices, 2, axis=0)
    return np.min([_segment_distance(points, a, b) for a, b in zip(vertices[:-1], vertices[1:], strict=True)], axis=0)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: float) -> np.ndarray:
    """A random field of unit standard deviation, smooth over about ``cells`` cells."""
    from scipy import ndimage

    field = ndimage.gaussian_filter(rng.standard_normal(shape), sigma=cells, mode="wrap")
    return field / max(float(field.std()), 1e-12)


def _skeleton(kind: str, rng: np.random.Generator, extent: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The kind's skeleton as polylines in map units (the shorter side is 1), and each one's half-width."""
    centre = extent / 2 + rng.uniform(-0.08, 0.08, 2) * extent
    long_axis = np.array([1.0, 0.0]) if extent[0] >= extent[1] else np.array([0.0, 1.0])
    span = float(extent.max())
    if kind in ("blob", "islands"):
        return [centre[None]], np.array([rng.uniform(0.33, 0.45)])
    if kind == "elongated":
        angle = rng.uniform(-0.35, 0.35)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        half = rot @ long_axis * span * rng.uniform(0.3, 0.38)
        return [np.stack([centre - half, centre + half])], np.array([rng.uniform(0.14, 0.22)])
    if kind == "bent":
        across = long_axis[::-1] * rng.choice([-1.0, 1.0]) * rng.uniform(0.25, 0.4)
        t = np.linspace(-1, 1, 9)[:, None]
        curve = centre + t * long_axis * span * 0.36 + (1 - t**2) * across - across / 2
        return [curve], np.array([rng.uniform(0.12, 0.18)])
    if kind == "channel":
        a, b = centre - long_axis * span * 0.27, centre + long_axis * span * 0.27
        basins = rng.uniform(0.2, 0.28, 2)
        return [a[None], b[None], np.stack([a, b])], np.array([*basins, rng.uniform(0.06, 0.09)])
    if kind == "arms":
        count = int(rng.integers(3, 6))
        angles = rng.uniform(0, 2 * np.pi) + np.arange(count) * 2 * np.pi / count + rng.uniform(-0.3, 0.3, count)
        lengths = rng.uniform(0.3, 0.45, count)
        arms = [np.stack([centre, centre + length * np.array([np.cos(a), np.sin(a)]) * extent / extent.min()])
                for a, length in zip(angles, lengths, strict=True)]
        return [centre[None], *arms], np.array([rng.uniform(0.15, 0.2), *rng.uniform(0.08, 0.12, count)])
    raise MapError(f"lake kind '{kind}' is not one of {', '.join(KINDS)}")


def _draw(kind: str, rng: np.random.Generator, shape: tuple[int, int], roughness: float) -> np.ndarray:
    h, w = shape
    unit = float(min(h, w))
    extent = np.array([h, w]) / unit
    rows, cols = np.mgrid[0:h, 0:w]
    points = np.stack([(rows.ravel() + 0.5) / unit, (cols.ravel() + 0.5) / unit], axis=1)
    skeleton, widths = _skeleton(kind, rng, extent)
    # How far inside the nearest skeleton piece's water each cell lies, in its half-widths (> 0: water).
    depth = np.max([1 - _polyline_distance(points, piece) / width for piece, width in zip(skeleton, widths, strict=True)], axis=0).reshape(h, w)
    depth = depth + roughness * _smooth_noise(rng, shape, rng.uniform(1.5, 4.0) * unit / 38)
    if kind == "islands":  # land around cells deep inside the water, so water surrounds it
        deep = np.argwhere(depth > 0.55)
        for _ in range(int(rng.integers(1, 4)) if len(deep) else 0):
            r, c = deep[rng.integers(len(deep))] + 0.5
            radius = rng.uniform(0.05, 0.09) * unit
            depth[np.hypot(rows + 0.5 - r, cols + 0.5 - c) <= radius] = -1.0
    mask = depth > 0
    mask[0], mask[-1], mask[:, 0], mask[:, -1] = False, False, False, False  # land all round
    return mask


def kind_of(seed: int) -> str:
    """The kind of lake a seed gives when none is asked for: the kinds in turn, so any six seeds in a row hold each once."""
    return KINDS[seed % len(KINDS)]


def generate(seed: int, shape: tuple[int, int] = (58, 38), kind: str | None = None,
             roughness: float | None = None, step: int = 2) -> np.ndarray:
    """A lake's (H, W) water mask, the same for the same arguments.

    Args:
        seed: draws the kind (unless given), the skeleton, the widths and the shore.
        shape: the map's (rows, cols) in cells, each side at least ``MIN_SIDE``.
        kind: one of ``KINDS``; None takes the seed's (``kind_of``).
        roughness: the shore's irregularity, 0 (smooth) to 1; None draws one in [0.05, 0.35].
        step: the move length in cells; every water cell of the result can be left by a move of it.
    """
    h, w = (int(v) for v in shape)
    if min(h, w) < MIN_SIDE:
        raise MapError(f"a generated lake needs a map of at least {MIN_SIDE}x{MIN_SIDE} cells, got {h}x{w}")
    if kind is not None and kind not in KINDS:
        raise MapError(f"lake kind '{kind}' is not one of {', '.join(KINDS)}")
    if roughness is not None and not 0 <= roughness <= 1:
        raise MapError(f"a lake's roughness is in [0, 1], got {roughness}")
    rng = np.random.default_rng(seed)
    kind = kind or kind_of(seed)
    for _ in range(ATTEMPTS):
        rough = rng.uniform(0.05, 0.35) if roughness is None else roughness
        mask = tidy(_draw(kind, rng, (h, w), rough), step)
        if mask.mean() >= MIN_WATER:
            return mask
    raise MapError(f"no {kind} lake of {MIN_WATER:.0%} water or more came out of seed {seed} on {h}x{w} cells "
                   f"in {ATTEMPTS} draws (a rougher shore or a larger map may help)")


def parse_name(name: str) -> tuple[str | None, int]:
    """The kind (``None``: the seed's own) and seed of a map named ``generated:<seed>`` or
    ``generated:<kind>:<seed>``."""
    parts = name[len(PREFIX):].split(":") if name.startswith(PREFIX) else []
    if not 1 <= len(parts) <= 2 or not parts[-1].lstrip("-").isdigit():
        raise MapError(f"a generated lake is named {PREFIX}<seed> or {PREFIX}<kind>:<seed> (kinds: {', '.join(KINDS)}), "
                       f"got {name!r}")
    seed, kind = int(parts[-1]), (parts[0] if len(parts) == 2 else None)
    if seed < 0:
        raise MapError(f"a generated lake's seed is >= 0, got {name!r}")
    return kind, seed


def from_name(name: str) -> tuple[np.ndarray, str]:
    """The mask of a map named ``generated:<seed>`` or ``generated:<kind>:<seed>``, and how it was made."""
    kind, seed = parse_name(name)
    mask = generate(seed, FRAME, kind)
    return mask, f"generated {kind or kind_of(seed)} lake {seed} on {FRAME[0]}x{FRAME[1]} cells of 290 m"


def main(argv: list[str] | None = None) -> list[Path]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--shape", type=int, nargs=2, default=[58, 38], metavar=("ROWS", "COLS"))
    p.add_argument("--kind", choices=KINDS, default=None, help="default: drawn from each seed")
    p.add_argument("--roughness", type=float, default=None, help="0 (smooth) to 1; default: drawn from each seed")
    p.add_argument("--out", type=Path, required=True, help="folder for lake_<kind>_<seed>.csv (1 = water)")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    written = []
    for seed in a.seeds:
        mask = generate(seed, tuple(a.shape), a.kind, a.roughness)
        kind = a.kind or kind_of(seed)
        path = a.out / f"lake_{kind}_{seed}.csv"
        np.savetxt(path, mask.astype(int), fmt="%d", delimiter=",")
        print(f"{path}: {describe(mask)}")
        written.append(path)
    return written


if __name__ == "__main__":
    main()
