"""The paper's figures that need trained policies, from the shipped ones (`make figures`):

    python -m lgpmarl.studies.figures [--grid results/grid] [--out results/figures] [--missions 30] [--seed 0]
                                      [--reward-seeds 0 1] [--sigma-policies DIR] [--reward-only]

- ``uncertainty.md``: the final mean sigma of every planner in every cell of the grid (read from
  ``results/grid/summary.json``, written by ``make reproduce``).
- ``local_vs_global/<policy>/``: the online local GPs against a global GP fitted on the same
  D-DQL samples, on held-out missions flown by each shipped 3-vehicle ``mu`` policy: the global
  GP once warm-started step after step (EG-PSO's model) and once refitted offline from its
  initial hyper-parameters with L-BFGS at every step (the paper's fit).
- ``reward/<benchmark>_<scenario>_n<N>/``: the ``mu`` and ``sigma`` policies of a cell on the same
  held-out missions (nSoR against the budget), for every cell that has both, on evaluation seed 0;
  ``reward_s<K>/`` the same on seed K (``--reward-seeds``, default 0 and 1). ``reward.md`` puts
  every such cell in one table per seed beside the paper's final mean sigma, then states each cell's
  verdict (mu against sigma of the same training seed, paired Wilcoxon at 100 %) on every seed, a
  verdict of its own only where all seeds give it, beside the paper's.
  ``--sigma-policies`` takes the sigma policies from another folder (a retrained set, shipped there with
  ``lgpmarl.studies.policies ship <run> --folder DIR``, against the shipped mu policies).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from lgpmarl.build import saved_env
from lgpmarl.config import BenchmarkConfig, EvalConfig
from lgpmarl.evaluation import (
    SEED_STRIDE,
    TEST_SEED,
    evaluate,
    paired_test,
    run_missions,
    with_start,
)
from lgpmarl.metrics import CHECKPOINTS
from lgpmarl.studies import policies
from lgpmarl.studies.reproduce import cell_benchmark

#: Planners in table order.
PLANNERS = ("D-DQL", "EG-PSO", "LMPP", "RWPP")

#: The paper's final mean sigma of its D-DQL policies (its table of final uncertainty), by (benchmark, reward, N).
PAPER_FINAL_SIGMA = {
    ("algae", "mu", 1): 0.419, ("algae", "mu", 2): 0.265, ("algae", "mu", 3): 0.235,
    ("algae", "sigma", 1): 0.338, ("algae", "sigma", 2): 0.147, ("algae", "sigma", 3): 0.104,
    ("wqp", "mu", 1): 0.252, ("wqp", "mu", 2): 0.152, ("wqp", "mu", 3): 0.024,
    ("wqp", "sigma", 1): 0.259, ("wqp", "sigma", 2): 0.185, ("wqp", "sigma", 3): 0.050,
}


#: The paper's verdict on the rewards at 100 % of the budget (its reward comparison), by (benchmark, N):
#: (the reward that ends significantly lower, Wilcoxon p < 0.05, or None for no significant difference; its words).
_SAME = (None, "no significant difference")
_ALGAE = ("mu", "mu ~50 % lower (p < 0.05)")
PAPER_REWARD = {("wqp", 1): ("mu", "mu ~26 % lower (p < 0.05)"), ("wqp", 2): _SAME, ("wqp", 3): _SAME,
                ("algae", 1): _ALGAE, ("algae", 2): _ALGAE, ("algae", 3): _ALGAE}


def uncertainty_table(grid_summary: dict) -> str:
    """Markdown: the final mean sigma (mean over missions) per cell and planner, lowest in bold."""
    rows = ["| cell | " + " | ".join(PLANNERS) + " |", "|---|" + "---|" * len(PLANNERS)]
    for cell, entry in grid_summary.items():
        planners = entry["planners"]
        values = {}
        for name in PLANNERS:
            labels = [lab for lab in planners if lab == name or lab.startswith(name + " (")]
            if labels:
                values[name] = [planners[lab]["100%"]["sigma_mean"]["mean"] for lab in labels]
        low = min(v for vs in values.values() for v in vs)
        cells = []
        for name in PLANNERS:
            vs = values.get(name)
            text = "-" if not vs else " / ".join(f"**{v:.3f}**" if v == low else f"{v:.3f}" for v in vs)
            cells.append(text)
        rows.append(f"| {cell} | " + " | ".join(cells) + " |")
    return ("Final mean sigma of the model over the water (mean over the grid's held-out missions; "
            "several D-DQL values: one per training seed).\n\n" + "\n".join(rows) + "\n")


def reward_table(cells: dict[str, tuple[list[str], dict]], index: dict[str, dict], seed: int = 0) -> str:
    """Markdown: each policy of the reward comparison in one row, on evaluation stream ``seed``.

    ``cells``: cell -> (the index names of its policies, evaluate's summary of them, labelled in that order).
    """
    rows = [f"| cell | policy | reward | missions of its run | nSoR 33 / 66 / 100 %, seed {seed} | Wilcoxon p vs the "
            "cell's best (100 %) | mean sigma | paper mean sigma |", "|---|---|---|---|---|---|---|---|"]
    for cell, (names, summary) in cells.items():
        best = summary["wilcoxon"]["best"]
        against = summary["wilcoxon"]["against"]
        for name, (label, result) in zip(names, summary["planners"].items(), strict=True):
            entry = index[name]
            nsor = " / ".join(f"{result[point]['nsor']['mean']:.3f}" for point in CHECKPOINTS)
            p = "best" if label == best else f"{against[label]['p_value']:.1g}"
            paper = PAPER_FINAL_SIGMA.get((entry["benchmark"], entry["reward"], entry["agents"]))
            paper_text = f"{paper:.3f}" if paper is not None and entry["scenario"] == "paper" else "-"
            rows.append(f"| {cell} | {name} | {entry['reward']} | {entry['missions_total']} | {nsor} | {p} | "
                        f"{result['100%']['sigma_mean']['mean']:.3f} | {paper_text} |")
    return ("The mu and sigma policies of each cell on the same held-out missions (missions of its run: the "
            "training budget; the shipped weights are the run's best in-training evaluation).\n\n" + "\n".join(rows) + "\n")


def reward_pair(names: list[str], index: dict[str, dict]) -> tuple[str, str]:
    """The (mu, sigma) policies a cell's verdict compares: the sigma policy of the lowest training seed
    and the mu policy of the same seed (else the mu policy of the lowest seed)."""
    by_reward = {r: sorted((index[n]["seed"], n) for n in names if index[n]["reward"] == r) for r in ("mu", "sigma")}
    seed, sigma = by_reward["sigma"][0]
    mu = next((n for s, n in by_reward["mu"] if s == seed), by_reward["mu"][0][1])
    return mu, sigma


#: A stream's verdict by the reward that ends significantly lower (None: neither).
VERDICT = {"mu": "mu lower", "sigma": "sigma lower", None: "no significant difference"}


def stream_verdict(names: list[str], summary: dict, index: dict[str, dict], alpha: float = 0.05) -> tuple[str | None, str]:
    """(the reward that ends significantly lower on one evaluation stream, or None; the table's cell text):
    the cell's ``reward_pair`` at 100 % of the budget, paired Wilcoxon on the stream's missions."""
    mu, sigma = reward_pair(names, index)
    labels = dict(zip(names, summary["planners"], strict=True))
    finals = {n: summary["planners"][labels[n]]["100%"]["nsor"]["mean"] for n in (mu, sigma)}
    p = paired_test(summary["paired"], labels[mu], labels[sigma])["100%"]["p_value"]
    winner = None if not p < alpha else ("mu" if finals[mu] < finals[sigma] else "sigma")
    gain = (finals[sigma] - finals[mu]) / finals[sigma]
    return winner, f"{finals[mu]:.3f} / {finals[sigma]:.3f} ({100 * gain:+.0f} %), p {p:.1g}"


def reward_verdicts(streams: dict[int, dict[str, tuple[list[str], dict]]], index: dict[str, dict],
                    alpha: float = 0.05) -> str:
    """Markdown: per cell, the mu policy against the sigma policy of the same training seed at 100 % of
    the budget on every evaluation stream (``streams``: seed -> ``reward_comparison``'s cells), the
    verdict (one only where every stream gives it), and the paper's beside it."""
    seeds = list(streams)
    rows = ["| cell | mu policy | sigma policy (missions of its run) | "
            + " | ".join(f"seed {s}: mu / sigma (mu lower by), p" for s in seeds) + " | verdict | paper | agrees |",
            "|---|---|---|" + "---|" * len(seeds) + "---|---|---|"]
    for cell, (names, _) in streams[seeds[0]].items():
        mu, sigma = reward_pair(names, index)
        winners, texts = zip(*(stream_verdict(*streams[s][cell], index, alpha) for s in seeds), strict=True)
        verdict = VERDICT[winners[0]] if len(set(winners)) == 1 else "differs: " + " / ".join(VERDICT[w] for w in winners)
        paper_winner, paper = PAPER_REWARD.get((index[mu]["benchmark"], index[mu]["agents"]), (None, "-"))
        if index[mu]["scenario"] != "paper":
            paper = "-"
        same = sum(w == paper_winner for w in winners)
        agrees = "-" if paper == "-" else "yes" if same == len(seeds) else "no" if same == 0 else f"on {same} of {len(seeds)} seeds"
        rows.append(f"| {cell} | {mu} | {sigma} ({index[sigma]['missions_total']}) | " + " | ".join(texts)
                    + f" | {verdict} | {paper} | {agrees} |")
    return (f"The verdict per cell: the mu policy against the sigma policy of the same training seed on the same "
            f"held-out missions, at 100 % of the budget, on {len(seeds)} evaluation stream(s) (mu lower by: "
            f"(sigma - mu) / sigma; a stream's verdict needs p < {alpha}, the cell's the same verdict on every "
            f"stream).\n\n" + "\n".join(rows) + "\n")


@torch.no_grad()
def policy_missions(entry: dict, folder: Path, missions: int, seed: int):
    """(fields (M, H, W), paths (T+1, M, N, 2), lake, online nSoR (M, T+1), the local GPs' fit) of
    ``missions`` held-out missions of a policy."""
    from lgpmarl.checkpoint import load
    from lgpmarl.dqn import policy_from_state

    state = load(folder / entry["file"])
    env = saved_env(state["config"], missions)
    policy, _ = policy_from_state(state, env)
    m = run_missions(env, policy, TEST_SEED + SEED_STRIDE * seed)
    paths = with_start(m.td, ("agents", "position"))
    online = with_start(m.td, "nsor")[..., 0]
    return m.fields, paths.transpose(0, 1).contiguous(), env.lake, online, env.model.kernel.optimizer


def local_vs_global(name: str, entry: dict, folder: Path, out: Path, missions: int, seed: int) -> dict:
    """The model comparison on a policy's own samples; checks the replayed local GPs against the env's online maps."""
    from lgpmarl.studies import gp_compare as compare

    fields, paths, lake, online, fit = policy_missions(entry, folder, missions, seed)
    summary = compare.run(missions, entry["benchmark"], entry["agents"], paths.shape[0] - 1, seed, out,
                          models=("local GP", "global GP", "global GP (paper fit)"), scenario=entry["scenario"],
                          fields=fields, paths=paths, lake=lake, fit=fit)
    summary["policy"] = name
    summary["online_final_nsor"] = float(online[:, -1].mean())
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def reward_policies(folder: Path, sigma_folder: Path | None = None) -> tuple[dict[str, dict], dict[str, Path]]:
    """(name -> index entry, name -> file) of the reward comparison's policies on the paper's map: the mu
    policies of ``folder`` and the sigma policies of ``sigma_folder`` (default: ``folder``)."""
    entries, files = {}, {}
    for reward, where in (("mu", folder), ("sigma", sigma_folder or folder)):
        for name, entry in policies.read_index(where).items():
            if entry["reward"] == reward and entry["map"] == BenchmarkConfig.map:
                entries[name], files[name] = entry, Path(where) / entry["file"]
    return entries, files


def reward_comparison(folder: Path, out: Path, episodes: int, seed: int,
                      sigma_folder: Path | None = None) -> tuple[dict[str, tuple[list[str], dict]], dict[str, dict]]:
    """Evaluate the mu and sigma policies of every cell that has both on the same missions.

    Returns (cell -> (the policies' index names, evaluate's summary, whose D-DQL labels follow the names'
    order), name -> index entry of every policy compared).
    """
    done = {}
    index, files = reward_policies(folder, sigma_folder)
    cells = {(e["benchmark"], e["scenario"], e["agents"]) for e in index.values()}
    for bench, scenario, n in sorted(cells):
        names = [name for r in ("mu", "sigma") for name, e in sorted(index.items())
                 if (e["benchmark"], e["scenario"], e["agents"], e["reward"]) == (bench, scenario, n, r)]
        if {index[name]["reward"] for name in names} != {"mu", "sigma"}:
            continue
        try:
            setup = cell_benchmark({name: index[name] for name in names}, bench, scenario)
        except ValueError:  # trained on different maps or budgets: not comparable on the same missions
            continue
        cfg = EvalConfig(benchmark=setup, agents=n, planners=["dqn"], checkpoint=[str(files[name]) for name in names],
                         episodes=episodes, seed=seed, out=str(out / f"{bench}_{scenario}_n{n}"))
        done[f"{bench}_{scenario}_n{n}"] = names, evaluate(cfg)
    return done, index


def model_figures(a: argparse.Namespace) -> None:
    """The uncertainty table and the local-against-global model comparison of ``main``'s arguments."""
    grid = a.grid / "summary.json"
    if grid.is_file():
        (a.out / "uncertainty.md").write_text(uncertainty_table(json.loads(grid.read_text())))
        print((a.out / "uncertainty.md").read_text())
    else:
        print(f"no {grid}: run make reproduce first for the uncertainty table")
    rows = ["| policy | online local GPs (env) | local GPs (replayed) | global GP, warm-started | "
            "global GP, refitted offline (paper fit) |", "|---|---|---|---|---|"]
    index = policies.read_index(a.policies)
    for name, entry in index.items():
        if entry["agents"] != 3 or entry["reward"] != "mu" or entry["map"] != BenchmarkConfig.map:
            continue
        s = local_vs_global(name, entry, a.policies, a.out / "local_vs_global" / name, a.missions, a.seed)
        final = s["final_nsor"]
        rows.append(f"| {name} | {s['online_final_nsor']:.3f} | {final['local GP']:.3f} | {final['global GP']:.3f} | "
                    f"{final['global GP (paper fit)']:.3f} |")
    table = (f"Final nSoR on {a.missions} held-out missions (seed {a.seed}) flown by each policy: every model "
             f"fitted on the same samples.\n\n" + "\n".join(rows) + "\n")
    (a.out / "local_vs_global.md").write_text(table)
    print(table)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", type=Path, default=policies.POLICY_DIR)
    p.add_argument("--grid", type=Path, default=Path("results/grid"), help="make reproduce's output")
    p.add_argument("--out", type=Path, default=Path("results/figures"))
    p.add_argument("--missions", type=int, default=30, help="held-out missions of the model comparison")
    p.add_argument("--episodes", type=int, default=300, help="held-out missions of the reward comparison")
    p.add_argument("--seed", type=int, default=0, help="held-out mission stream of the model comparison")
    p.add_argument("--reward-seeds", type=int, nargs="+", default=[0, 1],
                   help="held-out mission streams of the reward comparison (its verdict must hold on all)")
    p.add_argument("--sigma-policies", type=Path, default=None,
                   help="the folder of the reward comparison's sigma policies (default: --policies)")
    p.add_argument("--reward-only", action="store_true", help="only the reward comparison")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.reward_only:
        model_figures(a)
    streams = {}
    for seed in a.reward_seeds:
        where = a.out / ("reward" if seed == 0 else f"reward_s{seed}")
        streams[seed], index = reward_comparison(a.policies, where, a.episodes, seed, a.sigma_policies)
    if streams[a.reward_seeds[0]]:
        tables = [reward_table(cells, index, seed) for seed, cells in streams.items()]
        (a.out / "reward.md").write_text("\n".join(tables) + "\n" + reward_verdicts(streams, index))
        print((a.out / "reward.md").read_text())
    else:
        print("reward comparison: no cell has both a mu and a sigma policy yet")


if __name__ == "__main__":
    main()
