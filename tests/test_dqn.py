"""DQN pieces: network shapes, the loss updates priorities, the target network moves, masks, replay."""

import torch
from tensordict import TensorDict

from lgpmarl.config import AlgoConfig, ModelConfig
from lgpmarl.dqn import make_fleet_policy, make_loss, make_qnet, make_replay, make_target_updater
from lgpmarl.env import make_env
from lgpmarl.nets import PAPER_NET, DuelingQNet


def filled(agents=3, num_envs=4, steps=6):
    env = make_env("algae", agents=agents, num_envs=num_envs, max_steps=steps, seed=0)
    algo = AlgoConfig(batch_size=16, buffer_size=1000)
    net = make_qnet(env, ModelConfig())
    replay = make_replay(env, algo)
    replay.extend(env.rollout(steps, make_fleet_policy(net), break_when_any_done=False))
    return env, algo, net, replay


def test_dueling_net_shapes_and_paper_sizes():
    net = DuelingQNet((5, 115, 75), 8)
    assert net(torch.rand(2, 3, 5, 115, 75)).shape == (2, 3, 8)
    paper = DuelingQNet((5, 58, 38), 8, PAPER_NET)
    first = paper.body[0]
    assert first.in_features == 16 * 52 * 32 == 26624 and first.out_features == 512


def test_replay_stores_every_agent_and_rebuilds_observations():
    env, algo, net, replay = filled()
    assert len(replay) == 4 * 6 * 3
    batch = replay.sample()
    assert batch["observation"].shape == (16, 6, 115, 75)
    assert batch["next", "observation"].shape == (16, 6, 115, 75)
    # Centred: the agent at the centre (its fading path around it), the whole lake in view.
    own = batch["observation"][:, 3]
    assert torch.all(own[:, 57, 37] == 1) and torch.all((own == 1).sum((-1, -2)) == 1)
    assert torch.all(batch["observation"][:, 4].sum((-1, -2)) == env.lake.n_water)
    assert replay.bytes_per_transition() < 2000


def test_replay_rebuilds_map_frame_observations():
    env = make_env("algae", agents=2, num_envs=2, max_steps=4, seed=0, view="map", trail=0, coverage=False)
    replay = make_replay(env, AlgoConfig(batch_size=8, buffer_size=100))
    net = make_qnet(env, ModelConfig(view="map", trail=0, coverage=False, convs=[[16, 5, 1], [32, 3, 2], [32, 3, 2]]))
    replay.extend(env.rollout(4, make_fleet_policy(net), break_when_any_done=False))
    batch = replay.sample()
    assert batch["observation"].shape == (8, 5, 58, 38)
    assert torch.all(batch["observation"][:, 4] == env.lake.nav.float())
    assert torch.all(batch["observation"][:, 3].sum((-1, -2)) == 1)  # the paper's 'own' channel


def test_replay_rebuilds_the_coverage_channel():
    env = make_env("algae", agents=2, num_envs=2, max_steps=5, seed=1, coverage=True)
    replay = make_replay(env, AlgoConfig(batch_size=64, buffer_size=100))
    data = env.rollout(5, make_fleet_policy(make_qnet(env, ModelConfig(coverage=True))), break_when_any_done=False)
    replay.extend(data)
    batch = replay.sample()
    assert batch["observation"].shape == (64, 6, 115, 75)
    step, agent = batch["slot"] % 5, batch["agent"].long()  # slots run mission-major, 5 steps each
    mission = batch["slot"] // 5
    for prefix in ((), ("next",)):
        stored = data[(*prefix, "agents", "observation")][mission, step, agent]
        # The gap is stored as 8 bits of its clipped range.
        assert (batch[(*prefix, "observation")] - stored).abs().max() <= 1.0 / 255 + 1e-6


def test_loss_updates_priorities_and_target_moves():
    env, algo, net, replay = filled()
    loss_module = make_loss(net, algo)
    target = make_target_updater(loss_module, AlgoConfig(tau=0.5))
    optim = torch.optim.Adam(loss_module.parameters(), lr=1e-3)
    before_target = loss_module.target_value_network_params.clone()
    sampler = replay.buffer.sampler
    batch = replay.sample()
    idx = batch["index"]
    prio_before = torch.tensor([sampler._sum_tree[int(i)] for i in idx])
    loss = loss_module(batch)["loss"]
    optim.zero_grad()
    loss.backward()
    optim.step()
    target.step()
    replay.update_priority(batch)
    prio_after = torch.tensor([sampler._sum_tree[int(i)] for i in idx])
    assert not torch.allclose(prio_before, prio_after)
    # Priorities are (|delta| + eps) ** alpha; DQNLoss reports delta ** 2.
    expected = (batch["td_error"].detach().reshape(-1).sqrt() + algo.priority_eps) ** algo.alpha
    assert torch.allclose(prio_after, expected, rtol=1e-4)
    after_target = loss_module.target_value_network_params
    moved = [(a - b).abs().max()
             for a, b in zip(before_target.values(True, True), after_target.values(True, True), strict=True)]
    assert max(moved) > 0, "the target network never moved"
    online = loss_module.value_network_params
    gap = max((a - b).abs().max()
              for a, b in zip(online.values(True, True), after_target.values(True, True), strict=True))
    assert gap > 0  # soft update: the target trails the online network


def test_double_dqn_argmax_respects_next_action_mask():
    """The next-state mask censors the online argmax: a masked best action never bootstraps."""
    torch.manual_seed(0)
    env, algo, net, replay = filled()
    loss_module = make_loss(net, AlgoConfig(gamma=1.0))
    batch = replay.sample()
    with torch.no_grad():
        q_next = net(batch["next", "observation"])
    best = q_next.argmax(-1)
    mask = torch.ones_like(batch["next", "action_mask"])
    mask[torch.arange(len(best)), best] = False
    batch["next", "done"] = torch.zeros_like(batch["next", "done"])
    batch["next", "terminated"] = torch.zeros_like(batch["next", "terminated"])
    batch["next", "action_mask"] = mask
    value_net = loss_module.value_network
    td = TensorDict(observation=batch["next", "observation"], action_mask=mask, batch_size=batch.batch_size)
    with torch.no_grad():
        chosen = value_net(td)["action"]
    assert not (chosen == best).any()


def test_replay_sampling_follows_its_own_generator():
    """The buffer samples from a dedicated generator (checkpointed, so resumes sample alike)."""
    env, algo, net, replay = filled()
    state = replay.generator.get_state()
    first = replay.sample()["index"]
    replay.generator.set_state(state)
    torch.manual_seed(123)  # the global RNG must not matter
    assert torch.equal(replay.sample()["index"], first)


def test_n_step_returns_stop_at_mission_ends():
    from lgpmarl.replay import n_step_returns

    reward = torch.tensor([1.0, 2.0, 4.0, 8.0, 16.0]).reshape(1, 5, 1, 1)
    done = torch.tensor([False, False, True, False, False]).reshape(1, 5, 1)
    ret, last, steps = n_step_returns(reward, done, 3, 0.5)
    assert ret.flatten().tolist() == [1 + 1 + 1, 2 + 2, 4, 8 + 8, 16]
    assert last.flatten().tolist() == [2, 2, 2, 4, 4]
    assert steps.flatten().tolist() == [3, 2, 1, 2, 1]


def test_replay_stores_n_step_transitions():
    env = make_env("algae", agents=2, num_envs=2, max_steps=6, seed=0)
    replay = make_replay(env, AlgoConfig(batch_size=24, buffer_size=24, n_steps=3, gamma=0.9))
    data = env.rollout(6, make_fleet_policy(make_qnet(env, ModelConfig())), break_when_any_done=False)
    replay.extend(data)
    batch = replay.buffer.storage[:]  # rows in (mission, step, agent) order
    rewards = data["next", "agents", "reward"]
    assert torch.allclose(batch["next", "reward"][0], rewards[0, 0, 0] + 0.9 * rewards[0, 1, 0] + 0.81 * rewards[0, 2, 0])
    assert batch["steps_to_next_obs"].reshape(2, 6, 2)[0, :, 0].tolist() == [3, 3, 3, 3, 2, 1]
    # The bootstrap state of step 0 is the state after step 2.
    shared = replay.missions.storage[batch["slot"][0:1]]
    assert torch.equal(shared["next", "track"][0, :, 0].long(), data["next", "agents", "position"][0, 2])
