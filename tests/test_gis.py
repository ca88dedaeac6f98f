"""Lakes from GIS files: shoreline polygons (GeoJSON, Shapefile, GeoPackage) and GeoTIFF masks in UTM.

The fixtures are written here with the GIS libraries themselves: a 400 x 200 m elliptic lake with an
island near lat 37.42, lon -6.0, built in UTM 30N metres and stored in WGS84 lon/lat.
"""

from __future__ import annotations

import json
import pickle
import sqlite3
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyproj
import pytest
import shapely

from lgpmarl import gis
from lgpmarl.maps import Chart, MapError, islands, resample

pytestmark = pytest.mark.usefixtures("one_thread")

ROOT = Path(__file__).resolve().parents[1]
UTM = "EPSG:32630"
TO_UTM = pyproj.Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
TO_LONLAT = pyproj.Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
#: The lake's centre, and the island's centre 60 m east of it (both in lat, lon).
CENTRE = (37.42, -5.995)
EAST0, NORTH0 = TO_UTM.transform(CENTRE[1], CENTRE[0])
ISLAND = TO_LONLAT.transform(EAST0 + 60.0, NORTH0)[::-1]


def ellipse(east: float, north: float, a: float, b: float, n: int = 180, clockwise: bool = False) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    t = t[::-1] if clockwise else t
    return np.column_stack((east + a * np.cos(t), north + b * np.sin(t)))


def lake_utm() -> shapely.Polygon:
    """400 m east-west, 200 m north-south, an island of 60 x 40 m (a hole) 60 m east of the centre."""
    return shapely.Polygon(ellipse(EAST0, NORTH0, 200, 100), [ellipse(EAST0 + 60, NORTH0, 30, 20, clockwise=True)])


def lonlat(geom):
    return shapely.transform(geom, lambda xy: np.column_stack(TO_LONLAT.transform(xy[:, 0], xy[:, 1])))


def rings(poly) -> list[list[list[float]]]:
    return [np.asarray(r.coords).tolist() for r in (poly.exterior, *poly.interiors)]


def geodesic_area(poly) -> float:
    """The polygon's area on the ellipsoid (m^2): independent of any projection."""
    return abs(pyproj.Geod(ellps="WGS84").geometry_area_perimeter(poly)[0])


def write_geojson(path: Path, poly, crs: str | None = None, extra: list | None = None) -> Path:
    feats = [{"type": "Feature", "properties": {"name": "lake", "natural": "water"},
              "geometry": {"type": "Polygon", "coordinates": rings(poly)}},
             {"type": "Feature", "properties": {"name": "jetty"},  # a point feature: not water, ignored
              "geometry": {"type": "Point", "coordinates": list(poly.exterior.coords[0])}}]
    data = {"type": "FeatureCollection", "features": feats + (extra or [])}
    if crs:
        data["crs"] = {"type": "name", "properties": {"name": crs}}
    path.write_text(json.dumps(data))
    return path


def write_shapefile(path: Path, poly, epsg: int = 4326) -> Path:
    import shapefile

    with shapefile.Writer(str(path), shapeType=shapefile.POLYGON) as w:
        w.field("name", "C")
        # A Shapefile's outer rings run clockwise, its holes counter-clockwise: GeoJSON's (orient's) reversed.
        w.poly([r[::-1] for r in rings(shapely.geometry.polygon.orient(poly))])
        w.record("lake")
    path.with_suffix(".prj").write_text(pyproj.CRS.from_epsg(epsg).to_wkt("WKT1_ESRI"))
    return path


def write_geopackage(path: Path, poly, srs_id: int = 4326) -> Path:
    """A minimal GeoPackage as the spec lays it out (the tables GDAL reads), with an envelope on the blob."""
    crs = pyproj.CRS.from_epsg(srs_id)
    con = sqlite3.connect(path)
    con.executescript("""
        CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY, organization TEXT,
            organization_coordsys_id INTEGER, definition TEXT, description TEXT);
        CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT, identifier TEXT, description TEXT,
            last_change TEXT, min_x REAL, min_y REAL, max_x REAL, max_y REAL, srs_id INTEGER);
        CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, geometry_type_name TEXT,
            srs_id INTEGER, z TINYINT, m TINYINT);
        CREATE TABLE lake (fid INTEGER PRIMARY KEY, geom BLOB, name TEXT);
        CREATE TABLE quays (fid INTEGER PRIMARY KEY, geom BLOB);
    """)
    con.execute("INSERT INTO gpkg_spatial_ref_sys VALUES (?, ?, 'EPSG', ?, ?, '')", (crs.name, srs_id, srs_id, crs.to_wkt()))
    for table, kind in (("lake", "POLYGON"), ("quays", "POINT")):
        con.execute("INSERT INTO gpkg_contents VALUES (?, 'features', ?, '', '', 0, 0, 0, 0, ?)", (table, table, srs_id))
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', ?, ?, 0, 0)", (table, kind, srs_id))

    def blob(geom) -> bytes:
        x0, y0, x1, y1 = geom.bounds
        # 'GP', version 0, flags: little-endian (bit 0), a 32-byte xy envelope (code 1 in bits 1-3).
        return b"GP" + bytes([0, 0b011]) + struct.pack("<i4d", srs_id, x0, x1, y0, y1) + shapely.to_wkb(geom)

    con.execute("INSERT INTO lake VALUES (1, ?, 'lake')", (blob(poly),))
    con.execute("INSERT INTO quays VALUES (1, ?)", (blob(shapely.Point(poly.exterior.coords[0])),))
    con.commit()
    con.close()
    return path


def write_tif(path: Path, values: np.ndarray, crs: str, transform) -> Path:
    import rasterio

    with rasterio.open(path, "w", driver="GTiff", height=values.shape[0], width=values.shape[1], count=1,
                       dtype="uint8", crs=crs, transform=transform) as ds:
        ds.write(values.astype("uint8"), 1)
    return path


def polygon_file(tmp_path: Path, kind: str) -> Path:
    poly = lonlat(lake_utm())
    return {"geojson": lambda: write_geojson(tmp_path / "lake.geojson", poly),
            "shp": lambda: write_shapefile(tmp_path / "lake.shp", poly),
            "gpkg": lambda: write_geopackage(tmp_path / "lake.gpkg", poly)}[kind]()


def cell_of(georef, lat: float, lon: float, shape: tuple[int, int]) -> tuple[int, int]:
    """The cell of a point, which must be on the grid of ``shape``."""
    r, c = georef.to_cells(np.array([lat]), np.array([lon]))[0].tolist()
    assert 0 <= r < shape[0] and 0 <= c < shape[1], (r, c, shape)
    return r, c


def at(east: float, north: float) -> tuple[float, float]:
    """(lat, lon) of a point ``east``, ``north`` metres (UTM 30N) from the lake's centre."""
    lon, lat = TO_LONLAT.transform(EAST0 + east, NORTH0 + north)
    return lat, lon


# ------------------------------------------------------------------------------ polygons
@pytest.mark.parametrize("kind", ["geojson", "shp", "gpkg"])
def test_a_shoreline_polygon_rasterises_to_its_area_in_utm(tmp_path, kind):
    chart = gis.read_chart(polygon_file(tmp_path, kind))
    assert isinstance(chart, Chart) and chart.georef.crs == UTM and "UTM 30N" in chart.source
    fine = chart.cell[0]
    assert chart.cell == (fine, fine) and fine == pytest.approx(400 / 1024, rel=1e-3)  # the longer extent / 1024
    # North-up: the lake is twice as wide (east-west, columns) as it is tall (north-south, rows).
    h, w = chart.mask.shape
    assert (h - 2 * gis.MARGIN) * fine == pytest.approx(200, abs=fine) and (w - 2 * gis.MARGIN) * fine == pytest.approx(400, abs=fine)
    area = geodesic_area(lonlat(lake_utm()))
    assert chart.water_m2 == pytest.approx(area, rel=0.01)
    assert islands(chart.mask) == 1
    border = np.concatenate((chart.mask[0], chart.mask[-1], chart.mask[:, 0], chart.mask[:, -1]))
    assert not border.any()
    grid = chart.georef.mission(fine)
    assert not chart.mask[cell_of(grid, *ISLAND, chart.mask.shape)]  # the island is land
    assert chart.mask[cell_of(grid, *at(-100, 50), chart.mask.shape)]  # water west of it
    assert chart.mask[cell_of(grid, *CENTRE, chart.mask.shape)]


def test_the_georeference_round_trips_and_runs_south_and_east(tmp_path):
    chart = gis.read_chart(polygon_file(tmp_path, "geojson"))
    for cell_m in (chart.cell[0], 7.5):
        grid = chart.georef.mission(cell_m)
        cells = np.array([[0, 0], [3, 17], [25, 2], [40, 51]])
        latlon = grid.to_latlon(cells)
        assert latlon.shape == (4, 2) and grid.to_latlon(cells[None]).shape == (1, 4, 2)
        assert np.array_equal(grid.to_cells(latlon[:, 0], latlon[:, 1]), cells)
        # Cell (0, 0)'s centre lies half a cell east and south of the chart's outer corner, in UTM.
        east, north = TO_UTM.transform(latlon[0, 1], latlon[0, 0])
        assert (east, north) == pytest.approx((chart.georef.corner[0] + cell_m / 2, chart.georef.corner[1] - cell_m / 2),
                                              abs=1e-4)
        # Rows run south and columns east, up to UTM's grid convergence here (1.8 degrees: tan < 0.04).
        step = (grid.to_latlon(np.array([[10, 0], [0, 10]])) - latlon[0]) * [111_000, 88_500]  # metres north, east
        (row_n, row_e), (col_n, col_e) = step
        assert row_n < 0 and abs(row_e) < 0.04 * -row_n
        assert col_e > 0 and abs(col_n) < 0.04 * col_e
    assert grid.origin == pytest.approx(tuple(grid.to_latlon(np.zeros(2))))
    copy = pickle.loads(pickle.dumps(chart.georef))
    assert copy == chart.georef and np.array_equal(copy.mission(7.5).to_latlon(cells), grid.to_latlon(cells))
    assert "EPSG:32630" in repr(chart.georef)


def test_the_mission_grid_resampled_from_the_chart_keeps_the_lake_and_the_island(tmp_path):
    """What the builder does: resample the fine raster to 10 m cells from its outer corner, with mission(10)."""
    chart = gis.read_chart(polygon_file(tmp_path, "gpkg"))
    grid = resample(chart.mask, chart.cell, 10.0)
    geo = chart.georef.mission(10.0)
    assert grid.shape == (round(chart.mask.shape[0] * chart.cell[0] / 10), round(chart.mask.shape[1] * chart.cell[1] / 10))
    assert grid.sum() * 100 == pytest.approx(chart.water_m2, rel=0.05)
    assert not grid[cell_of(geo, *ISLAND, grid.shape)] and grid[cell_of(geo, *CENTRE, grid.shape)]
    for east, north in ((-150, 0), (0, -70), (120, 40)):  # points well inside the water
        assert grid[cell_of(geo, *at(east, north), grid.shape)]
    assert not grid[cell_of(geo, *at(190, 90), grid.shape)]  # the north-east corner, outside the ellipse


def test_a_declared_projected_crs_reads_like_wgs84(tmp_path):
    """A GeoJSON with GeoJSON 2008's crs member and a Shapefile whose .prj is ETRS89 / UTM 30N, both in metres."""
    ref = gis.read_chart(polygon_file(tmp_path, "geojson"))
    named = gis.read_chart(write_geojson(tmp_path / "utm.geojson", lake_utm(), crs="urn:ogc:def:crs:EPSG::32630"))
    etrs = gis.read_chart(write_shapefile(tmp_path / "etrs.shp", lake_utm(), epsg=25830))
    for chart in (named, etrs):
        assert chart.mask.shape == ref.mask.shape and chart.georef.corner == pytest.approx(ref.georef.corner, abs=0.01)
        assert (chart.mask != ref.mask).sum() < 0.001 * ref.mask.sum()


def test_islands_as_features_and_several_water_bodies(tmp_path):
    """An island drawn as its own feature tagged natural=island is cut out; two water polygons are united."""
    outer = lonlat(shapely.Polygon(lake_utm().exterior))
    island = lonlat(shapely.Polygon(lake_utm().interiors[0]))
    pond = lonlat(shapely.Polygon(ellipse(EAST0, NORTH0 - 200, 40, 30)))
    extra = [{"type": "Feature", "properties": {"natural": "island"}, "geometry": {"type": "Polygon", "coordinates": rings(island)}},
             {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": rings(pond)}}]
    chart = gis.read_chart(write_geojson(tmp_path / "lake.geojson", outer, extra=extra))
    grid = chart.georef.mission(chart.cell[0])
    assert not chart.mask[cell_of(grid, *ISLAND, chart.mask.shape)]
    assert chart.mask[cell_of(grid, *at(0, -200), chart.mask.shape)]
    area = geodesic_area(lonlat(lake_utm())) + geodesic_area(pond)
    assert chart.water_m2 == pytest.approx(area, rel=0.01)


def test_fine_m_sets_the_cells_and_too_fine_a_raster_is_refused(tmp_path):
    path = polygon_file(tmp_path, "geojson")
    chart = gis.read_chart(path, fine_m=2.0)
    h, w = chart.mask.shape
    assert chart.cell == (2.0, 2.0) and abs(h - 2 * gis.MARGIN - 100) <= 1 and abs(w - 2 * gis.MARGIN - 200) <= 1
    assert chart.water_m2 == pytest.approx(geodesic_area(lonlat(lake_utm())), rel=0.03)
    with pytest.raises(MapError, match=r"lake.geojson: .* too fine a raster .* cells of at least"):
        gis.read_chart(path, fine_m=0.02)


def test_utm_zones():
    assert gis.utm_crs(-6.0 + 1e-9, 37.42) == "EPSG:32630" and gis.utm_crs(-6.0 - 1e-9, 37.42) == "EPSG:32629"
    assert gis.utm_crs(-57.4, -25.3) == "EPSG:32721" and gis.utm_crs(180.0, 10.0) == "EPSG:32660"


def test_the_example_pond(tmp_path):
    """examples/lakes/pond.geojson: about 190 x 430 m with two islands, readable onto a 10 m mission grid."""
    chart = gis.read_chart(ROOT / "examples" / "lakes" / "pond.geojson")
    h, w = chart.mask.shape
    assert 180 < (h - 2 * gis.MARGIN) * chart.cell[0] < 200 and 420 < (w - 2 * gis.MARGIN) * chart.cell[1] < 440
    assert islands(chart.mask) == 2 and "2 island(s)" in chart.source
    grid = resample(chart.mask, chart.cell, 10.0)
    assert grid.sum() * 100 == pytest.approx(chart.water_m2, rel=0.05)
    lat, lon = chart.georef.mission(10.0).origin
    assert abs(lat - 37.4195) < 0.002 and abs(lon + 5.9995) < 0.003


def test_a_fleet_log_in_lat_lon_reads_onto_the_projected_mission_grid(tmp_path):
    """The planner's lat,lon logs go through the projected georeference: written and read back to the same cells."""
    import torch

    from lgpmarl import planning
    from lgpmarl.lake import grid_lake
    from lgpmarl.maps import tidy

    chart = gis.read_chart(ROOT / "examples" / "lakes" / "pond.geojson")
    lake = grid_lake(tidy(resample(chart.mask, chart.cell, 10.0), 2), 10.0, step=2)
    geo = chart.georef.mission(10.0)
    water = lake.water.numpy()
    start = water[np.argmin(np.abs(water - water.mean(0)).sum(1))]  # a water cell near the middle
    moved = start + (0, 2) if lake.nav[start[0], start[1] + 2] else start
    cells = torch.as_tensor(np.stack([[start, water[0]], [moved, water[0]]]))  # (T=2, N=2, 2)
    values = torch.tensor([[0.1, 0.2], [0.3, 0.4]])
    log = planning.read_log(planning.write_log(tmp_path / "log.csv", cells, values, geo=geo), lake, geo, max_vehicles=2)
    assert torch.equal(log.cells, cells)
    lat, lon = geo.to_latlon(start)
    (tmp_path / "gps.csv").write_text(f"step,vehicle,lat,lon,value\n0,0,{lat + 2e-5:.7f},{lon - 2e-5:.7f},0.5\n")
    assert planning.read_log(tmp_path / "gps.csv", lake, geo, max_vehicles=1).cells[0, 0].tolist() == start.tolist()


# ------------------------------------------------------------------------------ GeoTIFF
def utm_mask() -> tuple[np.ndarray, tuple[float, float]]:
    """60 x 100 cells of 5 m (True = water), an island, and its outer top-left corner in UTM 30N."""
    r, c = np.mgrid[0:60, 0:100]
    water = (((r - 30) / 25) ** 2 + ((c - 50) / 45) ** 2 <= 1) & ~((((r - 30) / 5) ** 2 + ((c - 60) / 8) ** 2) <= 1)
    return water, (EAST0 - 250.0, NORTH0 + 150.0)


def test_a_utm_geotiff_keeps_its_grid(tmp_path):
    from rasterio.transform import Affine, from_origin

    water, (west, north) = utm_mask()
    chart = gis.read_chart(write_tif(tmp_path / "lake.tif", water, UTM, from_origin(west, north, 5.0, 5.0)))
    assert np.array_equal(chart.mask, water) and chart.cell == (5.0, 5.0) and chart.water_m2 == water.sum() * 25
    assert chart.georef == gis.ProjectedGrid(UTM, (west, north), (5.0, 5.0), (60, 100))
    geo = chart.georef.mission(5.0)
    lon, lat = TO_LONLAT.transform(west + 5.0 * 71.5, north - 5.0 * 12.5)  # the centre of cell (12, 71)
    assert cell_of(geo, lat, lon, water.shape) == (12, 71)
    # Rows stored south-up (a positive y step) read as the same north-up chart.
    south_up = Affine(5.0, 0.0, west, 0.0, 5.0, north - 300.0)
    flipped = gis.read_chart(write_tif(tmp_path / "south_up.tif", water[::-1], UTM, south_up))
    assert np.array_equal(flipped.mask, water) and flipped.georef.corner == pytest.approx((west, north))
    # Obstacle masks (1 = land) read with water=0, and are refused as inverted without it.
    obstacles = write_tif(tmp_path / "obstacles.tif", ~water, UTM, from_origin(west, north, 5.0, 5.0))
    assert np.array_equal(gis.read_chart(obstacles, water=0).mask, water)
    with pytest.raises(MapError, match="obstacles.tif: .* looks inverted"):
        gis.read_chart(obstacles)


def test_a_geotiff_in_degrees_is_warped_to_utm(tmp_path):
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    water, (west, north) = utm_mask()
    src = from_origin(west, north, 5.0, 5.0)
    t, w, h = calculate_default_transform(UTM, "EPSG:4326", 100, 60, west, north - 300, west + 500, north)
    degrees = np.zeros((h, w), dtype=np.uint8)
    reproject(water.astype(np.uint8), degrees, src_transform=src, src_crs=UTM, dst_transform=t, dst_crs="EPSG:4326",
              resampling=Resampling.nearest)
    chart = gis.read_chart(write_tif(tmp_path / "degrees.tif", degrees, "EPSG:4326", t), fine_m=2.0)
    assert chart.georef.crs == UTM and chart.cell == pytest.approx((2.0, 2.0)) and "warped" in chart.source
    assert chart.water_m2 == pytest.approx(water.sum() * 25, rel=0.03)
    geo = chart.georef.mission(2.0)
    centre = TO_LONLAT.transform(west + 250, north - 150)[::-1]
    island = TO_LONLAT.transform(west + 302.5, north - 152.5)[::-1]  # the centre of cell (30, 60), the island's
    assert chart.mask[cell_of(geo, *centre, chart.mask.shape)] and not chart.mask[cell_of(geo, *island, chart.mask.shape)]


# ------------------------------------------------------------------------------ errors
def test_a_rotated_or_unreferenced_geotiff_is_refused(tmp_path):
    import rasterio
    from rasterio.transform import Affine

    water, (west, north) = utm_mask()
    rotated = Affine.translation(west, north) @ Affine.rotation(20) @ Affine.scale(5.0, -5.0)
    with pytest.raises(MapError, match=r"rotated.tif: the grid is rotated .* gdalwarp"):
        gis.read_chart(write_tif(tmp_path / "rotated.tif", water, UTM, rotated))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)  # what this file is
        plain = write_tif(tmp_path / "plain.tif", water, None, Affine.identity())
    with pytest.raises(MapError, match=r"plain.tif: no CRS"):
        gis.read_chart(plain)


MALFORMED = {
    "not JSON": ("lake.geojson", '{"type": "FeatureCollection",\n "features": [}', r"lake.geojson line 2, column \d+: not valid JSON"),
    "no polygon": ("lake.geojson", json.dumps({"type": "Feature", "properties": {},
                                               "geometry": {"type": "LineString", "coordinates": [[-6, 37.4], [-5.99, 37.41]]}}),
                   r"no polygon in the GeoJSON \(it holds LineString\)"),
    "bad ring": ("lake.geojson", json.dumps({"type": "Polygon", "coordinates": [[[-6, 37.4], [-5.99]]]}),
                 r"feature 0's geometry is not a valid geometry"),
    "metres, no CRS": ("lake.geojson", json.dumps({"type": "Polygon", "coordinates": rings(lake_utm())}),
                       r"are not lon,lat degrees; declare the file's CRS or re-export it in WGS84"),
    "unknown CRS": ("lake.geojson", json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]],
                                                "crs": {"type": "name", "properties": {"name": "EPSG:999999"}}}),
                    r"its CRS 'EPSG:999999' is not one pyproj knows"),
    "gpkg not sqlite": ("lake.gpkg", "not a database at all " * 20, r"lake.gpkg: not a GeoPackage"),
    "shp garbage": ("lake.shp", "\x00\x01garbage", r"lake.shp: not a readable Shapefile"),
    "tif garbage": ("lake.tif", "II*\x00garbage", r"lake.tif: not a readable GeoTIFF"),
    "kml": ("lake.kml", "<kml/>", r"lake.kml: .kml is not a GIS file lgpmarl reads; use .geojson"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_a_malformed_file_is_refused_in_one_line_naming_it(tmp_path, case):
    name, text, message = MALFORMED[case]
    (tmp_path / name).write_text(text)
    with pytest.raises(MapError, match=message) as err:
        gis.read_chart(tmp_path / name)
    assert str(tmp_path / name) in str(err.value) and "\n" not in str(err.value) and len(str(err.value)) < 300


def test_geotiff_values_and_bands_are_checked(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    water, (west, north) = utm_mask()
    values = water.astype(np.uint8)
    values[7, 9] = 2
    with pytest.raises(MapError, match=r"values.tif: values must be 0 or 1; found 2 at line 8, column 10"):
        gis.read_chart(write_tif(tmp_path / "values.tif", values, UTM, from_origin(west, north, 5.0, 5.0)))
    with rasterio.open(tmp_path / "rgb.tif", "w", driver="GTiff", height=60, width=100, count=3, dtype="uint8", crs=UTM,
                       transform=from_origin(west, north, 5.0, 5.0)) as ds:
        ds.write(np.stack([water.astype(np.uint8)] * 3))
    with pytest.raises(MapError, match=r"rgb.tif: 3 bands; a mask is one band"):
        gis.read_chart(tmp_path / "rgb.tif")


def test_a_gpkg_with_two_polygon_layers_is_refused(tmp_path):
    path = write_geopackage(tmp_path / "two.gpkg", lonlat(lake_utm()))
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE other (fid INTEGER PRIMARY KEY, geom BLOB)")
    con.execute("INSERT INTO gpkg_contents VALUES ('other', 'features', 'other', '', '', 0, 0, 0, 0, 4326)")
    con.execute("INSERT INTO gpkg_geometry_columns VALUES ('other', 'geom', 'POLYGON', 4326, 0, 0)")
    con.execute("INSERT INTO other SELECT fid, geom FROM lake")
    con.commit()
    con.close()
    with pytest.raises(MapError, match=r"two.gpkg: 2 polygon layers \('lake', 'other'\); keep the lake's shoreline alone"):
        gis.read_chart(path)


@pytest.mark.parametrize(("module", "kind"), [("shapely", "geojson"), ("pyproj", "gpkg"), ("shapefile", "shp"),
                                              ("rasterio", "tif")])
def test_a_missing_gis_library_names_the_extra(tmp_path, monkeypatch, module, kind):
    if kind == "tif":
        from rasterio.transform import from_origin

        water, (west, north) = utm_mask()
        path = write_tif(tmp_path / "lake.tif", water, UTM, from_origin(west, north, 5.0, 5.0))
    else:
        path = polygon_file(tmp_path, kind)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now raises ImportError
    with pytest.raises(MapError) as err:
        gis.read_chart(path)
    package = "pyshp" if module == "shapefile" else module
    assert str(err.value).endswith(f"({package} is not installed): pip install 'lgpmarl[gis]'")
    assert "\n" not in str(err.value) and path.name in str(err.value)


def test_the_module_imports_without_the_gis_libraries():
    """lgpmarl.gis (and so the builder that imports it) loads with none of the GIS libraries installed."""
    code = ("import sys\nfor m in ('shapely', 'pyproj', 'shapefile', 'rasterio'): sys.modules[m] = None\n"
            "import lgpmarl.gis\nprint(lgpmarl.gis.utm_crs(-6.0, 37.4))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == "EPSG:32630", proc.stderr[-2000:]


def test_a_gis_lake_refuses_a_second_georeference_or_cell_size(tmp_path):
    """The file georeferences itself and gives its cells: benchmark.georef, origin and map_cell_m are refused."""
    from lgpmarl import build

    path = polygon_file(tmp_path, "geojson")
    grid = tmp_path / "grid.csv"
    grid.write_text("0,0 0,1\n1,0 1,1\n")
    with pytest.raises(MapError, match="georeferenced by its own file: drop benchmark.georef"):
        build.mission_grid({"map": str(path), "georef": str(grid), "scale": "auto"})
    with pytest.raises(MapError, match="georeferenced by its own file: drop benchmark.origin"):
        build.georeference({"map": str(path), "origin": [37.4, -6.0], "scale": "auto"})
    with pytest.raises(MapError, match="gives its own cell size: drop benchmark.map_cell_m"):
        build.mission_grid({"map": str(path), "map_cell_m": 2.0, "scale": "auto"})
