"""A many-lakes run's learning curve on the lakes it trained on, against the held-out lakes it was validated on.

    python -m lgpmarl.studies.generalist_curve outputs/generalist/wqp_s1 [--every 2000] [--lakes 3]

The run must have kept its evaluated networks (``experiment.keep_evaluated=true``). Each kept network at
or past each multiple of ``--every`` missions (and the last) flies the run's own validation protocol,
its fleets, missions per lake, budgets and mission seed, twice: on the held-out validation lakes
(``lakes.validation``; these are the run's own in-training evaluations, repeated) and on its first
``--lakes`` training lakes (``generated:<lakes.first_seed>`` on). Writes ``curve.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import torch
from omegaconf import OmegaConf

from lgpmarl import checkpoint, config
from lgpmarl.evaluation import SEED_STRIDE, TRAIN_EVAL_SEED
from lgpmarl.studies.generalist import every_so_often

KEPT = re.compile(r"eval_(\d+)\.pt")


def kept_networks(run: Path, every: int) -> dict[int, Path]:
    """The run's kept networks by missions trained: the first at or past each multiple of ``every``, and the last."""
    files = {int(m.group(1)): f for f in (run / "checkpoints").glob("eval_*.pt") if (m := KEPT.fullmatch(f.name))}
    if not files:
        raise checkpoint.CheckpointError(f"{run} kept no evaluated networks: train it with experiment.keep_evaluated=true")
    return {missions: files[missions] for missions in every_so_often(sorted(files), every)}


def curve(run: Path, every: int = 2000, training_lakes: int = 3, device: str = "cpu") -> dict:
    """nSoR of each kept network (``kept_networks``) on the validation lakes and on ``training_lakes`` training lakes."""
    from lgpmarl.dqn import policy_from_state
    from lgpmarl.manylakes import summarise_lakes, validation_envs

    kept = kept_networks(run, every)
    saved = checkpoint.load(next(iter(kept.values())))["config"]
    cfg = config.validate(OmegaConf.merge(OmegaConf.structured(config.TrainConfig), saved))
    if cfg.benchmark.map != config.RANDOM_MAP:
        raise config.ConfigError(f"{run} was trained on map {cfg.benchmark.map!r}, not on many lakes (benchmark.map=random)")
    sets = {"held-out": list(cfg.lakes.validation),
            "training": [cfg.lakes.first_seed + k for k in range(min(training_lakes, cfg.lakes.count))]}
    seed = TRAIN_EVAL_SEED + SEED_STRIDE * cfg.seed
    batch = config.EvalConfig.num_envs  # missions stepped at once: the results do not depend on it
    envs = {name: validation_envs(cfg, batch, seed, device, seeds) for name, seeds in sets.items()}
    rows = []
    for missions, path in kept.items():
        state = checkpoint.load(path, map_location=device)
        row = {"missions": missions}
        for name, group in envs.items():
            policies = [policy_from_state(state, env, path)[0] for env in group]
            with torch.no_grad():
                row[name] = summarise_lakes(group, policies, seed, cfg.experiment.eval_episodes)[0]["nsor"]
        rows.append(row)
        print(f"{missions} missions: held-out {row['held-out']:.3f}, training {row['training']:.3f}", flush=True)
    return {"run": str(run), "lakes": sets, "fleets": cfg.lakes.validation_agents,
            "episodes": cfg.experiment.eval_episodes, "rows": rows}


def table(result: dict) -> str:
    """The curve as markdown: both sets' nSoR and their gap, by missions trained."""
    lines = ["| missions trained | training lakes | held-out lakes | held-out / training |", "|---:|---:|---:|---:|"]
    lines += [f"| {r['missions']} | {r['training']:.3f} | {r['held-out']:.3f} | {r['held-out'] / r['training']:.2f} |"
              for r in result["rows"]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a many-lakes run directory trained with experiment.keep_evaluated=true")
    p.add_argument("--every", type=int, default=2000, help="missions between the networks flown")
    p.add_argument("--lakes", type=int, default=3, help="training lakes flown (its first ones)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", type=Path, default=None, help="default: results/<the run's folder name>_curve")
    a = p.parse_args(argv)
    if a.every < 1 or a.lakes < 1:
        p.error("--every and --lakes must be >= 1")
    try:
        result = curve(a.run, a.every, a.lakes, a.device)
    except (checkpoint.CheckpointError, config.ConfigError) as err:
        p.error(str(err))
    out = a.out or Path("results") / f"{a.run.parent.name}_{a.run.name}_curve"
    out.mkdir(parents=True, exist_ok=True)
    (out / "curve.json").write_text(json.dumps(result, indent=2))
    print(table(result) + f"wrote {out / 'curve.json'}")
    return result


if __name__ == "__main__":
    main()
