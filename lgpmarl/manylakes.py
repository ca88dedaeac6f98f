"""Training on many lakes (``benchmark.map=random``): the run's generated lakes, and a collector that flies
each batch of missions on a lake, a fleet size and a budget of its own.

    lakes = TrainingLakes(cfg, device)              # lakes generated:<first_seed + k>, k < lakes.count
    collector = ManyLakesCollector(lakes, net, exploration, first_batch=0, batches=625)
    for data in collector:                          # (num_envs, steps) of lake collector.lake
        replay.extend(data, lake=collector.lake)

A batch's draw depends on the run's seed and the batch's index alone, so a resumed run flies the batches
the killed one would have. Every lake is at ``benchmark.scale=auto`` (the paper's proportions of moves,
local GPs, blooms and budget) and seen through the window view, whose frames are the same size on every
lake; the learner draws each replayed transition on its own lake's pixels (``raster.RasterBank``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

from lgpmarl import build
from lgpmarl.config import BenchmarkConfig, TrainConfig
from lgpmarl.env import IPPEnv
from lgpmarl.lake import Lake
from lgpmarl.lakegen import PREFIX
from lgpmarl.observation import gap_scale
from lgpmarl.raster import Raster, RasterBank, window_side

#: Mixed into a batch's seed so its draw is a stream of its own (not the missions' or the networks').
DRAW_STREAM = 0x4C414B45


def generated(bench: BenchmarkConfig, seed: int) -> BenchmarkConfig:
    """``bench`` on the generated lake of ``seed`` at ``benchmark.scale=auto`` (zones chosen on its water)."""
    return dataclasses.replace(bench, map=f"{PREFIX}{seed}", scale="auto", zones=None)


@dataclass(frozen=True)
class Draw:
    """What one batch of missions flies: lake ``lake`` of the run, ``agents`` vehicles, ``steps`` steps."""

    lake: int
    agents: int
    steps: int
    seed: int


class TrainingLakes:
    """The lakes of a run on many lakes, their window rasters as one ``RasterBank``, and each batch's draw."""

    def __init__(self, cfg: TrainConfig, device: torch.device | str = "cpu"):
        self.cfg, self.device = cfg, torch.device(device)
        seeds = range(cfg.lakes.first_seed, cfg.lakes.first_seed + cfg.lakes.count)
        self.benchmarks = [generated(cfg.benchmark, seed) for seed in seeds]
        self.lakes = [build.mission_grid(bench, self.device) for bench in self.benchmarks]
        self.steps = [build.mission_steps(bench) for bench in self.benchmarks]
        for lake in self.lakes:  # at start-up, not when a batch first draws the lake
            build.check_fleet(cfg.lakes.agents[1], lake)
        obs = cfg.observation
        self.side = window_side(obs.window_m, obs.pixel_m)
        self.bank = RasterBank([Raster(lake.to("cpu"), obs.pixel_m) for lake in self.lakes], self.side)
        self.gap_scales = [gap_scale(lake) for lake in self.lakes]

    def __len__(self) -> int:
        return len(self.lakes)

    @property
    def mean_steps(self) -> float:
        """Steps of a mission on average over the lakes at the lake's own budget (a factor of 1)."""
        return float(np.mean(self.steps))

    def frames(self, batches: int) -> int:
        """Mission-steps of the run's first ``batches`` batches (its exploration and beta schedules' length)."""
        return self.cfg.algo.num_envs * sum(self.draw(i).steps for i in range(batches))

    @property
    def most_steps(self) -> int:
        return math.ceil(max(self.steps) * self.cfg.lakes.budget[1])

    def draw(self, batch: int) -> Draw:
        """Batch ``batch``'s lake, fleet size and budget (uniform over the configured ranges) and missions' seed."""
        rng = np.random.default_rng([self.cfg.seed, batch, DRAW_STREAM])
        lake = int(rng.integers(len(self.lakes)))
        lo, hi = self.cfg.lakes.agents
        agents = int(rng.integers(lo, hi + 1))
        factor = rng.uniform(*self.cfg.lakes.budget)
        return Draw(lake, agents, max(1, round(self.steps[lake] * factor)), int(rng.integers(2**62)))

    def env(self, draw: Draw) -> IPPEnv:
        """The batch's ``num_envs`` missions."""
        bench = dataclasses.replace(self.benchmarks[draw.lake], max_steps=draw.steps)
        return mission_env(self.cfg, bench, self.lakes[draw.lake], draw.agents, self.cfg.algo.num_envs, draw.seed)


def mission_env(cfg: TrainConfig, bench: BenchmarkConfig, lake: Lake, agents: int, num_envs: int, seed: int) -> IPPEnv:
    """``cfg``'s env on ``lake`` (of ``bench``) with ``agents`` vehicles."""
    parts = {"benchmark": bench, "agents": agents, "gp": cfg.gp, "observation": cfg.observation, "reward": cfg.reward}
    return build.config_env(parts, lake, num_envs=num_envs, seed=seed)


def validation_fleets(cfg: TrainConfig) -> list[int]:
    """The fleet sizes of the in-training evaluation: ``lakes.validation_agents``, each brought into the
    trained range ``lakes.agents``, in order and once each."""
    smallest, largest = cfg.lakes.agents
    return list(dict.fromkeys(min(max(n, smallest), largest) for n in cfg.lakes.validation_agents))


def validation_envs(cfg: TrainConfig, num_envs: int, seed: int, device: torch.device | str,
                    lake_seeds: list[int] | None = None) -> list[IPPEnv]:
    """The in-training evaluation's envs: every held-out lake of ``lakes.validation`` (or of ``lake_seeds``:
    the same protocol on other generated lakes) with every fleet of ``validation_fleets``, each lake's own
    budget (lake by lake, fleets within a lake)."""
    envs = []
    for lake_seed in cfg.lakes.validation if lake_seeds is None else lake_seeds:
        bench = generated(cfg.benchmark, lake_seed)
        grid = build.mission_grid(bench, device)
        envs += [mission_env(cfg, bench, grid, agents, num_envs, seed) for agents in validation_fleets(cfg)]
    return envs


class ManyLakesCollector:
    """Batches of ``num_envs`` whole missions, each batch on its own draw (``TrainingLakes.draw``).

    Each batch runs through a TorchRL ``Collector`` on that draw's env, with a fleet policy of the shared
    network and exploration module drawn on that lake; ``lake`` and ``draw`` name the last batch's.
    """

    def __init__(self, lakes: TrainingLakes, net: torch.nn.Module, exploration, first_batch: int, batches: int):
        self.lakes, self.net, self.exploration = lakes, net, exploration
        self.first_batch, self.batches = first_batch, batches
        self.draw: Draw | None = None

    @property
    def lake(self) -> int:
        return self.draw.lake

    def __iter__(self) -> Iterator[TensorDictBase]:
        from lgpmarl import dqn

        cfg = self.lakes.cfg
        for batch in range(self.first_batch, self.first_batch + self.batches):
            self.draw = self.lakes.draw(batch)
            env = self.lakes.env(self.draw)
            renderer = dqn.make_renderer(env.lake, cfg.observation)
            policy = dqn.make_fleet_policy(renderer, self.net, self.exploration, cfg.consensus.prefer_new)
            collector = dqn.make_collector(env, policy, env.batch_size[0] * env.max_steps)
            try:
                data = next(iter(collector))
            finally:
                collector.shutdown()
            yield data

    def shutdown(self) -> None:
        """The in-process collector's interface (train.py shuts a collector down); each batch's own
        collector is already shut down after its batch."""


def missions_per_env(episodes: int, envs: int) -> int:
    """Missions ``summarise_lakes`` flies on each of ``envs`` envs for ``episodes`` in all (at least one each)."""
    return max(1, -(-episodes // envs))


def summarise_lakes(envs: list[IPPEnv], policies: list, seed: int, episodes: int):
    """``evaluation.summarise_missions`` over several envs, ``ceil(episodes / envs)`` missions on each: the
    mean of each figure over the envs (the standard error combined), with ``nsor_n<k>``, the mean nSoR of
    the envs of ``k`` vehicles, when their fleets differ; and the first env's missions. On one env, that
    env's summary."""
    from lgpmarl.evaluation import summarise_missions

    each = missions_per_env(episodes, len(envs))
    results, first = [], None
    for env, policy in zip(envs, policies, strict=True):
        result, missions = summarise_missions(env, policy, seed, each)
        results.append(result)
        first = missions if first is None else first
    keys = results[0].keys()
    combined = {k: float(np.mean([r[k] for r in results])) for k in keys}
    if "nsor_se" in combined:
        combined["nsor_se"] = float(np.sqrt(np.sum([r["nsor_se"] ** 2 for r in results])) / len(results))
    fleets = sorted({env.n_agents for env in envs})
    if len(fleets) > 1:
        for n in fleets:
            combined[f"nsor_n{n}"] = float(np.mean([r["nsor"] for r, env in zip(results, envs, strict=True) if env.n_agents == n]))
    return combined, first


__all__ = ["TrainingLakes", "ManyLakesCollector", "Draw", "generated", "validation_fleets", "validation_envs", "missions_per_env", "summarise_lakes"]
