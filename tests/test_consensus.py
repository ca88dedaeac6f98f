"""SafeConsensus ordering and claims; epsilon random values per fleet."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from lgpmarl.consensus import RandomValues, SafeConsensus, new_targets, safe_consensus
from lgpmarl.env import IPPEnv
from lgpmarl.lake import make_lake
from lgpmarl.navigation import MOVES


def test_higher_max_value_decides_first_and_claims_its_cell():
    # Two agents 4 px apart; both prefer the cell between them. Agent 1 is more confident.
    pos = torch.tensor([[[20, 10], [20, 14]]])
    values = torch.zeros(1, 2, 8)
    values[0, 0, 2] = 1.0  # agent 0: east, onto (20, 12)
    values[0, 0, 0] = 0.5  # then south
    values[0, 1, 6] = 2.0  # agent 1: west, onto (20, 12)
    mask = torch.ones(1, 2, 8, dtype=torch.bool)
    action = safe_consensus(values, pos, mask)
    assert action.tolist() == [[0, 6]]  # agent 1 got (20, 12); agent 0 fell back to its next best


def test_land_moves_are_never_chosen():
    values = torch.zeros(1, 1, 8)
    values[0, 0, 3] = 10.0
    mask = torch.ones(1, 1, 8, dtype=torch.bool)
    mask[0, 0, 3] = False
    values[0, 0, 5] = 1.0
    assert safe_consensus(values, torch.tensor([[[20, 10]]]), mask).item() == 5


def test_transform_writes_action_for_any_leading_shape():
    td = TensorDict({("agents", "action_value"): torch.rand(4, 2, 3, 8),
                     ("agents", "position"): torch.tensor([[20, 10], [22, 8], [28, 9]]).expand(4, 2, 3, 2),
                     ("agents", "action_mask"): torch.ones(4, 2, 3, 8, dtype=torch.bool)}, batch_size=[4, 2])
    out = SafeConsensus()(td)
    assert out["agents", "action"].shape == (4, 2, 3)
    targets = td["agents", "position"] + MOVES[out["agents", "action"]]
    assert ((targets[..., :, None, :] == targets[..., None, :, :]).all(-1).sum((-1, -2)) == 3).all()


def test_prefer_new_takes_an_unsampled_cell_whenever_one_is_in_reach():
    """A new cell outranks any revisit, the order among new cells stays the values'; with none new, the values decide."""
    pos = torch.tensor([[[20, 10]]])
    values = torch.arange(8.0).view(1, 1, 8)  # the best move is 7, then 6, ...
    mask = torch.ones(1, 1, 8, dtype=torch.bool)
    new = torch.zeros(1, 1, 8, dtype=torch.bool)
    new[0, 0, [1, 4]] = True
    assert safe_consensus(values, pos, mask, new=new).item() == 4
    mask[0, 0, 4] = False  # the best new move is onto land: the next new one
    assert safe_consensus(values, pos, mask, new=new).item() == 1
    assert safe_consensus(values, pos, mask, new=torch.zeros_like(new)).item() == 7


def test_prefer_new_lets_the_agent_with_a_new_cell_decide_first():
    pos = torch.tensor([[[20, 10], [20, 14]]])  # both want (20, 12): agent 1 more, but only agent 0 has it new
    values = torch.zeros(1, 2, 8)
    values[0, 0, 2], values[0, 1, 6] = 1.0, 2.0
    mask = torch.ones(1, 2, 8, dtype=torch.bool)
    new = torch.zeros(1, 2, 8, dtype=torch.bool)
    new[0, 0, 2] = True
    assert safe_consensus(values, pos, mask, new=new)[0, 0].item() == 2


def test_new_targets_are_water_cells_without_a_sample(lake):
    """From the sample gap: a sampled cell (gap 0) and land are not new, an unsampled water cell is."""
    start = lake.zones[0, 4]
    targets = start + lake.moves  # (8, 2)
    gap = torch.full((1, lake.n_water), 3.0)
    sampled = next(i for i, t in enumerate(targets.tolist()) if lake.nav[t[0], t[1]])
    gap[0, lake.cell_index[targets[sampled, 0], targets[sampled, 1]]] = 0.0
    new = new_targets(start.view(1, 1, 2), gap, lake.moves, lake.cell_index)[0, 0]
    water = lake.nav[targets[:, 0], targets[:, 1]]
    assert not new[sampled] and (new == (water & (torch.arange(8) != sampled))).all()
    corner = torch.tensor([[[0, 0]]])  # moves off the map are never new
    off = ((corner[0, 0] + lake.moves) < 0).any(-1)
    assert off.any() and not new_targets(corner, gap, lake.moves, lake.cell_index)[0, 0, off].any()


def test_exploration_coin_is_per_fleet():
    gen = torch.Generator().manual_seed(0)
    explore = RandomValues(0.5, 0.5, 1, generator=gen)
    q = torch.full((2000, 3, 8), 5.0)  # Q-values outside U(0, 1)
    out = explore(TensorDict({("agents", "action_value"): q.clone()}, batch_size=[2000]))["agents", "action_value"]
    randomised = (out < 1.5).all(-1)  # (missions, agents)
    assert (randomised.all(1) | (~randomised).all(1)).all()  # the whole fleet or nobody
    assert 0.45 < randomised[:, 0].float().mean() < 0.55
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = explore(TensorDict({("agents", "action_value"): q.clone()}, batch_size=[2000]))
    assert torch.equal(greedy["agents", "action_value"], q)


def test_epsilon_schedule_is_linear_then_flat():
    explore = RandomValues(1.0, 0.05, annealing_frames=100)
    assert explore.eps == 1.0
    explore.step(50)
    assert explore.eps == pytest.approx(0.525)
    explore.step(500)
    assert explore.eps == pytest.approx(0.05)
    with pytest.raises(ValueError):
        RandomValues(0.1, 0.5)


def test_map_with_a_trapped_water_cell_is_refused():
    grid = make_lake().nav.numpy().astype(float)
    trapped = np.zeros((9, 9))
    trapped[4, 4] = 1.0
    big = np.zeros((grid.shape[0] + 9, grid.shape[1]))
    big[: grid.shape[0]] = grid
    big[grid.shape[0]:, :9] = trapped
    with pytest.raises(ValueError, match="no 2-cell move"):
        IPPEnv(lake=make_lake(big))
