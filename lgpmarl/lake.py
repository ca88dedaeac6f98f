"""The lake: navigation maps shipped as package data, water-cell indexing and deployment zones.

Coordinates are (row, col) on the navigation grid, one pixel is about 290 m.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

DATA_DIR = Path(__file__).parent / "data"
#: Maps shipped with the package, by short name.
MAPS = {"58x38": "ypacarai_58x38.csv", "150x121": "ypacarai_150x121.csv"}

#: Deployment-zone centres on the 58x38 map; each zone is the 3x3 block around its centre.
DEFAULT_ZONES = ((17, 9), (22, 8), (28, 9))
REFERENCE_SHAPE = (58, 38)
#: Cell size in metres of the shipped maps that state one: the paper's budget of 100 px is 29 km on 58x38.
SHIPPED_CELL_M = {"58x38": 290.0}


def cell_size(map_name: str, cell_m: float | None = None) -> float | None:
    """The cell size in metres: ``cell_m`` if given, else the shipped map's, else None (distances stay in cells)."""
    return float(cell_m) if cell_m is not None else SHIPPED_CELL_M.get(str(map_name))


class MapError(ValueError):
    """A navigation map or a deployment zone that cannot be used."""


def read_map(source: str | Path = "58x38") -> np.ndarray:
    """Read a navigation map (1 = water, 0 = land) as a boolean array, any size.

    ``source`` is a shipped map's name (see ``MAPS``) or a path to a 0/1 grid: a text file with
    values separated by commas, spaces or tabs (``.csv``, ``.txt``, ...), a NumPy array (``.npy``)
    or an image (``.png``: light pixels are water, dark ones land).
    """
    if str(source) in MAPS:
        return _parse_text((DATA_DIR / MAPS[str(source)]).read_text(), f"package map {source!r}")
    path = Path(source)
    if not path.is_file():
        raise MapError(f"map {source!r} is neither a shipped map {sorted(MAPS)} nor a file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            grid = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise MapError(f"{path}: not a readable .npy array ({err})") from None
        return validate_map(grid.astype(float) if grid.dtype == bool else grid, str(path))
    if suffix == ".png":
        return validate_map(_png_mask(path), str(path))
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text map; use a 0/1 .csv, a .npy array or a .png mask") from None
    return _parse_text(text, str(path))


def _parse_text(text: str, origin: str) -> np.ndarray:
    """A 0/1 grid written as text, one row per line, values separated by commas, spaces or tabs."""
    rows = [[v for v in re.split(r"[,\s]+", line.strip()) if v] for line in text.strip().splitlines() if line.strip()]
    if not rows:
        raise MapError(f"{origin}: the map is empty")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise MapError(f"{origin}: rows have different lengths {sorted(widths)}; a map must be 2-D")
    try:
        grid = np.array(rows, dtype=float)
    except ValueError as err:
        raise MapError(f"{origin}: non-numeric entry ({err})") from None
    return validate_map(grid, origin)


def _png_mask(path: Path) -> np.ndarray:
    """Water (1) where a PNG is light: grey level above half of the image's range; alpha ignored."""
    import matplotlib.image

    try:
        img = np.asarray(matplotlib.image.imread(path), dtype=float)
    except (ValueError, OSError, SyntaxError) as err:
        raise MapError(f"{path}: not a readable PNG ({err})") from None
    grey = img[..., :3].mean(-1) if img.ndim == 3 else img
    lo, hi = grey.min(), grey.max()
    if hi <= lo:
        raise MapError(f"{path}: the image is uniform; water must be light and land dark")
    return (grey > (lo + hi) / 2).astype(float)


def validate_map(grid: np.ndarray | torch.Tensor, origin: str = "map") -> np.ndarray:
    """Check that ``grid`` is a 2-D 0/1 array with water and return it as booleans."""
    grid = np.asarray(grid.cpu() if isinstance(grid, torch.Tensor) else grid, dtype=float)
    if grid.ndim != 2:
        raise MapError(f"{origin}: expected a 2-D (rows, cols) map, got shape {grid.shape}")
    if min(grid.shape) < 3:
        raise MapError(f"{origin}: map {grid.shape} is too small (at least 3x3)")
    bad = ~np.isin(grid, (0.0, 1.0))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise MapError(f"{origin}: values must be 0 (land) or 1 (water); found {grid[r, c]} at ({r}, {c})")
    if not grid.any():
        raise MapError(f"{origin}: the map has no water cell")
    return grid.astype(bool)


@dataclass(frozen=True)
class Lake:
    """A navigation map with its water-cell index and deployment zones.

    Attributes:
        nav: (H, W) bool, True on water.
        water: (n_water, 2) long, the (row, col) of every water cell in row-major order.
        cell_index: (H, W) long, the index of a water cell in ``water``, -1 on land.
        zones: (Z, 9, 2) long, the cells of each 3x3 deployment zone.
    """

    nav: torch.Tensor
    water: torch.Tensor
    cell_index: torch.Tensor
    zones: torch.Tensor

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.nav.shape)  # type: ignore[return-value]

    @property
    def n_water(self) -> int:
        return self.water.shape[0]

    def distances(self) -> torch.Tensor:
        """(n_water, n_water) Euclidean distances between the water cells, in px."""
        water = self.water.float()
        return torch.cdist(water, water)

    def to(self, device: torch.device | str) -> Lake:
        return Lake(*(t.to(device) for t in (self.nav, self.water, self.cell_index, self.zones)))

    @property
    def device(self) -> torch.device:
        return self.nav.device


def make_lake(
    source: str | Path | np.ndarray = "58x38",
    zones: tuple[tuple[int, int], ...] | list[list[int]] | None = None,
    device: torch.device | str = "cpu",
) -> Lake:
    """Build a ``Lake`` from a shipped map name, a file or an array.

    Without explicit ``zones``, the paper's three zone centres are used, rescaled to the map's
    size when it is not 58x38. Every cell of every zone must be water.
    """
    grid = validate_map(source, "array") if isinstance(source, np.ndarray) else read_map(source)
    h, w = grid.shape
    if zones is None:
        sr, sc = (h - 1) / (REFERENCE_SHAPE[0] - 1), (w - 1) / (REFERENCE_SHAPE[1] - 1)
        zones = tuple((round(r * sr), round(c * sc)) for r, c in DEFAULT_ZONES)
    if len(zones) == 0:
        raise MapError("at least one deployment zone is needed")
    offsets = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
    cells = []
    for i, zone in enumerate(zones):
        if len(zone) != 2:
            raise MapError(f"deployment zone {i + 1} is {list(zone)}; a zone is its centre [row, col]")
        r, c = (int(v) for v in zone)
        block = np.array([r, c]) + offsets
        inside = (block[:, 0] >= 0) & (block[:, 0] < h) & (block[:, 1] >= 0) & (block[:, 1] < w)
        if not inside.all() or not grid[block[:, 0], block[:, 1]].all():
            raise MapError(f"deployment zone {i + 1} centred at ({r}, {c}) is not all water on a {h}x{w} map: "
                           f"set benchmark.zones to centres of 3x3 water blocks, e.g. [[{h // 2}, {w // 2}]]")
        cells.append(block)
    nav = torch.as_tensor(grid, device=device)
    water = torch.nonzero(nav).long()
    cell_index = torch.full((h, w), -1, dtype=torch.long, device=device)
    cell_index[water[:, 0], water[:, 1]] = torch.arange(water.shape[0], device=device)
    return Lake(nav, water, cell_index, torch.as_tensor(np.stack(cells), device=device).long())
