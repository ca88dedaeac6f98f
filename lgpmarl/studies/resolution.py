"""Same lake, two resolutions: the baselines' nSoR on the 58x38 and 150x121 maps, side by side.

Reads the ``evaluate.py`` summaries written by ``make resolution`` (``results/metres/<benchmark>_<map>_n3/``)
and writes ``results/metres/table.md``: each planner's mean nSoR at 33, 66 and 100 % of the budget on
both maps and the relative difference at 100 % (the target: within 15 %), plus EG-PSO on the other
lakes tried (``results/metres/lakes/<lake>_<benchmark>/``).

    python -m lgpmarl.studies.resolution --results results/metres
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lgpmarl.metrics import CHECKPOINTS

PLANNERS = ("LMPP", "RWPP", "EG-PSO")
MAPS = ("58x38", "150x121")
TOLERANCE = 0.15
PSO_LIMIT = 1.5


def _nsor(summary: dict, planner: str) -> list[float]:
    return [summary["planners"][planner][p]["nsor"]["mean"] for p in CHECKPOINTS]


def table(folder: Path) -> str:
    lines = ["# Same lake, two resolutions", "",
             "Mean nSoR over the same held-out missions (seed 0) at 33 / 66 / 100 % of the 29 km budget, 3 vehicles;",
             "`diff` is (150x121 - 58x38) / 58x38 at 100 %. Written by `python -m lgpmarl.studies.resolution`.", "",
             "| benchmark | planner | missions | 58x38 | 150x121 | diff at 100 % | within 15 % |", "|---|---|---|---|---|---|---|"]
    for bench in ("algae", "wqp"):
        runs = {m: folder / f"{bench}_{m}_n3" / "summary.json" for m in MAPS}
        if not all(p.is_file() for p in runs.values()):
            continue
        summ = {m: json.loads(p.read_text()) for m, p in runs.items()}
        for planner in PLANNERS:
            a, b = (_nsor(summ[m], planner) for m in MAPS)
            diff = (b[-1] - a[-1]) / a[-1]
            n = summ[MAPS[1]]["planners"][planner]["missions"]
            lines.append(f"| {bench} | {planner} | {n} | {' / '.join(f'{v:.3f}' for v in a)} | "
                         f"{' / '.join(f'{v:.3f}' for v in b)} | {diff:+.1%} | {'yes' if abs(diff) <= TOLERANCE else '**no**'} |")
    lakes = sorted((folder / "lakes").glob("*/summary.json")) if (folder / "lakes").is_dir() else []
    if lakes:
        lines += ["", "## EG-PSO on other lakes", "",
                  f"Mean nSoR at 33 / 66 / 100 %; the target: at most {PSO_LIMIT} at each point.", "",
                  "| lake and benchmark | missions | EG-PSO | LMPP | at most 1.5 |", "|---|---|---|---|---|"]
        for path in lakes:
            summ = json.loads(path.read_text())
            pso = _nsor(summ, "EG-PSO")
            lmpp = _nsor(summ, "LMPP") if "LMPP" in summ["planners"] else None
            n = summ["planners"]["EG-PSO"]["missions"]
            lines.append(f"| {path.parent.name} | {n} | {' / '.join(f'{v:.3f}' for v in pso)} | "
                         f"{' / '.join(f'{v:.3f}' for v in lmpp) if lmpp else '-'} | "
                         f"{'yes' if max(pso) <= PSO_LIMIT else '**no**'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description="The baselines on the same lake at two resolutions -> table.md")
    p.add_argument("--results", type=Path, default=Path("results/metres"))
    a = p.parse_args()
    text = table(a.results)
    (a.results / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
