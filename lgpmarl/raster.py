"""The lake on pixels of a fixed size in metres: what the window observation is drawn on.

A policy that sees the lake through pixels of ``pixel_m`` metres (the paper's 290 m by default)
sees the same picture of the same water at any grid resolution, and a frame of a fixed number of
pixels covers the same metres on any lake. ``Raster`` maps a mission grid onto such pixels:

- every grid cell belongs to the pixel that holds its centre; a pixel that holds no cell centre
  (grids coarser than the pixel) takes the cell that holds the pixel's centre;
- a pixel's value is the mean over its water cells, its ``water`` the fraction of its cells on
  water; pixels with no water cell are land;
- a vehicle is drawn at the pixel of its cell.

Pooling is one ``index_add`` over the water cells: its cost and the pooled state's size grow
with the lake's area in pixels, not with its cells.
"""

from __future__ import annotations

import math

import torch

from lgpmarl.defaults import REFERENCE_CELL_M
from lgpmarl.lake import Lake


class Raster:
    """``lake`` on square pixels of ``pixel_m`` metres at the lake's scale (``pixel_m * lake.scale``: a
    lake's view has the paper's proportions whatever its size).

    Attributes:
        shape: (rows, cols) of the raster.
        water: (n_pixels, 2) long, the (row, col) of every pixel that holds water, row-major.
        water_fraction: (n_pixels,) the fraction of each of those pixels' cells on water.
    """

    def __init__(self, lake: Lake, pixel_m: float = REFERENCE_CELL_M):
        if not pixel_m > 0:
            raise ValueError(f"pixel_m must be > 0, got {pixel_m!r}")
        self.lake, self.paper_pixel_m = lake, float(pixel_m)
        self.pixel_m = self.paper_pixel_m * lake.scale  # metres on this lake
        h, w = lake.shape
        dev = lake.device
        scale = lake.cell_m / self.pixel_m  # pixels per cell
        rows, cols = _pixel_of(torch.arange(h), scale), _pixel_of(torch.arange(w), scale)
        self.shape = (int(rows[-1]) + 1, int(cols[-1]) + 1)
        hp, wp = self.shape
        # Every cell's pixel (by its centre), then the pixels no centre falls in (by theirs).
        pixel_of_cell = (rows[:, None] * wp + cols[None, :]).reshape(-1)
        cell = torch.arange(h * w)
        empty = torch.bincount(pixel_of_cell, minlength=hp * wp) == 0
        if empty.any():
            lone = empty.nonzero()[:, 0]
            r = _cell_of(lone // wp, scale, h)
            c = _cell_of(lone % wp, scale, w)
            pixel_of_cell_pairs, cell_pairs = torch.cat((pixel_of_cell, lone)), torch.cat((cell, r * w + c))
        else:
            pixel_of_cell_pairs, cell_pairs = pixel_of_cell, cell
        wet = lake.nav.reshape(-1).cpu()[cell_pairs]
        total = torch.bincount(pixel_of_cell_pairs, minlength=hp * wp).float()
        wet_count = torch.bincount(pixel_of_cell_pairs, weights=wet.float(), minlength=hp * wp)
        is_water = wet_count > 0
        index = torch.full((hp * wp,), -1, dtype=torch.long)
        index[is_water] = torch.arange(int(is_water.sum()))
        flat_water = is_water.nonzero()[:, 0]
        self.water = torch.stack((flat_water // wp, flat_water % wp), -1).to(dev)
        self.water_fraction = (wet_count / total)[is_water].to(dev)
        # Pooling pairs: (pixel, water cell, 1 / the pixel's water cells).
        pair_pixel = index[pixel_of_cell_pairs[wet]]
        pair_cell = lake.cell_index.reshape(-1).cpu()[cell_pairs[wet]]
        self._pair_pixel, self._pair_cell = pair_pixel.to(dev), pair_cell.to(dev)
        self._pair_weight = (1.0 / wet_count[is_water])[pair_pixel].to(dev)
        self._pixel_rc = torch.stack((rows[:, None].expand(h, w), cols[None, :].expand(h, w)), -1).reshape(-1, 2).to(dev)
        self._views: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}

    @property
    def n_pixels(self) -> int:
        """Pixels that hold water: the length of a pooled state."""
        return self.water.shape[0]

    def pool(self, values: torch.Tensor) -> torch.Tensor:
        """(..., n_water) per-cell values -> (..., n_pixels) per-pixel means over their water cells."""
        lead = values.shape[:-1]
        flat = values.reshape(-1, values.shape[-1])
        out = torch.zeros(flat.shape[0], self.n_pixels, dtype=flat.dtype, device=flat.device)
        out.index_add_(1, self._pair_pixel, flat[:, self._pair_cell] * self._pair_weight.to(flat.dtype))
        return out.reshape(*lead, self.n_pixels)

    def whole_lake(self, side: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The whole lake in a ``side`` x ``side`` view, built once per side.

        Returns (where, count, water): each water pixel's flat view index (n_pixels,), the water
        pixels each view pixel merges (side * side,) and its water fraction (``coarse_water``).
        """
        if side not in self._views:
            where = coarse_index(self.shape, self.water, side)
            count = torch.zeros(side * side, device=where.device).index_add_(
                0, where, torch.ones_like(where, dtype=torch.float))
            self._views[side] = (where, count, coarse_water(self, side))
        return self._views[side]

    def pixels(self, cells: torch.Tensor) -> torch.Tensor:
        """(..., 2) long grid cells -> (..., 2) long raster pixels."""
        w = self.lake.shape[1]
        return self._pixel_rc[cells[..., 0] * w + cells[..., 1]]

    def to(self, device: torch.device | str) -> Raster:
        return self if self.water.device == torch.device(device) else Raster(self.lake.to(device), self.paper_pixel_m)


class RasterBank:
    """The rasters of several lakes padded to common sizes: a learner that replays missions flown on many
    lakes draws each transition on its own lake's pixels, in one batch (``observation.render_window``
    with ``lakes``).

    Each lake's tensors are padded past its own length: pixels with no water that lie off every window
    and count in no view pixel, grid cells beyond its shape. A pooled map of lake k is padded with
    zeros to ``n_pixels`` (``pad``).

    Args:
        rasters: the lakes' rasters (index k is lake k of the bank).
        side: the window's pixels along a side (``window_side``).
    """

    #: Where a padded pixel lies: off every window (a window is at most 401 pixels wide) and every raster.
    OFF = -(2**20)

    def __init__(self, rasters: list[Raster], side: int):
        if not rasters:
            raise ValueError("a raster bank needs at least one lake")
        k, size = len(rasters), side * side
        self.side, self.rasters = side, list(rasters)
        self.n_pixels = max(r.n_pixels for r in rasters)
        self.cells = max(r.lake.shape[0] * r.lake.shape[1] for r in rasters)
        dev = rasters[0].water.device
        self.water = torch.full((k, self.n_pixels, 2), self.OFF, dtype=torch.long, device=dev)
        self.water_fraction = torch.zeros(k, self.n_pixels, device=dev)
        self.where = torch.full((k, self.n_pixels), size, dtype=torch.long, device=dev)  # padding: a spare slot
        self.count = torch.zeros(k, size, device=dev)
        self.wet = torch.zeros(k, size, device=dev)
        self.shape = torch.tensor([r.shape for r in rasters], dtype=torch.long, device=dev)
        self.width = torch.tensor([r.lake.shape[1] for r in rasters], dtype=torch.long, device=dev)
        self.pixel_rc = torch.zeros(k, self.cells, 2, dtype=torch.long, device=dev)
        for i, r in enumerate(rasters):
            p = r.n_pixels
            where, count, wet = r.whole_lake(side)
            self.water[i, :p], self.water_fraction[i, :p] = r.water, r.water_fraction.float()
            self.where[i, :p], self.count[i], self.wet[i] = where, count, wet
            self.pixel_rc[i, : r._pixel_rc.shape[0]] = r._pixel_rc

    def __len__(self) -> int:
        return len(self.rasters)

    def pad(self, lake: int, pooled: torch.Tensor) -> torch.Tensor:
        """(..., n_pixels of lake ``lake``) -> (..., ``n_pixels``), zeros after the lake's own."""
        if pooled.shape[-1] != self.rasters[lake].n_pixels:
            raise ValueError(f"lake {lake} of the bank has {self.rasters[lake].n_pixels} pixels, got maps of {pooled.shape[-1]}")
        return torch.nn.functional.pad(pooled, (0, self.n_pixels - pooled.shape[-1]))

    def pixels(self, cells: torch.Tensor, lakes: torch.Tensor) -> torch.Tensor:
        """(M, ..., 2) long grid cells of missions on lakes ``lakes`` (M,) -> their raster pixels."""
        k = lakes.reshape(-1, *([1] * (cells.ndim - 2)))
        return self.pixel_rc[k, cells[..., 0] * self.width[k] + cells[..., 1]]

    def to(self, device: torch.device | str) -> RasterBank:
        if self.water.device == torch.device(device):
            return self
        return RasterBank([r.to(device) for r in self.rasters], self.side)


def _pixel_of(index: torch.Tensor, scale: float) -> torch.Tensor:
    """The pixel holding the centre of cells ``index`` along one axis (``scale`` pixels per cell)."""
    return torch.floor((index.double() + 0.5) * scale + 1e-9).long()


def _cell_of(pixel: torch.Tensor, scale: float, size: int) -> torch.Tensor:
    """The cell holding the centre of ``pixel`` along one axis (of ``size`` cells)."""
    return torch.floor((pixel.double() + 0.5) / scale).long().clamp(0, size - 1)


def window_side(window_m: float, pixel_m: float) -> int:
    """Pixels along a side of a window of radius ``window_m`` (odd: the vehicle sits at its centre)."""
    return 2 * max(1, round(window_m / pixel_m)) + 1


def coarse_index(shape: tuple[int, int] | torch.Tensor, pixels: torch.Tensor, side: int) -> torch.Tensor:
    """Flat index of raster ``pixels`` (..., 2) in a ``side`` x ``side`` view of a raster of ``shape``.

    The raster is shrunk by one factor along both axes (its aspect kept) to fit the view, never
    enlarged, and centred in it. ``shape`` may be a (M, 2) tensor, one raster per leading row of ``pixels``.
    """
    if isinstance(shape, torch.Tensor):
        lead = (-1, *([1] * (pixels.ndim - 2)))
        hp, wp = (shape[:, i].reshape(lead).double() for i in (0, 1))
        factor = torch.clamp_min(torch.maximum(hp, wp) / side, 1.0)
        r0 = torch.div(side - (torch.floor((hp - 1) / factor) + 1), 2, rounding_mode="floor")
        c0 = torch.div(side - (torch.floor((wp - 1) / factor) + 1), 2, rounding_mode="floor")
        r = torch.floor(pixels[..., 0].double() / factor) + r0
        c = torch.floor(pixels[..., 1].double() / factor) + c0
        return (r * side + c).long()
    hp, wp = shape
    factor = max(1.0, max(hp, wp) / side)
    r = torch.floor(pixels[..., 0].double() / factor).long()
    c = torch.floor(pixels[..., 1].double() / factor).long()
    r0 = (side - (math.floor((hp - 1) / factor) + 1)) // 2
    c0 = (side - (math.floor((wp - 1) / factor) + 1)) // 2
    return (r + r0) * side + (c + c0)


def coarse_water(raster: Raster, side: int) -> torch.Tensor:
    """(side * side,) the fraction of each view pixel's area on water (the raster's land pixels count)."""
    hp, wp = raster.shape
    dev = raster.water.device
    every = torch.cartesian_prod(torch.arange(hp, device=dev), torch.arange(wp, device=dev))
    area = torch.zeros(side * side, device=dev).index_add_(
        0, coarse_index(raster.shape, every, side), torch.ones(hp * wp, device=dev))
    wet = torch.zeros(side * side, device=dev).index_add_(
        0, coarse_index(raster.shape, raster.water, side), raster.water_fraction.float())
    return wet / area.clamp_min(1)


__all__ = ["Raster", "RasterBank", "window_side", "coarse_index", "coarse_water"]
