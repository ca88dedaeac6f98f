"""Small factories for the training pipeline: network, policies, loss, buffer, collector."""

from __future__ import annotations

import functools

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import QValueModule
from torchrl.objectives import DQNLoss, SoftUpdate

from lgpmarl import checkpoint
from lgpmarl.config import AlgoConfig, ModelConfig, ObservationConfig
from lgpmarl.consensus import ACTION_KEY, VALUE_KEY, RandomValues, SafeConsensus
from lgpmarl.env import IPPEnv
from lgpmarl.lake import Lake
from lgpmarl.navigation import N_ACTIONS
from lgpmarl.nets import DuelingQNet
from lgpmarl.observation import FRAME_KEY, Renderer, gap_scale
from lgpmarl.raster import Raster, RasterBank
from lgpmarl.replay import FleetReplay


def make_renderer(lake: Lake, obs: ObservationConfig, observer: str | None = None, reuse: bool = False,
                  pooled: bool = False, bank: RasterBank | None = None) -> Renderer:
    """The observation renderer for ``obs`` on ``lake``: the fleet's layout, or one agent per row.

    ``pooled``: the maps it reads are already on the window view's raster (the replay's, ``make_replay``);
    ``bank``: they are on the pixels of each row's own lake of a run on many lakes.
    """
    return Renderer(lake, obs.view, obs.trail, obs.coverage, observer, reuse, obs.budget, obs.window_m, obs.pixel_m,
                    pooled, bank)


def make_qnet(renderer: Renderer, cfg: ModelConfig, device: torch.device | str = "cpu") -> DuelingQNet:
    """The shared dueling Q-network, sized from the renderer's frames and the action count."""
    return DuelingQNet(renderer.shape, N_ACTIONS, cfg).to(device)


def make_fleet_policy(renderer: Renderer, net: DuelingQNet, exploration: RandomValues | None = None,
                      prefer_new: bool = False) -> TensorDictSequential:
    """Renderer -> Q-network on every agent -> (exploration values) -> SafeConsensus: writes ("agents", "action").

    The frames are intermediate: only the action values and the action leave the policy, so the
    Collector and rollouts carry the compact state. ``prefer_new``: the consensus ranks moves onto
    cells the mission has not sampled above the others (``consensus.prefer_new``).
    """
    q = TensorDictModule(net, in_keys=[FRAME_KEY], out_keys=[VALUE_KEY])
    lake = renderer.lake
    consensus = SafeConsensus(lake.moves, lake.cell_index if prefer_new else None)
    modules = [renderer, q] + ([exploration] if exploration is not None else []) + [consensus]
    return TensorDictSequential(*modules, selected_out_keys=[VALUE_KEY, ACTION_KEY])


def make_exploration(algo: AlgoConfig, total_frames: int, seed: int) -> RandomValues:
    gen = torch.Generator().manual_seed(seed + 7919)
    return RandomValues(algo.eps_init, algo.eps_end, int(algo.eps_fraction * total_frames), generator=gen)


class FleetDQNLoss(DQNLoss):
    """TorchRL's DQN loss on compact replay batches, each next state rendered once.

    Double DQN reads the next state's frames twice (the online network's argmax and the target
    network's value), on two copies of the batch; the renderer at the head of the value network
    would draw them for each. Drawn into the batch first (it gains ``("next", "observation")``),
    they are reused by both reads: two renders per update instead of three, same values.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.value_network[0](tensordict.get("next"))
        return super().forward(tensordict)


def make_loss(lake: Lake, obs: ObservationConfig, net: DuelingQNet, algo: AlgoConfig,
              bank: RasterBank | None = None) -> FleetDQNLoss:
    """The DQN loss on per-agent transitions; the next-state mask censors the double-DQN argmax.

    Its value network starts with a renderer in the one-agent-per-row layout, which draws each
    transition's frames from the compact replay batch (``bank``: each on its own lake of a run on many).
    """
    value_net = TensorDictSequential(
        make_renderer(lake, obs, observer="agent", reuse=True, pooled=obs.view == "window", bank=bank),
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical", action_mask_key="action_mask"),
    )
    loss = FleetDQNLoss(value_net, loss_function=algo.loss, delay_value=True, double_dqn=algo.double_dqn,
                        action_space="categorical")
    loss.set_keys(reward="reward", done="done", terminated="terminated", priority="td_error")
    loss.make_value_estimator(gamma=algo.gamma)
    return loss


class FleetSoftUpdate(SoftUpdate):
    """TorchRL's soft target update, stepped as one fused lerp over the parameters' flat lists.

    ``SoftUpdate.step`` walks the loss module's parameter TensorDicts on every call; on the CPU
    that walk cost more than the lerp itself (4-5 ms of a 22 ms gradient step). The pairs of target
    and source parameters are read once, after ``init_``, and their data at each step: the loss
    keeps the same parameter objects (a ``load_state_dict`` copies into them, a move to another
    device rebinds their data), so the same values move, to the same bits.
    """

    def init_(self) -> None:
        super().init_()
        self._pairs = [(self._targets.get(("target_" + key[0], *key[1:]) if isinstance(key, tuple) else "target_" + key),
                        source) for key, source in self._sources.items(True, True)]

    @torch.no_grad()
    def step(self) -> None:
        torch._foreach_lerp_([t.data for t, _ in self._pairs], [s.data for _, s in self._pairs], 1 - self.eps)


def make_target_updater(loss: DQNLoss, algo: AlgoConfig) -> FleetSoftUpdate:
    """Soft target updates at the paper's rate: tau per mission-step, applied once per gradient step."""
    return FleetSoftUpdate(loss, tau=1 - (1 - algo.tau) ** algo.train_every)


def make_optimizer(loss: DQNLoss, algo: AlgoConfig) -> torch.optim.Adam:
    """Adam over the online network, fused into one kernel per step.

    On the CPU the fused step is 3-5x faster than the per-tensor loop (one thread: 1.6 against
    5.2 ms for the centred network, 0.6 against 3.0 for the window one), with the same arithmetic
    to float rounding. A checkpoint's optimiser state brings its own setting back: runs saved
    unfused resume unfused.
    """
    return torch.optim.Adam(loss.parameters(), lr=algo.lr, fused=True)


def make_replay(env: IPPEnv, algo: AlgoConfig, obs: ObservationConfig, seed: int = 0) -> FleetReplay:
    """The replay of ``env``'s transitions; a window policy's maps are stored pooled on its raster (its
    size then grows with the lake's area, not its cells), and ``make_loss``'s renderer reads them so."""
    pool = Raster(env.lake.to("cpu"), obs.pixel_m).pool if obs.view == "window" else None
    return FleetReplay(env.n_agents, algo.buffer_size, algo.batch_size, algo.alpha, algo.beta, algo.priority_eps,
                       device=env.device, seed=seed + 104729, n_steps=algo.n_steps, gamma=algo.gamma,
                       trail=obs.trail, coverage=obs.coverage, budget=obs.budget, gap_scale=gap_scale(env.lake),
                       pool=pool)


def make_bank_replay(lakes, algo: AlgoConfig, obs: ObservationConfig, seed: int = 0,
                     device: torch.device | str = "cpu") -> FleetReplay:
    """The replay of a run on many lakes (``manylakes.TrainingLakes``): each batch stored with its lake."""
    smallest, largest = lakes.cfg.lakes.agents
    return FleetReplay(smallest, algo.buffer_size, algo.batch_size, algo.alpha, algo.beta, algo.priority_eps,
                       device=device, seed=seed + 104729, n_steps=algo.n_steps, gamma=algo.gamma, trail=obs.trail,
                       coverage=obs.coverage, budget=obs.budget, bank=lakes.bank, max_agents=largest,
                       gap_scales=lakes.gap_scales)


def make_collector(env: IPPEnv, policy: TensorDictSequential, total_frames: int) -> Collector:
    """Collects whole missions: one batch is one mission of each of the B envs.

    The Collector resets the env and calls the policy once when it is built. That trial call draws
    no exploration noise and leaves the global RNG as it was, so a resumed run (which builds a new
    Collector) continues the generators exactly where the killed run left them.
    """
    frames_per_batch = env.batch_size[0] * env.max_steps
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC):
        return Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
                         device=env.device, auto_register_policy_transforms=False)


def worker_seed(seed: int, worker: int, missions: int) -> int:
    """The seed of collector worker ``worker``'s missions and exploration in a run of ``seed`` that has
    flown ``missions``: hashed apart from the held-out streams (``evaluation``'s seeds) and from
    every other run's, worker's and resume's."""
    import numpy as np

    return int(np.random.SeedSequence([seed, worker, missions, 0x5EED]).generate_state(1)[0])


def worker_policy(renderer: Renderer, net: DuelingQNet, algo: AlgoConfig, total_frames: int, seed: int,
                  prefer_new: bool) -> TensorDictSequential:
    """A collector worker's fleet policy on the CPU: a copy of the network (the learner's weights
    reach it through ``WorkerCollector.sync``) and an exploration stream of its own."""
    import copy

    return make_fleet_policy(renderer, copy.deepcopy(net).cpu(), make_exploration(algo, total_frames, seed), prefer_new)


class WorkerCollector:
    """Collection in worker processes: TorchRL's MultiSyncCollector over ``env_factories`` (one
    process and one thread each), the learner on its own device in the main process.

    Every batch holds one mission of each worker's envs, concatenated along the missions as the
    in-process Collector's batch is, and moved to the learner's ``device``. The workers fly CPU
    copies of the policy (``policy_factories``); ``sync`` copies the learner's network and epsilon
    into a CPU mirror and from there, through shared memory, into every worker (atomic: a batch flies
    one version of the weights, as in process). The mirror is what lets a GPU learner feed CPU workers.
    """

    def __init__(self, env_factories: list, policy_factories: list, mirror: TensorDictSequential,
                 frames_per_worker: int, total_frames: int, device: torch.device):
        from torchrl.collectors import MultiSyncCollector
        from torchrl.weight_update import SharedMemWeightSyncScheme

        self.device = device
        self._net = next(m for m in mirror.modules() if isinstance(m, DuelingQNet))
        self._exploration = next(m for m in mirror.modules() if isinstance(m, RandomValues))
        self.collector = MultiSyncCollector(
            env_factories, mirror, policy_factory=policy_factories,
            frames_per_batch=[frames_per_worker] * len(env_factories), total_frames=total_frames, device="cpu",
            cat_results=0, num_threads=torch.get_num_threads(),  # the learner keeps its threads (TorchRL would
            num_sub_threads=1,  # take one per worker): it learns while the workers wait, and they collect while it waits
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)}, auto_register_policy_transforms=False)

    def __iter__(self):
        for data in self.collector:
            yield data.to(self.device)

    @torch.no_grad()
    def sync(self, net: DuelingQNet, exploration: RandomValues) -> None:
        """The workers' next batch flies ``net``'s weights and ``exploration``'s epsilon."""
        self._net.load_state_dict(net.state_dict())
        self._exploration.frames.copy_(exploration.frames)
        self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        self.collector.shutdown()


def load_policy(path, env: IPPEnv) -> tuple[TensorDictSequential, dict]:
    """Greedy fleet policy from a checkpoint (file, or run dir: its ``best.pt``) for ``env``, any fleet size.

    Returns the policy and the checkpoint's config; see ``policy_from_state``.
    """
    return policy_from_state(checkpoint.load(checkpoint.policy_file(path), map_location=env.device), env, path)


def policy_from_state(state: dict, env: IPPEnv, path="checkpoint", map_name: str | None = None,
                      prefer_new: bool | None = None) -> tuple[TensorDictSequential, dict]:
    """Greedy fleet policy from a loaded checkpoint ``state`` for ``env`` (see ``fleet_policy``).

    ``env`` must keep a long enough track for the trail the policy draws. Returns the policy and
    the checkpoint's config.
    """
    cfg = state["config"]
    trail = cfg["observation"]["trail"]
    if env.trail < trail:
        raise checkpoint.CheckpointError(f"checkpoint {path} draws a trail of {trail} steps; the environment "
                                         f"keeps {env.trail}: build it with trail >= {trail}")
    return fleet_policy(state, env.lake, env.device, path, map_name, prefer_new), cfg


def trained_prefer_new(config: dict) -> bool:
    """Whether a checkpoint's ``config`` trained (and so flies) ``consensus.prefer_new``; a checkpoint
    from before the setting was trained with the paper's consensus."""
    return bool(config.get("consensus", {}).get("prefer_new", False))


def fleet_policy(state: dict, lake: Lake, device: torch.device, path="checkpoint", map_name: str | None = None,
                 prefer_new: bool | None = None) -> TensorDictSequential:
    """Greedy fleet policy from a loaded checkpoint ``state`` on ``lake`` (``path`` and ``map_name`` name them in errors).

    The policy renders the observations it was trained on (``config["observation"]``) from the
    mission state; the network is egocentric and shared, so a policy trained with N agents runs
    with any other N, on a map of the trained size. Its consensus is the one it was trained with
    (``config["consensus"]``), unless ``prefer_new`` says otherwise.
    """
    cfg = state["config"]
    renderer = make_renderer(lake, ObservationConfig(**cfg["observation"]))
    net = make_qnet(renderer, ModelConfig(**cfg["model"]), device)
    try:
        net.load_state_dict(state["net"])
    except RuntimeError as err:
        trained_map = cfg.get("benchmark", {}).get("map", "?")
        raise checkpoint.CheckpointError(
            f"checkpoint {path} was trained on map {trained_map!r} and does not fit "
            f"{'map ' + repr(map_name) if map_name else 'this map'} ({lake.shape[0]}x{lake.shape[1]}, "
            f"frames {renderer.shape}): retrain on this map ({str(err).splitlines()[0]})"
        ) from None
    net.eval()
    if prefer_new is None:
        prefer_new = trained_prefer_new(cfg)
    return make_fleet_policy(renderer, net, prefer_new=prefer_new)


@functools.cache
def code_commit() -> str | None:
    """The short git commit of the code being run (with ``+dirty`` for uncommitted changes), or None."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)
    except OSError:
        return None
    commit = head.stdout.strip()
    return (commit + ("+dirty" if dirty.stdout.strip() else "")) if commit else None


@functools.cache
def package_versions() -> dict:
    """Python's and the numerical packages' versions: training is reproducible per machine and package set."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    found = {"python": platform.python_version()}
    for name in ("torch", "torchrl", "tensordict", "gpytorch", "numpy"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found


class TrainingState:
    """Everything a run needs to continue where it stopped, as one ``state_dict`` / ``load_state_dict``.

    ``env`` is the run's training env, whose generator draws its missions; None on many lakes, where each
    batch's env is seeded from the batch's draw.

    Save and resume go through this pair only, so a new piece of state cannot be saved and
    forgotten on load. With the replay buffer (``with_buffer``), a resumed run repeats the
    uninterrupted one bit for bit on the CPU: the missions of the next batch are drawn from the
    env's generator as it was before the collector's reset (``IPPEnv.rng_at_reset``).
    """

    def __init__(self, config: dict, loss: DQNLoss, net: DuelingQNet, optim: torch.optim.Optimizer,
                 exploration: RandomValues, replay: FleetReplay, env: IPPEnv | None, counters: dict,
                 run_id: str | None = None):
        self.config, self.loss, self.net, self.optim = config, loss, net, optim
        self.exploration, self.replay, self.env, self.counters, self.run_id = exploration, replay, env, counters, run_id
        self.train_seconds = 0.0  # collection and learning, evaluations excluded; metadata, not learning state
        code_commit()  # read now (it is cached): the code this process runs, not the tree at its first save

    def state_dict(self, with_buffer: bool = False) -> dict:
        state = {
            "config": self.config, "net": self.net.state_dict(), "loss": self.loss.state_dict(),
            "optim": self.optim.state_dict(), "exploration": self.exploration.state_dict(),
            "counters": dict(self.counters), "run_id": self.run_id,
            "meta": {"commit": code_commit(), "train_seconds": self.train_seconds, "versions": package_versions(),
                     "lake": self._lake()},
            "rng": {"torch": torch.get_rng_state(), "exploration": self.exploration.generator.get_state(),
                    "replay": self.replay.generator.get_state()},
        }
        if self.env is not None:
            state["rng"]["env"] = self.env.rng_at_reset
        if with_buffer:
            state["replay"] = self.replay.state_dict()
        return state

    def _lake(self) -> dict | str:
        """The units of the lake trained on; ``"any"`` on many lakes (no env: each batch draws its own)."""
        if self.env is None:
            return "any"
        lake = self.env.lake
        return {"scale": lake.scale, "cell_m": lake.cell_m, "step": lake.step}

    def load_state_dict(self, state: dict) -> None:
        """Restore a saved state (tensors are moved to the run's device); the buffer only if it was saved."""
        device = next(self.net.parameters()).device
        state = checkpoint.to_device(state, device)
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        self.exploration.load_state_dict(state["exploration"])
        self.counters.update(state["counters"])
        self.run_id = state.get("run_id")
        self.train_seconds = state.get("meta", {}).get("train_seconds", 0.0)
        torch.set_rng_state(state["rng"]["torch"])
        if self.env is not None:
            self.env.rng.set_state(state["rng"]["env"])
        self.exploration.generator.set_state(state["rng"]["exploration"])
        self.replay.generator.set_state(state["rng"]["replay"])
        if "replay" in state:
            self.replay.load_state_dict(state["replay"])
