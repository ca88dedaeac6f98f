"""Small factories for the training pipeline: network, policies, loss, buffer, collector."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.modules import QValueModule
from torchrl.objectives import DQNLoss, SoftUpdate

from lgpmarl import checkpoint
from lgpmarl.config import AlgoConfig, ModelConfig
from lgpmarl.consensus import RandomValues, SafeConsensus
from lgpmarl.env import IPPEnv
from lgpmarl.nets import DuelingQNet, NetConfig
from lgpmarl.replay import FleetReplay


def net_config(cfg: ModelConfig) -> NetConfig:
    return NetConfig(convs=tuple(tuple(c) for c in cfg.convs), hidden=tuple(cfg.hidden), head=cfg.head)


def make_qnet(env: IPPEnv, cfg: ModelConfig) -> DuelingQNet:
    """The shared dueling Q-network, sized from the env's specs."""
    obs_shape = env.observation_spec["agents", "observation"].shape[-3:]
    n_actions = env.action_spec["agents", "action"].space.n
    return DuelingQNet(tuple(obs_shape), n_actions, net_config(cfg)).to(env.device)


def make_fleet_policy(net: DuelingQNet, exploration: RandomValues | None = None) -> TensorDictSequential:
    """Q-network on every agent -> (exploration values) -> SafeConsensus: writes ("agents", "action")."""
    q = TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")])
    modules = [q] + ([exploration] if exploration is not None else []) + [SafeConsensus()]
    return TensorDictSequential(*modules)


def make_exploration(algo: AlgoConfig, total_frames: int, seed: int) -> RandomValues:
    gen = torch.Generator().manual_seed(seed + 7919)
    return RandomValues(algo.eps_init, algo.eps_end, int(algo.eps_fraction * total_frames), generator=gen)


def make_loss(net: DuelingQNet, algo: AlgoConfig) -> DQNLoss:
    """TorchRL's DQN loss on per-agent transitions; the next-state mask censors the double-DQN argmax."""
    value_net = TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical", action_mask_key="action_mask"),
    )
    loss = DQNLoss(value_net, loss_function=algo.loss, delay_value=True, double_dqn=algo.double_dqn,
                   action_space="categorical")
    loss.set_keys(reward="reward", done="done", terminated="terminated", priority="td_error")
    loss.make_value_estimator(gamma=algo.gamma)
    return loss


def make_target_updater(loss: DQNLoss, algo: AlgoConfig) -> SoftUpdate:
    """Soft target updates at the paper's rate: tau per mission-step, applied once per gradient step."""
    return SoftUpdate(loss, tau=1 - (1 - algo.tau) ** algo.train_every)


def make_replay(env: IPPEnv, algo: AlgoConfig, seed: int = 0) -> FleetReplay:
    return FleetReplay(env.lake, env.n_agents, algo.buffer_size, algo.batch_size, algo.alpha, algo.beta,
                       algo.priority_eps, device=env.device, seed=seed + 104729, view=env.view,
                       n_steps=algo.n_steps, gamma=algo.gamma, coverage=env.coverage)


def make_collector(env: IPPEnv, policy: TensorDictSequential, total_frames: int) -> Collector:
    """Collects whole missions: one batch is one mission of each of the B envs."""
    frames_per_batch = env.batch_size[0] * env.max_steps
    return Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
                     device=env.device, auto_register_policy_transforms=False)


def trained_observation(cfg: dict) -> dict:
    """The observation settings (``view``, ``trail``, ``coverage``) of a loaded checkpoint's config.

    ``checkpoint.load`` gives checkpoints from before these settings existed the paper's.
    """
    return {key: cfg["model"][key] for key in checkpoint.PAPER_OBSERVATION}


def load_policy(path, env: IPPEnv) -> tuple[TensorDictSequential, dict]:
    """Greedy fleet policy from a checkpoint (file or run dir) for ``env``, any fleet size.

    Returns the policy and the checkpoint's config; see ``policy_from_state``.
    """
    return policy_from_state(checkpoint.load(path, map_location=env.device), env, path)


def policy_from_state(state: dict, env: IPPEnv, path="checkpoint") -> tuple[TensorDictSequential, dict]:
    """Greedy fleet policy from a loaded checkpoint ``state`` (``path`` names it in errors).

    The network is egocentric and shared, so a policy trained with N agents runs with any other N;
    ``env`` must give the observations it was trained on (``trained_observation``).
    Returns the policy and the checkpoint's config.
    """
    cfg = state["config"]
    seen = trained_observation(cfg)
    gives = {key: getattr(env, key) for key in checkpoint.PAPER_OBSERVATION}
    if gives != seen:
        raise checkpoint.CheckpointError(f"checkpoint {path} was trained on observations {seen}, "
                                         f"the environment gives {gives}")
    model = ModelConfig(**cfg["model"])
    net = make_qnet(env, model)
    try:
        net.load_state_dict(state["net"])
    except RuntimeError as err:
        raise checkpoint.CheckpointError(f"checkpoint {path} does not fit this environment: {err}") from None
    net.eval()
    return make_fleet_policy(net), cfg
