"""The navigation maps, the water-cell index, the deployment zones and the map errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lgpmarl.build import mission_grid
from lgpmarl.lake import MapError, make_lake, read_map
from lgpmarl.maps import to_mask


def test_shipped_58x38(lake):
    """The reference map: 58x38, 827 water cells, three 3x3 zones on the water."""
    assert lake.shape == (58, 38)
    assert lake.nav.dtype == torch.bool
    assert lake.n_water == 827 == int(lake.nav.sum())
    assert lake.zones.shape == (3, 9, 2)
    assert lake.nav[lake.zones[..., 0], lake.zones[..., 1]].all()
    # Each zone is the 3x3 block around the paper's centres.
    centres = lake.zones[:, 4].tolist()
    assert centres == [[17, 9], [22, 8], [28, 9]]


def test_shipped_150x121():
    """The fine map is the same lake in cells of 102.4 m: moves of 6 cells, zones of 9 x 9 cells on water."""
    big = mission_grid({"map": "150x121"})
    assert big.shape == (150, 121) and big.cell_m == 102.4 and big.step == 6
    assert 6500 < big.n_water <= 6636  # a few shore cells without a 6-cell move onto water are dropped
    assert big.zones.shape == (3, 81, 2)
    assert big.nav[big.zones[..., 0], big.zones[..., 1]].all()


def test_cell_index_round_trip(lake):
    """cell_index maps every water cell to its row in ``water`` and land to -1."""
    idx = lake.cell_index[lake.water[:, 0], lake.water[:, 1]]
    assert torch.equal(idx, torch.arange(lake.n_water))
    assert torch.equal(lake.cell_index >= 0, lake.nav)
    assert int((lake.cell_index == -1).sum()) == 58 * 38 - 827
    # Row-major order, no duplicates.
    flat = lake.water[:, 0] * 38 + lake.water[:, 1]
    assert torch.all(flat[1:] > flat[:-1])


def test_array_and_file_sources_agree(lake, tmp_path):
    """A map given as an array or as a file builds the same lake as the shipped name."""
    grid = lake.nav.numpy().astype(int)
    path = tmp_path / "map.txt"
    np.savetxt(path, grid, fmt="%d")
    zones = lake.zones[:, 4].tolist()
    for source in (grid, path, str(path)):
        other = make_lake(source, zones=zones)
        assert torch.equal(other.nav, lake.nav)
        assert torch.equal(other.zones, lake.zones)


def _small_map(h: int = 6, w: int = 6) -> np.ndarray:
    grid = np.zeros((h, w))
    grid[1:-1, 1:-1] = 1
    return grid


def test_custom_zone():
    """An explicit zone fully on water is accepted."""
    small = make_lake(_small_map(), zones=((2, 2),))
    assert small.zones.shape == (1, 9, 2)
    assert small.n_water == 16


@pytest.mark.parametrize(
    "grid, match",
    [
        (np.ones((4, 4, 2)), "2-D"),
        (np.where(_small_map() > 0, 2.0, 0.0), r"values must be 0 or 1; found 2 at line 2, column 2"),
        (np.zeros((6, 6)), "no water"),
        (np.ones((2, 6)), "too small"),
    ],
    ids=["3d", "value-2", "no-water", "too-small"],
)
def test_bad_arrays(grid, match):
    """Bad arrays raise MapError with a message naming the problem."""
    with pytest.raises(MapError, match=match):
        make_lake(grid, zones=((2, 2),))
    with pytest.raises(MapError, match=match):
        to_mask(grid, "array", 1)


def test_map_error_is_value_error():
    """MapError can be caught as a ValueError."""
    assert issubclass(MapError, ValueError)


@pytest.mark.parametrize("zones", [((0, 0),), ((1, 1),), ((2, 2), (100, 100))], ids=["corner", "shore", "outside"])
def test_zone_on_land(zones):
    """A zone that is not all water names the zone and the map size."""
    with pytest.raises(MapError, match=r"deployment zone \d+ centred at .* is not all water on a 6x6 map"):
        make_lake(_small_map(), zones=zones)


def test_zone_on_land_shipped_map():
    """zones=((0,0),) on the shipped map is rejected."""
    with pytest.raises(MapError, match=r"zone 1 centred at \(0, 0\)"):
        make_lake("58x38", zones=((0, 0),))


def test_no_zones():
    with pytest.raises(MapError, match="at least one deployment zone"):
        make_lake(_small_map(), zones=())


def test_ragged_file(tmp_path):
    """Rows of different lengths are reported with the file name and the widths."""
    path = tmp_path / "ragged.txt"
    path.write_text("0 0 0 0\n0 1 1 0\n0 1 1\n0 0 0 0\n")
    with pytest.raises(MapError, match=r"ragged\.txt line 3: 3 values where line 1 has 4"):
        read_map(path)


def test_non_numeric_file(tmp_path):
    path = tmp_path / "letters.txt"
    path.write_text("0 0 0 0\n0 1 x 0\n0 1 1 0\n0 0 0 0\n")
    with pytest.raises(MapError, match=r"letters\.txt line 2, column 3: 'x' is not a number"):
        make_lake(path)


def test_bad_value_in_file(tmp_path):
    """A value other than 0/1 in a file is reported with its position."""
    path = tmp_path / "two.txt"
    path.write_text("0 0 0 0\n0 1 2 0\n0 1 1 0\n0 0 0 0\n")
    with pytest.raises(MapError, match=r"found 2 at line 2, column 3"):
        read_map(path)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.txt"
    path.write_text("\n\n")
    with pytest.raises(MapError, match="empty"):
        read_map(path)


def test_missing_file(tmp_path):
    """A name that is neither shipped nor a file lists the shipped maps."""
    with pytest.raises(MapError, match=r"neither a shipped map \['150x121', '58x38'\] nor a file"):
        make_lake(tmp_path / "nope.csv")
    with pytest.raises(MapError, match="neither a shipped map"):
        make_lake("100x100")


@pytest.mark.parametrize("delimiter", [",", " ", "\t", ", ", ";", "; "])
def test_text_maps_with_any_separator(lake, tmp_path, delimiter):
    """A 0/1 grid written with commas (the usual CSV), semicolons (spreadsheets in many locales),
    spaces or tabs reads the same."""
    path = tmp_path / "map.csv"
    np.savetxt(path, lake.nav.numpy().astype(int), fmt="%d", delimiter=delimiter)
    assert np.array_equal(read_map(path), lake.nav.numpy())


def test_npy_and_png_masks(tmp_path):
    """A .npy array (bool or 0/1) and a .png mask (light = water) of any size read as the grid."""
    import matplotlib.image

    grid = _small_map(30, 40)
    grid[10:14, 20:25] = 0  # an island
    np.save(tmp_path / "a.npy", grid.astype(bool))
    np.save(tmp_path / "b.npy", grid)
    matplotlib.image.imsave(tmp_path / "c.png", grid, cmap="gray")
    for name in ("a.npy", "b.npy", "c.png"):
        assert np.array_equal(read_map(tmp_path / name), grid.astype(bool)), name
    matplotlib.image.imsave(tmp_path / "flat.png", np.ones((8, 8)), cmap="gray", vmin=0, vmax=1)
    with pytest.raises(MapError, match="uniform"):
        read_map(tmp_path / "flat.png")
    (tmp_path / "bad.npy").write_bytes(b"not numpy")
    with pytest.raises(MapError, match="not a readable .npy"):
        read_map(tmp_path / "bad.npy")


def test_zones_from_config_lists():
    """Zones as the config gives them ([[row, col], ...]); a zone on land names the key to set."""
    grid = _small_map(30, 40)
    lake = make_lake(grid, zones=[[5, 5], [20, 30]])
    assert lake.zones[:, 4].tolist() == [[5, 5], [20, 30]]
    with pytest.raises(MapError, match=r"e\.g\. benchmark\.zones=\[\[(\d+),(\d+)\]\]") as err:
        make_lake(grid, zones=[[0, 0]])
    hint = [int(v) for v in err.value.args[0].split("[[")[1].split("]]")[0].split(",")]
    assert make_lake(grid, zones=[hint]).zones.shape == (1, 9, 2)  # the hint is a valid zone
    with pytest.raises(MapError, match=r"centre \[row, col\]"):
        make_lake(grid, zones=[[5, 5, 5]])
