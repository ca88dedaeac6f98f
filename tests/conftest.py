"""Shared fixtures: the shipped lake, the device list and a random-path sampler."""

from __future__ import annotations

import warnings

import pytest
import torch

from lgpmarl.lake import Lake, make_lake

with warnings.catch_warnings():  # gpytorch's import-time torch.jit.script deprecation warning
    warnings.simplefilter("ignore", FutureWarning)
    import gpytorch  # noqa: F401

#: The 8 king moves of an agent on the grid.
MOVES = torch.tensor([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


def pytest_collection_modifyitems(config, items) -> None:
    """Skip the tests marked ``cuda`` when no CUDA device is available."""
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA device")
    for item in items:
        if item.get_closest_marker("cuda"):
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def one_thread():
    """Run a module on one intra-op thread, restoring the setting afterwards. Opt in with
    ``pytestmark = pytest.mark.usefixtures("one_thread")``: the tensors of the lake, field and
    GP tests are small, and a second thread only adds overhead (4x slower on a busy 2-core box)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def lake() -> Lake:
    """The shipped 58x38 Ypacarai map on the CPU."""
    return make_lake("58x38")


def random_paths(lake: Lake, batch: int, agents: int, steps: int, seed: int = 0) -> torch.Tensor:
    """(steps, batch, agents, 2) long cells of agents wandering on the water from the zones.

    Each agent starts at its deployment zone's centre (zone ``a % Z``) and keeps its heading
    while the next cell is water, picking a random water neighbour otherwise or with 10% chance.
    """
    g = torch.Generator().manual_seed(seed)
    nav = lake.nav.cpu()
    h, w = nav.shape
    zones = lake.zones.cpu()
    pos = torch.stack([zones[a % zones.shape[0], 4] for a in range(agents)]).expand(batch, -1, -1).clone()
    heading = torch.randint(0, 8, (batch, agents), generator=g)
    out = torch.empty(steps, batch, agents, 2, dtype=torch.long)
    for t in range(steps):
        nxt = pos[..., None, :] + MOVES  # (B, A, 8, 2)
        inside = (nxt[..., 0] >= 0) & (nxt[..., 0] < h) & (nxt[..., 1] >= 0) & (nxt[..., 1] < w)
        nxt_c = torch.stack((nxt[..., 0].clamp(0, h - 1), nxt[..., 1].clamp(0, w - 1)), -1)
        ok = inside & nav[nxt_c[..., 0], nxt_c[..., 1]]  # (B, A, 8)
        keep = torch.gather(ok, 2, heading[..., None])[..., 0] & (torch.rand(batch, agents, generator=g) > 0.1)
        choice = torch.multinomial(ok.reshape(-1, 8).float(), 1, generator=g).reshape(batch, agents)
        heading = torch.where(keep, heading, choice)
        pos = torch.gather(nxt_c, 2, heading[..., None, None].expand(-1, -1, 1, 2))[:, :, 0]
        out[t] = pos
    return out


@pytest.fixture(scope="session")
def paths():
    """The ``random_paths`` sampler."""
    return random_paths
