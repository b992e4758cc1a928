"""The README's baseline table: the Eco-CACC's savings against every baseline of each run.

Usage (after `ecocacc simulate` of the scenarios):

    python scripts/baseline_table.py runs/highway1 runs/urban runs/highway2

prints a Markdown table, one row per run and Eco-CACC controller (and the
offline optimum where the run has one), one column per baseline controller
of the run (every fixed-gap, time-gap, idm, cacc or sumo controller): the
savings at equal end state, with the raw savings in brackets, computed by
`ecocacc compare --baseline NAME` (ecocacc.analysis.savings_rows).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ecocacc.analysis import savings_rows
from ecocacc.rundir import load_run
from ecocacc.tables import run_table_script

BASELINE_TYPES = ("fixed-gap", "time-gap", "idm", "cacc", "sumo")
SUBJECT_TYPES = ("eco-cacc", "offline-optimal")


def _cell(row) -> str:
    c, r = row["savings_corrected_pct"], row["savings_pct"]
    if c is None or r is None:
        return "-"
    return f"{c:.1f} % ({r:.1f} %)"


def table(run_dirs: list[Path], subjects: tuple[str, ...] = SUBJECT_TYPES) -> str:
    """The Markdown table; rows for the controllers whose type is in ``subjects``."""
    runs = [load_run(p) for p in run_dirs]
    baselines: list[str] = []
    for run in runs:
        for name, r in run.summary["runs"].items():
            if r.get("type") in BASELINE_TYPES and r.get("type") not in subjects and name not in baselines:
                baselines.append(name)
    lines = ["| scenario | controller | " + " | ".join(f"vs `{b}`" for b in baselines) + " |",
             "|---|---|" + "---|" * len(baselines)]
    for run in runs:
        s = run.summary["runs"]
        names = [n for n, r in s.items() if r.get("type") in subjects]
        by_base = {b: {row["controller"]: row for row in savings_rows([run], b)} for b in baselines if b in s}
        for n in names:
            cells = [_cell(by_base[b][n]) if b in by_base else "-" for b in baselines]
            lines.append(f"| {run.scenario} | `{n}` ({s[n]['type']}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    return run_table_script(__doc__.splitlines()[0], table, "(code at commit {commit})", argv)


if __name__ == "__main__":
    sys.exit(main())
