"""Plan a real fleet's next moves with a trained policy, from the log of what it has measured.

    python plan.py policy=policies/algae_paper_n3_mu_s0.pt samples=log.csv out=plan [steps=3]
    python plan.py policy=algae_paper_n3_mu_s0 samples=log.csv out=plan replay=true
    python plan.py policy=generalist_algae benchmark.map=lake.csv benchmark.map_cell_m=50 budget_steps=50 \
        samples=log.csv out=plan     # a policy trained on many lakes: on your lake, any fleet size

``samples``: one row per measurement, ``step,vehicle,row,col,value`` (or ``lat,lon`` for
``row,col`` with the map's georeference: the policy's, or ``benchmark.georef=<lat,lon grid>``, or
``benchmark.origin=[lat,lon]`` of cell (0, 0)). Writes to ``out``:
plan.json (per vehicle: its cell, the next cells, the moves and their Q-values), model.npz (the
fused mean and uncertainty maps) and plan.png; on a georeferenced map also plan.geojson (each
vehicle's position and planned path in WGS84, for a GIS or a ground station); with ``replay=true``,
replay.csv: at every step, what the policy would have done beside what the fleet did.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from lgpmarl import cli, config

config.register()
cli.report_hydra_errors()


@hydra.main(config_path="conf", config_name="plan", version_base="1.3")
def main(raw: DictConfig) -> None:
    import torch

    from lgpmarl import planning

    torch.set_num_threads(1)  # one mission's small GPs: a second thread only adds synchronisation (4x slower here)
    print(cli.guarded(lambda: planning.run(config.validate(raw, config.PlanConfig))))


if __name__ == "__main__":
    main()
