"""Evaluate planners on the same held-out missions and write the paper's tables and figures.

    python evaluate.py benchmark=algae agents=3 planners=[dqn,lmpp,rwpp,pso] \\
        checkpoint=<run dir> episodes=300 out=results/algae_n3

Writes to ``out``: metrics.csv (per mission, per step), summary.json, table.md (with Wilcoxon
p-values) and the figures. Every planner sees the identical missions (fields and start cells).
The full comparison grid of the paper: ``python -m lgpmarl.grid --checkpoints <folder>``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from lgpmarl import checkpoint, config
from lgpmarl.evaluation import evaluate

config.register()


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg: config.EvalConfig = config.validate(raw, config.EvalConfig)
    config.apply_threads(cfg.threads)
    try:
        evaluate(cfg)
    except checkpoint.CheckpointError as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
