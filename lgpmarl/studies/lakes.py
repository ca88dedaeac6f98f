"""Large lakes: cost and memory against the water cells, and training speed, in one run.

``make bench-lakes`` (``python -m lgpmarl.studies.lakes``) -> ``bench/lakes/results.json`` and
``bench/lakes/table.md``. The same lake (Ypacarai) at three resolutions: the paper's 58x38 grid
(827 water cells), the 150x121 map resampled to 200 m cells (~1 700) and the 150x121 map itself
(6 636). For each:

1. env steps per second (one step of one mission; B = 16 missions of 3 vehicles, random safe moves,
   the local GPs' update included) and microseconds per step per 1 000 water cells;
2. the bytes the env holds per mission (every tensor of the env and its model), the bytes one
   collected mission-step carries, and the replay's bytes per per-agent transition for the
   ``centred`` and ``window`` views (the window stores its maps pooled on 290 m pixels);
3. training frames per second of ``train.py`` (``experiment=quick`` settings, 48 missions, the two
   alternated ``--repeats`` times): 58x38 with the default ``centred`` view against 150x121 with
   ``observation=window model=window``, and 150x121 with ``centred`` once, with each run's peak
   resident memory;
4. the peak resident memory of a four-planner evaluation on 150x121 (``--eval-missions``; D-DQL: the
   short 150x121 window run of 3., or ``--checkpoint``): missions run in batches of 16 and only
   their metrics are kept, so the peak does not grow with the missions.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from lgpmarl import build
from lgpmarl.config import AlgoConfig, BenchmarkConfig, ObservationConfig, TrainConfig
from lgpmarl.consensus import random_fleet_policy
from lgpmarl.dqn import make_replay
from lgpmarl.studies.bench import peak_resident_gb

ROOT = Path(__file__).resolve().parents[2]
LAKES = {  # name -> benchmark keys
    "58x38": {"map": "58x38"},
    "150x121 at 200 m": {"map": "150x121", "cell_m": 200.0, "map_cell_m": 102.4},
    "150x121": {"map": "150x121"},
}
WINDOW = ["observation=window", "model=window"]


def lake_env(keys: dict, batch: int):
    bench = BenchmarkConfig(**keys)
    cfg = TrainConfig(agents=3, benchmark=bench)
    lake = build.mission_grid(bench)
    return build.config_env(cfg, lake, num_envs=batch, seed=0, trail=cfg.observation.trail)


def held_bytes(env) -> int:
    """Bytes of every tensor the env, its model and the model's hyper-parameters hold."""
    objects = (env, env.model, env.model.hypers)
    return sum(t.numel() * t.element_size() for o in objects for t in vars(o).values() if torch.is_tensor(t))


def env_row(keys: dict, batch: int = 16, steps: int | None = None) -> dict:
    env = lake_env(keys, batch)
    steps = steps or env.max_steps
    policy = random_fleet_policy(moves=env.lake.moves)
    data = env.rollout(env.max_steps, policy, break_when_any_done=False)  # a whole mission, as collected
    collected = sum(v.element_size() * v[0, 0].numel() for v in data.values(True, True))
    replay = {}
    for view in ("centred", "window"):
        r = make_replay(env, AlgoConfig(buffer_size=1000), ObservationConfig(view=view))
        r.extend(data)
        replay[view] = r.bytes_per_transition()
    td = env.reset()
    t0 = time.perf_counter()
    with torch.no_grad():
        for _ in range(steps):
            td = step_mdp(env.step(policy(td)))
    rate = batch * steps / (time.perf_counter() - t0)
    n = env.lake.n_water
    return {"water_cells": n, "cell_m": env.lake.cell_m, "steps": steps, "env_steps_per_s": rate,
            "us_per_step_per_1000_cells": 1e6 / rate / (n / 1000), "held_bytes_per_mission": held_bytes(env) / batch,
            "collected_bytes_per_mission_step": collected, "replay_bytes_per_transition": replay}


def train_run(args: list[str], name: str, root: Path = ROOT, episodes: int = 48) -> dict:
    """Frames/s (learning on) and peak resident memory of one short ``train.py`` run (in ``bench/lakes/<name>``)."""
    out = ROOT / "bench" / "lakes" / name
    subprocess.run(["rm", "-rf", str(out)], check=True)
    cmd = [sys.executable, str(root / "train.py"), "experiment=quick", f"experiment.episodes={episodes}",
           f"experiment.eval_every={episodes}", "experiment.eval_episodes=4", "algo.learning_starts=16",
           "logger=csv", "logger.progress=false", *args, f"hydra.run.dir={out}"]
    peak = peak_resident_gb(cmd, root)
    rows = [line.split(",") for line in (out / "csv" / "scalars.csv").read_text().splitlines()[1:]]
    fps = [float(v) for _, k, v in rows if k == "time/frames_per_s"][1:]  # the first batch does not learn
    return {"args": args, "frames_per_s": sum(fps) / len(fps), "peak_gb": peak}


def training(repeats: int) -> dict:
    pairs = {"58x38 centred": [], "150x121 window": []}
    for _ in range(repeats):
        pairs["58x38 centred"].append(train_run([], "train_58x38_centred"))
        pairs["150x121 window"].append(train_run(["benchmark.map=150x121", *WINDOW], "train_150x121_window"))
    rows = {name: {"frames_per_s": sum(r["frames_per_s"] for r in runs) / len(runs),
                   "runs_frames_per_s": [r["frames_per_s"] for r in runs],
                   "peak_gb": max(r["peak_gb"] for r in runs)} for name, runs in pairs.items()}
    rows["150x121 centred"] = train_run(["benchmark.map=150x121"], "train_150x121_centred")
    rows["ratio_150x121_window_over_58x38"] = rows["150x121 window"]["frames_per_s"] / rows["58x38 centred"]["frames_per_s"]
    return rows


def evaluation_peak(missions: int, checkpoint: Path) -> dict:
    out = ROOT / "bench" / "lakes" / "eval_run"
    cmd = [sys.executable, str(ROOT / "evaluate.py"), "agents=3", "benchmark.map=150x121", f"episodes={missions}",
           "planners=[dqn,lmpp,rwpp,pso]", f"checkpoint={checkpoint}", f"out={out}"]
    t0 = time.perf_counter()
    return {"missions": missions, "peak_gb": peak_resident_gb(cmd, ROOT), "seconds": time.perf_counter() - t0}


def table(results: dict) -> str:
    lines = ["| lake | water cells | env steps/s | us / step / 1 000 cells | env bytes / mission | "
             "collected bytes / mission-step | replay bytes / transition (centred, window) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, r in results["env"].items():
        rb = r["replay_bytes_per_transition"]
        lines.append(f"| {name} | {r['water_cells']} | {r['env_steps_per_s']:.0f} | {r['us_per_step_per_1000_cells']:.0f} | "
                     f"{r['held_bytes_per_mission'] / 1e6:.2f} MB | {r['collected_bytes_per_mission_step'] / 1e3:.1f} kB | "
                     f"{rb['centred']:.0f}, {rb['window']:.0f} |")
    if "training" in results:
        t = results["training"]
        lines += ["", "| training run (48 missions, experiment=quick) | frames/s | peak resident |", "|---|---:|---:|"]
        for name in ("58x38 centred", "150x121 window", "150x121 centred"):
            lines.append(f"| {name} | {t[name]['frames_per_s']:.1f} | {t[name]['peak_gb']:.2f} GB |")
        lines.append(f"\n150x121 window / 58x38 centred: {t['ratio_150x121_window_over_58x38']:.2f}x the frames/s.")
    if "evaluation" in results:
        e = results["evaluation"]
        lines.append(f"\nFour-planner evaluation on 150x121, {e['missions']} missions: peak {e['peak_gb']:.2f} GB "
                     f"({e['seconds'] / 60:.0f} min).")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=2, help="alternated training runs of each lake")
    p.add_argument("--skip-training", action="store_true")
    p.add_argument("--eval-missions", type=int, default=0, help="missions of the 150x121 evaluation (0: skip)")
    p.add_argument("--checkpoint", type=Path, default=ROOT / "bench" / "lakes" / "train_150x121_window",
                   help="the D-DQL policy of the 150x121 evaluation (default: the short training run's)")
    p.add_argument("--threads", type=int, default=2, help="torch threads of the env rows (run on a quiet machine)")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "lakes")
    a = p.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(a.threads)
    results: dict = {"env": {}}
    for name, keys in LAKES.items():
        results["env"][name] = row = env_row(keys)
        print(f"{name}: {json.dumps(row)}", flush=True)
    if not a.skip_training:
        results["training"] = training(a.repeats)
        print("training:", json.dumps(results["training"]), flush=True)
    if a.eval_missions:
        results["evaluation"] = evaluation_peak(a.eval_missions, a.checkpoint)
        print("evaluation:", results["evaluation"], flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(results, indent=2))
    (a.out / "table.md").write_text(table(results))
    print(table(results))


if __name__ == "__main__":
    main()
