"""The window view: the lake on pixels of a fixed size in metres, and frames of one size on any lake."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lgpmarl.build import make_env, mission_grid
from lgpmarl.consensus import random_fleet_policy
from lgpmarl.lake import grid_lake
from lgpmarl.observation import Renderer, render, window_shape
from lgpmarl.raster import Raster, coarse_water, window_side

pytestmark = pytest.mark.usefixtures("one_thread")


def test_the_paper_grid_is_its_own_raster():
    lake = mission_grid({"map": "58x38"})
    raster = Raster(lake)
    assert raster.shape == lake.shape and torch.equal(raster.water, lake.water)
    assert torch.all(raster.water_fraction == 1)
    values = torch.rand(3, lake.n_water)
    assert torch.equal(raster.pool(values), values)
    assert torch.equal(raster.pixels(lake.water), lake.water)


def test_a_finer_grid_pools_cell_means_into_pixels():
    """A 3x finer copy of a small lake: each 290 m pixel is the mean of its 3 x 3 cells."""
    coarse = np.zeros((6, 7), bool)
    coarse[1:5, 1:6] = True
    coarse[2, 3] = False
    fine = grid_lake(np.kron(coarse, np.ones((3, 3), bool)), 290 / 3, step=6)
    raster = Raster(fine, 290)
    assert raster.shape == (6, 7)
    assert torch.equal(raster.water, torch.nonzero(torch.as_tensor(coarse)))
    rows = fine.water[:, 0].double()
    pooled = raster.pool(rows[None])[0]
    expected = torch.tensor([3 * r + 1 for r, _ in raster.water.tolist()], dtype=torch.float64)
    assert torch.allclose(pooled, expected)
    assert torch.equal(raster.pixels(fine.water), fine.water // 3)


def test_a_coarser_grid_fills_every_pixel_from_its_cell():
    """Cells of 580 m on 290 m pixels: each cell covers 2 x 2 pixels, none is left empty."""
    mask = np.ones((4, 5), bool)
    mask[0, 0] = False
    lake = grid_lake(mask, 580, step=1)
    raster = Raster(lake, 290)
    assert raster.shape == (8, 10) and raster.n_pixels == 4 * (lake.n_water)
    pooled = raster.pool(torch.arange(lake.n_water, dtype=torch.float64)[None])[0]
    for (r, c), value in zip(raster.water.tolist(), pooled.tolist(), strict=True):
        assert value == lake.cell_index[r // 2, c // 2]


def test_partly_dry_pixels_keep_their_water_fraction():
    mask = np.zeros((4, 4), bool)
    mask[:, :3] = True  # pixel (0, 1) of a 2-cell pixel raster holds half water
    raster = Raster(grid_lake(mask, 145, step=4), 290)
    assert raster.shape == (2, 2)
    assert sorted(raster.water_fraction.tolist()) == [0.5, 0.5, 1.0, 1.0]
    assert torch.allclose(coarse_water(raster, 3).sum(), torch.tensor(3.0))


@pytest.mark.parametrize("map_name", ["58x38", "150x121"])
def test_window_frames_have_one_size_on_any_lake(map_name):
    env = make_env("algae", agents=3, num_envs=2, max_steps=4, seed=2, trail=3, map_name=map_name)
    td = env.rollout(3, random_fleet_policy(moves=env.lake.moves), break_when_any_done=False)[:, -1]["next"]
    obs = Renderer(env.lake, "window", trail=3, coverage=True)(td.clone())["agents", "observation"]
    side = window_side(5800, 290)
    assert side == 41 and obs.shape == (2, 3, *window_shape(side, coverage=True)) == (2, 3, 12, 41, 41)
    own, half = obs[:, :, 3], side // 2
    assert torch.all(own[:, :, half, half] == 1)  # the agent at the window's centre
    assert torch.all(obs[:, :, 0:2].amax((-1, -2)) <= 1) and torch.all(obs >= 0)
    lake_view = obs[:, :, 6:]
    assert torch.all(lake_view[:, :, 3].amax((-1, -2)) == 1)  # the agent on the lake's view
    assert torch.all(lake_view[:, :, 2].sum((-1, -2)) == 2)  # and the two others
    assert torch.all(lake_view[0, 0, 4] == lake_view[1, 2, 4])  # the lake's water is the same for all


def test_the_window_is_the_raster_around_the_agent():
    """On the paper's grid the window is the centred frame cut to 41 x 41 around the agent."""
    env = make_env("wqp", agents=2, num_envs=2, max_steps=6, seed=5, trail=2)
    td = env.rollout(5, random_fleet_policy(moves=env.lake.moves), break_when_any_done=False)[:, -1]["next"]
    obs = Renderer(env.lake, "window", trail=2, coverage=True)(td.clone())["agents", "observation"]
    centred = render(env.lake, td["model_mu"], td["model_sigma"], td["agents", "track"], view="centred",
                     gap=td["sample_gap"])
    h, w = env.lake.shape
    crop = centred[..., h - 1 - 20: h + 20, w - 1 - 20: w + 20]
    assert torch.allclose(obs[:, :, :6], crop)


def test_pooled_and_unpooled_inputs_render_alike():
    """The learner reads the replay's pooled maps; the acting renderer pools the env's maps: same frames."""
    env = make_env("algae", agents=2, num_envs=2, max_steps=3, seed=1, trail=1, map_name="150x121")
    td = env.rollout(2, random_fleet_policy(moves=env.lake.moves), break_when_any_done=False)[:, -1]["next"]
    acting = Renderer(env.lake, "window", trail=1, coverage=True)
    raster = acting.raster
    rows = TensorDict(model_mu=raster.pool(td["model_mu"]), model_sigma=raster.pool(td["model_sigma"]),
                      sample_gap=raster.pool(td["sample_gap"]), track=td["agents", "track"],
                      agent=torch.tensor([1, 0]), batch_size=[2])
    learner = Renderer(env.lake, "window", trail=1, coverage=True, observer="agent", pooled=True)
    fleet = acting(td.clone())["agents", "observation"]
    assert torch.allclose(learner(rows)["observation"], fleet[torch.arange(2), torch.tensor([1, 0])])


def test_nothing_the_env_holds_grows_with_the_square_of_the_water():
    """Large lakes: the env and its local GPs keep no n_water x n_water table (6 636 cells: 176 MB each)."""
    env = make_env("algae", agents=3, num_envs=1, max_steps=2, map_name="150x121")
    n = env.lake.n_water
    held = [t for obj in (env, env.model, env.model.hypers) for t in vars(obj).values() if torch.is_tensor(t)]
    assert held and max(t.numel() for t in held) < n * 100
    d = env.lake.distances_to(env.lake.water[:50])
    assert d.shape == (50, n) and torch.all(d[torch.arange(50), torch.arange(50)] == 0)
    assert torch.allclose(d, torch.cdist(env.lake.water[:50].double(), env.lake.water.double()).float())
