"""Local-GP variants against the global GP on the same samples (the evidence of issue 2's note).

    python -m lgpmarl.studies.gp_variants --missions 8

Fleets of 3 follow the comparison's non-reactive bouncing paths on algae fields for 100 steps;
every model sees the same samples. Prints, per variant, the final nSoR and the mean over steps
with >= 40 samples of SoR(variant) / SoR(global GP) (below 1: the local GP is better).
"""

from __future__ import annotations

import argparse

import torch

from lgpmarl.fields import make_fields
from lgpmarl.gp import GlobalGP, KernelConfig, LocalGPs
from lgpmarl.lake import make_lake
from lgpmarl.studies.gp_compare import bounce_paths

VARIANTS = {
    "local GP (default fit: grid 5 + 1 Adam step)": KernelConfig(),
    "no fit, lengthscale 10": KernelConfig(grid=0, steps=0),
    "no fit, lengthscale 5": KernelConfig(lengthscale=5.0, grid=0, steps=0),
    "no fit, lengthscale 3": KernelConfig(lengthscale=3.0, grid=0, steps=0),
    "lengthscale bound 20": KernelConfig(lengthscale_bounds=(0.5, 20.0)),
    "grid 8 + 3 Adam steps": KernelConfig(grid=8, steps=3),
    "warm L-BFGS to convergence": KernelConfig(grid=5, optimizer="lbfgs", steps=50),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--missions", type=int, default=8)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    lake, m = make_lake(), args.missions
    fields = make_fields("algae", lake, m, torch.Generator().manual_seed(args.seed))
    truth = fields[:, lake.water[:, 0], lake.water[:, 1]]
    paths = bounce_paths(lake, m, 3, args.steps, seed=args.seed)
    models = {name: LocalGPs(lake, m, kernel) for name, kernel in VARIANTS.items()}
    models["global GP"] = GlobalGP(lake, m)
    sor = {name: [] for name in models}
    for pos in paths:
        values = fields[torch.arange(m)[:, None], pos[..., 0], pos[..., 1]]
        for name, model in models.items():
            model.observe(pos, values)
            sor[name].append((model.mu - truth).abs().sum(1))
    enough = models["global GP"].n_samples  # distinct samples after the last step
    first = next(t for t in range(len(paths)) if 3 * (t + 1) >= 40)  # >= 40 samples from here on
    ref = torch.stack(sor["global GP"])
    print(f"{m} algae missions, 3 agents, {args.steps} steps ({enough.float().mean():.0f} distinct samples)")
    for name, values in sor.items():
        s = torch.stack(values)
        ratio = (s[first:] / ref[first:]).mean().item()
        print(f"{name:48s} final nSoR {(s[-1] / truth.sum(1)).mean():.3f}   SoR / global GP from 40 samples {ratio:.3f}")


if __name__ == "__main__":
    main()
