"""Savings of each controller against the baseline at several ambient temperatures, from run folders.

The closed loop does not depend on the ambient (the controllers do not model
the climate), so the trajectories of a run folder written by ``ecocacc
simulate`` are re-evaluated with the evaluator at each ambient: climate load
(warm car, cabin held at its set point), battery resistance and the
temperature-dependent drag (ecocacc.qss.thermal). Savings are raw and at
equal end state (ecocacc.evaluation.corrected_savings), as in
``summary.json``.

Usage:
    python scripts/climate_savings.py runs/highway1 runs/urban --ambient -7 0 23 35 [--cold-start] [--format md|json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ecocacc.errors import InputError  # noqa: E402
from ecocacc.evaluation import EndState, corrected_savings  # noqa: E402
from ecocacc.params import build  # noqa: E402
from ecocacc.qss import J_PER_KWH, QSSParams, evaluate, qss_params_for  # noqa: E402
from ecocacc.rundir import load_run  # noqa: E402


def evaluator_params(run) -> tuple[QSSParams, str]:
    """The run's evaluator parameters; a run written before the climate model gets its preset's current ones."""
    ev = run.summary.get("evaluator_params") or {}
    if "climate" in ev:
        return build(QSSParams, ev, "evaluator_params"), "the run's evaluator parameters"
    return qss_params_for(run.preset.vehicle.name), f"the current {run.preset.vehicle.name} evaluator preset"


def climate_rows(run_dir: str, ambients: list[float], cold_start: bool = False) -> list[dict]:
    run = load_run(run_dir)
    q0, origin = evaluator_params(run)
    ts = run.timeseries
    rows = []
    for amb in ambients:
        q = q0.with_overrides({"ambient_C": amb, "climate": {"cold_start": cold_start}})
        res, ends = {}, {}
        for name in run.controllers:
            d = ts[ts["controller"] == name].sort_values("t_s")
            v = d["ego_speed_mps"].to_numpy(float)
            v = np.where((v < 0) & (v > -1e-9), 0.0, v)
            res[name] = evaluate(v, d["gap_m"].to_numpy(float), float(run.summary["ts_s"]), run.preset, q,
                                 t0_s=float(d["t_s"].iloc[0]))
            pos = d["ego_pos_m"].to_numpy(float)
            ends[name] = EndState(float(v[-1]), float(pos[-1] - pos[0]))
        base = run.baseline
        for name in run.controllers:
            if name == base:
                continue
            sv = corrected_savings(res[name], ends[name], res[base], ends[base])
            rows.append({"scenario": run.scenario, "controller": name, "ambient_C": amb,
                         "baseline_Wh": res[base].totals["battery_chem_J"] / 3600.0,
                         "energy_Wh": res[name].totals["battery_chem_J"] / 3600.0,
                         "climate_Wh": float(res[base].steps["climate_power_W"].sum()) * res[base].ts_s / 3600.0,
                         "savings_pct": sv["savings_pct"], "savings_corrected_pct": sv["savings_corrected_pct"],
                         "evaluator": origin})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--ambient", nargs="+", type=float, default=[-7.0, 0.0, 23.0, 35.0])
    ap.add_argument("--cold-start", action="store_true", help="each run starts with the car soaked at ambient")
    ap.add_argument("--format", choices=("md", "json"), default="md")
    a = ap.parse_args(argv)
    try:
        rows = [r for d in a.runs for r in climate_rows(d, a.ambient, a.cold_start)]
    except InputError as exc:
        print(f"Error: {exc}", file=sys.stderr)
        return 2
    if a.format == "json":
        print(json.dumps(rows, indent=2))
        return 0
    print("| scenario | controller | ambient | ACC (Wh) | of which climate (Wh) | controller (Wh) | savings | at equal end state |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['controller']} | {r['ambient_C']:g} °C | {r['baseline_Wh']:.1f} | {r['climate_Wh']:.1f} | "
              f"{r['energy_Wh']:.1f} | {r['savings_pct']:.1f} % | {r['savings_corrected_pct']:.1f} % |")
    print(f"\nevaluator: {rows[0]['evaluator'] if rows else '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
