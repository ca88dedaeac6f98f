"""The documentation's numbers, written from the data files: ``make report`` (``python -m lgpmarl.studies.report``).

Writes ``docs/reference/config.md`` (every config key from the typed schemas: default, range, help)
and fills every generated block of README.md and docs/**.md. A block is the text between

    <!-- report:KIND ARGS -->
    ...
    <!-- /report:KIND -->

and is rendered by ``RENDERERS[KIND](*ARGS)`` from the committed results (``results/**/summary.json``,
``bench/**/results.json``) with the studies' own table functions, so a page cannot drift from its
data. ``--check`` writes nothing and fails (exit 1) when a page differs from what it would write.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import re
import sys
import typing
from collections.abc import Callable
from pathlib import Path

from lgpmarl import config
from lgpmarl.checkpoint import POLICY_DIR

ROOT = POLICY_DIR.parent
CONFIG_PAGE = Path("docs/reference/config.md")
BLOCK = re.compile(r"(<!-- report:(\w+)((?: [^ >]+)*) -->\n)(.*?)(<!-- /report:\2 -->)", re.S)


# ---------------------------------------------------------------------------------------------- renderers
def _json(path: str) -> dict:
    return json.loads((ROOT / path / "summary.json").read_text()) if (ROOT / path).is_dir() else \
        json.loads((ROOT / path).read_text())


def grid_table(folder: str) -> str:
    """A results grid (``make reproduce`` and its other streams) from its summary."""
    from lgpmarl.studies.reproduce import header, table

    cells = _json(folder)
    return header(next(iter(cells.values()))["settings"]) + table(cells)


def spread_table(folder: str, planner: str = "D-DQL") -> str:
    """Mission by mission, how ``planner``'s final nSoR differs from each other planner's (an evaluation folder).

    ``planner`` is a label, or a part of exactly one (a policy's name, where the folder holds several).
    """
    import numpy as np

    from lgpmarl.evaluation import policy_name, read_final

    final = read_final(ROOT / folder / "final.csv")
    paired = _json(folder)["paired"]
    if planner not in final:
        found = [label for label in final if planner in label]
        if len(found) != 1:
            raise ValueError(f"'{planner}' names {len(found)} of the planners in {folder}: {list(final)}")
        planner = found[0]
    name = policy_name(planner) or ""  # a policy among several: its name, without .pt
    name = name.removesuffix(".pt") if name.endswith(".pt") else planner
    rows = [f"| {name} minus | mean | median | missions where {name} is lower | 5 % / 95 % quantiles | "
            "Wilcoxon p |", "|---|---:|---:|---:|---:|---:|"]
    for other in (label for label in final if label != planner):
        d = final[planner] - final[other]
        test = paired.get(planner, {}).get(other) or paired[other][planner]
        lo, hi = np.quantile(d, [0.05, 0.95])
        rows.append(f"| {other} | {d.mean():+.4f} | {np.median(d):+.4f} | {(d < 0).sum()} of {d.size} | "
                    f"{lo:+.3f} / {hi:+.3f} | {test['100%']['p_value']:.2g} |")
    return "\n".join(rows) + "\n"


def headline(folder: str = "results/grid") -> str:
    """README's table: one row per cell, final nSoR of D-DQL (per training seed) and the baselines, the verdict."""
    from lgpmarl.studies.reproduce import BASELINES, paper_margin

    rows = ["| cell | D-DQL | EG-PSO | LMPP | RWPP | RHP | margin (paper) | verdict |", "|---|---|---|---|---|---|---|---|"]
    for name, cell in _json(folder).items():
        bench, n = name.rsplit("_n", 1)
        verdicts = list(cell["verdict"].values())
        final = {b: f"{cell['planners'][b]['100%']['nsor']['mean']:.2f}" if b in cell["planners"] else "-"
                 for b in BASELINES}
        ours = " / ".join(f"{v['nsor']['100%']:.2f}" for v in verdicts)
        margins = [v["margin"]["100%"] for v in verdicts]
        paper = paper_margin(bench, int(n))
        won = [p for p in ("33%", "66%", "100%") if all(v["wins"][p] for v in verdicts)]
        lost = [p for p in ("33%", "66%", "100%") if p not in won]
        text = f"wins at {'/'.join(p[:-1] for p in won)} %" if won else "no win"
        if lost:
            text += f"; not at {'/'.join(p[:-1] for p in lost)} %: a miss"
        elif all(m >= paper for m in margins):
            text += ", beyond the paper's margin"
        else:
            text += ", short of the paper's margin"
        noun = "vehicle" if n == "1" else "vehicles"
        rows.append(f"| {bench}, {n} {noun} | {ours} | " + " | ".join(final.values()) + " | "
                    f"{' / '.join(f'{m:.0%}' for m in margins)} ({paper:.0%}) | {text} |")
    return "\n".join(rows) + "\n"


def oracle_table(folder: str, episodes: str, seed: str, scenario: str) -> str:
    from lgpmarl.studies.oracle import markdown

    return markdown(_json(folder), int(episodes), int(seed), scenario)


def resolution_table(folder: str, part: str = "grids") -> str:
    """``make resolution``'s tables: ``grids`` (one lake at two resolutions) or ``lakes`` (EG-PSO on other lakes)."""
    from lgpmarl.studies.resolution import table

    grids, _, lakes = table(ROOT / folder).partition("## EG-PSO on other lakes\n\n")
    return lakes if part == "lakes" else grids.split("\n", 2)[2].rstrip() + "\n"  # without its own title


def placement_table(folder: str) -> str:
    """``make placement``'s tables: each planner's share of samples on the blooms, their rim and clear water."""
    from lgpmarl.studies.placement import table

    return table(_json(folder))


def levers_table(folder: str) -> str:
    """``lgpmarl.studies.levers``'s table: the policies of one protocol, each lever beside the baselines and the oracle."""
    from lgpmarl.studies.levers import table

    return table(_json(folder))


def swap_table(folder: str) -> str:
    from lgpmarl.studies.swap import markdown

    return markdown(_json(folder))


def uncertainty_table(folder: str = "results/grid") -> str:
    from lgpmarl.studies.figures import uncertainty_table as table

    return table(_json(folder))


def transfer_table(folder: str) -> str:
    """``lgpmarl.studies.transfer``'s table: a window policy on other lakes beside the policies trained there."""
    from lgpmarl.studies.transfer import table

    summ = _json(folder)
    return table(summ["lakes"], Path(summ["policy"]).stem, summ["episodes"], summ["seed"])


def generalist_table(folder: str) -> str:
    """``lgpmarl.studies.generalist``'s table: a policy of many lakes on unseen lakes and fleets beside the baselines."""
    from lgpmarl.studies.generalist import table

    summ = _json(folder)
    return table(summ["cells"], Path(summ["policy"]).stem, summ["episodes"], summ["seed"], summ["budget"],
                 summ.get("prefer_new", False))


def generalist_speed_table(path: str = "bench/generalist.json") -> str:
    """``lgpmarl.studies.generalist --speed``'s pair: training frames/s on many lakes against one."""
    from lgpmarl.studies.generalist import pair_table

    return pair_table(_json(path))


def generalist_curve(path: str, every: str = "2000") -> str:
    """A generalist's in-training evaluations on its held-out lakes (its shipped ``.eval.csv``)."""
    from lgpmarl.studies.generalist import curve_table

    return curve_table(ROOT / path, int(every))


def generalist_bound(benchmark: str, oracle: str, *folders: str) -> str:
    """Generalisation studies' cells beside the path-free references of ``studies.oracle`` (``oracle``/<lake>/)."""
    from lgpmarl.studies.generalist import bound_table

    studies = [_json(f) for f in folders]
    lakes = {c["lake"] for c in studies[0]["cells"]}
    refs = {lake: _json(f"{oracle}/{lake.replace(':', '_')}") for lake in lakes if (ROOT / oracle / lake.replace(":", "_")).is_dir()}
    return bound_table(studies, refs, benchmark)


def generalist_train_curve(path: str) -> str:
    """``studies.generalist_curve``'s table: a run's kept networks on its training lakes and on held-out ones."""
    from lgpmarl.studies.generalist_curve import table

    return table(_json(path + "/curve.json"))


def train_every_table(path: str) -> str:
    """``studies.train_every``'s tables: frames/s per ``train_every`` (its ``fps`` file) or the held-out verdict (a folder)."""
    from lgpmarl.studies.train_every import table

    return table(_json(path))


def speed_table(path: str = "bench/speed.json") -> str:
    """``make bench-speed``'s paired rows: this checkout against its baseline, and the collector workers."""
    from lgpmarl.studies.speed import table

    return table(_json(path))


def lakes_table(path: str = "bench/lakes/results.json") -> str:
    from lgpmarl.studies.lakes import table

    return table(_json(path))


def tables(path: str) -> str:
    """The tables of a study's markdown output (``results/figures/reward.md``...), as the study wrote them."""
    import itertools

    lines = (ROOT / path).read_text().splitlines()
    groups = [list(rows) for is_table, rows in itertools.groupby(lines, lambda line: line.startswith("|")) if is_table]
    return "\n\n".join("\n".join(rows) for rows in groups) + "\n"


def bench_table(path: str = "bench/results.json") -> str:
    """``make bench``'s rows (and its ``--baseline`` checkout's, when it ran one)."""
    r = _json(path)
    base = r.get("baseline", {})
    env = r["env_steps_per_s_cpu"]
    train, mem, replay = r["training_cpu"], r["memory"], r["replay"]
    b_train, b_mem = base.get("training_cpu"), base.get("memory")
    runs = lambda t: " / ".join(f"{v:.1f}" for v in t.get("runs_frames_per_s", []))  # noqa: E731
    rows = [
        ("peak resident memory, `train.py experiment=quick` "
         f"({mem['train_missions']} missions)", f"{mem['train_peak_gb']:.2f} GB",
         f"{b_mem['train_peak_gb']:.2f} GB" if b_mem else ""),
        (f"peak resident memory, `evaluate.py agents=3 episodes={mem['evaluate_missions']} "
         "planners=[dqn,lmpp,rwpp,pso]`", f"{mem['evaluate_peak_gb']:.2f} GB",
         f"{b_mem['evaluate_peak_gb']:.2f} GB" if b_mem else ""),
        ("collected bytes per mission-step (state, action, next state; 3 agents)",
         f"{r['collected_bytes_per_mission_step'] / 1e3:.1f} kB", ""),
        ("training frames/s, default config, 48 missions (alternated runs)", f"{train['frames_per_s']:.1f} ({runs(train)})",
         f"{b_train['frames_per_s']:.1f} ({runs(b_train)})" if b_train else ""),
        ("env steps/s, 3 agents, 58x38, local-GP update included, B = " + " / ".join(env),
         " / ".join(f"{v:.0f}" for v in env.values()), ""),
        ("reference mode (one mission at a time, every touched GP refitted to convergence with L-BFGS)",
         f"{r['reference_steps_per_s']:.1f} steps/s", ""),
        ("batched vs reference", f"{r['speedup_cpu_vs_reference']:.0f}x", ""),
        ("local-GP backends on the same samples: closed form vs GPyTorch",
         f"{r['backends']['closed_form']['ms_per_mission_step']:.2f} vs "
         f"{r['backends']['gpytorch']['ms_per_mission_step']:.2f} ms per mission-step", ""),
        ("local vs global GP: accumulated update time at 150 samples",
         f"global {r['local_vs_global_gp']['time_ratio_global_over_local_at_150']:.1f}x slower", ""),
        ("replay: bytes per per-agent transition / resident memory at "
         f"{replay['transitions']:,} transitions".replace(",", " "),
         f"{replay['bytes_per_transition']:.0f} B / {replay['resident_increase_gb']:.2f} GB", ""),
    ]
    learner = r.get("learner", {})
    for name in ("default", "window"):
        if name in learner:
            against = f"; last column: {learner['baseline_commit']}" if learner.get("baseline_commit") else ""
            rows.append((f"learner, one gradient step (batch 64, its renders included), {name} config, 3 agents "
                         f"(median of alternated runs, {learner['date']}{against})",
                         _learner_ms(learner[name].get("this")), _learner_ms(learner[name].get("baseline"))))
    for name, ab in learner.get("renderer_ab", {}).items():
        rows.append((f"speed-up of this checkout's frame renderers over the last column's, {name} config, alternated "
                     "step by step in one process (median ratio, quartiles): learner step; acting policy step (48 frames)",
                     "; ".join(f"{ab[k]['speedup']:.2f}x ({ab[k]['quartiles'][0]:.2f}-{ab[k]['quartiles'][1]:.2f})"
                               for k in ("update", "act")), ""))
    head = [f"`make bench` of {r['date']} ({r['machine']['cores']} cores, torch {r['machine']['torch']}, "
            f"GPU: {r['machine']['cuda'] or 'none'}).", "",
            "| what | this checkout | " + (f"baseline ({Path(base['root']).name})" if base else "baseline") + " |",
            "|---|---|---|"]
    return "\n".join(head + [f"| {a} | {b} | {c} |" for a, b, c in rows]) + "\n"


def _learner_ms(row: dict | None) -> str:
    """A learner row's median and its runs, or nothing."""
    if not row:
        return ""
    return f"{row['median_ms']:.1f} ms (" + " / ".join(f"{v:.1f}" for v in row["runs_ms"]) + ")"


def accuracy_table(path: str = "bench/results.json") -> str:
    """``bench.accuracy``: each fit's final nSoR per benchmark / scenario / path kind, and the default against the best."""
    rows = _json(path)["accuracy"]
    fits = [k for k in next(iter(rows.values())) if k != "default_vs_best"]
    lines = ["| benchmark / scenario / paths | " + " | ".join(fits) + " | default vs best |",
             "|---|" + "---|" * (len(fits) + 1)]
    for key, row in rows.items():
        lines.append(f"| {key.replace('/', ' / ')} | " + " | ".join(f"{row[f]:.3f}" for f in fits)
                     + f" | {100 * row['default_vs_best']:+.1f} % |")
    return "\n".join(lines) + "\n"


RENDERERS: dict[str, Callable[..., str]] = {
    "headline": headline, "grid": grid_table, "oracle": oracle_table, "resolution": resolution_table,
    "swap": swap_table, "placement": placement_table, "levers": levers_table, "uncertainty": uncertainty_table, "lakes": lakes_table, "tables": tables,
    "bench": bench_table, "spread": spread_table, "transfer": transfer_table, "accuracy": accuracy_table,
    "train_every": train_every_table, "speed": speed_table, "generalist": generalist_table,
    "generalist_speed": generalist_speed_table, "generalist_curve": generalist_curve,
    "generalist_train_curve": generalist_train_curve, "generalist_bound": generalist_bound,
}


def fill(text: str) -> str:
    """``text`` with every generated block rendered again."""
    def render(m: re.Match) -> str:
        kind, args = m.group(2), m.group(3).split()
        if kind not in RENDERERS:
            raise ValueError(f"unknown generated block 'report:{kind}' (known: {sorted(RENDERERS)})")
        return m.group(1) + RENDERERS[kind](*args).rstrip("\n") + "\n" + m.group(5)
    return BLOCK.sub(render, text)


# ---------------------------------------------------------------------------------------------- config page
def _field_help(cls: type) -> dict[str, str]:
    """Each field's trailing comment in the schema's source: its one line of help."""
    out = {}
    for line in inspect.getsource(cls).splitlines():
        m = re.match(r"\s+(\w+):[^#]*?=.*?#\s*(.+)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def _ranges(cls: type) -> dict[str, str]:
    """What ``__post_init__`` accepts per key, from its ``_check(ok, key, value, expected)`` calls."""
    post = getattr(cls, "__post_init__", None)
    if post is None:
        return {}
    tree = ast.parse(inspect.cleandoc("\n" + inspect.getsource(post)))
    default = cls()
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "_check" and len(node.args) == 4:
            try:
                key = eval(compile(ast.Expression(node.args[1]), "<key>", "eval"), vars(config), {"self": default})
                expected = eval(compile(ast.Expression(node.args[3]), "<expected>", "eval"), vars(config),
                                {"self": default})
            except Exception:  # an expression of other locals: shown as written
                key, expected = ast.unparse(node.args[1]), ast.unparse(node.args[3])
            out[str(key).split(".")[-1].split("/")[0]] = str(expected)
    for fn in ("_check_seed", "_check_threads", "_check_device"):  # shared checks, by the key they name
        if fn in ast.unparse(tree):
            src = inspect.getsource(getattr(config, fn))
            m = re.search(r'_check\([^,]+, "(\w+)", [^,]+, (f?"[^"]+")', src)
            if m:
                out[m.group(1)] = eval(m.group(2), vars(config))
    return out


def _default(cls: type, f: dataclasses.Field) -> str:
    value = getattr(cls(), f.name)
    return "null" if value is None else json.dumps(value) if not isinstance(value, str) else value


def _rows(cls: type, prefix: str = "") -> list[str]:
    rows, helps, ranges = [], _field_help(cls), _ranges(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            continue
        kind = getattr(hint, "__name__", None) or str(hint).replace("typing.", "")
        cells = [f"`{prefix}{f.name}`", kind.replace(" | ", " or "), f"`{_default(cls, f)}`", ranges.get(f.name, ""),
                 helps.get(f.name, "")]
        rows.append("| " + " | ".join(" ".join(c.replace("|", "/").split()) for c in cells) + " |")
    return rows


def config_page() -> str:
    head = ["# Configuration reference", "",
            "Every key of the three entry points, from the typed schemas in `lgpmarl/config.py` (written by",
            "`make report`; do not edit). Override any on the command line (`python train.py gp.spacing_m=1500`);",
            "a value outside its range stops the run at start-up with one line naming the key. Distances are",
            "metres (`_m`) or kilometres (`_km`) on the paper's lake, times `benchmark.scale` on another (`auto`:",
            "the lake's size against the paper's), converted to the grid's cells from `benchmark.cell_m`. An empty",
            "`accepted` means any value of its type at start-up (checked where it is used, e.g. on the lake).", ""]
    table_head = ["| key | type | default | accepted | what it sets |", "|---|---|---|---|---|"]
    parts = []
    for title, root in (("train.py", config.TrainConfig), ("evaluate.py", config.EvalConfig), ("plan.py", config.PlanConfig)):
        parts += [f"## {title}", "", *table_head, *_rows(root)]
        hints = typing.get_type_hints(root)
        for f in dataclasses.fields(root):
            if dataclasses.is_dataclass(hints[f.name]):
                doc = " ".join((inspect.getdoc(hints[f.name]) or "").split("\n\n")[0].split())
                doc = "" if doc.startswith(hints[f.name].__name__ + "(") else doc  # a dataclass's own signature
                parts += ["", f"### {title} `{f.name}`", "", doc, "", *table_head, *_rows(hints[f.name], f.name + ".")]
        parts.append("")
    return "\n".join(head + parts)


# ---------------------------------------------------------------------------------------------- main
def pages() -> dict[Path, str]:
    """Every page this command writes, with what it writes there."""
    out = {ROOT / CONFIG_PAGE: config_page()}
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        if path in out:
            continue
        text = path.read_text()
        if "<!-- report:" in text:
            out[path] = fill(text)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if a page is out of date")
    a = p.parse_args(argv)
    stale = []
    for path, text in pages().items():
        if not path.is_file() or path.read_text() != text:
            stale.append(path.relative_to(ROOT))
            if not a.check:
                path.write_text(text)
    verb = "out of date" if a.check else "rewritten"
    print(f"{verb}: {', '.join(map(str, stale))}" if stale else "every generated page is up to date")
    return 1 if a.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
