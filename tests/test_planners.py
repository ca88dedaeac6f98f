"""Baseline planners (LMPP, RWPP, EG-PSO, RHP): safety, coverage, model improvement, state re-initialisation.

Safety and coverage do not depend on the field model, so the 24 full missions of the
(benchmark, fleet size, planner) matrix run on local GPs without hyper-parameter fits; they are
cached and shared between tests. The PSO's model-improvement check runs on the global GP it is
meant for; the receding-horizon planner's search is checked against the enumeration of its paths.
"""

from __future__ import annotations

import itertools
from functools import cache
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict

from lgpmarl.config import ConfigError, RHPConfig
from lgpmarl.consensus import ACTION_KEY, VALUE_KEY
from lgpmarl.defaults import ACQUISITIONS
from lgpmarl.env import IPPEnv
from lgpmarl.gp import KernelConfig
from lgpmarl.lake import make_lake
from lgpmarl.metrics import checkpoint_metrics
from lgpmarl.navigation import MOVES, move_targets, on_water
from lgpmarl.planners import PLANNERS, make_planner
from lgpmarl.planners.lawnmower import LawnMower
from lgpmarl.planners.pso import EGPSO
from lgpmarl.planners.rhp import (
    RecedingHorizon,
    rank_preferences,
    sample_update,
    squared_correlations,
)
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
            elif planner == "rwpp":
                mask = td.get(("agents", "action_mask"))[:, t]
                assert torch.gather(mask, -1, state["heading"][..., None]).all()
            # rhp keeps no state: it replans on the tensordict's maps at every step.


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


# ---------------------------------------------------------------------------- receding horizon
def maps_td(env: IPPEnv, positions, mu: torch.Tensor, sigma: torch.Tensor, gap: torch.Tensor | None = None):
    """A hand-made step of ``env``'s missions with the given model maps (no cell sampled unless ``gap`` says)."""
    pos = torch.as_tensor(positions).long()
    mask = on_water(env.lake, move_targets(pos, env.lake.moves))
    gap = torch.ones_like(mu) if gap is None else gap
    return state_td(mask, pos, torch.ones(pos.shape[0]), model_mu=mu, model_sigma=sigma, sample_gap=gap)


def quiet_maps(lake, sigma: float = 0.01) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, n_water) mu = 0 and a small sigma: a lake mapped already, with no cell of interest."""
    return torch.zeros(1, lake.n_water), torch.full((1, lake.n_water), sigma)


@pytest.mark.parametrize("acquisition", ACQUISITIONS)
def test_rhp_heads_to_the_uncertainty_of_interest(acquisition: str) -> None:
    """East of the vehicle, uncertain cells of interest; west, nearer and as uncertain, cells whose mean is so
    low that mu + sigma stays under the threshold: the vehicle heads east."""
    env = make_env("algae", 1, num_envs=1)
    lake = env.lake
    mu, sigma = quiet_maps(lake)
    rows, cols = lake.water.unbind(1)
    band = (rows >= 20) & (rows <= 28)
    east, west = band & (cols >= 16), band & (cols <= 10)
    sigma[0, east | west] = 1.0
    mu[0, west] = -0.7  # mu + sigma = 0.3 < 0.4
    values = make_planner("rhp", env, acquisition=acquisition).module[0](
        maps_td(env, [[(24, 12)]], mu, sigma)).get(VALUE_KEY)[0, 0]
    assert values.argmax().item() in (1, 2, 3), values  # south-east, east, north-east
    assert values[[1, 2, 3]].max() > values[[5, 6, 7]].max() + 0.5


def test_rhp_sample_update_takes_sigma_to_the_noise_at_the_sample_and_leaves_far_cells() -> None:
    lake = make_lake()
    cell, noise = torch.tensor([24, 12]), 1e-5
    x = lake.cell_index[24, 12]
    sigma2 = torch.full((lake.n_water,), 0.25)
    r2 = squared_correlations(lake.water, cell, torch.tensor(2.0))
    new = sample_update(sigma2, r2, x, noise)
    assert noise / 2 < new[x] < 2 * noise  # sigma ~ sqrt(noise)
    d = lake.distances_to(cell)
    far, near = d > 20, (d > 0) & (d <= 2)  # 10 and 1 lengthscales away
    assert far.any() and torch.equal(new[far], sigma2[far])
    assert (new[near] < 0.7 * sigma2[near]).all() and (new <= sigma2).all()
    # Sampled already: the model keeps one sample per cell, so nothing changes.
    assert torch.equal(sample_update(new, r2, x, noise, torch.tensor(False)), new)
    # The local GPs: a sample reaches only the cells predicted by a GP that trains on it.
    env = make_env("algae", 1, num_envs=1)
    planner = make_planner("rhp", env).module[0]
    _, _, rows = planner._reachable(cell[None], planner._lengthscales(1))
    reach = rows[0, planner.root]
    assert (reach[d > 3 * env.model.radius] == 0).all() and (reach[d <= env.model.radius] > 0).all()


def enumerated_preferences(env: IPPEnv, planner: RecedingHorizon, td) -> torch.Tensor:
    """The planner's (B, N, 8) preferences by enumerating its 8^H paths one at a time: each sample a
    ``sample_update`` with the model's lengthscale at the sample's local GP, reaching the cells a GP that
    trains on it predicts; each vehicle on the maps its predecessors' best paths left."""
    lake, model = env.lake, env.model
    predicts = torch.zeros(model.n_gps, lake.n_water, dtype=torch.bool)
    for k in range(model.n_gps):
        predicts[k, model.test_cells[k][model.test_valid[k]]] = True
    owner = torch.cdist(lake.water.float(), model.centroids.float()).argmin(1)
    ls = model.lengthscales.float()
    out = torch.empty(td.batch_size[0], env.n_agents, 8)
    for b in range(td.batch_size[0]):
        mu, sigma = td.get("model_mu")[b], td.get("model_sigma")[b]
        sigma2, sampled = sigma.square(), td.get("sample_gap")[b] == 0
        weight = (mu + planner.beta * sigma >= planner.threshold).float()
        weight = weight if weight.any() else torch.ones_like(weight)
        for i in range(env.n_agents):
            best, top = torch.full((8,), -torch.inf), (-torch.inf, None)
            for moves in itertools.product(range(8), repeat=planner.horizon):
                cell, s2, seen, value = td.get(("agents", "position"))[b, i], sigma2, sampled, 0.0
                for a in moves:
                    cell = cell + lake.moves[a]
                    if not on_water(lake, cell):
                        value = -torch.inf
                        break
                    x = lake.cell_index[cell[0], cell[1]]
                    r2 = squared_correlations(lake.water, cell, ls[b, owner[x]]) * predicts[model.member[:, x]].any(0)
                    after = sample_update(s2, r2, x, planner.noise, ~seen[x])
                    if planner.acquisition == "interest":
                        value += float((weight * (s2 - after)).sum())
                    else:
                        value += float((mu[x] + planner.kappa * s2[x].sqrt()) * ~seen[x])
                    s2, seen = after, seen.clone()
                    seen[x] = True
                best[moves[0]] = max(best[moves[0]], value)
                if value > top[0]:
                    top = (value, (s2, seen))
            out[b, i] = rank_preferences(best[None], env.n_agents - i)[0]
            sigma2, sampled = top[1]
    return out


@pytest.mark.parametrize("acquisition", ACQUISITIONS)
@pytest.mark.parametrize("horizon", (1, 2))
def test_rhp_search_scores_paths_as_their_enumeration_does(horizon: int, acquisition: str) -> None:
    """Horizon 1 is the greedy planner (the best one-sample gain per move); at horizon 2 the tree search
    gives every first move the value of its best of the 8 x 8 paths, as scoring each path alone does. On
    maps of real missions: 2 vehicles after 6 steps, the local GPs fitted."""
    env = IPPEnv("algae", agents=2, num_envs=2, seed=1)
    walk = make_planner("rwpp", env, seed=0)
    td = env.reset()
    with torch.no_grad():
        for _ in range(6):
            td = env.step(walk(td))["next"]
    planner = make_planner("rhp", env, horizon=horizon, acquisition=acquisition).module[0]
    values = planner(td.clone()).get(VALUE_KEY)
    expected = enumerated_preferences(env, planner, td)
    torch.testing.assert_close(values, expected, atol=2e-4, rtol=0)
    assert torch.equal(values.argmax(-1), expected.argmax(-1))


def test_rhp_vehicles_do_not_claim_the_same_uncertainty() -> None:
    """Two pockets of uncertainty, the larger north: alone, the second vehicle would head north; after the
    first vehicle's path there, the pocket left is the south one."""
    env = make_env("algae", 2, num_envs=1)
    lake = env.lake
    mu, sigma = quiet_maps(lake)
    sigma[0, lake.distances_to(torch.tensor([16, 12])) <= 4] = 1.0
    sigma[0, lake.distances_to(torch.tensor([32, 12])) <= 3] = 1.0
    both = make_planner("rhp", env).module[0](maps_td(env, [[(24, 11), (24, 13)]], mu, sigma)).get(VALUE_KEY)[0]
    alone_env = make_env("algae", 1, num_envs=1)
    alone = make_planner("rhp", alone_env).module[0](maps_td(alone_env, [[(24, 13)]], mu, sigma)).get(VALUE_KEY)[0]
    north, south = (3, 4, 5), (7, 0, 1)
    assert both[0].argmax().item() in north and alone[0].argmax().item() in north
    assert both[1].argmax().item() in south
    assert both[0].max() > both[1].max()  # SafeConsensus lets the first vehicle decide first


def test_rhp_beats_the_random_wanderer_on_algae() -> None:
    """10 held-out algae missions of 3 vehicles on 58x38, 20 steps each: lower mean final nSoR than RWPP's
    (0.454 against 0.688 here; on the first 10 missions of evaluation seeds 1, 2 and 3 0.475 against 0.642,
    0.462 against 0.677 and 0.409 against 0.673; the narrowest seen, missions 10-19 of seed 0, 0.572 against 0.640)."""
    from lgpmarl.evaluation import TEST_SEED, run_missions

    final = {}
    for name in ("rwpp", "rhp"):
        env = IPPEnv("algae", agents=3, num_envs=10, max_steps=20, seed=0)
        td = run_missions(env, make_planner(name, env, seed=0), TEST_SEED).td
        final[name] = td.get(("next", "nsor"))[:, -1, 0]
    assert final["rhp"].mean() < final["rwpp"].mean() - 0.05, final


def test_rhp_flies_on_the_global_gp_too() -> None:
    env = make_env("algae", 2, model="global", num_envs=2, seed=4, max_steps=6)
    with torch.no_grad():
        td = env.rollout(env.max_steps, make_planner("rhp", env, acquisition="ucb"), break_when_any_done=False)
    assert_safe(env, td)


def test_rhp_settings_are_checked() -> None:
    env = make_env("algae", 1, num_envs=1)
    for bad in ({"horizon": 6}, {"horizon": 0}, {"acquisition": "ei"}, {"beam": 0}, {"kappa": -1.0}):
        with pytest.raises(ValueError):
            make_planner("rhp", env, **bad)
    for bad in ({"horizon": 6}, {"acquisition": "ei"}, {"threshold": 1.5}, {"beam": 5000}, {"beta": -1.0}):
        with pytest.raises(ConfigError, match="rhp."):
            RHPConfig(**bad)
    assert make_planner("rhp", env, horizon=2, beam=8).module[0].horizon == 2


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
