"""Train a fleet policy: Double Dueling DQN, one network shared by all agents, safe consensus.

    python train.py agents=3 reward=mu                 # the paper's 10 000 missions
    python train.py experiment=quick benchmark=wqp     # ~15 minutes on a 2-core CPU
    python train.py -m agents=1,2,3 reward=mu,sigma benchmark=wqp,algae   # a sweep
    python train.py resume=<run dir>                   # continue a killed run
"""

from __future__ import annotations

import copy
import csv
import functools
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from lgpmarl import build, checkpoint, cli, config, dqn, manylakes, runtime
from lgpmarl.allocator import release_free_heap
from lgpmarl.env import IPPEnv
from lgpmarl.evaluation import (
    SEED_STRIDE,
    TRAIN_EVAL_SEED,
    eval_batch,
    final_maps,
    paths,
)
from lgpmarl.gp import to_map
from lgpmarl.lake import Lake
from lgpmarl.logger import RunLogger, library_logs_to_file
from lgpmarl.plots import mission_figure
from lgpmarl.progress import Progress

config.register()
cli.report_hydra_errors()
#: Missions an in-training evaluation rolls out at most at once (the same missions in any batch), within
#: ``evaluation.eval_batch``'s cap on water cells: its memory is one batch's rollout, ~0.2 GB on 150x121.
EVAL_BATCH = 25


def make_envs(cfg: config.TrainConfig, lake: Lake, device: torch.device) -> tuple[IPPEnv, IPPEnv]:
    train_env = build.config_env(cfg, lake, num_envs=cfg.algo.num_envs, seed=cfg.seed, device=device)
    batch = eval_batch(EVAL_BATCH, cfg.experiment.eval_episodes, lake.n_water)
    eval_env = build.config_env(cfg, lake, num_envs=batch, seed=TRAIN_EVAL_SEED + SEED_STRIDE * cfg.seed, device=device)
    return train_env, eval_env


def run(raw_cfg: DictConfig, run_dir: Path) -> float:
    # Resume first, so a bad checkpoint fails before any work; the run keeps its own config.
    saved = None
    if raw_cfg.resume:
        ckpt = checkpoint.resolve(raw_cfg.resume)
        saved = checkpoint.load(ckpt)
        raw_cfg = runtime.resumed_config(saved["config"], list(HydraConfig.get().overrides.task))
        run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    cfg: config.TrainConfig = config.validate(raw_cfg)
    library_logs_to_file(run_dir)  # torchrl's INFO lines to the run's train.log, not the terminal
    if cfg.experiment.name == "grid" and saved is None:
        print("notice: experiment=grid is now experiment=long (the same settings)")
    cfg_dict = OmegaConf.to_container(raw_cfg, resolve=True)
    if saved is not None:
        checkpoint.check_compatible(saved["config"], cfg_dict)
    device = runtime.resolve_device(cfg.device)
    runtime.apply_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    ckpt_dir = run_dir / "checkpoints"

    b = cfg.algo.num_envs
    if many_lakes := cfg.benchmark.map == config.RANDOM_MAP:
        lakes = manylakes.TrainingLakes(cfg, device)
        (smallest, largest), (low, high) = cfg.lakes.agents, cfg.lakes.budget
        print(f"training on {len(lakes)} generated lakes (seeds {cfg.lakes.first_seed} to "
              f"{cfg.lakes.first_seed + len(lakes) - 1}, {lakes.bank.n_pixels} window pixels at most), fleets of "
              f"{smallest} to {largest} vehicles, budgets of {low:g} to {high:g} times each lake's; validation on "
              f"held-out lakes {cfg.lakes.validation} with {manylakes.validation_fleets(cfg)} vehicles")
        lake = lakes.lakes[0]  # sizes the network: the window's frames are the same on every lake
        eval_envs = manylakes.validation_envs(cfg, eval_batch(EVAL_BATCH, cfg.experiment.eval_episodes, lake.n_water),
                                              TRAIN_EVAL_SEED + SEED_STRIDE * cfg.seed, device)
        train_env = None  # each batch's env comes from its draw
        steps, agents, per_batch = lakes.mean_steps, smallest, b * lakes.most_steps * largest
    else:
        lake = build.mission_grid(cfg.benchmark, device, verbose=True)
        print(build.units(cfg, lake))
        build.check_fleet(cfg.agents, lake)
        train_env, eval_env = make_envs(cfg, lake, device)
        eval_envs = [eval_env]
        steps, agents = train_env.max_steps, cfg.agents
        per_batch = b * steps * cfg.agents  # per-agent transitions collected per batch
    if cfg.algo.buffer_size < per_batch:
        raise config.ConfigError(f"config key 'algo.buffer_size' = {cfg.algo.buffer_size} is invalid: expected "
                                 f">= one collected batch (num_envs x max_steps x agents = {per_batch})")
    # Learning waits for learning_starts missions in the buffer (also after a resume without it).
    warm_transitions = min(cfg.algo.buffer_size, round(cfg.algo.learning_starts * steps * agents))
    total_episodes = -(-cfg.experiment.episodes // b) * b  # whole batches of missions
    # One frame = one mission-step; on many lakes the batches' draws give their steps.
    total_frames = lakes.frames(total_episodes // b) if many_lakes else total_episodes * steps

    # Renderer and model, exploration, buffer, loss, target updater, optimiser: one training state.
    renderer = dqn.make_renderer(lake, cfg.observation)
    net = dqn.make_qnet(renderer, cfg.model, device)
    exploration = dqn.make_exploration(cfg.algo, total_frames, cfg.seed)
    greedies = [dqn.make_fleet_policy(dqn.make_renderer(env.lake, cfg.observation), net,
                                      prefer_new=cfg.consensus.prefer_new) for env in eval_envs]
    if many_lakes:
        replay = dqn.make_bank_replay(lakes, cfg.algo, cfg.observation, cfg.seed, device)
        loss_module = dqn.make_loss(lake, cfg.observation, net, cfg.algo, bank=lakes.bank)
    else:
        replay = dqn.make_replay(train_env, cfg.algo, cfg.observation, cfg.seed)
        loss_module = dqn.make_loss(lake, cfg.observation, net, cfg.algo)
    target = dqn.make_target_updater(loss_module, cfg.algo)
    optim = dqn.make_optimizer(loss_module, cfg.algo)
    counters = {"frames": 0, "episodes": 0, "updates": 0, "best_nsor": float("inf"), "final_nsor": float("nan")}
    state = dqn.TrainingState(cfg_dict, loss_module, net, optim, exploration, replay, train_env, counters)
    if saved is not None:
        state.load_state_dict(saved)
        print(f"resuming {run_dir} from {ckpt} at {counters['episodes']} missions", end="")
        print(" with its replay buffer" if "replay" in saved else
              f": the replay buffer was not saved (save_buffer=false), so learning waits for "
              f"{cfg.algo.learning_starts} new missions and the run will not repeat an uninterrupted one")
        del saved  # loaded memory-mapped: holding it would keep the old file mapped (and on disk) all run

    group = cfg.logger.group or (Path(HydraConfig.get().sweep.dir).name if HydraConfig.get().mode.name == "MULTIRUN" else "single")
    logger = RunLogger(run_dir, cfg.logger.backend, cfg.logger.mode, cfg.logger.project, group=group,
                       name=run_dir.name, config=cfg_dict, resume_id=state.run_id)
    state.run_id = logger.run_id
    remaining = total_frames - counters["frames"]
    if counters["episodes"] >= total_episodes:
        print(f"run already complete ({counters['episodes']} missions)")
        return counters["best_nsor"]
    progress = Progress(total_episodes, counters["episodes"], enabled=cfg.logger.progress)
    eval_csv = EvalCSV(run_dir / "eval.csv", sorted(manylakes.validation_fleets(cfg)) if many_lakes else [])
    if many_lakes:
        done_batches = counters["episodes"] // b
        collector = manylakes.ManyLakesCollector(lakes, net, exploration, done_batches, total_episodes // b - done_batches)
    else:
        policy = dqn.make_fleet_policy(renderer, net, exploration, cfg.consensus.prefer_new)
        collector = make_train_collector(cfg, lake, train_env, policy, net, exploration, total_frames, remaining,
                                         counters["episodes"], device)

    def save(name: str, with_buffer: bool = False) -> None:
        checkpoint.save(ckpt_dir / name, state.state_dict(with_buffer))

    session_episodes, final_se = 0, float("nan")
    t_start = time.perf_counter()
    try:
        for data in collector:
            t_collected = time.perf_counter()
            n_frames = data.numel()
            counters["frames"] += n_frames
            new_episodes = int(data.get(("next", "done")).sum())
            counters["episodes"] += new_episodes
            session_episodes += new_episodes
            replay.extend(data, lake=collector.lake if many_lakes else None)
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
            if cfg.algo.workers:
                collector.sync(net, exploration)  # the next batch flies the weights (and epsilon) just learned
            t_trained = time.perf_counter()
            state.train_seconds += t_trained - t_start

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
            finished = counters["episodes"] >= total_episodes
            if crossed(counters["episodes"], b, cfg.experiment.eval_every) or finished:
                result, first = manylakes.summarise_lakes(eval_envs, greedies, TRAIN_EVAL_SEED + SEED_STRIDE * cfg.seed,
                                                          cfg.experiment.eval_episodes)
                scalars.update({f"eval/{k}": v for k, v in result.items()})
                eval_csv.write(counters["episodes"], counters["frames"], result)
                shown = eval_envs[0].lake  # the first validation lake's first mission
                mu, sigma = (to_map(shown, m)[0] for m in final_maps(first.td))
                fig = mission_figure(first.fields[0], mu, sigma, paths(first.td), shown.nav,
                                     f"{counters['episodes']} missions: nSoR {result['nsor']:.3f}")
                logger.log_figure("eval/mission", fig, counters["frames"], name=f"{counters['episodes']:06d}_missions")
                counters["final_nsor"], final_se = result["nsor"], result["nsor_se"]
                if result["nsor"] < counters["best_nsor"]:
                    counters["best_nsor"] = result["nsor"]
                    save("best.pt")
                if cfg.experiment.keep_evaluated:
                    save(f"eval_{counters['episodes']:06d}.pt")
                progress.evaluation(counters["episodes"], result["nsor"], counters["best_nsor"])
                del first
                release_free_heap()  # the evaluation's GP and map blocks: the training loop does not reuse them
            logger.log(scalars, counters["frames"])
            stopping = bool(cfg.experiment.stop_after and session_episodes >= cfg.experiment.stop_after)
            if not cfg.save_buffer:
                save("last.pt")
            elif crossed(counters["episodes"], b, cfg.buffer_every) or finished or stopping:
                save("last.pt", with_buffer=True)  # the buffer costs seconds to write: every buffer_every missions
            progress.update(b, scalars)
            if stopping:
                print(f"stopping after {counters['episodes']} missions; continue with resume={run_dir}")
                break
            t_start = time.perf_counter()

    finally:
        collector.shutdown()  # the worker processes, also when the run fails
    progress.close()
    logger.close()
    validated = len(eval_envs) * manylakes.missions_per_env(cfg.experiment.eval_episodes, len(eval_envs))
    print(f"run dir: {run_dir}\n"
          f"eval nSoR after {counters['episodes']} missions: {counters['final_nsor']:.3f} +- {final_se:.3f} "
          f"(standard error over its {validated} validation missions); best "
          f"{counters['best_nsor']:.3f}, kept in checkpoints/best.pt: the lowest of every evaluation on those same "
          f"missions, so lower than on missions it was not picked on (evaluate.py flies held-out ones)\n"
          f"evaluate it: python evaluate.py benchmark={cfg.benchmark.name} "
          f"benchmark.scenario={cfg.benchmark.scenario} agents={cfg.agents} " +
          ("benchmark.map=generated:0 benchmark.scale=auto " if many_lakes else own_lake(cfg)) +
          f"planners=[dqn,lmpp,rwpp,pso,rhp] checkpoint={run_dir}")
    return counters["best_nsor"]


def make_train_collector(cfg: config.TrainConfig, lake: Lake, train_env: IPPEnv, policy, net, exploration,
                         total_frames: int, remaining: int, episodes: int, device: torch.device):
    """The in-process Collector on ``train_env``, or with ``algo.workers`` TorchRL's multi-process one.

    Worker i steps ``num_envs / workers`` missions of its own env and explores with a generator of its
    own, both seeded from the run's seed, i and the missions already flown (``dqn.worker_seed``: a resumed
    run draws new missions; unlike the in-process collector's, not those an uninterrupted run would have flown).
    """
    if cfg.algo.workers == 0:
        return dqn.make_collector(train_env, policy, remaining)
    per_worker = cfg.algo.num_envs // cfg.algo.workers
    seeds = [dqn.worker_seed(cfg.seed, i, episodes) for i in range(cfg.algo.workers)]
    lake = lake.to("cpu")  # the workers' missions and policies run on the CPU, the learner on ``device``
    renderer = dqn.make_renderer(lake, cfg.observation)
    envs = [functools.partial(build.config_env, cfg, lake, num_envs=per_worker, seed=seed, device="cpu")
            for seed in seeds]
    cpu_net = copy.deepcopy(net).cpu()  # what the workers' factories carry to their processes
    policies = [functools.partial(dqn.worker_policy, renderer, cpu_net, cfg.algo, total_frames, seed,
                                  cfg.consensus.prefer_new) for seed in seeds]
    mirror = dqn.worker_policy(renderer, cpu_net, cfg.algo, total_frames, seed=0, prefer_new=cfg.consensus.prefer_new)
    collector = dqn.WorkerCollector(envs, policies, mirror, per_worker * train_env.max_steps, remaining, device)
    try:
        collector.sync(net, exploration)  # a resumed run's weights and epsilon, before the first batch
    except BaseException:
        collector.shutdown()
        raise
    return collector


def own_lake(cfg) -> str:
    """The evaluate.py overrides of a run's map, zones, units and budget where they are not the defaults."""
    default = config.BenchmarkConfig()
    parts = []
    for key in LAKE_KEYS:
        value = getattr(cfg.benchmark, key)
        if value != getattr(default, key):
            parts.append(f"benchmark.{key}={str(value).replace(' ', '')} ")
    return "".join(parts)


#: The benchmark keys that describe the lake and the budget (an evaluation must repeat them).
LAKE_KEYS = ("map", "scale", "cell_m", "map_cell_m", "water", "georef", "zones", "zone_m", "budget_km", "move_m", "max_steps",
             "field_cell_m")


def crossed(episodes: int, batch: int, every: int) -> bool:
    """True when the last batch of ``batch`` missions crossed a multiple of ``every``."""
    return episodes // every > (episodes - batch) // every


class EvalCSV:
    """The in-training evaluations as ``<run dir>/eval.csv``, whatever the logger."""

    COLUMNS = ("missions", "frames", "nsor", "return", "collisions")

    def __init__(self, path: Path, fleets: list[int] = ()):
        """``fleets``: the validation's fleet sizes when there are several, each with its ``nsor_n<k>`` column."""
        self.path = path
        self.columns = self.COLUMNS + tuple(f"nsor_n{n}" for n in (fleets if len(fleets) > 1 else ()))

    def write(self, missions: int, frames: int, result: dict) -> None:
        new = not self.path.exists()
        with open(self.path, "a", newline="") as fh:
            out = csv.writer(fh)
            if new:
                out.writerow(self.columns)
            out.writerow([missions, frames, *(f"{result[k]:.6g}" for k in self.columns[2:])])


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(raw_cfg: DictConfig) -> float:
    # Hydra's folder for this session; a resumed run writes to its own folder, so this one holds
    # nothing of it (and a run refused at start-up leaves nothing either).
    session = Path(HydraConfig.get().runtime.output_dir)
    try:
        return cli.guarded(lambda: run(raw_cfg, session), lambda: cli.remove_if_only_hydra(session))
    finally:
        if raw_cfg.get("resume"):
            cli.remove_if_only_hydra(session)


if __name__ == "__main__":
    main()
