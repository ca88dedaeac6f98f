"""Map files as fleet software writes them: masks, their conventions, resampling and georeferences.

A mask is read as numbers (text with commas, semicolons, spaces or tabs; ``.npy``; ``.png``), turned
into water / land with the convention ``water`` (the value that marks water: 1 or 0), checked for
an inverted convention, resampled from the file's cell size to the mission grid's square cells in
metres, and tidied so every water cell can be sailed. ``read_georef`` reads a per-cell lat/lon grid.
Errors name the file, the line and the column, and quote at most a short excerpt.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SEPARATORS = re.compile(r"[,;\s]+")
#: Metres per degree of latitude (mean WGS84 value); a degree of longitude is this times cos(lat).
M_PER_DEG = 111_320.0
#: A map whose outer border is more water than this looks inverted (land marked as water).
BORDER_WATER_MAX = 0.5
EXCERPT = 24


class MapError(ValueError):
    """A navigation map, georeference or deployment zone that cannot be used."""


def excerpt(text: str, limit: int = EXCERPT) -> str:
    """``text`` quoted, cut to ``limit`` characters."""
    text = text.strip()
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")


def _rows(text: str, origin: str) -> list[tuple[int, list[str]]]:
    rows = [(i + 1, [v for v in SEPARATORS.split(line.strip()) if v]) for i, line in enumerate(text.splitlines())]
    rows = [(n, r) for n, r in rows if r]
    if not rows:
        raise MapError(f"{origin}: the file is empty")
    return rows


def parse_numbers(text: str, origin: str) -> np.ndarray:
    """A 2-D grid of numbers written as text, one row per line; line and column named in errors."""
    rows = _rows(text, origin)
    first_line, first = rows[0]
    for line, row in rows:
        if len(row) != len(first):
            raise MapError(f"{origin} line {line}: {len(row)} values where line {first_line} has {len(first)}; "
                           "a map is a rectangle (one row per line)")
    try:
        return np.array([row for _, row in rows], dtype=float)
    except ValueError:  # find the entry to name
        for line, row in rows:
            for j, token in enumerate(row):
                try:
                    float(token)
                except ValueError:
                    raise MapError(f"{origin} line {line}, column {j + 1}: {excerpt(token)} is not a number") from None
        raise


def read_values(source: str | Path, text: str | None = None) -> np.ndarray:
    """The raw numbers of a map file (or of ``text``, named ``source`` in errors)."""
    if text is not None:
        return parse_numbers(text, str(source))
    path = Path(source)
    if not path.is_file():
        raise MapError(f"map {str(source)!r} is neither a shipped map nor a file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            grid = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise MapError(f"{path}: not a readable .npy array ({str(err)[:80]})") from None
        return np.asarray(grid, dtype=float)
    if suffix == ".png":
        return _png_levels(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text map; use a 0/1 .csv, a .npy array or a .png mask") from None
    return parse_numbers(text, str(path))


def _png_levels(path: Path) -> np.ndarray:
    """1 where a PNG is light (grey level above half of the image's range), else 0; alpha ignored."""
    import matplotlib.image

    try:
        img = np.asarray(matplotlib.image.imread(path), dtype=float)
    except (ValueError, OSError, SyntaxError) as err:
        raise MapError(f"{path}: not a readable PNG ({str(err)[:80]})") from None
    grey = img[..., :3].mean(-1) if img.ndim == 3 else img
    lo, hi = grey.min(), grey.max()
    if hi <= lo:
        raise MapError(f"{path}: the image is uniform; water and land must differ")
    return (grey > (lo + hi) / 2).astype(float)


def to_mask(values: np.ndarray, origin: str, water: int | None = None) -> np.ndarray:
    """Water (True) where ``values`` equals ``water`` (1 when None).

    With ``water=None`` a map whose outer border is mostly water is refused as inverted (fleet
    software often writes 1 for obstacles); ``water=1`` set explicitly accepts a lake that really
    touches the border.
    """
    grid = np.asarray(values, dtype=float)
    if grid.ndim != 2:
        raise MapError(f"{origin}: expected a 2-D (rows, cols) map, got shape {grid.shape}")
    if min(grid.shape) < 3:
        raise MapError(f"{origin}: map {grid.shape[0]}x{grid.shape[1]} is too small (at least 3x3)")
    bad = ~np.isin(grid, (0.0, 1.0))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise MapError(f"{origin}: values must be 0 or 1; found {grid[r, c]:g} at line {r + 1}, column {c + 1}")
    mask = grid == (1.0 if water is None else float(water))
    if not mask.any():
        raise MapError(f"{origin}: the map has no water cell (water is marked {1 if water is None else water})")
    if water is None:
        border = np.concatenate((mask[0], mask[-1], mask[1:-1, 0], mask[1:-1, -1]))
        if border.mean() > BORDER_WATER_MAX:
            raise MapError(f"{origin}: {border.mean():.0%} of the map's border is water, so it looks inverted "
                           "(land marked as water): set benchmark.water=0 if 0 marks water, or benchmark.water=1 "
                           "if the lake really touches the border")
    return mask


# ------------------------------------------------------------------------------ resampling
def _overlap(n_src: int, src: float, n_dst: int, dst: float) -> np.ndarray:
    """(n_dst, n_src) fraction of each destination interval covered by each source interval (1-D)."""
    s_lo, d_lo = np.arange(n_src) * src, np.arange(n_dst) * dst
    lo = np.maximum(d_lo[:, None], s_lo[None, :])
    hi = np.minimum(d_lo[:, None] + dst, s_lo[None, :] + src)
    return np.clip(hi - lo, 0.0, None) / dst


def resample(mask: np.ndarray, src_cell: tuple[float, float], cell_m: float) -> np.ndarray:
    """A mask of cells ``src_cell`` = (along rows, along cols) metres on square cells of ``cell_m``.

    A mission cell is water when at least half of its area is water in the file (exact area
    fractions, so non-square sources and up- or downsampling are handled alike). Water that this
    cuts off from the main body through a channel narrower than a cell is joined to it again by the
    shortest path of cells that hold some water (``bridge``).
    """
    h, w = mask.shape
    rows, cols = max(1, round(h * src_cell[0] / cell_m)), max(1, round(w * src_cell[1] / cell_m))
    frac = _overlap(h, src_cell[0], rows, cell_m) @ mask.astype(float) @ _overlap(w, src_cell[1], cols, cell_m).T
    return bridge(frac >= 0.5 - 1e-9, frac > 1e-9)


NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]


def bridge(mask: np.ndarray, wet: np.ndarray) -> np.ndarray:
    """``mask`` with every water body that ``wet`` cells connect to the largest one joined to it by
    the shortest 8-connected path of ``wet`` cells (a channel the resampling narrowed away)."""
    from collections import deque

    labels, count = components(mask)
    if count <= 1:
        return mask
    main = 1 + int(np.bincount(labels.ravel())[1:].argmax())
    h, w = mask.shape
    parent = np.full((h, w, 2), -1, dtype=np.int64)
    seen = labels == main
    queue = deque(map(tuple, np.argwhere(seen)))
    while queue:
        r, c = queue.popleft()
        for dr, dc in NEIGHBOURS:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and not seen[nr, nc] and (wet[nr, nc] or mask[nr, nc]):
                seen[nr, nc] = True
                parent[nr, nc] = (r, c)
                queue.append((nr, nc))
    out = mask.copy()
    for k in range(1, count + 1):
        if k == main:
            continue
        reached = np.argwhere((labels == k) & seen)
        if not len(reached):
            continue
        r, c = reached[0]
        while labels[r, c] != main:  # walk back to the main body, marking the channel as water
            out[r, c] = True
            r, c = parent[r, c]
    return out


def components(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of ``mask``: labels (0 outside) and their count."""
    from scipy import ndimage

    labels, count = ndimage.label(mask, structure=np.ones((3, 3), dtype=int))
    return labels, int(count)


def islands(mask: np.ndarray) -> int:
    """Land regions enclosed by water (4-connected land that does not reach the map's border)."""
    from scipy import ndimage

    labels, count = ndimage.label(~mask)
    border = set(np.unique(np.concatenate((labels[0], labels[-1], labels[:, 0], labels[:, -1])))) - {0}
    return count - len(border)


def tidy(mask: np.ndarray, step: int) -> np.ndarray:
    """Keep the largest water body and drop cells from which no move of ``step`` cells reaches water.

    Both would be cells a vehicle can never sample while they count in every error metric.
    """
    labels, count = components(mask)
    if count > 1:
        sizes = np.bincount(labels.ravel())[1:]
        mask = labels == 1 + int(sizes.argmax())
    moves = [(dr * step, dc * step) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    while True:
        padded = np.pad(mask, step)
        h, w = mask.shape
        movable = np.zeros_like(mask)
        for dr, dc in moves:
            movable |= padded[step + dr: step + dr + h, step + dc: step + dc + w]
        stuck = mask & ~movable
        if not stuck.any():
            return mask
        mask = mask & ~stuck


def describe(mask: np.ndarray) -> str:
    """``58x38 cells (827 water, 0 islands)``."""
    return f"{mask.shape[0]}x{mask.shape[1]} cells ({int(mask.sum())} water, {islands(mask)} islands)"


# ------------------------------------------------------------------------------ georeference
@dataclass(frozen=True)
class Georeference:
    """Cell (0, 0)'s centre at ``origin`` (lat, lon) and square cells of ``cell_m`` metres.

    ``heading`` is the direction of increasing columns in degrees counter-clockwise from east (0:
    columns to the east, rows to the south, a north-up grid); rows run 90 degrees clockwise of it.
    """

    origin: tuple[float, float]
    cell_m: float
    heading: float = 0.0

    def _axes(self) -> np.ndarray:
        """(2, 2): rows' and cols' unit vectors in (east, north) metres."""
        a = math.radians(self.heading)
        col = np.array([math.cos(a), math.sin(a)])
        row = np.array([col[1], -col[0]])
        return np.stack((row, col))

    def _east_north(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        lat0, lon0 = self.origin
        return np.stack(((lon - lon0) * M_PER_DEG * math.cos(math.radians(lat0)), (lat - lat0) * M_PER_DEG), -1)

    def to_cells(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(K, 2) nearest (row, col) of points given in degrees (equirectangular: a lake is small)."""
        en = self._east_north(np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64))
        cells = en @ self._axes().T / self.cell_m
        return np.rint(cells).astype(np.int64)

    def to_latlon(self, cells: np.ndarray) -> np.ndarray:
        """(..., 2) (lat, lon) in degrees of the centres of ``cells`` (..., 2)."""
        lat0, lon0 = self.origin
        en = np.asarray(cells, dtype=np.float64) * self.cell_m @ self._axes()
        lat = lat0 + en[..., 1] / M_PER_DEG
        lon = lon0 + en[..., 0] / (M_PER_DEG * math.cos(math.radians(lat0)))
        return np.stack((lat, lon), -1)


@dataclass(frozen=True)
class GridGeoreference:
    """What a per-cell lat/lon file says of its grid: cell (0, 0)'s centre, cell sizes, orientation."""

    origin: tuple[float, float]
    row_m: float  # metres between the centres of consecutive rows
    col_m: float  # metres between consecutive columns
    heading: float  # direction of increasing columns, degrees counter-clockwise from east
    shape: tuple[int, int]
    note: str = "the cells' centres"  # how the file was read (centres, or corners averaged to centres)

    def mission(self, cell_m: float) -> Georeference:
        """The georeference of the square ``cell_m`` grid resampled from this one (same corner, same axes)."""
        g = Georeference(self.origin, 1.0, self.heading)
        # The mission cell (0, 0)'s centre in this grid's (row, col) units, from the shared outer corner.
        r, c = cell_m / self.row_m / 2 - 0.5, cell_m / self.col_m / 2 - 0.5
        en = np.array([r * self.row_m, c * self.col_m]) @ g._axes()
        lat0, lon0 = self.origin
        origin = (lat0 + en[1] / M_PER_DEG, lon0 + en[0] / (M_PER_DEG * math.cos(math.radians(lat0))))
        return Georeference(origin, cell_m, self.heading)


@dataclass(frozen=True)
class Chart:
    """A lake as its files give it, before it becomes a mission grid (``build.mission_grid``).

    ``cell`` is the file's cell size in metres (along rows, along cols), None when the files do not
    say (the mission grid's cells are then the file's); ``georef`` is anything with
    ``mission(cell_m) -> Georeference`` (a ``GridGeoreference``, or ``gis``'s projected one).
    """

    mask: np.ndarray  # (H, W) bool, True on water
    cell: tuple[float, float] | None = None
    georef: object | None = None
    source: str = ""  # how it was read, for the start-up line (e.g. "a GeoJSON polygon rasterised in UTM 30N")

    @property
    def water_m2(self) -> float | None:
        """The water's area in square metres, None when the cell size is unknown."""
        return None if self.cell is None else float(self.mask.sum()) * self.cell[0] * self.cell[1]


#: Between a georeference file's pairs: semicolons, spaces or tabs (a pair is ``lat,lon``).
PAIR_SEPARATORS = re.compile(r"[;\s]+")


def read_georef(path: str | Path, shape: tuple[int, int] | None = None) -> GridGeoreference:
    """Read a grid of ``lat,lon`` pairs, one map row per line, as fleet software writes it.

    Pairs are separated by semicolons, spaces or tabs (trailing separators and CRLF line ends are
    fine). With the map's ``shape``, a grid of that shape holds the cells' centres and one with a
    row and a column more their corners (each centre the mean of its four corners); any other
    shape is refused, naming both. The grid is fitted with an affine map (least squares), so a
    rotated grid or one whose cells are not square in metres (a square in degrees) is described exactly.
    """
    path = Path(path)
    if not path.is_file():
        raise MapError(f"georeference {str(path)!r} is not a file")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text file of lat,lon pairs") from None
    rows: list[list[tuple[float, float]]] = []
    for n, line in enumerate(lines, 1):
        tokens = [t for t in PAIR_SEPARATORS.split(line.strip()) if t]
        if not tokens:
            continue
        row = []
        for j, token in enumerate(tokens, 1):
            parts = token.split(",")
            try:
                lat, lon = (float(p) for p in parts)
            except ValueError:
                raise MapError(f"{path} line {n}, column {j}: {excerpt(token)} is not a lat,lon pair "
                               "(pairs are lat,lon, separated by semicolons, spaces or tabs)") from None
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise MapError(f"{path} line {n}, column {j}: {excerpt(token)} is not a latitude,longitude in degrees")
            row.append((lat, lon))
        if rows and len(row) != len(rows[0]):
            raise MapError(f"{path} line {n}: {len(row)} cells where the first row has {len(rows[0])}")
        rows.append(row)
    grid = np.array(rows, dtype=np.float64)
    if grid.ndim != 3 or grid.shape[0] < 2 or grid.shape[1] < 2:
        raise MapError(f"{path}: a georeference needs at least 2 rows and 2 columns of lat,lon pairs")
    note = "the cells' centres"
    if shape is not None and grid.shape[:2] != tuple(shape):
        if grid.shape[:2] != (shape[0] + 1, shape[1] + 1):
            raise MapError(f"{path}: a {grid.shape[0]}x{grid.shape[1]} grid of lat,lon pairs for a {shape[0]}x{shape[1]} "
                           f"map: expected {shape[0]}x{shape[1]} (the cells' centres) or {shape[0] + 1}x{shape[1] + 1} "
                           "(their corners)")
        grid = (grid[:-1, :-1] + grid[1:, :-1] + grid[:-1, 1:] + grid[1:, 1:]) / 4
        note = f"a {shape[0] + 1}x{shape[1] + 1} grid of the cells' corners, their centres the corners' means"
    h, w = grid.shape[:2]
    lat0 = grid[0, 0, 0]
    en = np.stack(((grid[..., 1] - grid[0, 0, 1]) * M_PER_DEG * math.cos(math.radians(lat0)),
                   (grid[..., 0] - grid[0, 0, 0]) * M_PER_DEG), -1).reshape(-1, 2)
    r, c = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    design = np.stack((np.ones(h * w), r.ravel(), c.ravel()), 1)
    coef, *_ = np.linalg.lstsq(design, en, rcond=None)  # rows: offset, per row, per col (east, north)
    row_v, col_v = coef[1], coef[2]
    row_m, col_m = float(np.linalg.norm(row_v)), float(np.linalg.norm(col_v))
    if min(row_m, col_m) <= 0:
        raise MapError(f"{path}: the cells do not advance along the rows or the columns")
    heading = math.degrees(math.atan2(col_v[1], col_v[0]))
    expected_row = np.array([col_v[1], -col_v[0]]) / col_m
    if row_v @ expected_row / row_m < 0.9:
        raise MapError(f"{path}: rows must run 90 degrees clockwise of the columns (a north-up grid has rows "
                       "to the south, columns to the east); this grid is mirrored or sheared")
    offset = coef[0]
    origin = (grid[0, 0, 0] + offset[1] / M_PER_DEG,
              grid[0, 0, 1] + offset[0] / (M_PER_DEG * math.cos(math.radians(lat0))))
    return GridGeoreference(origin, row_m, col_m, heading, (h, w), note)
