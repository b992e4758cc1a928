"""Benchmark the Eco-CACC solver options on one scenario (default: highway 1).

Not a test: it measures wall-clock time. Every solver runs the same closed
loop in the same process, one after the other, and the table reports per-step
solve time (median / p95 / max, whole controller step), iterations, fallback
and infeasible steps, and the closed-loop energy by the controller's power
model, with ratios against IPOPT.

    PYTHONPATH=. python benchmarks/bench_solvers.py [configs/highway1.yaml] [--solvers ipopt,fatrop,...]
        [--controller eco] [--steps N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ecocacc.closedloop import simulate  # noqa: E402
from ecocacc.forecast import make_forecast  # noqa: E402
from ecocacc.metrics import kinematic_summary  # noqa: E402
from ecocacc.mpc.spec import SOLVERS  # noqa: E402
from ecocacc.registry import CONTROLLER_TYPES  # noqa: E402
from ecocacc.scenario import load_scenario  # noqa: E402
from ecocacc.traces import TargetTrace  # noqa: E402


def _truncate(trace: TargetTrace, steps: int | None) -> TargetTrace:
    if steps is None or steps >= trace.steps:
        return trace
    import dataclasses
    fields = {f.name for f in dataclasses.fields(trace)}
    kw = {}
    for name in fields:
        val = getattr(trace, name)
        kw[name] = val[: steps + 1] if isinstance(val, np.ndarray) and len(val) == trace.steps + 1 else val
    return type(trace)(**kw)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "highway1.yaml"))
    ap.add_argument("--controller", default=None, help="Eco-CACC controller of the scenario to vary (default: first eco-cacc)")
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--steps", type=int, default=None, help="Only the first STEPS steps of the trace")
    args = ap.parse_args(argv)

    sc = load_scenario(args.scenario)
    name = args.controller or next((n for n, s in sc.controllers.items() if s.type == "eco-cacc"), None)
    if name is None:
        print(f"{args.scenario}: no eco-cacc controller", file=sys.stderr)
        return 2
    base_spec = sc.controllers[name]
    trace = _truncate(sc.trace, args.steps)
    forecast = make_forecast(sc.spec.forecast.type, trace)
    _, factory = CONTROLLER_TYPES["eco-cacc"]
    rows = []
    for solver in args.solvers.split(","):
        spec = base_spec.replace(solver=solver)
        t_build = time.perf_counter()
        ctrl = factory(f"{name}-{solver}", spec, sc.preset, trace, sc)
        t_build = time.perf_counter() - t_build
        traj = simulate(ctrl, trace, sc.preset, forecast, sc.spec.target.initial_gap_m, sc.spec.ego.initial_speed_mps)
        s = kinematic_summary(traj)
        it = traj.columns["iterations"][:-1]
        rows.append({"solver": solver, "build_s": t_build, "median": s["solve_ms_median"], "p95": s["solve_ms_p95"],
                     "max": s["solve_ms_max"], "it_med": float(np.median(it)), "it_max": int(it.max()),
                     "fallback": s["fallback_steps"], "infeasible": s["infeasible_steps"],
                     "energy_kWh": s["model_energy_kWh"], "min_gap": s["min_gap_m"], "max_dv": s["max_abs_dv_mps"],
                     "collision": s["collision"]})
        print(f"  done {solver}: {traj.steps} steps, {traj.wall_time_s:.1f} s", file=sys.stderr)
    ref = next((r for r in rows if r["solver"] == "ipopt"), rows[0])
    print(f"\n{sc.name}, controller {name}, {trace.steps} steps of Ts = {sc.ts_s} s, horizon {base_spec.horizon_s} s, "
          f"forecast {sc.spec.forecast.type}; solve time = whole controller step; ratios vs {ref['solver']}")
    hdr = (f"{'solver':9s} {'build s':>7s} {'median ms':>9s} {'p95 ms':>7s} {'max ms':>7s} {'x med':>6s} "
           f"{'iter med':>8s} {'iter max':>8s} {'fallback':>8s} {'infeas':>6s} {'energy kWh':>10s} {'dE %':>8s} "
           f"{'min gap':>7s} {'max|dv|':>7s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        de = 100.0 * (r["energy_kWh"] - ref["energy_kWh"]) / abs(ref["energy_kWh"])
        print(f"{r['solver']:9s} {r['build_s']:7.2f} {r['median']:9.2f} {r['p95']:7.2f} {r['max']:7.1f} "
              f"{r['median'] / ref['median']:6.2f} {r['it_med']:8.1f} {r['it_max']:8d} {r['fallback']:8d} "
              f"{r['infeasible']:6d} {r['energy_kWh']:10.5f} {de:+8.3f} {r['min_gap']:7.3f} {r['max_dv']:7.3f}"
              + ("  COLLISION" if r["collision"] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
