"""A lake from GIS files: a shoreline polygon (GeoJSON, GeoPackage, Shapefile) or a GeoTIFF mask.

The only module that imports GIS libraries, each lazily inside the function that needs it, so the
rest of the project runs without them; a missing one is a ``MapError`` that names the extra to
install (``pip install 'lgpmarl[gis]'``). What reads what:

- ``.geojson``/``.json``: plain ``json``, then shapely (geometry) and pyproj (projection);
- ``.gpkg``: the standard library's ``sqlite3`` and shapely's WKB reader (a GeoPackage is an SQLite
  file whose geometry blobs are a short header then WKB), so no GDAL/OGR build is needed;
- ``.shp``: pyshp (pure Python), its ``.prj`` read by pyproj;
- ``.tif``/``.tiff``: rasterio (a GeoTIFF's transform, CRS, compression and nodata as GDAL reads them).

A polygon is projected into its local UTM zone (from its centroid) and rasterised north-up on
square cells; a GeoTIFF keeps its own projected grid, or is warped to UTM when it is in degrees.
Either way the chart's georeference is a ``ProjectedGrid``: the mission grid's cells share the
chart's outer top-left corner, rows run grid-south and columns grid-east in that CRS.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import math
import sqlite3
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lgpmarl.maps import Chart, MapError, to_mask

EXTRA = "pip install 'lgpmarl[gis]'"
VECTOR = {".geojson": "GeoJSON", ".json": "GeoJSON", ".gpkg": "GeoPackage", ".shp": "Shapefile"}
RASTER = {".tif": "GeoTIFF", ".tiff": "GeoTIFF"}
SUFFIXES = (*VECTOR, *RASTER)
#: The default raster of a polygon: this many cells along its longer extent.
FINE_CELLS = 1024
#: Land cells around a rasterised polygon, so the lake never touches the raster's border.
MARGIN = 2
#: A raster larger than this (cells) is refused: the builder's resampling holds it several times.
MAX_CELLS = 16_000_000
#: Polygon features tagged as land (OpenStreetMap's island tags) are cut out of the water, not added.
LAND_TAGS = {"natural": ("island", "islet"), "place": ("island", "islet")}
WGS84 = "EPSG:4326"
#: Bytes of a GeoPackage geometry blob's envelope, by the indicator in bits 1-3 of its flags.
GPKG_ENVELOPE = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}


def need(module: str, what: str):
    """``module`` imported, or a one-line ``MapError`` naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        package = {"shapefile": "pyshp"}.get(module.split(".")[0], module.split(".")[0])
        raise MapError(f"{what} needs the GIS libraries ({package} is not installed): {EXTRA}") from None


# ------------------------------------------------------------------------------ georeference
@functools.lru_cache(maxsize=16)
def _transformer(src: str, dst: str):
    """A cached pyproj transformer, in (x, y) = (lon, lat) / (easting, northing) order."""
    pyproj = need("pyproj", "a projected georeference")
    return pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(src), pyproj.CRS.from_user_input(dst), always_xy=True)


def _crs_name(crs: str) -> str:
    pyproj = need("pyproj", "a projected georeference")
    return pyproj.CRS.from_user_input(crs).name


@dataclass(frozen=True)
class ProjectedGeoreference:
    """A north-up grid of square ``cell_m`` cells in a projected CRS (metres): cell (0, 0)'s outer
    top-left corner at ``corner`` (easting, northing); rows run grid-south, columns grid-east.

    Plain data (the CRS as a string), so it pickles and prints; transformers are built on use.
    """

    crs: str  # "EPSG:32630", or the file's CRS as WKT
    corner: tuple[float, float]  # (easting, northing) of the grid's outer top-left corner
    cell_m: float

    def to_cells(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(K, 2) nearest (row, col) of points given in degrees (WGS84)."""
        lat, lon = np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64)
        east, north = _transformer(WGS84, self.crs).transform(lon.ravel(), lat.ravel())
        east, north = np.asarray(east).reshape(lat.shape), np.asarray(north).reshape(lat.shape)
        rows = (self.corner[1] - north) / self.cell_m - 0.5
        cols = (east - self.corner[0]) / self.cell_m - 0.5
        return np.rint(np.stack((rows, cols), -1)).astype(np.int64)

    def to_latlon(self, cells: np.ndarray) -> np.ndarray:
        """(..., 2) (lat, lon) in degrees (WGS84) of the centres of ``cells`` (..., 2)."""
        cells = np.asarray(cells, dtype=np.float64)
        east = self.corner[0] + (cells[..., 1] + 0.5) * self.cell_m
        north = self.corner[1] - (cells[..., 0] + 0.5) * self.cell_m
        lon, lat = _transformer(self.crs, WGS84).transform(east.ravel(), north.ravel())
        return np.stack((np.asarray(lat).reshape(east.shape), np.asarray(lon).reshape(east.shape)), -1)

    @property
    def origin(self) -> tuple[float, float]:
        """(lat, lon) of cell (0, 0)'s centre."""
        lat, lon = self.to_latlon(np.zeros(2))
        return float(lat), float(lon)


@dataclass(frozen=True)
class ProjectedGrid:
    """A chart's raster in a projected CRS: ``shape`` cells of ``cell`` = (along rows, along cols) metres,
    its outer top-left corner at ``corner`` (easting, northing), north-up in ``crs``."""

    crs: str
    corner: tuple[float, float]
    cell: tuple[float, float]
    shape: tuple[int, int]

    def mission(self, cell_m: float) -> ProjectedGeoreference:
        """The georeference of the square ``cell_m`` grid resampled from this one (the same outer corner)."""
        if not cell_m > 0:
            raise MapError(f"a mission grid's cells must be > 0 m, got {cell_m}")
        return ProjectedGeoreference(self.crs, self.corner, float(cell_m))

    @property
    def crs_name(self) -> str:
        """The CRS's name, e.g. ``WGS 84 / UTM zone 30N``."""
        return _crs_name(self.crs)


def utm_crs(lon: float, lat: float) -> str:
    """The WGS84 UTM zone's CRS of a point, e.g. ``EPSG:32630`` (north) or ``EPSG:32730`` (south)."""
    zone = min(60, max(1, math.floor((lon + 180.0) / 6.0) + 1))
    return f"EPSG:{(32600 if lat >= 0 else 32700) + zone}"


def utm_name(crs: str) -> str:
    """``UTM 30N (EPSG:32630)`` for a CRS of ``utm_crs``."""
    code = int(crs.split(":")[1])
    return f"UTM {code % 100}{'N' if code < 32700 else 'S'} ({crs})"


# ------------------------------------------------------------------------------ reading
def read_chart(path: str | Path, water: int | None = None, fine_m: float | None = None) -> Chart:
    """A lake from a GIS file: a shoreline polygon rasterised in UTM, or a GeoTIFF mask.

    Polygon files (``.geojson``/``.json``, ``.gpkg``, ``.shp``): the union of the file's polygons
    (islands as holes; polygon features tagged ``natural``/``place`` = ``island``/``islet`` are cut
    out), in WGS84 lon/lat unless the file declares another CRS, rasterised on square cells of
    ``fine_m`` metres (default: the longer extent / 1024) by cell centres; ``water`` does not apply.
    ``.tif``/``.tiff``: a one-band 0/1 GeoTIFF read with ``to_mask``'s ``water`` convention (nodata
    is land); north-up in a projected CRS in metres, or in degrees and then warped to UTM on square
    cells (``fine_m``, default GDAL's suggestion). A rotated grid is refused.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise MapError(f"{path}: {suffix or 'no suffix'} is not a GIS file lgpmarl reads; use .geojson/.json, .gpkg "
                       "or .shp (a shoreline polygon), or .tif (a GeoTIFF mask)")
    if not path.is_file():
        raise MapError(f"map {str(path)!r} is not a file")
    if fine_m is not None and not fine_m > 0:
        raise MapError(f"{path}: the raster's cells must be > 0 m, got fine_m={fine_m}")
    if suffix in RASTER:
        return _geotiff(path, water, fine_m)
    kind = VECTOR[suffix]
    need("shapely", f"reading a {kind} ({path.name})")
    need("pyproj", f"reading a {kind} ({path.name})")
    features, crs = {"GeoJSON": _geojson, "GeoPackage": _geopackage, "Shapefile": _shapefile}[kind](path)
    return _polygon_chart(path, kind, features, crs, fine_m)


def _shape(path: Path, geometry, where: str):
    """A shapely geometry from a GeoJSON-like mapping; a malformed one names ``where``."""
    import shapely.geometry

    if geometry is None:
        return None
    try:
        return shapely.geometry.shape(geometry)
    except Exception as err:  # shapely raises several types (GEOS, ValueError, KeyError...) on malformed input
        raise MapError(f"{path}: {where} is not a valid geometry ({str(err)[:80] or type(err).__name__})") from None


def _geojson(path: Path) -> tuple[list, str | None]:
    """(geometry, properties) of every feature of a GeoJSON file, and its declared CRS (None: WGS84)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text file; a GeoJSON file is UTF-8 JSON") from None
    except json.JSONDecodeError as err:
        raise MapError(f"{path} line {err.lineno}, column {err.colno}: not valid JSON ({err.msg})") from None
    if not isinstance(data, dict) or "type" not in data:
        raise MapError(f"{path}: not a GeoJSON object (a FeatureCollection, a Feature or a geometry with a \"type\")")
    crs = None
    if isinstance(data.get("crs"), dict):  # GeoJSON 2008's named CRS (RFC 7946 dropped it: WGS84 only)
        name = (data["crs"].get("properties") or {}).get("name")
        if data["crs"].get("type") != "name" or not isinstance(name, str):
            raise MapError(f"{path}: its \"crs\" member is not a named CRS; re-export the file in WGS84 (EPSG:4326)")
        crs = name
    kind = data["type"]
    if kind == "FeatureCollection":
        feats = data.get("features")
        if not isinstance(feats, list):
            raise MapError(f"{path}: the FeatureCollection has no \"features\" list")
    elif kind == "Feature":
        feats = [data]
    else:
        feats = [{"type": "Feature", "geometry": data, "properties": {}}]
    out = []
    for i, feat in enumerate(feats):
        if not isinstance(feat, dict) or "geometry" not in feat:
            raise MapError(f"{path}: feature {i} is not a GeoJSON Feature (no \"geometry\")")
        out.append((_shape(path, feat["geometry"], f"feature {i}'s geometry"), feat.get("properties") or {}))
    return out, crs


def _geopackage(path: Path) -> tuple[list, str | None]:
    """(geometry, properties) of the features of a GeoPackage's polygon layer, and its CRS.

    Read with sqlite3: each geometry blob is ``GP``, a version, flags, the srs id and an optional
    envelope, then standard WKB (GeoPackage 1.x, section 2.1.3).
    """
    import shapely

    try:
        con = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True)
    except sqlite3.Error as err:
        raise MapError(f"{path}: cannot be opened as a GeoPackage ({err})") from None
    try:
        try:
            layers = con.execute("SELECT c.table_name, g.column_name, g.srs_id FROM gpkg_contents c JOIN "
                                 "gpkg_geometry_columns g ON g.table_name = c.table_name "
                                 "WHERE c.data_type = 'features'").fetchall()
        except sqlite3.DatabaseError as err:
            raise MapError(f"{path}: not a GeoPackage (an SQLite file with gpkg_contents and gpkg_geometry_columns): "
                           f"{err}") from None
        found = []
        for table, column, srs_id in layers:
            cur = con.execute(f'SELECT * FROM "{table.replace(chr(34), chr(34) * 2)}"')
            names = [d[0] for d in cur.description]
            feats = []
            for n, row in enumerate(cur, 1):
                record = dict(zip(names, row, strict=True))
                blob = record.pop(column)
                if blob is None:
                    continue
                wkb = _gpkg_wkb(path, table, n, bytes(blob))
                if wkb is None:
                    continue
                try:
                    geom = shapely.from_wkb(wkb)
                except Exception as err:  # GEOS's WKB reader on a corrupt blob
                    raise MapError(f"{path}: layer {table!r} feature {n} is not valid WKB ({str(err)[:80]})") from None
                feats.append((geom, record))
            if any(g.geom_type in ("Polygon", "MultiPolygon") for g, _ in feats):
                found.append((table, srs_id, feats))
        if len(found) > 1:
            raise MapError(f"{path}: {len(found)} polygon layers ({', '.join(repr(t) for t, _, _ in found)}); keep the "
                           "lake's shoreline alone in the file")
        if not found:
            return [], None
        table, srs_id, feats = found[0]
        crs = _gpkg_crs(con, path, srs_id)
    finally:
        con.close()
    return feats, crs


def _gpkg_wkb(path: Path, table: str, n: int, blob: bytes) -> bytes | None:
    """The WKB of a GeoPackage geometry blob (None: an empty geometry)."""
    where = f"{path}: layer {table!r} feature {n}"
    if len(blob) < 8 or blob[:2] != b"GP":
        raise MapError(f"{where}: not a GeoPackage geometry (no 'GP' header)")
    flags = blob[3]
    if flags & 0x20:
        raise MapError(f"{where}: an extended (non-standard) GeoPackage geometry; save the layer as plain polygons")
    if flags & 0x10:
        return None
    envelope = GPKG_ENVELOPE.get((flags >> 1) & 0x07)
    if envelope is None:
        raise MapError(f"{where}: invalid envelope code {(flags >> 1) & 0x07} in the geometry header")
    return blob[8 + envelope:]


def _gpkg_crs(con: sqlite3.Connection, path: Path, srs_id: int) -> str | None:
    """The layer's CRS as pyproj reads it (None: undefined, then taken as WGS84 lon/lat if it fits)."""
    row = con.execute("SELECT organization, organization_coordsys_id, definition FROM gpkg_spatial_ref_sys "
                      "WHERE srs_id = ?", (srs_id,)).fetchone()
    if row is None or srs_id in (-1, 0):
        return None
    org, code, definition = row
    if str(org).upper() == "EPSG" and code and int(code) > 0:
        return f"EPSG:{int(code)}"
    if definition and definition.strip().lower() != "undefined":
        return definition
    raise MapError(f"{path}: the layer's spatial reference {srs_id} has no definition; set its CRS (e.g. EPSG:4326)")


def _shapefile(path: Path) -> tuple[list, str | None]:
    """(geometry, properties) of a Shapefile's shapes, and the CRS of its ``.prj`` (None: none beside it)."""
    shapefile = need("shapefile", f"reading a Shapefile ({path.name})")
    try:
        reader = shapefile.Reader(str(path), encodingErrors="replace")
    except (shapefile.ShapefileException, OSError, struct.error, ValueError) as err:
        raise MapError(f"{path}: not a readable Shapefile ({str(err)[:80]})") from None
    with reader:
        try:
            shapes = reader.shapes()
        except (shapefile.ShapefileException, OSError, struct.error, ValueError, IndexError) as err:
            raise MapError(f"{path}: not a readable Shapefile ({str(err)[:80]})") from None
        try:
            records = [r.as_dict() for r in reader.records()]
        except (shapefile.ShapefileException, OSError, struct.error, ValueError, AttributeError):
            records = []  # no (or an unreadable) .dbf: the attributes only say which polygons are islands
    records += [{}] * (len(shapes) - len(records))
    feats = []
    for i, (shape, props) in enumerate(zip(shapes, records, strict=False)):
        if shape.shapeType == shapefile.NULL:
            continue
        feats.append((_shape(path, shape.__geo_interface__, f"shape {i}"), props))
    prj = next((p for p in (path.with_suffix(".prj"), path.with_suffix(".PRJ")) if p.is_file()), None)
    return feats, None if prj is None else prj.read_text(errors="replace")


def _polygon_chart(path: Path, kind: str, features: list, crs: str | None, fine_m: float | None) -> Chart:
    """Union the polygons, project them to their UTM zone and rasterise them north-up."""
    import pyproj
    import shapely

    water, land, other = [], [], set()
    for geom, props in features:
        if geom is None or geom.is_empty:
            continue
        parts = _polygons(geom)
        if not parts:
            other.add(geom.geom_type)
            continue
        tagged = any(str(props.get(k, "")).lower() in v for k, v in LAND_TAGS.items())
        (land if tagged else water).extend(parts)
    if not water:
        found = f" (it holds {', '.join(sorted(other))})" if other else ""
        raise MapError(f"{path}: no polygon in the {kind}{found}; a lake is the closed polygon of its shoreline, "
                       "islands as holes")
    try:
        src = pyproj.CRS.from_user_input(crs or WGS84)
    except pyproj.exceptions.CRSError:
        raise MapError(f"{path}: its CRS {crs[:60]!r} is not one pyproj knows; re-export the file in WGS84 "
                       "(EPSG:4326)") from None
    lake = shapely.union_all([shapely.make_valid(p) for p in water])
    if land:
        lake = lake.difference(shapely.union_all([shapely.make_valid(p) for p in land]))
    lake = shapely.MultiPolygon(_polygons(lake)) if lake.geom_type not in ("Polygon", "MultiPolygon") else lake
    if src.is_geographic:
        west, south, east, north = lake.bounds
        if not (-180 <= west <= east <= 180 and -90 <= south <= north <= 90):
            raise MapError(f"{path}: coordinates such as ({west:g}, {south:g}) are not lon,lat degrees; declare the "
                           "file's CRS or re-export it in WGS84 (EPSG:4326)")
    centre = lake.representative_point()
    lon, lat = _transformer(src.to_wkt(), WGS84).transform(centre.x, centre.y)
    utm = utm_crs(lon, lat)
    to_utm = _transformer(src.to_wkt(), utm)
    projected = shapely.transform(lake, lambda xy: np.column_stack(to_utm.transform(xy[:, 0], xy[:, 1])))
    if not projected.area > 0:
        raise MapError(f"{path}: the polygon has no area")
    mask, corner, fine = _rasterise(path, projected, fine_m)
    if not mask.any():
        raise MapError(f"{path}: the polygon ({projected.area:.3g} m2) covers no cell centre of {fine:g} m; use a "
                       "smaller fine_m")
    holes = sum(len(p.interiors) for p in _polygons(projected))
    source = f"a {kind} polygon with {holes} island(s), rasterised on {fine:.3g} m cells in {utm_name(utm)}"
    return Chart(mask, (fine, fine), ProjectedGrid(utm, corner, (fine, fine), mask.shape), source)


def _polygons(geom) -> list:
    """The polygons of a geometry (those inside a collection too); lines and points are dropped."""
    if geom.geom_type == "Polygon":
        return [geom]
    if geom.geom_type in ("MultiPolygon", "GeometryCollection"):
        return [p for g in geom.geoms for p in _polygons(g)]
    return []


def _rasterise(path: Path, geom, fine_m: float | None) -> tuple[np.ndarray, tuple[float, float], float]:
    """(mask, outer top-left corner, cell) of ``geom`` (metres) on square cells, True where a cell's centre is inside."""
    import shapely

    west, south, east, north = geom.bounds
    fine = float(fine_m) if fine_m is not None else max(east - west, north - south) / FINE_CELLS
    # An extent that is a whole number of cells (up to rounding) takes no extra row or column.
    h = math.ceil((north - south) / fine - 1e-6) + 2 * MARGIN
    w = math.ceil((east - west) / fine - 1e-6) + 2 * MARGIN
    if h * w > MAX_CELLS:
        raise MapError(f"{path}: {h}x{w} cells of {fine:g} m is too fine a raster (at most {MAX_CELLS:,} cells); use "
                       f"cells of at least {fine * math.sqrt(h * w / MAX_CELLS):.3g} m")
    corner = (west - MARGIN * fine, north + MARGIN * fine)
    shapely.prepare(geom)
    x = corner[0] + (np.arange(w) + 0.5) * fine
    mask = np.zeros((h, w), dtype=bool)
    for r0 in range(0, h, 256):  # blocks of rows: no (H, W) coordinate arrays for a large raster
        y = corner[1] - (np.arange(r0, min(h, r0 + 256)) + 0.5) * fine
        mask[r0:r0 + len(y)] = shapely.contains_xy(geom, x[None, :], y[:, None])
    return mask, corner, fine


def _geotiff(path: Path, water: int | None, fine_m: float | None) -> Chart:
    """A one-band 0/1 GeoTIFF as a chart, in its projected CRS (north-up) or warped from degrees to UTM."""
    what = f"reading a GeoTIFF ({path.name})"
    rasterio = need("rasterio", what)
    pyproj = need("pyproj", what)
    with _quiet(rasterio):
        try:
            ds = rasterio.open(path)
        except rasterio.errors.RasterioIOError as err:
            raise MapError(f"{path}: not a readable GeoTIFF ({str(err)[:80]})") from None
        with ds:
            if ds.count != 1:
                raise MapError(f"{path}: {ds.count} bands; a mask is one band of 0/1 values")
            if ds.crs is None:
                raise MapError(f"{path}: no CRS (a plain TIFF?); give a GeoTIFF, or a .png/.npy mask with "
                               "benchmark.map_cell_m")
            t, crs, shape = ds.transform, pyproj.CRS.from_wkt(ds.crs.to_wkt()), (ds.height, ds.width)
            band = ds.read(1, masked=True)
            bounds = ds.bounds
    if t.b or t.d:
        raise MapError(f"{path}: the grid is rotated or sheared (transform {tuple(round(v, 6) for v in t[:6])}); "
                       "warp it north-up first (e.g. gdalwarp)")
    land = 1.0 if water == 0 else 0.0
    values = np.where(np.ma.getmaskarray(band), land, np.ma.getdata(band).astype(float))
    mask = to_mask(values, str(path), water)
    if crs.is_geographic:
        return _warp(path, mask, t, crs, bounds, fine_m)
    unit = crs.axis_info[0] if crs.axis_info else None
    if unit is None or abs(unit.unit_conversion_factor - 1.0) > 1e-9:
        raise MapError(f"{path}: its CRS {crs.name!r} is in {unit.unit_name if unit else 'unknown units'}, not "
                       "metres; reproject it to a metric CRS (e.g. its UTM zone)")
    if t.a < 0:  # columns running west: flip to east
        mask, corner_x = mask[:, ::-1], t.c + t.a * shape[1]
    else:
        corner_x = t.c
    if t.e > 0:  # rows running north: flip to south
        mask, corner_y = mask[::-1], t.f + t.e * shape[0]
    else:
        corner_y = t.f
    cell = (abs(t.e), abs(t.a))
    code = crs.to_epsg()
    name = f"EPSG:{code}" if code else crs.to_wkt()
    grid = ProjectedGrid(name, (float(corner_x), float(corner_y)), cell, mask.shape)
    size = f"{cell[0]:g} m" if cell[0] == cell[1] else f"{cell[0]:g} x {cell[1]:g} m"
    return Chart(np.ascontiguousarray(mask), cell, grid, f"a GeoTIFF mask of {size} cells in {crs.name}")


def _warp(path: Path, mask: np.ndarray, t, crs, bounds, fine_m: float | None) -> Chart:
    """A mask in degrees warped to its UTM zone on square cells (nearest neighbour; outside the file is land)."""
    warp = need("rasterio.warp", f"reading a GeoTIFF ({path.name})")
    from rasterio.crs import CRS

    lon, lat = (bounds.left + bounds.right) / 2, (bounds.bottom + bounds.top) / 2
    utm = utm_crs(lon, lat)
    src, dst = CRS.from_wkt(crs.to_wkt()), CRS.from_user_input(utm)
    h, w = mask.shape
    if fine_m is None:  # GDAL's suggestion keeps about as many cells; make them square
        suggested, _, _ = warp.calculate_default_transform(src, dst, w, h, *bounds)
        fine_m = min(abs(suggested.a), abs(suggested.e))
    out_t, out_w, out_h = warp.calculate_default_transform(src, dst, w, h, *bounds, resolution=(fine_m, fine_m))
    if out_w * out_h > MAX_CELLS:
        raise MapError(f"{path}: warped to {fine_m:g} m cells it would be {out_h}x{out_w} cells (at most "
                       f"{MAX_CELLS:,}); use a larger fine_m")
    out = np.zeros((out_h, out_w), dtype=np.uint8)
    warp.reproject(mask.astype(np.uint8), out, src_transform=t, src_crs=src, dst_transform=out_t, dst_crs=dst,
                   resampling=warp.Resampling.nearest)
    cell = (abs(out_t.e), abs(out_t.a))
    grid = ProjectedGrid(utm, (float(out_t.c), float(out_t.f)), cell, out.shape)
    return Chart(out.astype(bool), cell, grid, f"a GeoTIFF mask in degrees, warped to {fine_m:.3g} m cells in {utm_name(utm)}")


@contextlib.contextmanager
def _quiet(rasterio):
    """Silence rasterio's NotGeoreferencedWarning: a missing CRS is refused with our own line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        yield


__all__ = ["read_chart", "ProjectedGrid", "ProjectedGeoreference", "utm_crs", "EXTRA", "SUFFIXES"]
