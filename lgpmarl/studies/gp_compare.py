"""The paper's model comparison: local GPs vs a global GP, kNN and a decision tree on the same samples.

    python -m lgpmarl.studies.gp_compare --missions 50 --benchmark algae --agents 3 --steps 100 [--paper-fits]

Fleets follow non-reactive bouncing paths (straight lines, a random new heading when blocked);
every model is refitted on all samples so far after every step. Writes ``compare.csv``,
``summary.json`` and three figures to ``--out``.

The other GP studies (``gp_fit``, ``gp_variants``, ``bench``'s accuracy rows) draw their samples here
too: ``PATHS``, the authors' fit ``AUTHORS_KERNEL`` and ``final_nsor`` of local GPs fed along paths.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from sklearn.neighbors import KNeighborsRegressor  # noqa: E402
from sklearn.tree import DecisionTreeRegressor  # noqa: E402

from lgpmarl.defaults import OPTIMIZERS  # noqa: E402
from lgpmarl.fields import make_fields  # noqa: E402
from lgpmarl.gp import GLOBAL_KERNEL, GlobalGP, LocalGPs, global_kernel  # noqa: E402
from lgpmarl.gp.core import DEFAULT_KERNEL, REFERENCE_KERNEL, KernelConfig  # noqa: E402
from lgpmarl.lake import Lake, make_lake  # noqa: E402
from lgpmarl.metrics import nsor  # noqa: E402
from lgpmarl.navigation import on_water, zone_cells  # noqa: E402


def _starts(lake: Lake, missions: int, agents: int, g: torch.Generator) -> torch.Tensor:
    """(M, N, 2) distinct start cells in the deployment zones, the fleet spread over them."""
    zones = lake.zones
    zone = torch.arange(agents) % zones.shape[0]
    slot = torch.argsort(torch.rand(missions, zones.shape[0], zone_cells(lake), generator=g), -1)[:, zone, torch.arange(agents) // zones.shape[0]]
    return zones[zone[None].expand(missions, -1), slot]


def bounce_paths(lake: Lake, missions: int, agents: int, steps: int, seed: int) -> torch.Tensor:
    """(steps+1, M, N, 2) non-reactive paths: keep heading, pick a random one when blocked."""
    g = torch.Generator().manual_seed(seed)
    pos = _starts(lake, missions, agents, g)
    heading = torch.randint(0, 8, (missions, agents), generator=g)
    moves = lake.moves.cpu()
    out = [pos]
    for _ in range(steps):
        for _attempt in range(32):
            ok = on_water(lake, pos + moves[heading])
            if ok.all():
                break
            heading = torch.where(ok, heading, torch.randint(0, 8, heading.shape, generator=g))
        pos = torch.where(ok[..., None], pos + moves[heading], pos)
        out.append(pos)
    return torch.stack(out)


def random_paths(lake: Lake, missions: int, agents: int, steps: int, seed: int) -> torch.Tensor:
    """(steps+1, M, N, 2) random safe paths: every step a move drawn uniformly among those onto water."""
    g = torch.Generator().manual_seed(seed)
    pos = _starts(lake, missions, agents, g)
    moves = lake.moves.cpu()
    out = [pos]
    for _ in range(steps):
        ok = on_water(lake, pos[..., None, :] + moves)  # (M, N, 8)
        pick = torch.multinomial(ok.reshape(-1, moves.shape[0]).float(), 1, generator=g)  # every water cell has one
        pos = pos + moves[pick.reshape(missions, agents)]
        out.append(pos)
    return torch.stack(out)


#: The two kinds of non-reactive paths the fits are compared on.
PATHS = {"bouncing": bounce_paths, "random": random_paths}

#: The public implementation's fit: scikit-learn's ConstantKernel(1.0, (1e-5, 1e5)) * RBF(5, (0.5, 10))
#: + WhiteKernel(1e-5, fixed) with alpha 1e-5, L-BFGS from those values at every update.
AUTHORS_KERNEL = dataclasses.replace(REFERENCE_KERNEL, lengthscale=5.0, outputscale_max=1e5, noise=2e-5)


def fed(lake: Lake, fields: torch.Tensor, paths: torch.Tensor, kernel: KernelConfig, model_cls=LocalGPs):
    """Local GPs fed the samples along ``paths`` (T+1, M, N, 2) of ``fields``: yields the model after each step."""
    rows = torch.arange(fields.shape[0])[:, None]
    gp = model_cls(lake, fields.shape[0], kernel)
    for cells in paths:
        gp.observe(cells, fields[rows, cells[..., 0], cells[..., 1]])
        yield gp


def final_nsor(lake: Lake, fields: torch.Tensor, paths: torch.Tensor, kernel: KernelConfig,
               model_cls=LocalGPs) -> np.ndarray:
    """Per-mission final nSoR of local GPs fed the samples along ``paths`` (T+1, M, N, 2)."""
    *_, gp = fed(lake, fields, paths, kernel, model_cls)  # the same model, after the last step
    return nsor(fields[:, lake.water[:, 0], lake.water[:, 1]], gp.mu).double().numpy()


class SklearnModel:
    """kNN or decision tree refitted per mission on the distinct samples (a loop: a baseline)."""

    def __init__(self, lake: Lake, missions: int, make):
        self.lake, self.make = lake, make
        self.sampled = torch.zeros(missions, lake.n_water, dtype=torch.bool)
        self.values = torch.zeros(missions, lake.n_water)
        self.mu = torch.zeros(missions, lake.n_water)

    def observe(self, cells: torch.Tensor, values: torch.Tensor) -> None:
        idx = self.lake.cell_index[cells[..., 0], cells[..., 1]]
        self.sampled.scatter_(1, idx, True)
        self.values.scatter_(1, idx, values.float())
        x_all = self.lake.water.numpy()
        for m in range(self.sampled.shape[0]):
            keep = self.sampled[m].numpy()
            model = self.make(int(keep.sum()))
            model.fit(x_all[keep], self.values[m].numpy()[keep])
            self.mu[m] = torch.from_numpy(model.predict(x_all)).float()


ALL_MODELS = ("local GP", "global GP", "kNN (k=5)", "tree (depth 10)")
PAPER_FITS = ("local GP (paper fit)", "global GP (paper fit)")
#: The paper's fit: every GP re-optimised from its initial hyper-parameters with L-BFGS at each step.
PAPER_GLOBAL = dataclasses.replace(GLOBAL_KERNEL, optimizer="lbfgs", steps=100, grid=0, warm_start=False)


def run(missions: int, benchmark: str, agents: int, steps: int, seed: int, out: Path,
        models: tuple[str, ...] = ALL_MODELS, scenario: str = "paper", lengthscale_max: float | None = None,
        fields: torch.Tensor | None = None, paths: torch.Tensor | None = None, lake: Lake | None = None,
        fit: str = DEFAULT_KERNEL.optimizer) -> dict:
    """Every model of ``models`` on the same fields and paths; ``lengthscale_max`` replaces the
    local GPs' upper lengthscale bound (10; the paper's histogram used 100).

    ``fields`` (M, H, W) and ``paths`` (T+1, M, N, 2) replace the drawn fields and the bouncing
    paths (e.g. a trained policy's missions); ``missions``, ``agents`` and ``steps`` then follow them.
    ``fit`` is the local GPs' ``gp.optimizer``.
    """
    lake = lake or make_lake()
    if (fields is None) != (paths is None):
        raise ValueError("give both fields and paths, or neither")
    if fields is None:
        fields = make_fields(benchmark, lake, missions, seed, scenario)
        paths = bounce_paths(lake, missions, agents, steps, seed + 1)
    steps, missions, agents = paths.shape[0] - 1, paths.shape[1], paths.shape[2]
    local = dataclasses.replace(DEFAULT_KERNEL, optimizer=fit)
    if lengthscale_max is not None:
        local = dataclasses.replace(local, lengthscale_bounds=(local.lengthscale_bounds[0], lengthscale_max))
    truth = fields[:, lake.water[:, 0], lake.water[:, 1]]
    rows = torch.arange(missions)[:, None]
    makers = {
        "local GP": lambda: LocalGPs(lake, missions, local),
        "global GP": lambda: GlobalGP(lake, missions),
        "local GP (paper fit)": lambda: LocalGPs(lake, missions, REFERENCE_KERNEL),
        "global GP (paper fit)": lambda: GlobalGP(lake, missions, global_kernel(lake, PAPER_GLOBAL)),
        "kNN (k=5)": lambda: SklearnModel(lake, missions, lambda n: KNeighborsRegressor(n_neighbors=min(5, n))),
        "tree (depth 10)": lambda: SklearnModel(
            lake, missions, lambda n: DecisionTreeRegressor(max_depth=10, random_state=0)),
    }
    models = {name: makers[name]() for name in models}
    records = []
    for name, model in models.items():
        elapsed = 0.0
        for t, cells in enumerate(paths):
            values = fields[rows, cells[..., 0], cells[..., 1]]
            t0 = time.perf_counter()
            model.observe(cells, values)
            elapsed += time.perf_counter() - t0
            sor = (model.mu - truth).abs().sum(1)
            nsor = sor / truth.sum(1)
            records.append({
                "model": name, "step": t, "samples": (t + 1) * agents,
                "distinct": float(model.sampled.sum(1).float().mean()),
                "sor_mean": float(sor.mean()), "sor_std": float(sor.std()),
                "nsor_mean": float(nsor.mean()), "nsor_std": float(nsor.std()),
                "time_per_mission_s": elapsed / missions,
            })
        print(f"{name:16s} final nSoR {records[-1]['nsor_mean']:.3f}  accumulated {elapsed:.1f} s")

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(records[0]))
        writer.writeheader()
        writer.writerows(records)
    summary = summarise(records, models, agents)
    summary.update(missions=missions, benchmark=benchmark, scenario=scenario, agents=agents, steps=steps, seed=seed,
                   local_lengthscale_max=local.lengthscale_bounds[1])
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot(records, models, out)
    return summary


def _series(records, name, key):
    r = [x for x in records if x["model"] == name]
    return np.array([x["samples"] for x in r]), np.array([x[key] for x in r])


def summarise(records: list[dict], models: dict, agents: int) -> dict:
    s, local = _series(records, "local GP", "sor_mean")
    _, glob = _series(records, "global GP", "sor_mean")
    _, t_local = _series(records, "local GP", "time_per_mission_s")
    _, t_glob = _series(records, "global GP", "time_per_mission_s")
    from40 = s >= 40
    at150 = int(np.argmin(np.abs(s - 150)))

    def slope(t):  # log-log growth exponent of the accumulated time over the second half
        half = len(s) // 2
        return float(np.polyfit(np.log(s[half:]), np.log(t[half:]), 1)[0])

    paper = {}
    if "local GP (paper fit)" in models and "global GP (paper fit)" in models:
        _, pl = _series(records, "local GP (paper fit)", "sor_mean")
        _, pg = _series(records, "global GP (paper fit)", "sor_mean")
        paper = {"paper_fit_sor_ratio_local_over_global_from_40": float(np.mean(pl[from40] / pg[from40])),
                 "paper_fit_local_at_or_below_global_from_40_fraction": float(np.mean(pl[from40] <= pg[from40]))}
    return {
        "sor_ratio_local_over_global_from_40": float(np.mean(local[from40] / glob[from40])),
        "local_at_or_below_global_from_40_fraction": float(np.mean(local[from40] <= glob[from40])),
        **paper,
        "final_nsor": {n: _series(records, n, "nsor_mean")[1][-1] for n in models},
        "time_ratio_global_over_local_at_150": float(t_glob[at150] / t_local[at150]),
        "time_growth_exponent": {"local GP": slope(t_local), "global GP": slope(t_glob)},
        "final_lengthscales": {
            "local GP": models["local GP"].lengthscales[models["local GP"].member_counts() > 0].tolist(),
            "global GP": models["global GP"].lengthscales.reshape(-1).tolist(),
        },
    }


def plot(records: list[dict], models: dict, out: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, name in enumerate(models):
        s, m = _series(records, name, "sor_mean")
        _, sd = _series(records, name, "sor_std")
        ax.plot(s, m, label=name, color=f"C{i}", ls="--" if "paper" in name else "-")
        ax.fill_between(s, m - sd, m + sd, color=f"C{i}", alpha=0.15)
    ax.set_xlabel("samples taken")
    ax.set_ylabel("SoR = sum |mu - f|")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(out / "sor_vs_samples.png", dpi=100, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, name in enumerate(models):
        if "GP" not in name:
            continue
        s, t = _series(records, name, "time_per_mission_s")
        ax.plot(s, t, label=name, color=f"C{i}", ls="--" if "paper" in name else "-")
    ax.set_xlabel("samples taken")
    ax.set_ylabel("accumulated fit + predict time per mission (s)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(out / "time_vs_samples.png", dpi=100, bbox_inches="tight")
    plt.close(fig)

    local = models["local GP"]
    ls_local = local.lengthscales[local.member_counts() > 0].numpy()
    ls_global = models["global GP"].lengthscales.reshape(-1).numpy()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    axes[0].hist(ls_local, bins=30, range=(0.5, 10), color="C0")
    axes[0].set_title("local GPs: fitted lengthscale (px)")
    axes[1].hist(np.log10(ls_global), bins=30, color="C1")
    axes[1].set_title("global GP: log10 fitted lengthscale")
    fig.savefig(out / "lengthscales.png", dpi=100, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--missions", type=int, default=50)
    p.add_argument("--benchmark", default="algae", choices=("algae", "wqp"))
    p.add_argument("--scenario", default="paper", choices=("paper", "open"))
    p.add_argument("--lengthscale-max", type=float, default=None, help="local GPs' upper lengthscale bound (default 10)")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--steps", type=int, default=100, help="steps per mission (3 agents x 100 = 300 samples)")
    p.add_argument("--paper-fits", action="store_true",
                   help="also run both GPs with the paper's fit (L-BFGS from the initial values at every step; slow)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fit", default=DEFAULT_KERNEL.optimizer, choices=OPTIMIZERS,
                   help="the local GPs' fit (gp.optimizer); the committed runs used adam, the fit of the shipped policies")
    p.add_argument("--out", type=Path, default=Path("bench/gp_compare"))
    a = p.parse_args()
    if a.missions < 1 or a.agents < 1 or a.steps < 1:
        p.error("--missions, --agents and --steps must be >= 1")
    models = ALL_MODELS[:2] + (PAPER_FITS if a.paper_fits else ()) + ALL_MODELS[2:]
    summary = run(a.missions, a.benchmark, a.agents, a.steps, a.seed, a.out, models, a.scenario, a.lengthscale_max,
                  fit=a.fit)
    print(json.dumps({k: v for k, v in summary.items() if k != "final_lengthscales"}, indent=2))


if __name__ == "__main__":
    main()
