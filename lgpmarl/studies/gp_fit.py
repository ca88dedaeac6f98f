"""The local GPs' fit against the authors': final nSoR on identical samples, and what each fit costs.

    python -m lgpmarl.studies.gp_fit [--missions 32] [--steps 50] [--tune-seed 0] [--test-seeds 1] \
        [--fits default authors ...] [--sklearn-missions 4] [--out bench/gp_fit]

Every fit of ``--fits`` (``FITS``) models the same samples: 3 vehicles on non-reactive paths of two
kinds (bouncing: straight lines, a new random heading when blocked; random: a uniformly drawn safe
move every step), on the paper's map and fields, ``--missions`` missions per benchmark, path kind
and seed. ``authors`` is the public implementation's fit in this code (every touched GP refitted
alone from lengthscale 5 with SciPy's L-BFGS-B, output scale in [1e-5, 1e5], noise 2e-5: the
optimiser and parametrisation of scikit-learn); ``--sklearn-missions`` checks it against
scikit-learn's GaussianProcessRegressor with the authors' exact kernel on the first missions of
the tuning seed (mean |mu difference| over the water at every step).

Per cell: each fit's mean final nSoR, its paired Wilcoxon test against ``authors`` (by mission),
and the verdict "not worse" (mean lower, or p >= 0.05). The tuning seed is the one candidates were
chosen on; the test seeds are not. The cost is env steps per second at B = 16 missions (local-GP
update included), each fit beside the default in the same run (``cost``). Writes ``results.json``
and ``table.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from scipy.stats import wilcoxon

from lgpmarl.defaults import BENCHMARKS
from lgpmarl.fields import make_fields
from lgpmarl.gp import LocalGPs
from lgpmarl.gp.core import DEFAULT_KERNEL, KernelConfig
from lgpmarl.lake import make_lake
from lgpmarl.studies.bench import env_steps_per_second as env_rate
from lgpmarl.studies.gp_compare import AUTHORS_KERNEL, PATHS, fed, final_nsor

FITS: dict[str, KernelConfig] = {
    "default": DEFAULT_KERNEL,
    "authors": AUTHORS_KERNEL,
    # The fit the shipped policies were trained with: the grid start by profile likelihood, one Adam step.
    "adam (shipped policies)": dataclasses.replace(DEFAULT_KERNEL, optimizer="adam"),
    # Candidates: more scoring steps; the output scale bounded above like the authors' (the fields lie in [0, 1]).
    "scoring, 3 steps": dataclasses.replace(DEFAULT_KERNEL, steps=3),
    "output scale <= 1e5": dataclasses.replace(DEFAULT_KERNEL, outputscale_max=1e5),
}


class SklearnLocalGPs(LocalGPs):
    """The local GPs with each GP fitted and predicted by scikit-learn, one at a time (the authors' way)."""

    def update(self, gps: torch.Tensor) -> None:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

        k = self.kernel
        water = self.lake.water.double().numpy()
        for g in gps.tolist():
            mission, gp = divmod(g, self.n_gps)
            cells = self.train_cells[gp][self.train_valid[gp]]
            cells = cells[self.sampled[mission, cells]]
            if cells.numel() == 0:
                continue
            kernel = ConstantKernel(k.outputscale, (k.outputscale_min, k.outputscale_max)) * RBF(
                k.lengthscale, k.lengthscale_bounds) + WhiteKernel(k.noise / 2, "fixed")
            model = GaussianProcessRegressor(kernel, alpha=k.noise / 2, normalize_y=False)
            with warnings.catch_warnings():  # a hyper-parameter at its bound is the authors' fit too
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(water[cells.numpy()], self.values[mission, cells].numpy())
            mean, std = model.predict(water[self.test_cells[gp].numpy()], return_std=True)
            # scikit-learn's std includes the WhiteKernel's noise: the local GPs' is of the field.
            var = np.maximum(std ** 2 - k.noise / 2, 1e-12)
            self.gp_mean[g] = torch.from_numpy(mean)
            self.gp_std[g] = torch.from_numpy(np.sqrt(var))


def env_steps_per_second(kernel: KernelConfig, batch: int = 16, steps: int = 50) -> float:
    return env_rate(batch, torch.device("cpu"), steps, kernel)


def cost(fits: dict[str, KernelConfig], rounds: int) -> dict[str, float]:
    """Median env steps/s of each fit over ``rounds`` rounds, the fits alternated within each round
    (so a slow spell of a shared machine falls on all of them alike)."""
    rates: dict[str, list[float]] = {name: [] for name in fits}
    for _ in range(rounds):
        for name, kernel in fits.items():
            rates[name].append(env_steps_per_second(kernel))
    return {name: float(np.median(r)) for name, r in rates.items()}


def compare(missions: int, steps: int, seeds: list[int], fits: dict[str, KernelConfig]) -> dict:
    """Every fit on the same samples per benchmark, path kind and seed: nSoR and the tests against ``authors``."""
    lake = make_lake()
    out: dict = {}
    for bench in BENCHMARKS:
        for kind, make_paths in PATHS.items():
            for seed in seeds:
                fields = make_fields(bench, lake, missions, seed, "paper")
                paths = make_paths(lake, missions, 3, steps, seed + 1)
                finals = {}
                for name, kernel in fits.items():
                    t0 = time.perf_counter()
                    finals[name] = final_nsor(lake, fields, paths, kernel)
                    print(f"{bench} {kind} seed {seed}: {name:32s} {finals[name].mean():.4f} "
                          f"({time.perf_counter() - t0:.0f} s)", flush=True)
                cell = {}
                for name, values in finals.items():
                    diff = values - finals["authors"]
                    p = None if np.allclose(diff, 0) else float(wilcoxon(diff).pvalue)  # None: the same maps
                    cell[name] = {"nsor": float(values.mean()), "vs_authors": float(diff.mean()), "p_value": p,
                                  "not_worse": bool(diff.mean() <= 0 or p is None or p >= 0.05)}
                out[f"{bench}/{kind}/{seed}"] = cell
    return out


def sklearn_check(missions: int, steps: int, seed: int) -> dict:
    """``authors`` against scikit-learn on the same samples: mean |dmu| over every step and the water."""
    lake = make_lake()
    out = {}
    for bench in BENCHMARKS:
        fields = make_fields(bench, lake, missions, seed, "paper")
        paths = PATHS["random"](lake, missions, 3, steps, seed + 1)
        ours = fed(lake, fields, paths, AUTHORS_KERNEL)
        theirs = fed(lake, fields, paths, AUTHORS_KERNEL, SklearnLocalGPs)
        gaps = torch.stack([(a.mu - b.mu).abs().mean() for a, b in zip(ours, theirs, strict=True)])
        out[bench] = {"missions": missions, "mean_abs_dmu": float(gaps.mean()), "max_step_mean_abs_dmu": float(gaps.max())}
        print(f"authors' fit vs scikit-learn, {bench}: {out[bench]}", flush=True)
    return out


def table(results: dict, tune: int) -> str:
    fits = list(next(iter(results["cells"].values())))
    lines = ["| benchmark / paths / seed | " + " | ".join(fits) + " |", "|---|" + "---|" * len(fits)]
    for key, cell in results["cells"].items():
        seed = int(key.rsplit("/", 1)[1])
        label = key.replace("/", " / ") + (" (tuned on)" if seed == tune else "")
        row = []
        for name in fits:
            c = cell[name]
            p = "-" if c["p_value"] is None else f"{c['p_value']:.2g}"
            mark = "" if name == "authors" else (f" ({c['vs_authors']:+.4f}, p {p})"
                                                 + ("" if c["not_worse"] else " **worse**"))
            row.append(f"{c['nsor']:.4f}{mark}")
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    cost = results["env_steps_per_s"]
    lines += ["", "| fit | env steps/s (B = 16, median) | cost vs default |", "|---|---:|---:|"]
    for name, rate in cost.items():
        lines.append(f"| {name} | {rate:.0f} | {cost['default'] / rate:.2f}x |")
    if results.get("sklearn"):
        lines += ["", "| authors' fit vs scikit-learn | missions | mean abs dmu | worst step |", "|---|---:|---:|---:|"]
        for bench, s in results["sklearn"].items():
            lines.append(f"| {bench} | {s['missions']} | {s['mean_abs_dmu']:.1e} | {s['max_step_mean_abs_dmu']:.1e} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--missions", type=int, default=32)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--tune-seed", type=int, default=0, help="the missions candidates were chosen on")
    p.add_argument("--test-seeds", type=int, nargs="*", default=[1], help="missions no candidate was chosen on")
    p.add_argument("--fits", nargs="+", default=list(FITS), choices=list(FITS))
    p.add_argument("--sklearn-missions", type=int, default=0, help="check 'authors' against scikit-learn (0: skip)")
    p.add_argument("--cost-rounds", type=int, default=3, help="rounds of the cost rows (their median)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("bench/gp_fit"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    fits = {name: FITS[name] for name in dict.fromkeys(["default", "authors", *a.fits])}
    results: dict = {"missions": a.missions, "steps": a.steps, "tune_seed": a.tune_seed, "test_seeds": a.test_seeds,
                     "fits": {name: dataclasses.asdict(k) for name, k in fits.items()}}
    results["cells"] = compare(a.missions, a.steps, [a.tune_seed, *a.test_seeds], fits)
    results["env_steps_per_s"] = cost({name: k for name, k in fits.items() if name != "authors"}, a.cost_rounds)
    if a.sklearn_missions:
        results["sklearn"] = sklearn_check(a.sklearn_missions, a.steps, a.tune_seed)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(results, indent=2))
    (a.out / "table.md").write_text(table(results, a.tune_seed))
    print(table(results, a.tune_seed))
    return results


if __name__ == "__main__":
    main()
