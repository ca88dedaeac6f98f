"""Generated lakes: seeded, of their kind, and lakes every part of the pipeline accepts."""

import numpy as np
import pytest

from lgpmarl import lakegen
from lgpmarl.lake import make_lake, read_map
from lgpmarl.maps import MapError, components, islands, tidy


def test_a_seed_gives_the_same_lake_and_seeds_differ():
    assert np.array_equal(lakegen.generate(3), lakegen.generate(3))
    assert not np.array_equal(lakegen.generate(3), lakegen.generate(9))  # the same kind, another lake


@pytest.mark.parametrize("seed", range(12))
def test_every_kind_makes_a_lake_the_env_accepts(seed):
    mask = lakegen.generate(seed)
    assert components(mask)[1] == 1
    assert np.array_equal(tidy(mask, 2), mask)  # every water cell can be left by a move
    assert lakegen.MIN_WATER <= mask.mean() < 0.8
    assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
    lake = make_lake(mask)
    assert lake.n_water == int(mask.sum()) and len(lake.zones) >= 1


def test_the_kinds_have_their_shapes():
    assert all(islands(lakegen.generate(s, kind="islands")) >= 1 for s in range(6))
    assert all(islands(lakegen.generate(s, kind="blob", roughness=0.0)) == 0 for s in range(6))
    for s in range(6):  # an elongated lake is at least twice as long as it is wide (principal axes)
        cells = np.argwhere(lakegen.generate(s, kind="elongated", roughness=0.0)).astype(float)
        axes = np.sqrt(np.linalg.eigvalsh(np.cov(cells.T)))
        assert axes[1] / axes[0] > 2, (s, axes)


def test_other_map_shapes_and_the_cli(tmp_path):
    big = lakegen.generate(1, (150, 121))
    assert big.shape == (150, 121) and big.mean() >= lakegen.MIN_WATER
    written = lakegen.main(["--seeds", "4", "5", "--shape", "40", "30", "--out", str(tmp_path)])
    assert [p.name for p in written] == ["lake_arms_4.csv", "lake_islands_5.csv"]
    assert np.array_equal(read_map(written[1]), lakegen.generate(5, (40, 30)))


@pytest.mark.parametrize("kwargs, message", [
    ({"shape": (10, 40)}, "at least 16x16"),
    ({"kind": "pond"}, "not one of"),
    ({"roughness": 1.5}, "roughness is in"),
])
def test_bad_requests_say_what_is_wrong(kwargs, message):
    with pytest.raises(MapError, match=message):
        lakegen.generate(0, **kwargs)
