"""The navigation grid every other layer stands on: moves, on-water tests, conflicts, start cells.

Nothing here knows about the environment, the model or the policy, so the consensus, the
planners, the GP comparison and the env all share one definition of how a vehicle moves.
"""

from __future__ import annotations

import torch

from lgpmarl.lake import Lake

#: The 8 moves (d_row, d_col) of 2 px: 0 south, then counter-clockwise as in the paper.
MOVES = torch.tensor([(2, 0), (2, 2), (0, 2), (-2, 2), (-2, 0), (-2, -2), (0, -2), (2, -2)])
N_ACTIONS = MOVES.shape[0]
#: Vehicles per deployment zone: a zone is a 3x3 block and vehicles start on distinct cells.
CELLS_PER_ZONE = 9


def max_agents(lake: Lake) -> int:
    """The largest fleet ``lake`` can deploy: 9 distinct start cells per deployment zone."""
    return CELLS_PER_ZONE * lake.zones.shape[0]


def move_targets(positions: torch.Tensor) -> torch.Tensor:
    """(..., 2) positions -> (..., 8, 2) cells reached by each move."""
    return positions[..., None, :] + MOVES.to(positions.device)


def move_lengths(action: torch.Tensor) -> torch.Tensor:
    """Length in px of each move in ``action`` (any shape, long)."""
    return MOVES.to(action.device)[action].float().norm(dim=-1)


def on_water(lake: Lake, cells: torch.Tensor) -> torch.Tensor:
    """Bool mask of ``cells`` (..., 2) inside the map and on water."""
    h, w = lake.shape
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    r, c = cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)
    return inside & lake.nav[r, c]


def check_movable(lake: Lake) -> None:
    """Raise ``MapError`` if some water cell has no move onto water (a vehicle there could never move)."""
    from lgpmarl.lake import MapError

    stuck = ~on_water(lake, move_targets(lake.water)).any(-1)
    if stuck.any():
        r, c = lake.water[stuck][0].tolist()
        raise MapError(f"the map has {int(stuck.sum())} water cell(s) with no 2-px move onto water, e.g. "
                       f"({r}, {c}): a vehicle there could never move")


def resolve_moves(lake: Lake, positions: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply moves (B, N); a move off the water or onto another vehicle's final cell is rejected.

    Returns the new positions (B, N, 2) and which moves were executed (B, N). Rejected vehicles
    stay, which can block another vehicle's target in turn, so conflicts are resolved until
    stable (at most N rounds).
    """
    n = positions.shape[1]
    target = positions + MOVES.to(positions.device)[action]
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

    Draws one permutation of each zone's 9 cells per mission from ``generator`` (on the CPU).
    """
    zones = lake.zones  # (Z, 9, 2)
    z = zones.shape[0]
    order = torch.argsort(torch.rand(missions, z, CELLS_PER_ZONE, generator=generator), dim=-1).to(lake.device)
    agent = torch.arange(agents, device=lake.device)
    zone, slot = agent % z, agent // z
    cell = order[:, zone, slot]  # (missions, N): distinct within a zone because slots differ
    return zones[zone[None].expand(missions, -1), cell]


__all__ = ["MOVES", "N_ACTIONS", "CELLS_PER_ZONE", "max_agents", "move_targets", "move_lengths", "on_water",
           "check_movable", "resolve_moves", "start_cells"]
