"""The README's savings table (issue 8): Eco-CACC and optimum against the run's baseline, per run folder.

Usage (after `ecocacc simulate configs/NAME.yaml -o runs/NAME` of the scenarios):

    python scripts/savings_table.py runs/highway1 runs/highway2 runs/urban runs/stopgo runs/hwfet runs/udds

prints a Markdown table, one row per run and Eco-CACC controller: its raw and
equal-end-state savings against the run's baseline, its fallback steps (count,
share of steps), the optimum's equal-end-state savings and whether its plan
converged, the share of the optimum the Eco-CACC captured, the Eco-CACC's wall
time, and the acceptance goals of issue 8 it meets or misses. Every figure is
read from the runs' summary.json through `ecocacc.analysis.savings_rows`, the
function behind `ecocacc compare`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ecocacc.analysis import savings_rows
from ecocacc.rundir import load_run
from ecocacc.tables import run_table_script

FALLBACK_GOAL = 0.5
"""Issue 8: fallback steps below 0.5 % of the steps."""
SAVING_GOAL = 10.0
"""Issue 8: Eco-CACC equal-end-state savings of at least 10 % on every bundled whole-cycle scenario."""
CAPTURE_GOAL = {"urban": 75.0, "udds": 75.0}
"""Issue 8: share of the optimum's savings captured: 75 % on urban and udds, 85 % elsewhere."""


def _pct(x, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f} %"


def rows(run_dirs: list[Path]) -> list[dict]:
    out = []
    for path in run_dirs:
        run = load_run(path)
        s = run.summary["runs"]
        by_name = {r["controller"]: r for r in savings_rows([run])}
        optimal = [n for n, r in s.items() if r.get("type") == "offline-optimal"]
        opt = by_name[optimal[0]] if optimal else None
        opt_ok = None
        if optimal:
            o = s[optimal[0]]
            opt_ok = not o.get("fallback_steps") and not o.get("infeasible_steps")
        for name, r in s.items():
            if r.get("type") != "eco-cacc":
                continue
            row = by_name[name]
            steps = int(r["steps"])
            fb = int(r.get("fallback_steps") or 0)
            out.append({
                "scenario": run.scenario, "controller": name, "baseline": run.baseline,
                "raw": row["savings_pct"], "corrected": row["savings_corrected_pct"],
                "fallback": fb, "steps": steps, "fallback_pct": 100.0 * fb / steps if steps else 0.0,
                "optimum": None if opt is None else opt["savings_corrected_pct"], "optimum_converged": opt_ok,
                "captured": row["captured_pct"], "wall_s": r.get("wall_time_s"),
                "collision": bool(r.get("collision")), "min_gap_m": r.get("min_gap_m"),
            })
    return out


def _goals(r: dict) -> str:
    missed = []
    if r["collision"]:
        missed.append("collision")
    if r["corrected"] is None or r["corrected"] < SAVING_GOAL:
        missed.append(f"saving < {SAVING_GOAL:g} %")
    if r["fallback_pct"] >= FALLBACK_GOAL:
        missed.append(f"fallback ≥ {FALLBACK_GOAL:g} %")
    goal = CAPTURE_GOAL.get(r["scenario"], 85.0)
    if r["captured"] is not None and r["captured"] < goal:
        missed.append(f"captured < {goal:g} %")
    if r["optimum_converged"] is False:
        missed.append("optimum did not converge")
    return "met" if not missed else "missed: " + ", ".join(missed)


def table(run_dirs: list[Path]) -> str:
    lines = ["| scenario | Eco-CACC raw / equal end state | fallback steps | optimum (equal end state) | captured "
             "| Eco-CACC wall | issue 8 goals |",
             "|---|---|---|---|---|---|---|"]
    for r in rows(run_dirs):
        opt = _pct(r["optimum"]) if r["optimum_converged"] is not False else f"{_pct(r['optimum'])} (not converged)"
        wall = "-" if r["wall_s"] is None else f"{r['wall_s']:.0f} s"
        lines.append(f"| {r['scenario']} | {_pct(r['raw'])} / {_pct(r['corrected'])} | {r['fallback']} of "
                     f"{r['steps']} ({r['fallback_pct']:.2f} %) | {opt} | {_pct(r['captured'], 0)} | {wall} "
                     f"| {_goals(r)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    return run_table_script(__doc__.splitlines()[0], table, "(table printed at commit {commit}; simulate the runs at the same commit)", argv)


if __name__ == "__main__":
    sys.exit(main())
