"""Writes the two fleet-style files of this folder (run from the repository root; seeded, so the files are
reproduced byte for byte). They have the layout an ASV fleet's software writes, which the docs' "a pond of
your own" flies unmodified:

- ``pond_obstacles_94x215.csv``: an obstacle mask (1 obstacle, 0 water) of 2 m cells, semicolons, CRLF,
  a pond of about 190 x 430 m with nine islands; ``pond_latlon_95x216.csv``: its georeference, one line
  per row of the cells' *corners* (95 x 216 ``lat,lon`` pairs), each pair ended by ``;``, CRLF;
- ``channel_obstacles_239x121.csv``: a looped channel around an island, 2 m cells, semicolons, no
  georeference (fly it with ``benchmark.map_cell_m=2``).
"""

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
CELL_M = 2.0
M_PER_DEG = 111_320.0


def pond(rng: np.random.Generator) -> np.ndarray:
    h, w = 94, 215
    r, c = np.mgrid[0:h, 0:w].astype(float)
    angle = np.arctan2((r - h / 2) / h, (c - w / 2) / w)
    rough = 1 + 0.06 * np.sin(3 * angle + 0.4) + 0.04 * np.sin(7 * angle + 1.3)
    water = ((r - h / 2) / (0.47 * h)) ** 2 + ((c - w / 2) / (0.48 * w)) ** 2 <= rough**2
    placed: list[tuple[float, float]] = []
    while len(placed) < 9:  # islands of 3-6 m radius, apart from each other and from the shore
        i, j = rng.uniform(0.25 * h, 0.75 * h), rng.uniform(0.15 * w, 0.85 * w)
        if water[int(i), int(j)] and all((i - a) ** 2 + (j - b) ** 2 > 12**2 for a, b in placed):
            placed.append((i, j))
            water &= (r - i) ** 2 + (c - j) ** 2 > rng.uniform(1.5, 3.0) ** 2
    return (~water).astype(int)


def channel() -> np.ndarray:
    h, w = 239, 121
    r, c = np.mgrid[0:h, 0:w].astype(float)
    outer = ((r - 119) / 110) ** 2 + ((c - 60) / 52) ** 2 <= 1
    inner = ((r - 119) / 88) ** 2 + ((c - 60) / 30) ** 2 <= 1
    return (~(outer & ~inner)).astype(int)


def corners(h: int, w: int, top_left=(37.420088, -6.001346), heading_deg: float = -4.0) -> np.ndarray:
    """(h + 1, w + 1, 2) lat, lon of the cells' corners: columns at ``heading_deg`` from east, rows 90 degrees clockwise."""
    a = math.radians(heading_deg)
    col = np.array([math.cos(a), math.sin(a)]) * CELL_M
    row = np.array([col[1], -col[0]])
    r, c = np.mgrid[0:h + 1, 0:w + 1]
    en = r[..., None] * row + c[..., None] * col
    lat = top_left[0] + en[..., 1] / M_PER_DEG
    lon = top_left[1] + en[..., 0] / (M_PER_DEG * math.cos(math.radians(top_left[0])))
    return np.stack((lat, lon), -1)


def write_mask(path: Path, mask: np.ndarray) -> None:
    path.write_bytes("".join(";".join(map(str, row)) + "\r\n" for row in mask).encode())


def main() -> None:
    rng = np.random.default_rng(2026)
    mask = pond(rng)
    write_mask(HERE / "pond_obstacles_94x215.csv", mask)
    grid = corners(*mask.shape)
    lines = ("".join(f"{lat:.6f},{lon:.6f};" for lat, lon in row) + "\r\n" for row in grid)
    (HERE / "pond_latlon_95x216.csv").write_bytes("".join(lines).encode())
    write_mask(HERE / "channel_obstacles_239x121.csv", channel())


if __name__ == "__main__":
    main()
