"""Baseline planners (LMPP, RWPP, EG-PSO): safety, coverage, model improvement, state re-initialisation.

Safety and coverage do not depend on the field model, so the 18 full missions of the
(benchmark, fleet size, planner) matrix run on local GPs without hyper-parameter fits; they are
cached and shared between tests. The PSO's model-improvement check runs on the global GP it is
meant for.
"""

from __future__ import annotations

import itertools
from functools import cache
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict

from lgpmarl.consensus import ACTION_KEY, VALUE_KEY
from lgpmarl.env import IPPEnv
from lgpmarl.gp import KernelConfig
from lgpmarl.lake import make_lake
from lgpmarl.metrics import checkpoint_metrics
from lgpmarl.navigation import MOVES, on_water
from lgpmarl.planners import PLANNERS, make_planner
from lgpmarl.planners.lawnmower import LawnMower
from lgpmarl.planners.pso import EGPSO
from lgpmarl.planners.wanderer import RandomWanderer

CHEAP = KernelConfig(steps=0, grid=0)  # safety and coverage do not depend on the fit
BENCHMARKS = ("wqp", "algae")
NUM_ENVS = 4

# Small tensors: a second intra-op thread only adds contention (7x slower on a busy 2-core box).
pytestmark = pytest.mark.usefixtures("one_thread")


def make_env(benchmark: str, agents: int, model: str = "local", seed: int = 0, **kwargs) -> IPPEnv:
    """IPPEnv with cheap local GPs (no hyper-parameter fit) or the PSO's global GP."""
    kernel = CHEAP if model == "local" else None
    return IPPEnv(benchmark, agents=agents, num_envs=kwargs.pop("num_envs", NUM_ENVS), kernel=kernel,
                  model=model, seed=seed, **kwargs)


@cache
def mission(benchmark: str, agents: int, planner: str, num_envs: int = NUM_ENVS):
    """One full mission of ``num_envs`` envs; the same missions (env seed) for every planner."""
    env = make_env(benchmark, agents, seed=10 * agents + len(benchmark), num_envs=num_envs)
    policy = make_planner(planner, env, seed=agents)
    with torch.no_grad():
        td = env.rollout(env.max_steps, policy, break_when_any_done=False)
    return env, td


def path(td) -> torch.Tensor:
    """(B, T+1, N, 2) positions, start included."""
    return torch.cat((td.get(("agents", "position"))[:, :1], td.get(("next", "agents", "position"))), 1)


def distinct_cells(td) -> torch.Tensor:
    """(B,) number of distinct cells the fleet visited."""
    p = path(td)
    return torch.tensor([len(set(map(tuple, p[b].reshape(-1, 2).tolist()))) for b in range(p.shape[0])])


def assert_safe(env: IPPEnv, td) -> None:
    p = path(td)
    assert td.get(ACTION_KEY).min() >= 0 and td.get(ACTION_KEY).max() < 8
    assert on_water(env.lake, p).all(), "a vehicle left the water"
    assert td.get(("next", "agents", "collisions")).sum() == 0, "a move was rejected"
    n = p.shape[2]
    for i, j in itertools.combinations(range(n), 2):
        assert (p[:, :, i] != p[:, :, j]).any(-1).all(), f"agents {i} and {j} shared a cell"


# ---------------------------------------------------------------------------- full missions
@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("agents", (1, 2, 3))
@pytest.mark.parametrize("benchmark", BENCHMARKS)
def test_full_mission_is_safe(benchmark: str, agents: int, planner: str) -> None:
    env, td = mission(benchmark, agents, planner)
    assert td.batch_size == torch.Size([NUM_ENVS, env.max_steps])
    assert td.get(VALUE_KEY).shape == (NUM_ENVS, env.max_steps, agents, 8)
    assert_safe(env, td)
    # Every vehicle keeps moving: every executed move is a real 2 px move.
    assert (td.get(("next", "agents", "distance"))[:, -1] >= 2 * env.max_steps).all()


def test_lawn_mower_covers_more_than_wanderer() -> None:
    """Over 96 missions (the planners ignore the field, so one benchmark serves)."""
    lmpp = torch.cat([distinct_cells(mission("wqp", n, "lmpp", 32)[1]) for n in (1, 2, 3)])
    rwpp = torch.cat([distinct_cells(mission("wqp", n, "rwpp", 32)[1]) for n in (1, 2, 3)])
    assert lmpp.float().mean() > rwpp.float().mean()


def test_lawn_mower_sweeps_parallel_lines() -> None:
    """Along a mission a single mower only ever uses its heading, its reverse and its side moves."""
    env, td = mission("wqp", 1, "lmpp")
    action = td.get(ACTION_KEY)[..., 0]  # (B, T)
    for b in range(action.shape[0]):
        heading = action[b].mode().values.item()
        line = torch.tensor([heading, (heading + 4) % 8])
        assert torch.isin(action[b], line).float().mean() > 0.5, action[b].tolist()


def test_pso_moves_and_improves_global_model() -> None:
    env = make_env("wqp", 2, model="global", seed=5)
    policy = make_planner("pso", env, seed=0)
    with torch.no_grad():
        td = env.rollout(env.max_steps, policy, break_when_any_done=False)
    assert_safe(env, td)
    assert (td.get(("next", "agents", "distance"))[:, -1] > 0).all()
    start, end = td.get("nsor")[:, 0, 0], td.get(("next", "nsor"))[:, -1, 0]
    assert end.mean() < start.mean()
    assert (end < start).float().mean() >= 0.75
    # The metrics module agrees with the env's own nSoR (the last step is not auto-reset).
    metrics = checkpoint_metrics(env.lake, env.truth, td)
    torch.testing.assert_close(metrics["100%"]["nsor"], end, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("planner", PLANNERS)
def test_state_reinitialises_on_new_mission(planner: str) -> None:
    """Two missions in one rollout (auto-reset): the state is reset exactly at each mission start."""
    env = make_env("algae", 2, seed=3, max_steps=10)
    policy = make_planner(planner, env, seed=0)
    module = policy.module[0]
    events = []
    original = module.reset_state

    def spy(new, td):
        original(new, td)
        events.append((new.clone(), {k: v.clone() for k, v in vars(module).items() if isinstance(v, torch.Tensor)}))

    module.reset_state = spy
    with torch.no_grad():
        td = env.rollout(2 * env.max_steps, policy, break_when_any_done=False)
    assert_safe(env, td)
    steps = td.get("step")[..., 0]  # (B, T)
    assert (steps[:, 0] == 0).all() and (steps[:, env.max_steps] == 0).all()
    for t, (new, state) in enumerate(events):
        assert torch.equal(new, steps[:, t] == 0), t
        if t == env.max_steps:  # the second mission's first decision sees fresh state
            if planner == "pso":
                assert torch.isinf(state["best_value"]).all() and (state["velocity"] == 0).all()
                pos = td.get(("agents", "position"))[:, t].float()
                torch.testing.assert_close(state["best_position"], pos)
            elif planner == "lmpp":
                assert (state["turn"] == 0).all()
                assert torch.equal(state["side"], (state["heading"] - 2) % 8)
            else:
                mask = td.get(("agents", "action_mask"))[:, t]
                assert torch.gather(mask, -1, state["heading"][..., None]).all()


@pytest.mark.parametrize("planner", PLANNERS)
def test_same_seed_same_missions_same_paths(planner: str) -> None:
    runs = []
    for _ in range(2):
        env = make_env("wqp", 2, num_envs=2, seed=7, max_steps=8)
        with torch.no_grad():
            runs.append(env.rollout(env.max_steps, make_planner(planner, env, seed=3), break_when_any_done=False))
    assert torch.equal(runs[0].get(ACTION_KEY), runs[1].get(ACTION_KEY))


# ---------------------------------------------------------------------------- decision rules
def fake_env(agents: int = 1):
    return SimpleNamespace(n_agents=agents, lake=make_lake())


def state_td(mask, position, step, **extra) -> TensorDict:
    """A (B,) tensordict shaped like the env's for hand-made decisions."""
    mask = torch.as_tensor(mask, dtype=torch.bool)
    b, n = mask.shape[:2]
    agents = {"action_mask": mask, "position": torch.as_tensor(position).long()}
    if "measurement" in extra:
        agents["measurement"] = torch.as_tensor(extra.pop("measurement")).float().reshape(b, n, 1)
    td = TensorDict(agents=TensorDict(agents, batch_size=(b, n)),
                    step=torch.as_tensor(step).long().reshape(b, 1), batch_size=(b,))
    for k, v in extra.items():
        td.set(k, torch.as_tensor(v).float())
    return td


def open_mask(b: int = 1, n: int = 1, closed: tuple = ()) -> torch.Tensor:
    mask = torch.ones(b, n, 8, dtype=torch.bool)
    for a in closed:
        mask[..., a] = False
    return mask


def test_lawn_mower_turn_sequence() -> None:
    mower = LawnMower(fake_env(), seed=0, sidesteps=2)
    pos = torch.tensor([[[20, 10]]])
    mower(state_td(open_mask(), pos, 0))  # initialises the state

    def set_state(heading, side, turn):
        mower.heading[:], mower.side[:], mower.turn[:] = heading, side, turn

    def best(closed=(), step=1):
        return mower(state_td(open_mask(closed=closed), pos, step)).get(VALUE_KEY).argmax(-1).item()

    set_state(0, 6, 0)  # south, sweeping west
    assert best() == 0  # open: keep going south
    assert best(closed=(0,)) == 6  # blocked: side
    assert best() == 6  # second sidestep
    assert mower.heading.item() == 4  # then reversed
    assert best() == 4  # back north on the next line
    # North blocked: the side stays west (6), not the reverse's perpendicular.
    assert best(closed=(4,)) == 6 and mower.side.item() == 6
    # West blocked mid-turn, diagonals open: the diagonal away from the wall is a sidestep too.
    assert best(closed=(6,)) == 7 and mower.heading.item() == 0
    # No side move at all mid-turn: the turn ends, the side flips, the mower runs back.
    set_state(4, 6, 1)
    assert best(closed=(5, 6, 7)) == 0
    assert (mower.heading.item(), mower.side.item(), mower.turn.item()) == (0, 2, 0)
    # Blocked ahead and at the side, side diagonals open: closest to the side, away from the wall.
    set_state(0, 6, 0)
    assert best(closed=(0, 6, 7)) == 5 and mower.turn.item() == 1
    # Blocked with the whole side half-plane closed (the lake's edge): the side flips to east
    # and the turn is half as wide (one move here), so the heading reverses at once.
    set_state(0, 6, 0)
    assert best(closed=(0, 5, 6, 7)) == 2
    assert (mower.heading.item(), mower.side.item(), mower.turn.item()) == (4, 2, 0)


def test_lawn_mower_preferences_ordered_by_angle() -> None:
    mower = LawnMower(fake_env(), seed=0)
    values = mower(state_td(open_mask(), torch.tensor([[[20, 10]]]), 0)).get(VALUE_KEY)[0, 0]
    chosen = values.argmax().item()
    order = values.argsort(descending=True).tolist()
    dist = [min((a - chosen) % 8, (chosen - a) % 8) for a in order]
    assert dist == sorted(dist) and dist[0] == 0


def test_wanderer_never_reverses_unless_forced() -> None:
    b = 64
    walker = RandomWanderer(fake_env(), seed=1)
    pos = torch.tensor([[20, 10]]).expand(b, 1, 2)
    walker(state_td(open_mask(b), pos, torch.zeros(b)))
    walker.heading[:] = 2  # east
    choice = walker(state_td(open_mask(b, closed=(2,)), pos, torch.ones(b))).get(VALUE_KEY).argmax(-1)
    assert not (choice == 6).any() and not (choice == 2).any()
    assert len(set(choice.flatten().tolist())) > 3  # random among the others
    walker.heading[:] = 2
    only_back = open_mask(b, closed=(0, 1, 2, 3, 4, 5, 7))
    choice = walker(state_td(only_back, pos, torch.full((b,), 2))).get(VALUE_KEY).argmax(-1)
    assert (choice == 6).all()


def test_wanderer_keeps_heading_and_resets_only_new_missions() -> None:
    walker = RandomWanderer(fake_env(2), seed=0)
    pos = torch.tensor([[[20, 10], [24, 10]]]).expand(2, 2, 2)
    walker(state_td(open_mask(2, 2), pos, [0, 0]))
    first = walker.heading.clone()
    walker(state_td(open_mask(2, 2), pos, [3, 3]))
    assert torch.equal(walker.heading, first)
    # Only mission 0 starts over: only its agents may change their heading (to an allowed one).
    mask = open_mask(2, 2, closed=tuple(range(8)))
    mask[0, :, 5] = True
    walker(state_td(mask, pos, [0, 4]))
    assert (walker.heading[0] == 5).all() and torch.equal(walker.heading[1], first[1])


def pso_td(position, measurement, step, sigma_cell, mu_cell=None):
    lake = make_lake()
    assert all(lake.nav[p].item() for p in [*position, sigma_cell])
    sigma = torch.zeros(1, lake.n_water)
    sigma[0, lake.cell_index[sigma_cell]] = 1.0
    mu = torch.zeros(1, lake.n_water)
    if mu_cell is not None:
        mu[0, lake.cell_index[mu_cell]] = 1.0
    n = len(position)
    return state_td(open_mask(1, n), torch.tensor([position]), step, measurement=[measurement],
                    model_mu=mu, model_sigma=sigma)


def test_pso_heads_to_uncertainty() -> None:
    pso = EGPSO(fake_env(), seed=0)
    td = pso(pso_td([(20, 10)], [0.3], 0, sigma_cell=(34, 10)))  # straight south
    values = td.get(VALUE_KEY)[0, 0]
    assert values.argmax().item() == 0
    assert 2.0 - 1e-5 <= pso.velocity.norm().item() <= 5.0 + 1e-5
    torch.testing.assert_close(values[0], torch.tensor(1.0))  # cosine, pure south velocity
    for _ in range(30):  # the norm stays within [2, 5]
        pso(pso_td([(20, 10)], [0.3], 1, sigma_cell=(20, 18)))
        assert 2.0 - 1e-5 <= pso.velocity.norm().item() <= 5.0 + 1e-5
    assert pso(pso_td([(20, 10)], [0.3], 2, sigma_cell=(20, 18))).get(VALUE_KEY)[0, 0].argmax().item() == 2


def test_pso_personal_best_uses_current_measurement() -> None:
    pso = EGPSO(fake_env(2), seed=0)
    pso(pso_td([(20, 10), (24, 10)], [0.5, 0.2], 0, sigma_cell=(34, 10)))
    torch.testing.assert_close(pso.best_value, torch.tensor([[0.5, 0.2]]))
    pso(pso_td([(22, 10), (26, 12)], [0.9, 0.1], 1, sigma_cell=(34, 10)))
    torch.testing.assert_close(pso.best_value, torch.tensor([[0.9, 0.2]]))
    assert pso.best_position.tolist() == [[[22.0, 10.0], [24.0, 10.0]]]
    pso(pso_td([(24, 10), (28, 12)], [0.1, 0.6], 2, sigma_cell=(34, 10)))
    assert pso.best_position.tolist() == [[[22.0, 10.0], [28.0, 12.0]]]
    torch.testing.assert_close(pso.best_value, torch.tensor([[0.9, 0.6]]))


def test_pso_pulls_to_personal_best_without_other_terms() -> None:
    pso = EGPSO(fake_env(), seed=0, coefficients=(0.0, 1.0, 0.0, 0.0, 0.0))
    pso(pso_td([(20, 10)], [0.9], 0, sigma_cell=(34, 10)))
    values = pso(pso_td([(20, 14)], [0.1], 1, sigma_cell=(34, 10))).get(VALUE_KEY)[0, 0]
    assert values.argmax().item() == 6  # back west to the best cell
    assert torch.equal(MOVES[6], torch.tensor([0, -2]))


def test_make_planner_rejects_unknown() -> None:
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("astar", fake_env())


@pytest.mark.cuda
@pytest.mark.parametrize("planner", PLANNERS)
def test_planners_on_cuda(planner: str) -> None:
    env = make_env("algae", 3, model="global" if planner == "pso" else "local", device="cuda", max_steps=12)
    policy = make_planner(planner, env, seed=0)
    with torch.no_grad():
        td = env.rollout(2 * env.max_steps, policy, break_when_any_done=False)
    assert td.get(VALUE_KEY).device.type == "cuda"
    assert_safe(env, td.cpu())


def test_eg_pso_global_gp_stays_in_its_start_basin():
    """EG-PSO's global GP fit must not jump to the likelihood's degenerate maximum (lengthscale at its
    1e4 bound, a flat mean): of 20 algae missions flown together, mission 18 ended at nSoR 1.7 with a
    profile-likelihood grid over the lengthscale range, and ends near 0.5 with the fit from the
    previous step's values."""
    import dataclasses

    from lgpmarl.evaluation import run_missions
    from lgpmarl.gp import GLOBAL_KERNEL

    finals = {}
    for name, kernel in (("default", GLOBAL_KERNEL), ("grid", dataclasses.replace(GLOBAL_KERNEL, grid=8))):
        env = IPPEnv("algae", agents=3, num_envs=20, model="global", kernel=kernel, seed=0)
        td = run_missions(env, make_planner("pso", env, seed=0), 0).td
        finals[name] = td.get(("next", "nsor"))[18, -1].item()
        if name == "default":
            assert env.model.lengthscales.max() < 1e3
    assert finals["default"] < 0.8 < 1.2 < finals["grid"], finals
