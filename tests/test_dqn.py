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
    net = DuelingQNet((5, 58, 38), 8)
    assert net(torch.rand(2, 3, 5, 58, 38)).shape == (2, 3, 8)
    paper = DuelingQNet((5, 58, 38), 8, PAPER_NET)
    first = paper.body[0]
    assert first.in_features == 16 * 52 * 32 == 26624 and first.out_features == 512


def test_replay_stores_every_agent_and_rebuilds_observations():
    env, algo, net, replay = filled()
    assert len(replay) == 4 * 6 * 3
    batch = replay.sample()
    assert batch["observation"].shape == (16, 5, 58, 38)
    assert batch["next", "observation"].shape == (16, 5, 58, 38)
    # The rebuilt observation of an agent has exactly one 'own' cell, at its position.
    assert torch.all(batch["observation"][:, 3].sum((-1, -2)) == 1)
    assert torch.all(batch["observation"][:, 4] == env.lake.nav.float())
    assert replay.bytes_per_transition() < 2000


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
