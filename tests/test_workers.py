"""Collection in worker processes (``algo.workers``): TorchRL's MultiSyncCollector with the learner's weights."""

from __future__ import annotations

import functools

import torch

from lgpmarl import build, dqn
from lgpmarl.config import AlgoConfig, ObservationConfig, TrainConfig
from lgpmarl.consensus import VALUE_KEY


def worker_collector(algo: AlgoConfig, steps: int = 3, per_worker: int = 2, workers: int = 2):
    cfg = TrainConfig(agents=2)
    cfg.benchmark.max_steps = steps
    lake = build.mission_grid(cfg.benchmark, torch.device("cpu"))
    renderer = dqn.make_renderer(lake, ObservationConfig())
    net = dqn.make_qnet(renderer, cfg.model)
    total = 10 * per_worker * workers * steps
    exploration = dqn.make_exploration(algo, total, 0)
    seeds = [11 + i for i in range(workers)]
    envs = [functools.partial(build.config_env, cfg, lake, num_envs=per_worker, seed=s) for s in seeds]
    policies = [functools.partial(dqn.worker_policy, renderer, net, algo, total, s, False) for s in seeds]
    mirror = dqn.worker_policy(renderer, net, algo, total, 0, False)
    collector = dqn.WorkerCollector(envs, policies, mirror, per_worker * steps, total, torch.device("cpu"))
    collector.sync(net, exploration)
    return collector, renderer, net, exploration


def learner_values(renderer, net, data: torch.Tensor) -> torch.Tensor:
    """The main process's network on the collected states, every step."""
    greedy = dqn.make_fleet_policy(renderer, net)
    with torch.no_grad():
        return torch.stack([greedy(data[:, t].clone()).get(VALUE_KEY) for t in range(data.shape[1])], 1)


def test_workers_fly_the_learners_weights_and_epsilon_batch_after_batch():
    algo = AlgoConfig(eps_init=1.0, eps_end=0.0, eps_fraction=0.1)
    collector, renderer, net, exploration = worker_collector(algo)
    try:
        batches = iter(collector)
        first = next(batches)
        assert first.batch_size == torch.Size([4, 3])  # two workers' two missions, time last
        # Epsilon 1 in the first batch: uniform values, from each worker's own generator.
        values = first.get(VALUE_KEY)
        assert (values >= 0).all() and (values <= 1).all()
        assert not torch.equal(values[:2], values[2:])
        exploration.step(10**6)  # epsilon reaches 0 ...
        with torch.no_grad():
            for p in net.parameters():
                p.mul_(1.5)  # ... and the network moves
        collector.sync(net, exploration)
        second = next(batches)
        torch.testing.assert_close(second.get(VALUE_KEY), learner_values(renderer, net, second), rtol=1e-5, atol=1e-5)
    finally:
        collector.shutdown()
