"""Evaluate planners on the same held-out missions and write the paper's tables and figures.

    python evaluate.py benchmark=algae agents=3 planners=[dqn,lmpp,rwpp,pso] \\
        checkpoint=<run dir> episodes=300 out=results/algae_n3

Writes to ``out``: metrics.csv (per mission, per step), summary.json, table.md (with Wilcoxon
p-values) and the figures. Every planner sees the identical missions (fields and start cells).
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from lgpmarl import checkpoint as ckpt
from lgpmarl import config
from lgpmarl.dqn import load_policy
from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import TEST_SEED, evaluate_policy, write_outputs
from lgpmarl.lake import make_lake
from lgpmarl.planners import make_planner

config.register()


def run(cfg: config.EvalConfig) -> dict:
    """Evaluate every planner (and every checkpoint) of ``cfg``; returns the summary."""
    from train import pick_device  # one device rule for both entry points

    device = pick_device(cfg.device)
    lake = make_lake(cfg.map, device=device)
    # Fail before any work: every checkpoint must load and fit this map.
    policies = {}

    def env_for(model: str) -> IPPEnv:
        return IPPEnv(benchmark=cfg.benchmark, agents=cfg.agents, num_envs=min(cfg.num_envs, cfg.episodes),
                      reward=cfg.reward, lake=lake, max_steps=cfg.max_steps, model=model, device=device,
                      seed=TEST_SEED + cfg.seed)

    local_env = env_for("local")
    if "dqn" in cfg.planners:
        for path in cfg.checkpoints:
            policy, _ = load_policy(path, local_env)
            label = "D-DQL" if len(cfg.checkpoints) == 1 else f"D-DQL ({Path(path).name})"
            policies[label] = (policy, local_env)
    names = {"lmpp": "LMPP", "rwpp": "RWPP", "pso": "EG-PSO"}
    for p in cfg.planners:
        if p == "dqn":
            continue
        env = env_for("global") if p == "pso" else local_env
        policies[names[p]] = (make_planner(p, env, seed=cfg.seed), env)

    results = []
    for label, (policy, env) in policies.items():
        print(f"evaluating {label} on {cfg.episodes} {cfg.benchmark} missions with {cfg.agents} agents")
        results.append(evaluate_policy(env, policy, label, cfg.episodes, TEST_SEED + cfg.seed))
    title = f"{cfg.benchmark}, {cfg.agents} agent(s), {cfg.episodes} missions"
    summary = write_outputs(results, Path(cfg.out), cfg.max_steps, lake.to("cpu"), title)
    print((Path(cfg.out) / "table.md").read_text())
    return summary


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg: config.EvalConfig = config.validate(raw, config.EvalConfig)
    try:
        run(cfg)
    except ckpt.CheckpointError as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
