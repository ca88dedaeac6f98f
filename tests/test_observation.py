"""The renderer: frames drawn from the env's compact state, for the fleet and for one agent per row."""

import torch
from tensordict import TensorDict

from lgpmarl.build import make_env
from lgpmarl.consensus import random_fleet_policy
from lgpmarl.gp.local import RADIUS
from lgpmarl.observation import BUDGET_KEY, Renderer, render


def frames(env, td, **settings):
    return Renderer(env.lake, **settings)(td.clone())["agents", "observation"]


def test_map_view_keeps_the_map_frame():
    env = make_env("wqp", agents=2, num_envs=2, max_steps=5, trail=0)
    obs = frames(env, env.reset(), view="map")
    assert obs.shape == (2, 2, 5, 58, 38)
    assert torch.all(obs[:, :, 4] == env.lake.nav.float())
    assert torch.all(obs[:, :, 3].sum((-1, -2)) == 1)  # the paper's 'own' channel: one cell


def test_centred_view_is_the_map_view_shifted():
    """Every channel of the centred frame is the map frame moved so the agent sits at (H-1, W-1)."""
    env = make_env("algae", agents=3, num_envs=3, seed=4)
    td = env.rollout(7, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"]
    pos, track = td["agents", "position"], td["agents", "track"]
    frame = render(env.lake, td["model_mu"], td["model_sigma"], track, view="map", gap=td["sample_gap"])
    obs = frames(env, td, view="centred", trail=10, coverage=True)
    assert obs.shape == (3, 3, 6, 115, 75)
    h, w = env.lake.shape
    for b in range(3):
        for i in range(3):
            r, c = pos[b, i].tolist()
            rows, cols = slice(h - 1 - r, 2 * h - 1 - r), slice(w - 1 - c, 2 * w - 1 - c)
            assert torch.equal(obs[b, i, :, rows, cols], frame[b, i])
            rest = obs[b, i].clone()
            rest[:, rows, cols] = 0
            assert not rest.any()  # nothing outside the map's window
    one = render(env.lake, td["model_mu"], td["model_sigma"], track, torch.tensor([2, 0, 1]), gap=td["sample_gap"])
    assert torch.equal(one, obs[torch.arange(3), torch.tensor([2, 0, 1])])


def test_one_agent_per_row_equals_the_fleet_layout():
    """The learner's layout (what the replay gives) draws the same frames as the acting layout."""
    env = make_env("algae", agents=3, num_envs=2, seed=1)
    td = env.rollout(4, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"]
    fleet = frames(env, td, trail=10, coverage=True)
    agent = torch.tensor([1, 2])
    rows = TensorDict(model_mu=td["model_mu"], model_sigma=td["model_sigma"], sample_gap=td["sample_gap"],
                      track=td["agents", "track"], agent=agent, batch_size=[2])
    one = Renderer(env.lake, trail=10, coverage=True, observer="agent")(rows)["observation"]
    assert torch.equal(one, fleet[torch.arange(2), agent])


def test_trail_shows_the_recent_path_fading():
    env = make_env("algae", agents=2, num_envs=2, seed=0, trail=3)
    td = env.rollout(5, random_fleet_policy(), break_when_any_done=False)
    track, pos = td[:, -1]["next", "agents", "track"], td["next", "agents", "position"]
    assert torch.equal(track[:, :, :4], torch.stack([pos[:, -1 - k] for k in range(4)], 2))
    own = frames(env, td[:, -1]["next"], trail=3)[:, :, 3]
    h, w = env.lake.shape
    for b in range(2):
        for i in range(2):
            seen = {}
            for k in range(3, -1, -1):  # a revisited cell keeps its most recent value
                r, c = (track[b, i, k] - track[b, i, 0]).tolist()
                seen[(r, c)] = 1 - k / 4
            for (r, c), value in seen.items():
                assert own[b, i, h - 1 + r, w - 1 + c] == value
            assert (own[b, i] > 0).sum() == len(seen)


def test_a_shorter_trail_reads_the_head_of_a_longer_track():
    env = make_env("algae", agents=2, num_envs=2, seed=0, trail=10)
    td = env.rollout(5, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"]
    short = td.clone()
    short["agents", "track"] = td["agents", "track"][:, :, :3]
    assert torch.equal(frames(env, td, trail=2), frames(env, short, trail=2))


def test_a_trail_longer_than_the_track_is_refused():
    env = make_env("algae", agents=2, num_envs=1, trail=2)
    try:
        frames(env, env.reset(), trail=5)
    except ValueError as err:
        assert "trail >= 5" in str(err)
    else:
        raise AssertionError("a 5-step trail on a 2-step track must fail")


def test_coverage_channel_is_the_scaled_distance_to_the_samples():
    """With ``coverage``, a sixth channel shows gap / 2r, the gap being the distance to the nearest sample."""
    env = make_env("algae", agents=2, num_envs=2, seed=3, trail=8)
    td = env.rollout(6, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"]
    obs = frames(env, td, view="map", coverage=True)
    for b in range(2):
        for i in range(2):
            expected = torch.zeros_like(obs[b, i, 5])
            expected[env.lake.water[:, 0], env.lake.water[:, 1]] = (td["sample_gap"][b] / (2 * RADIUS)).clamp(0, 1)
            assert torch.allclose(obs[b, i, 5], expected)
    assert frames(env, td, coverage=False).shape[-3] == 5


def test_budget_channel_counts_down_on_the_water():
    """With ``budget``, the last channel holds the fraction of the mission's steps left, on the water cells."""
    env = make_env("wqp", agents=2, num_envs=2, seed=0, max_steps=8, trail=4)
    td = env.rollout(6, random_fleet_policy(), break_when_any_done=False)
    assert torch.equal(env.reset()[BUDGET_KEY], torch.ones(2, 1))
    assert torch.allclose(td["next", BUDGET_KEY][0, :, 0], 1 - torch.arange(1, 7) / 8)
    last = td[:, -1]["next"]
    obs = frames(env, last, trail=4, coverage=True, budget=True)
    plain = frames(env, last, trail=4, coverage=True)
    assert obs.shape[-3] == plain.shape[-3] + 1 == 7
    assert torch.equal(obs[:, :, :-1], plain)  # the other channels are untouched
    h, w = env.lake.shape
    water = env.lake.water
    for i in range(2):  # centred: agent i's frame holds the map shifted by its position
        r, c = (torch.tensor([h - 1, w - 1]) - last["agents", "position"][0, i]).tolist()
        channel = obs[0, i, -1]
        assert torch.allclose(channel[water[:, 0] + r, water[:, 1] + c], torch.tensor(0.25))
        assert channel.count_nonzero() == env.lake.n_water
    rows = TensorDict(model_mu=last["model_mu"], model_sigma=last["model_sigma"], sample_gap=last["sample_gap"],
                      budget_left=last[BUDGET_KEY], track=last["agents", "track"], agent=torch.tensor([1, 0]),
                      batch_size=[2])
    one = Renderer(env.lake, trail=4, coverage=True, budget=True, observer="agent")(rows)["observation"]
    assert torch.equal(one, obs[torch.arange(2), torch.tensor([1, 0])])
