"""Throughput benchmarks: `make bench` (or `python -m lgpmarl.studies.bench`) -> bench/results.json + a table.

Measures, in one run so the ratios are fair on a shared machine:
  1. environment steps per second (one step of one mission = 1), 3 agents, 58x38 map, local GP
     update included, for several batch sizes B;
  2. the reference mode: one mission at a time, every touched local GP refitted from its initial
     hyper-parameters to convergence with L-BFGS at every step (the public implementation's way);
  3. the accuracy of the default fit: final nSoR on the same samples as converged fits started
     from lengthscale 5 and 10 (the paper's) and the authors' fit, per benchmark, scenario and path
     kind (bouncing, random safe moves);
  3b. the closed-form solver against GPyTorch exact inference (gp.backend) on the same samples;
  4. local vs global GP: accumulated update time against the number of samples;
  5. the training loop (collection + learning) in frames per second at the default config, and
     the projected hours of `experiment=paper`; the learner alone, milliseconds per gradient step
     (sampling, loss with its renders, backward, step, target and priorities) of the default and
     the window configs;
  6. replay memory: bytes per per-agent transition and resident memory at 500 000 transitions;
  7. collected bytes per mission-step (what the Collector carries) and the peak resident memory
     of a training run and of a 300-mission evaluation of all four planners.

``--baseline DIR`` runs the training and memory rows of another checkout too (e.g. the commit
before a change, with ``git worktree add DIR <commit>``), in the same run, so they compare as ratios;
the training runs of the two alternate, three of each.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import platform
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import psutil
import torch
from torchrl.envs.utils import step_mdp

from lgpmarl.consensus import random_fleet_policy
from lgpmarl.defaults import BENCHMARKS, SCENARIOS
from lgpmarl.env import IPPEnv
from lgpmarl.fields import make_fields
from lgpmarl.gp.core import DEFAULT_KERNEL, REFERENCE_KERNEL
from lgpmarl.studies.gp_compare import AUTHORS_KERNEL, PATHS, bounce_paths
from lgpmarl.studies.gp_compare import final_nsor as mission_nsor

ROOT = Path(__file__).resolve().parents[2]


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def paper_lake():
    """The shipped 58x38 mission grid, from the config builder: the GP studies run on the paper's map."""
    from lgpmarl import build

    return build.mission_grid({"map": "58x38"})


def bench_env(batch: int, device: torch.device | str = "cpu", steps: int | None = None, kernel=None,
              agents: int = 3, map_name: str = "58x38") -> IPPEnv:
    """The algae env of ``agents`` vehicles on ``map_name`` from the config builder (as train.py builds it)."""
    from lgpmarl import build
    from lgpmarl.config import BenchmarkConfig, TrainConfig

    cfg = TrainConfig(agents=agents, benchmark=BenchmarkConfig(map=map_name, max_steps=steps))
    return build.config_env(cfg, build.mission_grid(cfg.benchmark, device), num_envs=batch, seed=0, kernel=kernel)


def env_steps_per_second(batch: int, device: torch.device, steps: int = 50, kernel=None) -> float:
    """Mission-steps per second of full missions (reset excluded) with random safe actions."""
    env = bench_env(batch, device, steps, kernel)
    policy = random_fleet_policy(moves=env.lake.moves)
    env.rollout(2, policy, break_when_any_done=False)  # warm-up
    td = env.reset()
    sync(device)
    t0 = time.perf_counter()
    with torch.no_grad():
        for _ in range(steps):  # step without keeping the trajectory: the env's own cost only
            td = step_mdp(env.step(policy(td)))
    sync(device)
    return batch * steps / (time.perf_counter() - t0)


def reference_steps_per_second(missions: int = 2, steps: int = 50) -> float:
    """One mission at a time on the CPU, every touched local GP refitted with L-BFGS to convergence."""
    rates = [env_steps_per_second(1, torch.device("cpu"), steps, REFERENCE_KERNEL) for _ in range(missions)]
    return sum(rates) / len(rates)


def converged_kernel(lengthscale: float):
    """A local-GP fit to convergence from ``lengthscale`` at every step (L-BFGS, no warm start)."""
    return dataclasses.replace(REFERENCE_KERNEL, lengthscale=lengthscale)


#: The fits of the accuracy row: the default schedule, converged fits started from the authors'
#: lengthscale (5) and the paper's (10), and the authors' fit itself (``studies.gp_fit``).
ACCURACY_FITS = {"default": DEFAULT_KERNEL, "converged from 5": converged_kernel(5.0),
                 "converged from 10": converged_kernel(10.0), "authors": AUTHORS_KERNEL}


def final_nsor(lake, fields: torch.Tensor, paths: torch.Tensor, kernel=DEFAULT_KERNEL) -> float:
    """Mean final nSoR of local GPs fed the samples along ``paths`` (T+1, M, N, 2) of ``fields``."""
    return float(mission_nsor(lake, fields, paths, kernel).mean())


def accuracy(missions: int = 32, steps: int = 50) -> dict:
    """Final nSoR of each fit in ``ACCURACY_FITS`` on the same fields and paths, per benchmark,
    scenario and path kind (bouncing, random safe moves: ``gp_compare.PATHS``).

    ``default_vs_best`` is (default - best) / best: at most 0.02 is the target.
    """
    lake = paper_lake()
    out = {}
    for bench in BENCHMARKS:
        for scenario in SCENARIOS:
            fields = make_fields(bench, lake, missions, 0, scenario)
            for kind, make_paths in PATHS.items():
                paths = make_paths(lake, missions, 3, steps, 1)
                row = {name: final_nsor(lake, fields, paths, kernel) for name, kernel in ACCURACY_FITS.items()}
                best = min(v for k, v in row.items() if k != "default")
                row["default_vs_best"] = (row["default"] - best) / best
                out[f"{bench}/{scenario}/{kind}"] = row
    return out


def backends(missions: int = 16, steps: int = 50) -> dict:
    """The local GPs' two backends on the same samples: time per mission-step and final nSoR."""
    lake = paper_lake()
    fields = make_fields("algae", lake, missions, 0)
    paths = bounce_paths(lake, missions, 3, steps, 1)
    out = {}
    for backend in ("closed_form", "gpytorch"):
        t0 = time.perf_counter()
        # Adam: the only optimiser of the gpytorch backend (the closed form's, for the same fit)
        value = final_nsor(lake, fields, paths, dataclasses.replace(DEFAULT_KERNEL, backend=backend, optimizer="adam"))
        out[backend] = {"final_nsor": value, "ms_per_mission_step": 1e3 * (time.perf_counter() - t0) / (missions * steps)}
    out["speedup"] = out["gpytorch"]["ms_per_mission_step"] / out["closed_form"]["ms_per_mission_step"]
    return out


def gp_scaling(missions: int, steps: int) -> dict:
    from lgpmarl.studies.gp_compare import run

    s = run(missions, "algae", 3, steps, 0, ROOT / "bench" / "gp_scaling", models=("local GP", "global GP"))
    return {k: s[k] for k in ("time_ratio_global_over_local_at_150", "time_growth_exponent",
                              "sor_ratio_local_over_global_from_40", "final_nsor")}


def training_fps(device: str, episodes: int = 48, root: Path = ROOT, overrides: list[str] = ()) -> dict:
    """Frames/s of train.py at the default config plus ``overrides`` (learning on from the 16th mission), via the real CLI."""
    out = ROOT / "bench" / "train_run"
    cmd = [sys.executable, str(root / "train.py"), "logger=csv", "logger.progress=false", f"device={device}",
           f"experiment.episodes={episodes}", f"experiment.eval_every={episodes}", "experiment.eval_episodes=4",
           "algo.learning_starts=16", f"hydra.run.dir={out}", *overrides]
    subprocess.run(["rm", "-rf", str(out)], check=True)
    subprocess.run(cmd, check=True, capture_output=True, cwd=root)
    rows = [line.split(",") for line in (out / "csv" / "scalars.csv").read_text().splitlines()[1:]]
    fps = [float(v) for _, k, v in rows if k == "time/frames_per_s"]
    updates = [float(v) for _, k, v in rows if k == "train/updates"]
    learning = fps[1:] if len(fps) > 1 else fps  # the first batch collects without learning
    rate = sum(learning) / len(learning)
    collect, train = ([float(v) for _, k, v in rows if k == key][1:] for key in ("time/collect_s", "time/train_s"))
    paper_frames = 10_000 * 50
    return {"frames_per_s": rate, "updates": updates[-1], "seconds_per_1000_missions": 1000 * 50 / rate,
            "projected_paper_hours": paper_frames / rate / 3600,
            "learner_share": sum(train) / (sum(train) + sum(collect)) if train else 0.0}


def paired_training_fps(baseline: Path, repeats: int = 3) -> tuple[dict, dict]:
    """``training_fps`` of this checkout and of ``baseline``, alternated ``repeats`` times (the
    shared machine's speed drifts by 2x within minutes): the mean of each, and each run's rate."""
    runs: dict[Path, list[dict]] = {ROOT: [], baseline: []}
    for _ in range(repeats):
        for root, done in runs.items():
            done.append(training_fps("cpu", root=root))
    def mean(rows: list[dict]) -> dict:
        out = {k: sum(r[k] for r in rows) / len(rows) for k in rows[0]}
        return out | {"runs_frames_per_s": [r["frames_per_s"] for r in rows]}
    return mean(runs[ROOT]), mean(runs[baseline])


#: A learner's gradient steps, timed in the checkout the script runs in (``learner_ms``, ``renderer_ab``):
#: the training objects as train.py builds them, a replay filled by one collected batch of real missions.
#: Its step repeats train.py's loop body on purpose: it must also run in a baseline checkout of before.
#: argv: conf dir, mode ("time:<steps>" or "ab:<baseline checkout>:<pairs>"), train.py overrides.
LEARNER_SCRIPT = r"""
import importlib.util, json, statistics, sys, time
import torch
from hydra import compose, initialize_config_dir
from lgpmarl import build, config, dqn, runtime
from lgpmarl import observation as ours
config.register()
with initialize_config_dir(config_dir=sys.argv[1], version_base=None):
    cfg = config.validate(compose("config", overrides=sys.argv[3:]))
runtime.apply_threads(cfg.threads)
torch.manual_seed(0)
lake = build.mission_grid(cfg.benchmark, torch.device("cpu"))
env = build.config_env(cfg, lake, num_envs=cfg.algo.num_envs, seed=0)
renderer = dqn.make_renderer(lake, cfg.observation)
net = dqn.make_qnet(renderer, cfg.model)
policy = dqn.make_fleet_policy(renderer, net, dqn.make_exploration(cfg.algo, 10**6, 0))
replay = dqn.make_replay(env, cfg.algo, cfg.observation, 0)
loss_module = dqn.make_loss(lake, cfg.observation, net, cfg.algo)
target, optim = dqn.make_target_updater(loss_module, cfg.algo), dqn.make_optimizer(loss_module, cfg.algo)
with torch.no_grad():
    data = env.rollout(env.max_steps, policy, break_when_any_done=False)
replay.extend(data)
PARTS = ("sample", "loss", "backward", "clip and step", "target and priority")
def update():
    t = [time.perf_counter()]
    batch = replay.sample(); t.append(time.perf_counter())
    loss = loss_module(batch)["loss"]; t.append(time.perf_counter())
    optim.zero_grad(); loss.backward(); t.append(time.perf_counter())
    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.algo.grad_clip); optim.step(); t.append(time.perf_counter())
    target.step(); replay.update_priority(batch); t.append(time.perf_counter())
    return [b - a for a, b in zip(t, t[1:])]
def act():  # the acting policy on one env step's state (every vehicle of every mission)
    t = time.perf_counter()
    with torch.no_grad():
        policy(data[:, 0].clone())
    return time.perf_counter() - t
mode, *args = sys.argv[2].split(":", 1)
if mode == "time":
    n, parts = int(args[0]), dict.fromkeys(PARTS, 0.0)
    for _ in range(10):
        update()
    for _ in range(n):
        for key, dt in zip(parts, update()):
            parts[key] += 1000 * dt / n
    print(json.dumps({"ms_per_update": sum(parts.values()), "parts_ms": parts}))
else:  # "ab": this checkout's frame renderers against a baseline checkout's, alternated step by step
    baseline, pairs = args[0].rsplit(":", 1)
    spec = importlib.util.spec_from_file_location("baseline_observation", baseline + "/lgpmarl/observation.py")
    theirs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(theirs)
    renderers = {"this": (ours.render, ours.render_window), "baseline": (theirs.render, theirs.render_window)}
    timed = {(who, what): [] for who in renderers for what in ("update", "act")}
    for i in range(int(pairs) + 5):
        for who in (("this", "baseline") if i % 2 == 0 else ("baseline", "this")):
            ours.render, ours.render_window = renderers[who]
            for what, dt in (("update", sum(update())), ("act", act())):
                if i >= 5:  # warm-up
                    timed[who, what].append(1000 * dt)
    out = {}
    for what in ("update", "act"):
        ratios = [b / a for a, b in zip(timed["this", what], timed["baseline", what])]
        out[what] = {"this_ms": statistics.median(timed["this", what]), "baseline_ms": statistics.median(timed["baseline", what]),
                     "speedup": statistics.median(ratios), "quartiles": statistics.quantiles(ratios, n=4)[::2]}
    print(json.dumps(out))
"""

#: The learner rows' configs (train.py overrides), each timed at two threads.
LEARNER_CONFIGS = {"default": [], "window": ["observation=window", "model=window"]}


def _learner_script(root: Path, mode: str, overrides: list[str]) -> dict:
    import os

    cmd = [sys.executable, "-c", LEARNER_SCRIPT, str(root / "conf"), mode, "agents=3", "threads=2", *overrides]
    run = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=root,
                         env={**os.environ, "PYTHONPATH": str(root)})
    return json.loads(run.stdout.strip().splitlines()[-1])


def learner_ms(overrides: list[str], root: Path = ROOT, updates: int = 60) -> dict:
    """Milliseconds per gradient step of the config ``overrides`` (3 vehicles, algae) in checkout ``root``."""
    return _learner_script(root, f"time:{updates}", overrides)


def renderer_ab(baseline: Path, overrides: list[str], pairs: int = 120) -> dict:
    """The learner's gradient step and the acting policy's step with this checkout's frame renderers
    against ``baseline``'s (its ``lgpmarl/observation.py`` loaded beside), alternated step by step in
    one process: the ratio of a change to the renderers that the machine's drift cannot blur."""
    return _learner_script(ROOT, f"ab:{baseline.resolve()}:{pairs}", overrides)


def paired_learner_ms(baseline: Path | None, repeats: int = 3) -> dict:
    """``learner_ms`` of every ``LEARNER_CONFIGS`` entry, this checkout and ``baseline`` alternated ``repeats`` times."""
    out = {}
    for name, overrides in LEARNER_CONFIGS.items():
        runs: dict[str, list[dict]] = {"this": [], "baseline": []}
        for _ in range(repeats):
            runs["this"].append(learner_ms(overrides))
            if baseline is not None:
                runs["baseline"].append(learner_ms(overrides, baseline))
        row = {}
        for who, done in runs.items():
            if done:
                ms = sorted(r["ms_per_update"] for r in done)
                row[who] = {"median_ms": ms[len(ms) // 2], "runs_ms": [r["ms_per_update"] for r in done],
                            "parts_ms": done[0]["parts_ms"]}
        if baseline is not None:
            row["speedup"] = row["baseline"]["median_ms"] / row["this"]["median_ms"]
        out[name] = row
        print(f"learner {name}:", json.dumps(row))
    return out


def learner_meta(baseline: Path | None) -> dict:
    """The learner rows' date and the baseline checkout's commit (None without one)."""
    commit = None
    if baseline is not None:
        run = subprocess.run(["git", "-C", str(baseline), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
        commit = run.stdout.strip() or None
    return {"date": str(date.today()), "baseline_root": str(baseline) if baseline else None, "baseline_commit": commit}


def replay_memory(capacity: int = 500_000) -> dict:
    """Fill a FleetReplay with ``capacity`` transitions (copies of one real batch) and measure RSS."""
    from lgpmarl.config import AlgoConfig, ObservationConfig
    from lgpmarl.dqn import make_replay

    env = bench_env(16)
    batch = env.rollout(50, random_fleet_policy(moves=env.lake.moves), break_when_any_done=False)
    gc.collect()
    rss0 = psutil.Process().memory_info().rss
    replay = make_replay(env, AlgoConfig(buffer_size=capacity), ObservationConfig())
    while len(replay) < capacity:
        replay.extend(batch)
    gc.collect()
    rss1 = psutil.Process().memory_info().rss
    t0 = time.perf_counter()
    for _ in range(20):
        replay.sample()
    return {"transitions": len(replay), "bytes_per_transition": replay.bytes_per_transition(),
            "resident_increase_gb": (rss1 - rss0) / 1e9, "sample_ms": (time.perf_counter() - t0) / 20 * 1e3}


def peak_resident_gb(cmd: list[str], cwd: Path) -> float:
    """Peak resident memory (GB) of ``cmd`` and its children, sampled every 0.2 s."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ps, peak = psutil.Process(proc.pid), 0
    while proc.poll() is None:
        try:
            peak = max(peak, sum(p.memory_info().rss for p in [ps, *ps.children(recursive=True)]))
        except psutil.Error:
            pass
        time.sleep(0.2)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.read().decode()[-2000:]}")
    return peak / 1e9


def memory(root: Path = ROOT, train_episodes: int = 160, eval_episodes: int = 300) -> dict:
    """Peak resident memory of a training run (experiment=quick's settings, shortened) and of the
    300-mission evaluation of all four planners (the D-DQL policy from that run)."""
    run = ROOT / "bench" / "memory_run"
    subprocess.run(["rm", "-rf", str(run)], check=True)
    train = [sys.executable, str(root / "train.py"), "experiment=quick", "logger=csv", "logger.progress=false",
             f"experiment.episodes={train_episodes}", f"experiment.eval_every={train_episodes}",
             "algo.learning_starts=16", f"hydra.run.dir={run}"]
    evaluate = [sys.executable, str(root / "evaluate.py"), "agents=3", f"episodes={eval_episodes}",
                "planners=[dqn,lmpp,rwpp,pso]", f"checkpoint={run}", f"out={ROOT / 'bench' / 'memory_eval'}"]
    return {"train_peak_gb": peak_resident_gb(train, root), "train_missions": train_episodes,
            "evaluate_peak_gb": peak_resident_gb(evaluate, root), "evaluate_missions": eval_episodes}


def collected_bytes_per_mission_step(agents: int = 3) -> float:
    """Bytes per mission-step of what a rollout of the training policy carries (state, actions, next state)."""
    from lgpmarl.config import AlgoConfig, ModelConfig, ObservationConfig
    from lgpmarl.dqn import make_exploration, make_fleet_policy, make_qnet, make_renderer

    env = bench_env(2, steps=3, agents=agents)
    renderer = make_renderer(env.lake, ObservationConfig())
    policy = make_fleet_policy(renderer, make_qnet(renderer, ModelConfig()), make_exploration(AlgoConfig(), 10, 0))
    data = env.rollout(3, policy, break_when_any_done=False)
    return float(sum(v.element_size() * v[0, 0].numel() for v in data.values(True, True)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256, 1024])
    p.add_argument("--gp-missions", type=int, default=16)
    p.add_argument("--gp-steps", type=int, default=100)
    p.add_argument("--skip-training", action="store_true")
    p.add_argument("--baseline", type=Path, help="another checkout: its training and memory rows too")
    p.add_argument("--accuracy-only", action="store_true",
                   help="rerun the accuracy rows alone into the existing --out (the timing rows kept as they are)")
    p.add_argument("--learner-only", action="store_true",
                   help="rerun the learner rows alone (paired with --baseline when given) into the existing --out")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results.json")
    a = p.parse_args()
    torch.manual_seed(0)
    if a.learner_only:
        results = json.loads(a.out.read_text())
        results["learner"] = paired_learner_ms(a.baseline) | learner_meta(a.baseline)
        if a.baseline:
            results["learner"]["renderer_ab"] = {name: renderer_ab(a.baseline, overrides)
                                                 for name, overrides in LEARNER_CONFIGS.items()}
            print("renderers, alternated step by step:", json.dumps(results["learner"]["renderer_ab"]))
        a.out.write_text(json.dumps(results, indent=2, default=str))
        return
    if a.accuracy_only:
        results = json.loads(a.out.read_text())
        results["accuracy"] = accuracy()
        results["accuracy_date"] = str(date.today())
        a.out.write_text(json.dumps(results, indent=2, default=str))
        print("accuracy (final nSoR on the same samples):", json.dumps(results["accuracy"], indent=1))
        return
    results: dict = {"date": str(date.today()), "machine": {
        "cpu": platform.processor() or platform.machine(), "cores": psutil.cpu_count(),
        "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None}}
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])

    for dev in devices:
        rates = {}
        for b in a.batches if dev.type == "cpu" else a.batches + [4096]:
            try:
                rates[b] = env_steps_per_second(b, dev)
            except (RuntimeError, MemoryError) as err:  # out of memory: the largest B that fits is the last one
                print(f"B={b} on {dev}: {type(err).__name__}, stopping here")
                break
            print(f"env {dev.type} B={b:5d}: {rates[b]:9.0f} steps/s")
        results[f"env_steps_per_s_{dev.type}"] = rates
    ref = reference_steps_per_second()
    results["reference_steps_per_s"] = ref
    best = max(results["env_steps_per_s_cpu"].values())
    results["speedup_cpu_vs_reference"] = best / ref
    print(f"reference mode: {ref:.1f} steps/s; batched CPU best {best:.0f} -> {best / ref:.0f}x")
    results["backends"] = backends()
    print("local-GP backends on the same samples:", results["backends"])
    results["accuracy"] = accuracy()
    print("accuracy (final nSoR on the same samples):", json.dumps(results["accuracy"], indent=1))
    results["local_vs_global_gp"] = gp_scaling(a.gp_missions, a.gp_steps)
    print("local vs global GP:", results["local_vs_global_gp"])
    if not a.skip_training:
        for dev in devices:
            if dev.type == "cpu" and a.baseline:
                results["training_cpu"], baseline_training = paired_training_fps(a.baseline)
            else:
                results[f"training_{dev.type}"] = training_fps(dev.type)
            print(f"training {dev.type}:", results[f"training_{dev.type}"])
    results["learner"] = paired_learner_ms(a.baseline) | learner_meta(a.baseline)
    results["replay"] = replay_memory()
    print("replay:", results["replay"])
    results["collected_bytes_per_mission_step"] = collected_bytes_per_mission_step()
    print("collected bytes per mission-step:", results["collected_bytes_per_mission_step"])
    if not a.skip_training:
        results["memory"] = memory()
        print("memory:", results["memory"])
        if a.baseline:
            results["baseline"] = {"root": str(a.baseline), "training_cpu": baseline_training,
                                   "memory": memory(a.baseline)}
            results["training_speedup_vs_baseline"] = (results["training_cpu"]["frames_per_s"]
                                                       / baseline_training["frames_per_s"])
            print("baseline:", results["baseline"])
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(results, indent=2, default=str))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
