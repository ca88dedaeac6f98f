"""Map files as fleet software writes them: conventions, inversion, resampling, tidying, georeferences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgpmarl.build import mission_grid
from lgpmarl.lake import read_map
from lgpmarl.maps import (
    M_PER_DEG,
    Georeference,
    MapError,
    islands,
    read_georef,
    resample,
    tidy,
    to_mask,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def fine_lake(rows: int = 300, cols: int = 200) -> np.ndarray:
    """A lake of 1 m cells (True = water): a basin with two islands, and a side pond joined to it by a
    channel 4 m wide (narrower than the 10 m mission cells the tests resample to)."""
    r, c = np.mgrid[0:rows, 0:cols]
    water = ((r - 120) / 100) ** 2 + ((c - 80) / 60) ** 2 <= 1
    water |= ((r - 255) / 30) ** 2 + ((c - 150) / 30) ** 2 <= 1  # the side pond
    water |= (np.abs(c - 150) < 2) & (r > 120) & (r < 240)  # the channel to it
    water |= (np.abs(r - 120) < 2) & (c > 80) & (c <= 150)
    water[100:120, 60:90] = False  # islands
    water[40:55, 70:80] = False
    return water


def write(path, grid: np.ndarray, sep: str) -> None:
    path.write_text("\n".join(sep.join(str(int(v)) for v in row) for row in grid) + "\n")


@pytest.mark.parametrize("sep", [";", ",", " ", "\t", "; "])
def test_obstacle_masks_read_with_water_0(tmp_path, sep):
    """A mask that marks obstacles with 1 (water 0), any separator, reads as the lake with benchmark.water=0."""
    lake = fine_lake()
    path = tmp_path / "obstacles.csv"
    write(path, ~lake, sep)
    assert np.array_equal(read_map(path, water=0), lake)


def test_an_inverted_mask_is_refused_with_the_key_to_set(tmp_path):
    """Read as 1 = water, an obstacle mask has a water border: refused, naming benchmark.water=0."""
    path = tmp_path / "obstacles.csv"
    write(path, ~fine_lake(), ";")
    with pytest.raises(MapError, match=r"looks inverted.*benchmark\.water=0") as err:
        read_map(path)
    assert len(str(err.value)) < 300
    # A lake that really touches the border passes when the convention is given explicitly.
    touching = fine_lake()
    touching[:, :3] = True
    touching[:3, :] = True
    touching[-3:, :] = True
    write(path, touching, ",")
    with pytest.raises(MapError, match="looks inverted"):
        read_map(path)
    assert np.array_equal(read_map(path, water=1), touching)


def test_errors_name_line_and_column_with_a_short_excerpt(tmp_path):
    path = tmp_path / "long.csv"
    row = ";".join(["0"] * 120)
    bad = ";".join(["0"] * 60 + ["water_water_water_water_water_water"] + ["0"] * 59)
    path.write_text("\n".join([row, row, bad, row]))
    with pytest.raises(MapError) as err:
        read_map(path)
    msg = str(err.value)
    assert "line 3, column 61" in msg and len(msg) < 160 and row not in msg
    path.write_text("\n".join([row, row, row[:-2], row]))
    with pytest.raises(MapError, match=r"line 3: 119 values where line 1 has 120") as err:
        read_map(path)
    assert len(str(err.value)) < 160


def test_resampling_keeps_the_lake_in_metres():
    """1 m cells to 10 m cells: the water area in m^2 is kept within a few per cent, islands survive."""
    lake = fine_lake()
    coarse = resample(lake, (1.0, 1.0), 10.0)
    assert coarse.shape == (30, 20)
    assert abs(coarse.sum() * 100 - lake.sum()) / lake.sum() < 0.05
    assert islands(coarse) == islands(lake) == 2
    # Up-sampling a coarse mask gives the same area too, and a non-square source becomes square cells.
    assert resample(coarse, (10.0, 10.0), 5.0).sum() == coarse.sum() * 4
    wide = resample(lake, (1.0, 2.0), 10.0)  # cells twice as long along the columns: the lake is twice as wide
    assert wide.shape == (30, 40)
    assert abs(wide.sum() * 100 - 2 * lake.sum()) / (2 * lake.sum()) < 0.05


def test_tidy_drops_what_no_vehicle_can_sample():
    """The largest water body is kept; cells with no move of ``step`` cells onto water go."""
    grid = np.zeros((20, 20), dtype=bool)
    grid[2:12, 2:12] = True
    grid[16, 16] = True  # a pond apart
    kept = tidy(grid, 2)
    assert not kept[16, 16] and kept[2:12, 2:12].all()
    line = np.zeros((9, 9), dtype=bool)
    line[4, 2:7] = True  # a channel 5 cells long: with 6-cell moves no cell can move
    assert not tidy(line, 6).any()


def test_a_channel_narrower_than_a_cell_keeps_its_pond():
    lake = fine_lake()
    assert islands(lake) == 2
    coarse = resample(lake, (1.0, 1.0), 10.0)
    from lgpmarl.maps import components

    assert components(coarse)[1] == 1  # the pond is still joined to the lake
    assert coarse[25, 15]  # the pond's centre (row 255, col 150 in metres)


def test_the_scenario_note_is_for_a_lake_of_your_own(capsys):
    """The paper's lake flies its own scenario silently; the open one names nothing either."""
    mission_grid({"map": "58x38"}, verbose=True)
    mission_grid({"map": "58x38", "scenario": "open"}, verbose=True)
    assert "benchmark.scenario" not in capsys.readouterr().out


def test_fine_mask_to_mission_grid(tmp_path, capsys):
    """benchmark.map_cell_m resamples a 1 m mask onto the mission grid, printing before and after."""
    path = tmp_path / "lake_1m.csv"
    write(path, ~fine_lake(), ";")
    lake = mission_grid({"map": str(path), "water": 0, "map_cell_m": 1.0, "cell_m": 10.0, "move_m": 20.0,
                         "zone_m": 30.0}, verbose=True)
    out = capsys.readouterr().out
    assert "300x200 cells (" in out and "mission grid 30x20 cells (" in out and "2 islands" in out
    assert "deployment zones chosen on water" in out
    assert "benchmark.scenario=open draws them anywhere on the water" in out  # the default is the paper lake's
    assert lake.shape == (30, 20) and lake.step == 2 and lake.cell_m == 10.0
    assert lake.zones.shape == (3, 9, 2)
    assert lake.nav[lake.zones[..., 0], lake.zones[..., 1]].all()
    centres = lake.zones[:, 4].float()
    assert min(float((a - b).norm()) for i, a in enumerate(centres) for b in centres[i + 1:]) > 3  # spread


def latlon_grid(rows: int, cols: int, origin=(-25.3, -57.4), row_m: float = 2.0, col_m: float = 3.0,
                heading: float = 0.0) -> str:
    lat0, lon0 = origin
    a = math.radians(heading)
    col = np.array([math.cos(a), math.sin(a)])  # (east, north) per column
    row = np.array([col[1], -col[0]])
    lines = []
    for r in range(rows):
        cells = []
        for c in range(cols):
            east, north = r * row_m * row + c * col_m * col
            lat = lat0 + north / M_PER_DEG
            lon = lon0 + east / (M_PER_DEG * math.cos(math.radians(lat0)))
            cells.append(f"{lat:.9f},{lon:.9f}")
        lines.append(" ".join(cells))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("heading", [0.0, 25.0])
def test_georef_reads_origin_cell_sizes_and_orientation(tmp_path, heading):
    path = tmp_path / "grid.txt"
    path.write_text(latlon_grid(12, 15, row_m=2.0, col_m=3.0, heading=heading))
    g = read_georef(path)
    assert g.shape == (12, 15)
    assert g.row_m == pytest.approx(2.0, rel=1e-4) and g.col_m == pytest.approx(3.0, rel=1e-4)
    assert g.heading == pytest.approx(heading, abs=1e-3)
    assert g.origin == pytest.approx((-25.3, -57.4), abs=1e-9)
    # The mission grid of 6 m cells: its cells map back to the file's points.
    mission = g.mission(6.0)
    lines = path.read_text().split()
    # File cell (r, c) = (4, 3) lies inside mission cell (1, 1) (rows of 3 file cells, cols of 2).
    lat, lon = (float(v) for v in lines[4 * 15 + 3].split(","))
    assert mission.to_cells(np.array([lat]), np.array([lon])).tolist() == [[1, 1]]


def test_georef_errors_name_line_and_column(tmp_path):
    path = tmp_path / "grid.txt"
    text = latlon_grid(4, 5).splitlines()
    text[2] = text[2].replace(",", ";", 1)
    path.write_text("\n".join(text))
    with pytest.raises(MapError, match=r"line 3, column 1: .* is not a lat,lon pair") as err:
        read_georef(path)
    assert len(str(err.value)) < 200


def test_georeference_round_trip():
    g = Georeference((-25.3, -57.4), 100.0, heading=30.0)
    cells = np.array([[0, 0], [3, 7], [10, 2]])
    latlon = g.to_latlon(cells)
    assert g.to_cells(latlon[:, 0], latlon[:, 1]).tolist() == cells.tolist()
    north_up = Georeference((-25.3, -57.4), 100.0)
    lat, lon = north_up.to_latlon(np.array([2, 0]))
    assert lat < -25.3 and lon == pytest.approx(-57.4)  # rows run south


def test_to_mask_rejects_values_other_than_0_and_1():
    with pytest.raises(MapError, match="values must be 0 or 1"):
        to_mask(np.full((5, 5), 3.0), "m", 1)


@pytest.mark.parametrize("sep, trailing, newline", [(" ", "", "\n"), (";", ";", "\r\n"), ("\t", "\t", "\n"),
                                                    ("; ", ";", "\r\n")])
def test_georef_reads_each_separator_trailing_ones_and_crlf(tmp_path, sep, trailing, newline):
    """Fleet software writes pairs with semicolons (a trailing one too) and CRLF; spaces and tabs also work."""
    rows = [line.split(" ") for line in latlon_grid(6, 7, row_m=2.0, col_m=2.0, heading=10.0).splitlines()]
    path = tmp_path / "grid.csv"
    path.write_bytes("".join(sep.join(r) + trailing + newline for r in rows).encode())
    g = read_georef(path, (6, 7))
    assert g.shape == (6, 7) and g.note == "the cells' centres"
    assert (g.row_m, g.col_m, g.heading) == pytest.approx((2.0, 2.0, 10.0), rel=1e-4)


def test_georef_with_a_row_and_a_column_more_is_read_as_the_corners(tmp_path):
    """The corners' grid of a 6x7 map is 7x8: its centres are the corners' means, half a cell in."""
    corners, centres = tmp_path / "corners.csv", tmp_path / "centres.csv"
    corners.write_text(latlon_grid(7, 8, row_m=2.0, col_m=2.0, heading=-4.0).replace(" ", ";"))
    g = read_georef(corners, (6, 7))
    assert g.shape == (6, 7) and "corners" in g.note
    # The same grid shifted by half a cell along both axes, given as centres.
    a = math.radians(-4.0)
    col = np.array([math.cos(a), math.sin(a)]) * 2.0
    row = np.array([col[1], -col[0]])
    east, north = 0.5 * row + 0.5 * col
    lat0, lon0 = -25.3 + north / M_PER_DEG, -57.4 + east / (M_PER_DEG * math.cos(math.radians(-25.3)))
    centres.write_text(latlon_grid(6, 7, row_m=2.0, col_m=2.0, heading=-4.0, origin=(lat0, lon0)))
    c = read_georef(centres, (6, 7))
    assert g.origin == pytest.approx(c.origin, abs=1e-8)
    assert (g.row_m, g.col_m) == pytest.approx((c.row_m, c.col_m), rel=1e-5)
    assert g.heading == pytest.approx(c.heading, abs=1e-4)


def test_georef_of_another_shape_names_both(tmp_path):
    path = tmp_path / "grid.csv"
    path.write_text(latlon_grid(5, 9))
    with pytest.raises(MapError, match=r"a 5x9 grid of lat,lon pairs for a 6x7 map: expected 6x7 .* or 7x8 \(their corners\)"):
        read_georef(path, (6, 7))
