"""Evaluate planners on the same held-out missions and write the paper's tables and figures.

    python evaluate.py benchmark=algae agents=3 planners=[dqn,lmpp,rwpp,pso] \\
        checkpoint=<run dir> episodes=300 out=results/algae_n3

Writes to ``out``: metrics.csv (per mission, per step), final.csv (each mission's end), summary.json, table.md (with Wilcoxon
p-values) and the figures. Every planner sees the identical missions (fields and start cells).
The full comparison grid of the paper: ``python -m lgpmarl.studies.reproduce --checkpoints <folder>``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from lgpmarl import cli, config, runtime
from lgpmarl.evaluation import evaluate

config.register()
cli.report_hydra_errors()


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(raw: DictConfig) -> None:
    session = Path(HydraConfig.get().runtime.output_dir)  # <out>/.hydra_run: the evaluation's config

    def run() -> None:
        cfg: config.EvalConfig = config.validate(raw, config.EvalConfig)
        runtime.apply_threads(cfg.threads)
        evaluate(cfg)

    def cleanup() -> None:  # a refused evaluation leaves no <out>/.hydra_run (nor an <out> holding only it)
        cli.remove_if_only_hydra(session)
        cli.remove_if_only_hydra(session.parent)

    cli.guarded(run, cleanup)


if __name__ == "__main__":
    main()
