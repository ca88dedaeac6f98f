"""The navigation grid every other layer stands on: moves, on-water tests, conflicts, start cells.

Nothing here knows about the environment, the model or the policy, so the consensus, the
planners, the GP comparison and the env all share one definition of how a vehicle moves. A move
is ``lake.step`` cells along each axis it changes (the paper's 2 px, 580 m).
"""

from __future__ import annotations

import torch

from lgpmarl.lake import DIRECTIONS, Lake, MapError, clip_cells

#: The 8 moves (d_row, d_col) on the paper's grid (2 px): 0 south, then counter-clockwise as in the paper.
#: A lake at another resolution has its own, ``lake.moves``.
MOVES = torch.tensor(DIRECTIONS) * 2
N_ACTIONS = MOVES.shape[0]


def zone_cells(lake: Lake) -> int:
    """Start cells per deployment zone (a zone is a square block and vehicles start on distinct cells)."""
    return lake.zones.shape[1]


def max_agents(lake: Lake) -> int:
    """The largest fleet ``lake`` can deploy: one distinct start cell per vehicle in each zone."""
    return zone_cells(lake) * lake.zones.shape[0]


def move_targets(positions: torch.Tensor, moves: torch.Tensor = MOVES) -> torch.Tensor:
    """(..., 2) positions -> (..., 8, 2) cells reached by each of ``moves`` (a lake's ``lake.moves``)."""
    return positions[..., None, :] + moves.to(positions.device)


def move_lengths(action: torch.Tensor, moves: torch.Tensor = MOVES) -> torch.Tensor:
    """Length in cells of each move in ``action`` (any shape, long)."""
    return moves.to(action.device)[action].float().norm(dim=-1)


def on_water(lake: Lake, cells: torch.Tensor) -> torch.Tensor:
    """Bool mask of ``cells`` (..., 2) inside the map and on water."""
    cell, inside = clip_cells(cells, lake.shape)
    return inside & lake.nav[cell[..., 0], cell[..., 1]]


def check_movable(lake: Lake) -> None:
    """Raise ``MapError`` if some water cell has no move onto water (a vehicle there could never move)."""
    stuck = ~on_water(lake, move_targets(lake.water, lake.moves)).any(-1)
    if stuck.any():
        r, c = lake.water[stuck][0].tolist()
        raise MapError(f"the map has {int(stuck.sum())} water cell(s) with no {lake.step}-cell move onto water, "
                       f"e.g. ({r}, {c}): a vehicle there could never move")


def resolve_moves(lake: Lake, positions: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply moves (B, N); a move off the water or onto another vehicle's final cell is rejected.

    Returns the new positions (B, N, 2) and which moves were executed (B, N). Rejected vehicles
    stay, which can block another vehicle's target in turn, so conflicts are resolved until
    stable (at most N rounds).
    """
    n = positions.shape[1]
    target = positions + lake.moves.to(positions.device)[action]
    valid = on_water(lake, target)
    others = ~torch.eye(n, dtype=torch.bool, device=positions.device)
    for _ in range(n):
        final = torch.where(valid[..., None], target, positions)
        same = (final[:, :, None, :] == final[:, None, :, :]).all(-1) & others  # (B, N, N)
        clash = same.any(-1) & valid
        if not clash.any():
            break
        valid = valid & ~clash
    return torch.where(valid[..., None], target, positions), valid


def start_cells(lake: Lake, missions: int, agents: int, generator: torch.Generator) -> torch.Tensor:
    """(missions, agents, 2) start cells: vehicle i in zone i mod Z, distinct cells within a zone.

    Draws one permutation of each zone's cells per mission from ``generator`` (on the CPU).
    """
    zones = lake.zones  # (Z, C, 2)
    z = zones.shape[0]
    order = torch.argsort(torch.rand(missions, z, zone_cells(lake), generator=generator), dim=-1).to(lake.device)
    agent = torch.arange(agents, device=lake.device)
    zone, slot = agent % z, agent // z
    cell = order[:, zone, slot]  # (missions, N): distinct within a zone because slots differ
    return zones[zone[None].expand(missions, -1), cell]


__all__ = ["MOVES", "N_ACTIONS", "zone_cells", "max_agents", "move_targets", "move_lengths", "on_water",
           "check_movable", "resolve_moves", "start_cells"]
