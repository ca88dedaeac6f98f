"""Train a fleet policy: Double Dueling DQN, one network shared by all agents, safe consensus.

    python train.py agents=3 reward=mu                 # the paper's 10 000 missions
    python train.py experiment=quick benchmark=wqp     # ~15 minutes on a 2-core CPU
    python train.py -m agents=1,2,3 reward=mu,sigma benchmark=wqp,algae   # a sweep
    python train.py resume=<run dir>                   # continue a killed run
"""

from __future__ import annotations

import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from lgpmarl import checkpoint, config, dqn
from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import TRAIN_EVAL_SEED, final_maps, paths, run_missions, summarise
from lgpmarl.gp import to_map
from lgpmarl.lake import make_lake
from lgpmarl.logger import RunLogger
from lgpmarl.plots import mission_figure
from lgpmarl.progress import Progress

config.register()


def make_envs(cfg: config.TrainConfig, device: torch.device) -> tuple[IPPEnv, IPPEnv]:
    lake = make_lake(cfg.benchmark.map, device=device)
    common = dict(benchmark=cfg.benchmark.name, agents=cfg.agents, reward=cfg.reward.kind, lake=lake,
                  max_steps=cfg.benchmark.max_steps, kernel=config.kernel_config(cfg.gp), view=cfg.model.view,
                  trail=cfg.model.trail, coverage=cfg.model.coverage, device=device)
    train_env = IPPEnv(num_envs=cfg.algo.num_envs, seed=cfg.seed, **common)
    eval_env = IPPEnv(num_envs=cfg.experiment.eval_episodes, seed=TRAIN_EVAL_SEED + cfg.seed, **common)
    return train_env, eval_env


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(raw_cfg: DictConfig) -> float:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    # Resume first, so a bad checkpoint fails before any work; the run keeps its own config.
    state = None
    if raw_cfg.resume:
        ckpt = checkpoint.resolve(raw_cfg.resume)
        state = checkpoint.load(ckpt)
        raw_cfg = config.resumed_config(state["config"], list(HydraConfig.get().overrides.task))
        run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    cfg: config.TrainConfig = config.validate(raw_cfg)
    cfg_dict = OmegaConf.to_container(raw_cfg, resolve=True)
    if state is not None:
        checkpoint.check_compatible(state["config"], cfg_dict)
    device = config.resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    ckpt_dir = run_dir / "checkpoints"

    train_env, eval_env = make_envs(cfg, device)
    b, steps = cfg.algo.num_envs, cfg.benchmark.max_steps
    per_batch = b * steps * cfg.agents  # per-agent transitions collected per batch
    if cfg.algo.buffer_size < per_batch:
        raise config.ConfigError(f"config key 'algo.buffer_size' = {cfg.algo.buffer_size} is invalid: expected "
                                 f">= one collected batch (num_envs x max_steps x agents = {per_batch})")
    # Learning waits for learning_starts missions in the buffer (also after a resume without it).
    warm_transitions = min(cfg.algo.buffer_size, cfg.algo.learning_starts * steps * cfg.agents)
    total_episodes = -(-cfg.experiment.episodes // b) * b  # whole batches of missions
    total_frames = total_episodes * steps  # one frame = one mission-step

    # Model, exploration, buffer, loss, target updater, optimiser.
    net = dqn.make_qnet(train_env, cfg.model)
    exploration = dqn.make_exploration(cfg.algo, total_frames, cfg.seed)
    policy = dqn.make_fleet_policy(net, exploration)
    greedy = dqn.make_fleet_policy(net)
    replay = dqn.make_replay(train_env, cfg.algo, cfg.seed)
    loss_module = dqn.make_loss(net, cfg.algo)
    target = dqn.make_target_updater(loss_module, cfg.algo)
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.algo.lr)
    counters = {"frames": 0, "episodes": 0, "updates": 0, "best_nsor": float("inf")}
    if state is not None:
        state = checkpoint.to_device(state, device)
        loss_module.load_state_dict(state["loss"])
        optim.load_state_dict(state["optim"])
        exploration.load_state_dict(state["exploration"])
        counters.update(state["counters"])
        torch.set_rng_state(state["rng"]["torch"])
        train_env.rng.set_state(state["rng"]["env"])
        exploration.generator.set_state(state["rng"]["exploration"])
        replay.generator.set_state(state["rng"]["replay"])
        if "replay" in state:
            replay.load_state_dict(state["replay"])

    group = cfg.logger.group or (Path(HydraConfig.get().sweep.dir).name if HydraConfig.get().mode.name == "MULTIRUN" else "single")
    logger = RunLogger(run_dir, cfg.logger.backend, cfg.logger.mode, cfg.logger.project, group=group,
                       name=run_dir.name, config=cfg_dict, resume_id=state.get("run_id") if state else None)
    remaining = total_frames - counters["frames"]
    if remaining <= 0:
        print(f"run already complete ({counters['episodes']} missions)")
        return counters["best_nsor"]
    collector = dqn.make_collector(train_env, policy, remaining)
    progress = Progress(total_episodes, counters["episodes"], enabled=cfg.logger.progress)

    def save(name: str) -> None:
        extra = {"replay": replay.state_dict()} if cfg.save_buffer else {}
        checkpoint.save(ckpt_dir / name, {
            "config": cfg_dict, "loss": loss_module.state_dict(), "net": net.state_dict(),
            "optim": optim.state_dict(), "exploration": exploration.state_dict(), "counters": dict(counters),
            "rng": {"torch": torch.get_rng_state(), "env": train_env.rng.get_state(),
                    "exploration": exploration.generator.get_state(), "replay": replay.generator.get_state()},
            "run_id": logger.run_id, **extra,
        })

    session_episodes = 0
    t_start = time.perf_counter()
    for data in collector:
        t_collected = time.perf_counter()
        n_frames = data.numel()
        counters["frames"] += n_frames
        new_episodes = int(data.get(("next", "done")).sum())
        counters["episodes"] += new_episodes
        session_episodes += new_episodes
        replay.extend(data)
        exploration.step(n_frames)
        replay.beta = cfg.algo.beta + (1 - cfg.algo.beta) * min(
            1.0, counters["frames"] / (cfg.algo.beta_fraction * total_frames))

        losses = []
        if counters["episodes"] >= cfg.algo.learning_starts and len(replay) >= warm_transitions:
            for _ in range(n_frames // cfg.algo.train_every):
                batch = replay.sample()
                loss = loss_module(batch)["loss"]
                optim.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.algo.grad_clip)
                optim.step()
                target.step()
                replay.update_priority(batch)
                losses.append(loss.detach())
                counters["updates"] += 1
        t_trained = time.perf_counter()

        scalars = {
            "train/reward": data.get(("next", "agents", "reward")).sum(1).mean().item(),
            "train/nsor": data.get(("next", "nsor"))[:, -1].mean().item(),
            "train/epsilon": exploration.eps,
            "train/beta": replay.beta,
            "train/episodes": counters["episodes"],
            "train/updates": counters["updates"],
            "time/frames_per_s": n_frames / (t_trained - t_start),
            "time/collect_s": t_collected - t_start,
            "time/train_s": t_trained - t_collected,
        }
        if losses:
            scalars["train/loss"] = torch.stack(losses).mean().item()
        if counters["episodes"] // cfg.experiment.eval_every > (counters["episodes"] - b) // cfg.experiment.eval_every \
                or counters["frames"] >= total_frames:
            missions = run_missions(eval_env, greedy, TRAIN_EVAL_SEED + cfg.seed)
            result = summarise(missions.td)
            scalars.update({f"eval/{k}": v for k, v in result.items()})
            mu, sigma = (to_map(eval_env.lake, m[:1])[0] for m in final_maps(missions.td))
            fig = mission_figure(missions.fields[0], mu, sigma, paths(missions.td), eval_env.lake.nav,
                                 f"{counters['episodes']} missions: nSoR {result['nsor']:.3f}")
            logger.log_figure("eval/mission", fig, counters["frames"])
            if result["nsor"] < counters["best_nsor"]:
                counters["best_nsor"] = result["nsor"]
                save("best.pt")
        logger.log(scalars, counters["frames"])
        save("last.pt")
        progress.update(b, scalars)
        if cfg.experiment.stop_after and session_episodes >= cfg.experiment.stop_after:
            print(f"stopping after {counters['episodes']} missions; continue with resume={run_dir}")
            break
        t_start = time.perf_counter()

    collector.shutdown()
    progress.close()
    logger.close()
    return counters["best_nsor"]


if __name__ == "__main__":
    main()
