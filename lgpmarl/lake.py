"""The lake: the mission grid (square cells of ``cell_m`` metres), water-cell indexing, moves and zones.

Coordinates are (row, col) on the mission grid. The method's distances are given in metres and
turned into cells here, from the grid's cell size: on the shipped 58x38 map (290 m cells, the
paper's pixels) they are exactly the paper's values in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lgpmarl.defaults import REFERENCE_CELL_M
from lgpmarl.maps import MapError, parse_numbers, read_values, to_mask

DATA_DIR = Path(__file__).parent / "data"
#: Maps shipped with the package, by short name.
MAPS = {"58x38": "ypacarai_58x38.csv", "150x121": "ypacarai_150x121.csv"}
#: Cell size in metres of the shipped maps; 150x121 is the same lake with the same water area.
SHIPPED_CELL_M = {"58x38": 290.0, "150x121": 102.4}
#: Deployment-zone centres on the 58x38 map (the paper's Z1-Z3).
DEFAULT_ZONES = ((17, 9), (22, 8), (28, 9))
#: The shipped maps' zones: the paper's, and on 150x121 the same places in metres (the two maps
#: aligned by their water: 150x121 resampled to 290 m overlaps 58x38 best shifted by (3, -3) cells).
SHIPPED_ZONES = {"58x38": DEFAULT_ZONES, "150x121": ((41, 36), (54, 33), (73, 36))}
#: The 8 move directions (d_row, d_col): 0 south, then counter-clockwise as in the paper.
DIRECTIONS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))

__all__ = ["Lake", "MapError", "make_lake", "read_map", "cell_size", "cells", "zone_side", "auto_zones",
           "grid_lake", "MAPS", "REFERENCE_CELL_M", "SHIPPED_CELL_M", "DIRECTIONS"]


def cell_size(map_name: str, cell_m: float | None = None) -> float | None:
    """The cell size in metres: ``cell_m`` if given, else the shipped map's, else None (unknown)."""
    return float(cell_m) if cell_m is not None else SHIPPED_CELL_M.get(str(map_name))


def cells(metres: float, cell_m: float, minimum: int = 1) -> int:
    """A distance in metres as a whole number of cells (at least ``minimum``)."""
    return max(minimum, round(metres / cell_m))


def zone_side(zone_m: float, cell_m: float) -> int:
    """The side in cells of a square deployment zone of ``zone_m`` metres: odd, so it has a centre cell."""
    side = cells(zone_m, cell_m)
    return side if side % 2 else side + 1


def clip_cells(cells: torch.Tensor, shape: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer ``cells`` (..., 2) clamped into a map of ``shape`` (safe to index with), and which were inside it."""
    h, w = shape
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    return torch.stack((cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)), -1), inside


def read_map(source: str | Path = "58x38", water: int | None = None) -> np.ndarray:
    """A navigation map as booleans (True on water): a shipped map's name or a file (see ``maps``)."""
    if str(source) in MAPS:
        text = (DATA_DIR / MAPS[str(source)]).read_text()
        return to_mask(parse_numbers(text, f"package map {source!r}"), f"package map {source!r}", 1)
    if not Path(source).is_file():
        raise MapError(f"map {str(source)!r} is neither a shipped map {sorted(MAPS)} nor a file")
    return to_mask(read_values(source), str(source), water)


@dataclass(frozen=True)
class Lake:
    """The mission grid: a navigation map with its water-cell index, deployment zones and scale.

    Attributes:
        nav: (H, W) bool, True on water.
        water: (n_water, 2) long, the (row, col) of every water cell in row-major order.
        cell_index: (H, W) long, the index of a water cell in ``water``, -1 on land.
        zones: (Z, C, 2) long, the cells of each square deployment zone (C cells each).
        cell_m: the cells' size in metres.
        step: the length of a move along an axis, in cells (the paper's 2 px = 580 m).
        scale: the factor on every distance of the method (``benchmark.scale``): the method's metres,
            given for the paper's lake, are ``scale`` times as long on this one (1 on the paper's lake).
    """

    nav: torch.Tensor
    water: torch.Tensor
    cell_index: torch.Tensor
    zones: torch.Tensor
    cell_m: float = REFERENCE_CELL_M
    step: int = 2
    scale: float = 1.0

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.nav.shape)  # type: ignore[return-value]

    @property
    def n_water(self) -> int:
        return self.water.shape[0]

    @property
    def ref_cells(self) -> float:
        """The paper's 290 m pixel, at this lake's scale, in this grid's cells (1.0 on 58x38): sizes
        defined in pixels scale by it."""
        return REFERENCE_CELL_M * self.scale / self.cell_m

    @property
    def moves(self) -> torch.Tensor:
        """(8, 2) long: the cells each move shifts a vehicle by, in action order."""
        return torch.tensor(DIRECTIONS, device=self.nav.device) * self.step

    def cells(self, metres: float) -> float:
        """A distance of the method, in metres on the paper's lake, in this grid's cells at this lake's
        scale (not rounded)."""
        return metres * self.scale / self.cell_m

    def whole_cells(self, metres: float, minimum: int = 1) -> int:
        """``cells(metres)`` as a whole number of cells (at least ``minimum``)."""
        return cells(metres * self.scale, self.cell_m, minimum)

    def distances_to(self, cells: torch.Tensor) -> torch.Tensor:
        """(..., n_water) Euclidean distances in cells from ``cells`` (..., 2) long to every water cell.

        Exact (integer squares), and computed on demand: nothing of size n_water^2 is kept.
        """
        d = self.water - cells[..., None, :]
        return (d * d).sum(-1).float().sqrt()

    def distances(self) -> torch.Tensor:
        """(n_water, n_water) Euclidean distances between the water cells, in cells."""
        water = self.water.float()
        return torch.cdist(water, water)

    def to(self, device: torch.device | str) -> Lake:
        tensors = (t.to(device) for t in (self.nav, self.water, self.cell_index, self.zones))
        return Lake(*tensors, cell_m=self.cell_m, step=self.step, scale=self.scale)

    @property
    def device(self) -> torch.device:
        return self.nav.device


def grid_lake(mask: np.ndarray, cell_m: float, step: int = 2) -> Lake:
    """A ``Lake`` of a boolean mask without deployment zones (what the field generators need)."""
    nav = torch.as_tensor(np.ascontiguousarray(mask, dtype=bool))
    water = torch.nonzero(nav).long()
    cell_index = torch.full(nav.shape, -1, dtype=torch.long)
    cell_index[water[:, 0], water[:, 1]] = torch.arange(water.shape[0])
    return Lake(nav, water, cell_index, torch.zeros(0, 1, 2, dtype=torch.long), cell_m=float(cell_m), step=step)


def _zone_offsets(side: int) -> np.ndarray:
    half = side // 2
    return np.array([(dr, dc) for dr in range(-half, half + 1) for dc in range(-half, half + 1)])


def _valid_centres(grid: np.ndarray, side: int) -> np.ndarray:
    """(K, 2) centres whose side x side block lies on water inside the map."""
    from scipy import ndimage

    half = side // 2
    full = ndimage.minimum_filter(grid.astype(np.uint8), size=side, mode="constant", cval=0).astype(bool)
    full[:half], full[grid.shape[0] - half:], full[:, :half], full[:, grid.shape[1] - half:] = False, False, False, False
    return np.argwhere(full)


def auto_zones(grid: np.ndarray, side: int, count: int = 3) -> list[list[int]]:
    """``count`` zone centres on water, spread over the lake (deterministic).

    The first is the valid centre deepest inside the lake (farthest from land); each next one is
    the valid centre farthest from those already chosen. Fewer are returned when fewer fit.
    """
    from scipy import ndimage

    centres = _valid_centres(grid, side)
    if len(centres) == 0:
        return []
    depth = ndimage.distance_transform_edt(np.pad(grid, 1))[1:-1, 1:-1][centres[:, 0], centres[:, 1]]
    chosen = [int(depth.argmax())]
    gap = np.linalg.norm(centres - centres[chosen[0]], axis=1)
    while len(chosen) < min(count, len(centres)) and gap.max() > side:
        chosen.append(int(gap.argmax()))
        gap = np.minimum(gap, np.linalg.norm(centres - centres[chosen[-1]], axis=1))
    return [centres[i].tolist() for i in chosen]


def make_lake(
    source: str | Path | np.ndarray = "58x38",
    zones: tuple[tuple[int, int], ...] | list[list[int]] | None = None,
    device: torch.device | str = "cpu",
    cell_m: float = REFERENCE_CELL_M,
    step: int = 2,
    zone_cells: int = 3,
    scale: float = 1.0,
) -> Lake:
    """Build a ``Lake`` from a shipped map name, a file or a boolean/0-1 array (already on the mission grid).

    Without explicit ``zones``, a shipped map (given by name) gets its ``SHIPPED_ZONES``; any other
    map gets zones chosen on water (``auto_zones``). Every cell
    of every zone (``zone_cells`` x ``zone_cells``, odd) must be water.
    """
    if isinstance(source, np.ndarray | torch.Tensor):
        grid = to_mask(np.asarray(source.cpu() if isinstance(source, torch.Tensor) else source, dtype=float),
                       "array", 1)
    else:
        grid = read_map(source, 1 if str(source) in MAPS else None)
    h, w = grid.shape
    if zone_cells < 1 or zone_cells % 2 == 0:
        raise MapError(f"a deployment zone is an odd number of cells wide, got {zone_cells}")
    if zones is None:
        zones = SHIPPED_ZONES.get(str(source)) if isinstance(source, str | Path) else None
        zones = zones or auto_zones(grid, zone_cells)
        if not zones:
            raise MapError(f"no {zone_cells}x{zone_cells} block of the {h}x{w} map is all water, so no deployment "
                           "zone fits: use a finer mission grid (benchmark.cell_m) or smaller zones (benchmark.zone_m)")
    if len(zones) == 0:
        raise MapError("at least one deployment zone is needed")
    offsets = _zone_offsets(zone_cells)
    blocks = []
    for i, zone in enumerate(zones):
        if len(zone) != 2:
            raise MapError(f"deployment zone {i + 1} is {list(zone)}; a zone is its centre [row, col]")
        r, c = (int(v) for v in zone)
        block = np.array([r, c]) + offsets
        inside = (block[:, 0] >= 0) & (block[:, 0] < h) & (block[:, 1] >= 0) & (block[:, 1] < w)
        if not inside.all() or not grid[block[inside, 0], block[inside, 1]].all():
            hint = auto_zones(grid, zone_cells, 1)
            fix = (f"e.g. benchmark.zones=[[{hint[0][0]},{hint[0][1]}]]" if hint else
                   "no block of this map is all water: use a finer mission grid or smaller zones")
            raise MapError(f"deployment zone {i + 1} centred at ({r}, {c}) is not all water on a {h}x{w} map "
                           f"(zones are {zone_cells}x{zone_cells} cells): {fix}")
        blocks.append(block)
    nav = torch.as_tensor(grid, device=device)
    water = torch.nonzero(nav).long()
    cell_index = torch.full((h, w), -1, dtype=torch.long, device=device)
    cell_index[water[:, 0], water[:, 1]] = torch.arange(water.shape[0], device=device)
    return Lake(nav, water, cell_index, torch.as_tensor(np.stack(blocks), device=device).long(),
                cell_m=float(cell_m), step=int(step), scale=float(scale))
