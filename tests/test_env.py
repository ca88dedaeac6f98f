"""IPPEnv: specs, safety under SafeConsensus, rewards, partial resets, seeding, bad arguments."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from lgpmarl.build import make_env
from lgpmarl.consensus import random_fleet_policy
from lgpmarl.env import IPPEnv
from lgpmarl.navigation import MOVES, on_water, resolve_moves


@pytest.mark.parametrize("benchmark", ["algae", "wqp"])
@pytest.mark.parametrize("agents", [1, 2, 3, 5])
def test_check_env_specs(benchmark, agents):
    env = make_env(benchmark, agents=agents, num_envs=2, max_steps=5)
    check_env_specs(env)
    td = env.reset()
    assert td["agents"].batch_size == (2, agents)


def test_env_emits_compact_state_only():
    """No frames in the env's output: the policy renders them (lgpmarl.observation)."""
    env = make_env("algae", agents=3, num_envs=2, max_steps=5, trail=4)
    td = env.reset()
    assert "observation" not in td["agents"].keys()
    assert td["agents", "track"].shape == (2, 3, 5, 2)
    assert td["model_mu"].shape == td["sample_gap"].shape == (2, env.lake.n_water)


def test_sample_gap_is_the_distance_to_the_nearest_sample():
    env = make_env("algae", agents=2, num_envs=2, seed=3, trail=8)
    td = env.rollout(6, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"]
    water = env.lake.water.float()
    for b in range(2):
        sampled = td["agents", "track"][b, :, :7].reshape(-1, 2).float()  # every sample: trail 8 >= 6 steps
        assert torch.allclose(td["sample_gap"][b], torch.cdist(water, sampled).amin(1))


def test_safe_consensus_never_collides():
    """Thousands of mission-steps of random values: no land, no shared cell, no rejected move."""
    env = make_env("algae", agents=5, num_envs=48, seed=3)
    td = env.rollout(env.max_steps, random_fleet_policy(), break_when_any_done=False)
    pos = td["next", "agents", "position"]  # (B, T, N, 2)
    assert pos.shape[:2] == (48, 50)  # 2400 mission-steps, 12 000 agent moves
    assert on_water(env.lake, pos).all()
    same = (pos[:, :, :, None] == pos[:, :, None, :]).all(-1).sum() - pos.shape[0] * pos.shape[1] * 5
    assert same == 0
    assert td["next", "agents", "collisions"].sum() == 0


def test_stored_action_is_executed_action():
    env = make_env("wqp", agents=3, num_envs=8, max_steps=20, seed=1)
    td = env.rollout(20, random_fleet_policy(), break_when_any_done=False)
    moved = td["next", "agents", "position"] - td["agents", "position"]
    assert torch.equal(moved, MOVES[td["agents", "action"]])


def test_rejected_moves_counted_without_consensus():
    env = make_env("algae", agents=3, num_envs=16, max_steps=30, seed=2)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    expected = torch.zeros(16, 3, dtype=torch.long)
    for _ in range(30):
        action = torch.randint(0, 8, (16, 3), generator=gen)
        before = env.positions.clone()
        _, valid = resolve_moves(env.lake, before, action)
        land = ~on_water(env.lake, before + MOVES[action])
        assert not (valid & land).any()  # a land move is never executed
        expected += (~valid).long()
        td = env.step(env.full_action_spec.zero().set(("agents", "action"), action))
        assert torch.equal(td["next", "agents", "collisions"][..., 0], expected)
        assert (td["next", "agents", "reward"][~valid] == -1).all()
    assert expected.sum() > 0
    assert on_water(env.lake, env.positions).all()


def test_same_cell_moves_rejected():
    env = make_env("algae", agents=2, num_envs=1, seed=0)
    env.reset()
    env.positions[:] = torch.tensor([[[20, 10], [20, 14]]])
    new, valid = resolve_moves(env.lake, env.positions, torch.tensor([[2, 6]]))  # both onto (20, 12)
    assert not valid.any()
    assert torch.equal(new, env.positions)


def test_reward_hand_computed():
    """Redundancy halves a shared change; an agent within 2 px costs 1; a collision gives -1."""
    env = make_env("algae", agents=2, num_envs=1, seed=0)
    env.reset()
    lake = env.lake
    a, b = torch.tensor([20, 10]), torch.tensor([20, 12])
    assert lake.nav[a[0], a[1]] and lake.nav[b[0], b[1]]
    delta = torch.zeros(1, lake.n_water)
    delta[0, lake.cell_index[20, 11]] = 1.0  # inside both influence areas
    delta[0, lake.cell_index[20, 16]] = 0.5  # within 4.95 of b only
    pos = torch.stack((a, b))[None]
    r = env.compute_reward(delta, pos, torch.ones(1, 2, dtype=torch.bool))
    assert torch.allclose(r, torch.tensor([[0.5 - 1.0, 0.5 + 0.5 - 1.0]]))
    far = torch.stack((a, torch.tensor([30, 10])))[None]
    delta_far = torch.zeros(1, lake.n_water)
    delta_far[0, lake.cell_index[20, 11]] = 1.0
    r = env.compute_reward(delta_far, far, torch.tensor([[True, False]]))
    assert torch.allclose(r, torch.tensor([[1.0, -1.0]]))


def test_sigma_reward_is_nonnegative_gain():
    """With the sigma reward, what an agent gains (its reward plus the proximity penalty) is >= 0."""
    env = make_env("wqp", agents=3, num_envs=4, reward="sigma", max_steps=10, seed=5)
    td = env.rollout(10, random_fleet_policy(), break_when_any_done=False)
    r = td["next", "agents", "reward"][..., 0]
    pos = td["next", "agents", "position"].float()
    others_close = (torch.cdist(pos, pos) <= 2.0).sum(-1) - 1
    gain = r + others_close
    assert (td["next", "agents", "collisions"] == 0).all()
    assert (gain >= -1e-6).all() and gain.max() > 0


def test_partial_reset_touches_only_masked_missions():
    env = make_env("algae", agents=3, num_envs=4, seed=0)
    last = env.rollout(5, random_fleet_policy(), break_when_any_done=False)[:, -1]["next"].exclude("agents")
    fields, pos, mu, steps = env.fields.clone(), env.positions.clone(), env.model.mu.clone(), env.steps.clone()
    mask = torch.tensor([True, False, True, False])
    td = env.reset(last.set("_reset", mask[:, None]))
    keep = ~mask
    assert torch.equal(env.fields[keep], fields[keep]) and torch.equal(env.positions[keep], pos[keep])
    assert torch.equal(env.model.mu[keep], mu[keep]) and torch.equal(env.steps[keep], steps[keep])
    assert not torch.equal(env.fields[mask], fields[mask])
    assert (env.steps[mask] == 0).all()
    assert torch.equal(td["step"][:, 0], env.steps)


def test_start_cells_follow_zones():
    env = make_env("algae", agents=5, num_envs=32, seed=0)
    env.reset()
    zones = env.lake.zones
    for i in range(5):
        cells = env.positions[:, i]
        zone = zones[i % zones.shape[0]]
        assert (cells[:, None] == zone[None]).all(-1).any(-1).all()
    same = (env.positions[:, :, None] == env.positions[:, None]).all(-1).sum((1, 2))
    assert (same == 5).all()


def test_seeding_is_deterministic():
    def run(seed):
        env = make_env("algae", agents=3, num_envs=4, max_steps=8, seed=seed)
        td = env.rollout(8, random_fleet_policy(11), break_when_any_done=False)
        return env.fields.clone(), td

    f1, td1 = run(7)
    f2, td2 = run(7)
    f3, _ = run(8)
    assert torch.equal(f1, f2) and not torch.equal(f1, f3)
    for key in [("agents", "position"), ("next", "agents", "reward"), ("next", "nsor")]:
        assert torch.equal(td1[key], td2[key])


def test_budget_ends_missions_and_auto_resets():
    env = make_env("wqp", agents=2, num_envs=3, max_steps=6, seed=0)
    td = env.rollout(12, random_fleet_policy(), break_when_any_done=False)
    done = td["next", "done"][..., 0]
    assert done[:, 5].all() and done[:, 11].all() and not done[:, :5].any()
    assert (td["next", "agents", "distance"][:, 5] >= 2 * 6 - 1e-4).all()
    assert (td["step"][:, 6] == 0).all()


@pytest.mark.parametrize("kwargs, key", [
    ({"agents": 0}, "agents"), ({"num_envs": 0}, "num_envs"), ({"benchmark": "sea"}, "benchmark"),
    ({"reward": "foo"}, "reward"), ({"agents": 28}, "agents"), ({"max_steps": 0}, "max_steps"),
])
def test_bad_arguments_fail_at_construction(kwargs, key):
    with pytest.raises(ValueError, match=key):
        IPPEnv(**kwargs)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_rollout_safe():
    env = make_env("algae", agents=3, num_envs=16, device="cuda", seed=0)
    td = env.rollout(env.max_steps, random_fleet_policy(), break_when_any_done=False)
    assert td.device.type == "cuda"
    assert td["next", "agents", "collisions"].sum() == 0


def test_interest_and_error_rewards_measure_their_gains():
    """reward=interest: the drop of sigma^2 on the cells of interest before the step; reward=error: the
    drop of the squared error against the truth; both summed over the influence area as mu's."""
    from lgpmarl.metrics import cells_of_interest

    for kind in ("interest", "error"):
        env = make_env("algae", agents=2, num_envs=3, reward=kind, max_steps=6, seed=3)
        td = env.reset()
        policy = random_fleet_policy(seed=1)
        for _ in range(4):
            old_mu, old_sigma = env.model.mu.clone(), env.model.sigma.clone()
            td = env.step(policy(td))
            mu, sigma = env.model.mu, env.model.sigma
            if kind == "interest":
                want = (old_sigma.square() - sigma.square()) * cells_of_interest(old_mu, old_sigma, 1.0, 0.4)
            else:
                want = (old_mu - env.truth).square() - (mu - env.truth).square()
            pos = td["next", "agents", "position"]
            expect = env.compute_reward(want, pos, torch.ones(pos.shape[:2], dtype=torch.bool))
            got = td["next", "agents", "reward"][..., 0]
            moved = got != -1.0
            assert torch.allclose(got[moved], expect[moved], atol=1e-6)
            td = step_mdp(td)


def test_the_cells_of_interest_fall_back_to_every_cell():
    from lgpmarl.metrics import cells_of_interest

    mu = torch.tensor([[0.0, 0.5, 0.1], [0.0, 0.0, 0.0]])
    sigma = torch.tensor([[0.0, 0.0, 0.35], [0.1, 0.1, 0.1]])
    assert cells_of_interest(mu, sigma, 1.0, 0.4).tolist() == [[0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]
