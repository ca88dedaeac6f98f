"""DQN pieces: network shapes, the loss updates priorities, the target network moves, masks, replay."""

import pytest
import torch
from tensordict import TensorDict

from lgpmarl.build import make_env
from lgpmarl.config import AlgoConfig, ModelConfig, ObservationConfig
from lgpmarl.dqn import (
    make_fleet_policy,
    make_loss,
    make_optimizer,
    make_qnet,
    make_renderer,
    make_replay,
    make_target_updater,
)
from lgpmarl.keys import GAP_KEY, MU_KEY, SIGMA_KEY, TRACK_KEY
from lgpmarl.nets import DuelingQNet
from lgpmarl.replay import JoinMissionState, as_rows, dequantise, quantise

PAPER_MODEL = ModelConfig(name="paper", convs=[[64, 3, 1], [32, 3, 1], [16, 3, 1]], hidden=[512, 256, 256, 256])
MAP_FRAME = ObservationConfig(view="map", trail=0, coverage=False)
SMALL_MAP_NET = ModelConfig(convs=[[16, 5, 1], [32, 3, 2], [32, 3, 2]])
CENTRED = ObservationConfig()
LEAN = ModelConfig()


def policy_for(env, obs=CENTRED, model=LEAN):
    renderer = make_renderer(env.lake, obs)
    net = make_qnet(renderer, model)
    return net, make_fleet_policy(renderer, net)


def learner_frames(env, batch, obs=CENTRED):
    """The frames the loss's renderer draws from a replay batch (and its next states)."""
    renderer = make_renderer(env.lake, obs, observer="agent", pooled=obs.view == "window")
    return renderer(batch.clone())["observation"], renderer(batch["next"].clone())["observation"]


def filled(agents=3, num_envs=4, steps=6):
    env = make_env("algae", agents=agents, num_envs=num_envs, max_steps=steps, seed=0)
    algo = AlgoConfig(batch_size=16, buffer_size=1000)
    net, policy = policy_for(env)
    replay = make_replay(env, algo, ObservationConfig())
    replay.extend(env.rollout(steps, policy, break_when_any_done=False))
    return env, algo, net, replay


def test_dueling_net_shapes_and_paper_sizes():
    net = DuelingQNet((5, 115, 75), 8, ModelConfig())
    assert net(torch.rand(2, 3, 5, 115, 75)).shape == (2, 3, 8)
    paper = DuelingQNet((5, 58, 38), 8, PAPER_MODEL)
    first = paper.body[0]
    assert first.in_features == 16 * 52 * 32 == 26624 and first.out_features == 512


def test_replay_stores_compact_state_and_the_loss_renders_it():
    env, algo, net, replay = filled()
    assert len(replay) == 4 * 6 * 3
    batch = replay.sample()
    assert "observation" not in batch.keys()
    obs, nxt = learner_frames(env, batch)
    assert obs.shape == nxt.shape == (16, 6, 115, 75)
    # Centred: the agent at the centre (its fading path around it), the whole lake in view.
    own = obs[:, 3]
    assert torch.all(own[:, 57, 37] == 1) and torch.all((own == 1).sum((-1, -2)) == 1)
    assert torch.all(obs[:, 4].sum((-1, -2)) == env.lake.n_water)
    assert replay.bytes_per_transition() < 2000


def test_replay_renders_map_frame_observations():
    env = make_env("algae", agents=2, num_envs=2, max_steps=4, seed=0, trail=0)
    replay = make_replay(env, AlgoConfig(batch_size=8, buffer_size=100), MAP_FRAME)
    _, policy = policy_for(env, MAP_FRAME, SMALL_MAP_NET)
    replay.extend(env.rollout(4, policy, break_when_any_done=False))
    obs, _ = learner_frames(env, replay.sample(), MAP_FRAME)
    assert obs.shape == (8, 5, 58, 38)
    assert torch.all(obs[:, 4] == env.lake.nav.float())
    assert torch.all(obs[:, 3].sum((-1, -2)) == 1)  # the paper's 'own' channel


@pytest.mark.parametrize(("obs", "map_name"), [(CENTRED, "58x38"), (ObservationConfig(budget=True), "58x38"),
                                               (ObservationConfig(view="window", budget=True), "150x121")],
                         ids=["centred", "budget", "window"])
def test_learner_frames_equal_the_acting_frames_within_quantisation(obs, map_name):
    """What the loss sees of a transition is what the policy saw when it acted (8-bit maps aside).

    The window view's replay keeps the maps pooled on its raster (883 pixels for 6 636 cells)."""
    env = make_env("algae", agents=2, num_envs=2, max_steps=5, seed=1, map_name=map_name)
    replay = make_replay(env, AlgoConfig(batch_size=64, buffer_size=100), obs)
    _, policy = policy_for(env, obs)
    data = env.rollout(5, policy, break_when_any_done=False)
    replay.extend(data)
    batch = replay.sample()
    renderer = make_renderer(env.lake, obs)
    step, agent = batch["slot"] % 5, batch["agent"].long()  # slots run mission-major, 5 steps each
    mission = batch["slot"] // 5
    for prefix, seen in zip(((), ("next",)), learner_frames(env, batch, obs), strict=True):
        acted = renderer(data[prefix].clone() if prefix else data.clone())["agents", "observation"]
        stored = acted[mission, step, agent]
        assert (seen - stored).abs().max() <= 1.0 / 255 + 1e-6
    stored_maps = replay.missions.storage[0].get("mu").shape[-1]
    assert stored_maps == (make_renderer(env.lake, obs).raster.n_pixels if obs.view == "window" else env.lake.n_water)


def test_collected_state_is_compact():
    """Bytes per collected mission-step: the state, not the frames (20x fewer at least)."""
    env = make_env("algae", agents=3, num_envs=2, max_steps=3, seed=0)
    _, policy = policy_for(env)
    data = env.rollout(3, policy, break_when_any_done=False).exclude(("agents", "action_value"))
    per_step = sum(v.element_size() * v[0, 0].numel() for v in data.values(True, True))
    frames = 2 * 3 * 6 * 115 * 75 * 4  # what observation and next observation held as frames
    assert per_step * 20 < frames, per_step


def test_loss_updates_priorities_and_target_moves():
    env, algo, net, replay = filled()
    loss_module = make_loss(env.lake, ObservationConfig(), net, algo)
    target = make_target_updater(loss_module, AlgoConfig(tau=0.5))
    optim = make_optimizer(loss_module, AlgoConfig(lr=1e-3))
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


def test_the_fused_target_update_moves_the_target_as_torchrls_soft_update_does():
    """FleetSoftUpdate's one lerp over the cached tensors gives TorchRL's SoftUpdate's target to the
    bit, also after the loss's state is loaded (a resume copies into the same tensors)."""
    import copy

    from torchrl.objectives import SoftUpdate

    env, algo, net, replay = filled()
    ours = make_loss(env.lake, ObservationConfig(), net, algo)
    theirs = copy.deepcopy(ours)
    fast, slow = make_target_updater(ours, AlgoConfig(tau=0.05)), SoftUpdate(theirs, tau=1 - 0.95 ** 10)
    with torch.no_grad():  # the online networks move away from their targets, alike
        for p, q in zip(ours.value_network_params.values(True, True), theirs.value_network_params.values(True, True),
                        strict=True):
            noise = torch.randn_like(p)
            p.add_(noise)
            q.add_(noise)

    def same() -> bool:
        pairs = zip(ours.target_value_network_params.values(True, True),
                    theirs.target_value_network_params.values(True, True), strict=True)
        return all(torch.equal(a, b) for a, b in pairs)

    start = [t.clone() for t in ours.target_value_network_params.values(True, True)]
    for _ in range(3):
        fast.step()
        slow.step()
    assert same() and not all(torch.equal(a, b) for a, b in
                              zip(start, ours.target_value_network_params.values(True, True), strict=True))
    with torch.no_grad():
        for p in theirs.value_network_params.values(True, True):
            p.mul_(0.5)
    ours.load_state_dict(copy.deepcopy(theirs.state_dict()))
    fast.step()
    slow.step()
    assert same()


def test_the_learners_fused_adam_steps_as_the_per_tensor_loop_does():
    """make_optimizer's fused Adam moves the online network as torch's default Adam would."""
    env, algo, net, replay = filled()
    loss_module = make_loss(env.lake, ObservationConfig(), net, algo)
    start = [p.detach().clone() for p in loss_module.parameters()]
    twin = [p.clone().requires_grad_() for p in start]
    fused, loop = make_optimizer(loss_module, AlgoConfig(lr=1e-3)), torch.optim.Adam(twin, lr=1e-3, foreach=False)
    for _ in range(3):
        fused.zero_grad()
        loss_module(replay.sample())["loss"].backward()
        for mine, other in zip(loss_module.parameters(), twin, strict=True):
            other.grad = mine.grad.clone()
        fused.step()
        loop.step()
    moved = max((p.detach() - s).abs().max() for p, s in zip(loss_module.parameters(), start, strict=True))
    apart = max((p.detach() - q.detach()).abs().max() for p, q in zip(loss_module.parameters(), twin, strict=True))
    assert moved > 1e-4 and apart < 1e-3 * moved, (moved, apart)  # apart: float rounding only


def test_loss_renders_each_next_state_once_with_torchrl_values():
    """FleetDQNLoss draws the next frames once for both double-DQN reads; loss and td_error equal
    TorchRL's DQNLoss on a value network that renders at every read."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import QValueModule
    from torchrl.objectives import DQNLoss

    env, algo, net, replay = filled()
    ours = make_loss(env.lake, ObservationConfig(), net, algo)
    plain = DQNLoss(TensorDictSequential(
        make_renderer(env.lake, ObservationConfig(), "agent"),
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical", action_mask_key="action_mask")),
        loss_function=algo.loss, delay_value=True, double_dqn=True, action_space="categorical")
    plain.set_keys(reward="reward", done="done", terminated="terminated", priority="td_error")
    plain.make_value_estimator(gamma=algo.gamma)
    renderer = ours.value_network[0]
    calls = []
    renderer.register_forward_pre_hook(lambda module, args: calls.append("observation" in args[0].keys()))
    batch = replay.sample()
    a, b = batch.clone(False), batch.clone(False)
    assert torch.equal(ours(a)["loss"], plain(b)["loss"])
    assert torch.equal(a["td_error"], b["td_error"])
    assert calls.count(False) == 2, calls  # the state and the next state, each drawn once


def test_double_dqn_argmax_respects_next_action_mask():
    """Through DQNLoss itself: the next-state mask censors the argmax, so a masked best move never bootstraps."""
    torch.manual_seed(0)
    env, algo, net, replay = filled()
    loss_module = make_loss(env.lake, ObservationConfig(), net, AlgoConfig(gamma=1.0))
    batch = replay.sample()
    obs, next_frames = learner_frames(env, batch)
    with torch.no_grad():
        q, q_next = net(obs), net(next_frames)
    best = q_next.argmax(-1)
    mask = torch.ones_like(batch["next", "action_mask"])
    mask[torch.arange(len(best)), best] = False
    for key in ("done", "terminated"):
        batch["next", key] = torch.zeros_like(batch["next", key])
    batch["next", "reward"] = torch.zeros_like(batch["next", "reward"])
    batch["next", "action_mask"] = mask
    loss_module(batch)
    q_taken = q.gather(-1, batch["action"][:, None])[:, 0]
    masked = q_next.masked_fill(~mask, -torch.inf).amax(-1)  # the target net equals the online one at start
    td_error = batch["td_error"].reshape(-1)
    assert torch.allclose(td_error, (q_taken - masked) ** 2, atol=1e-5)
    assert not torch.allclose(td_error, (q_taken - q_next.amax(-1)) ** 2, atol=1e-5)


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
    replay = make_replay(env, AlgoConfig(batch_size=24, buffer_size=24, n_steps=3, gamma=0.9), ObservationConfig())
    data = env.rollout(6, policy_for(env)[1], break_when_any_done=False)
    replay.extend(data)
    batch = replay.buffer.storage[:]  # rows in (mission, step, agent) order
    rewards = data["next", "agents", "reward"]
    assert torch.allclose(batch["next", "reward"][0], rewards[0, 0, 0] + 0.9 * rewards[0, 1, 0] + 0.81 * rewards[0, 2, 0])
    assert batch["steps_to_next_obs"].reshape(2, 6, 2)[0, :, 0].tolist() == [3, 3, 3, 3, 2, 1]
    # The bootstrap state of step 0 is the state after step 2.
    assert torch.equal(joined(replay)["next", "track"][0, :, 0], data["next", "agents", "position"][0, 2])


def quantised(x: torch.Tensor) -> torch.Tensor:
    return dequantise(quantise(x))


def joined(replay) -> TensorDict:
    """Every stored transition with its mission-step's state and next state, in buffer order."""
    rows = replay.buffer.storage[: len(replay)].clone()
    return JoinMissionState(replay.missions, replay.ends, replay.coverage, replay.budget, replay.gap_scale)(rows)


def test_each_transition_bootstraps_from_the_state_after_its_window():
    """3-step targets read the collected state after the window: a later step's own, or an end state."""
    steps = 6
    env = make_env("algae", agents=2, num_envs=2, max_steps=steps, seed=0)
    replay = make_replay(env, AlgoConfig(buffer_size=100, n_steps=3), ObservationConfig())
    _, policy = policy_for(env)
    data = env.rollout(steps, policy, break_when_any_done=False)
    # Mission 0 ends early after step 2 (and its next state there is no step's own, so mark it).
    data["next", "done"][0, 2] = True
    data["next", MU_KEY][0, 2] = 0.0
    replay.extend(data)
    assert len(replay.missions) == 2 * steps and len(replay.ends) == 3  # the two batch ends and the early end
    rows = joined(replay)
    step = torch.arange(len(replay)) // 2  # two agents per mission-step, mission-major
    b, t = step // steps, step % steps
    ends = torch.tensor([[2, 2, 2, 5, 5, 5], [2, 3, 4, 5, 5, 5]])
    last = ends[b, t]
    assert torch.equal(rows["steps_to_next_obs"][:, 0].long(), last - t + 1)
    assert torch.equal(rows[MU_KEY], quantised(data[MU_KEY][b, t]))
    assert torch.equal(rows["next", MU_KEY], quantised(data["next", MU_KEY][b, last]))
    assert torch.equal(rows["next", "track"], data["next", TRACK_KEY][b, last].long())


def test_a_buffer_saved_before_end_states_loads_with_the_same_transitions():
    """Old buffer checkpoints stored every mission row with its next state: they resume unchanged."""
    env, algo, _, replay = filled()
    new = replay.state_dict()
    rows = joined(replay)
    missions = as_rows(new["missions"]["rows"]).clone()
    assert "gap" in missions.keys()  # the coverage channel: every stored key must come back
    following = missions.clone().zero_()
    for i in range(len(replay)):  # every transition of a mission-step shares its next state
        j = rows["next_slot"][i]
        following[rows["slot"][i]] = replay.ends.storage[j] if rows["next_end"][i] else replay.missions.storage[j]
    # as an old file loads: its rows as plain dicts of tensors (``checkpoint.load``)
    old = {"missions": {**new["missions"], "rows": missions.update({"next": following}).to_dict()},
           "buffer": {**new["buffer"], "rows": as_rows(new["buffer"]["rows"]).exclude("next_slot", "next_end").to_dict()}}
    loaded = make_replay(env, algo, ObservationConfig())
    loaded.load_state_dict(old)
    again = joined(loaded)
    for key in (MU_KEY, SIGMA_KEY, GAP_KEY, "track", ("next", MU_KEY), ("next", SIGMA_KEY), ("next", GAP_KEY),
                ("next", "track"), "action"):
        assert torch.equal(again[key], rows[key]), key


def test_a_saved_replay_is_plain_and_loads_the_same_priorities_and_samples(tmp_path):
    """A buffer's state is tensors and plain containers (a checkpoint loads it with ``weights_only=True``)."""
    from lgpmarl import checkpoint

    env, algo, _, replay = filled()
    sampled = replay.sample()
    replay.update_priority(sampled.set("td_error", torch.rand(sampled.shape[0]) ** 2))  # priorities of their own
    checkpoint.save(tmp_path / "replay.pt", {"replay": replay.state_dict()})
    with checkpoint.only_these_globals([]):  # torch's own types only, not tensordict's
        state = torch.load(tmp_path / "replay.pt", weights_only=True)["replay"]
    loaded = make_replay(env, algo, ObservationConfig())
    loaded.load_state_dict(state)
    a, b = replay.buffer.sampler, loaded.buffer.sampler
    n = torch.arange(a._sum_tree.size)
    assert torch.equal(a._sum_tree.at(n), b._sum_tree.at(n)) and torch.equal(a._min_tree.at(n), b._min_tree.at(n))
    assert a._sum_tree.query(0, len(replay)) == b._sum_tree.query(0, len(replay))
    loaded.generator.set_state(replay.generator.get_state())
    assert torch.equal(joined(loaded)["action"], joined(replay)["action"])
    assert torch.equal(loaded.sample()["index"], replay.sample()["index"])


def test_prefer_new_consensus_revisits_only_when_no_new_cell_is_in_reach():
    """An untrained network's fleet, with and without ``consensus.prefer_new``: the same env and missions."""
    from lgpmarl.keys import POSITION_KEY

    def revisits(prefer_new: bool) -> tuple[int, int]:
        env = make_env("algae", agents=3, num_envs=4, max_steps=20, seed=0)
        torch.manual_seed(0)
        renderer = make_renderer(env.lake, CENTRED)
        policy = make_fleet_policy(renderer, make_qnet(renderer, LEAN), prefer_new=prefer_new)
        td = env.rollout(20, policy, break_when_any_done=False)
        cells = torch.cat([td.get(POSITION_KEY)[:, :1], td.get(("next", *POSITION_KEY))], 1)  # (B, T+1, N, 2)
        flat = (cells[..., 0] * env.lake.shape[1] + cells[..., 1]).flatten(1)  # every sample of a mission
        distinct = sum(int(row.unique().numel()) for row in flat)
        return flat.numel() - distinct, flat.numel()

    stale, total = revisits(False)
    fresh, _ = revisits(True)
    assert fresh < stale and fresh <= 0.05 * total, (fresh, stale, total)  # boxed in by samples, a vehicle may revisit
