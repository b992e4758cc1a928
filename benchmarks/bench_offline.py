"""Timings of the offline solvers (not a test: timings vary with the machine and its load).

    PYTHONPATH=. python benchmarks/bench_offline.py            # ch. 5 benchmark: PMP, DP grids, NLP sizes
    PYTHONPATH=. python benchmarks/bench_offline.py --full-info  # also the offline-optimal NLP on HWFET, UDDS
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

DP_GRIDS = [(61, 201, 41, 0.5), (121, 401, 61, 0.25), (161, 801, 81, 0.2)]
NLP_SIZES = [120, 480, 1200]


def bench_chapter5(config: Path) -> None:
    from ecocacc.offline.dp import solve_dp
    from ecocacc.offline.nlp import solve_nlp
    from ecocacc.offline.pmp import solve_pmp
    from ecocacc.offline.problem import DpGrid, NlpSpec, load_config

    cfg = load_config(config)
    prob = cfg.problem
    pmp = solve_pmp(prob, cfg.spec.pmp)
    print(f"{cfg.spec.name}")
    print(f"  pmp  cost {pmp.cost_J:12.1f} J  time {pmp.compute_time_s:7.3f} s  {pmp.status}")
    for nv, ns, na, dt in DP_GRIDS:
        sol = solve_dp(prob, cfg.spec.dp, DpGrid(speed_points=nv, position_points=ns, accel_points=na, time_step_s=dt))
        ds, dv = sol.terminal_errors(prob)
        print(f"  dp   {nv}x{ns}x{na} dt {dt:g}: cost {sol.cost_J:12.1f} J ({100 * (sol.cost_J / pmp.cost_J - 1):+.3f} %)"
              f"  time {sol.compute_time_s:7.2f} s  end errors {ds:+.4f} m {dv:+.4f} m/s")
    for n in NLP_SIZES:
        sol = solve_nlp(prob, NlpSpec(intervals=n))
        print(f"  nlp  N={n:5d}: cost {sol.cost_J:12.1f} J ({100 * (sol.cost_J / pmp.cost_J - 1):+.4f} %)"
              f"  time {sol.compute_time_s:7.2f} s  {sol.status}")


def bench_full_info(name: str) -> None:
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import PerfectForecast
    from ecocacc.metrics import kinematic_summary
    from ecocacc.runner import build_controller
    from ecocacc.scenario import load_scenario

    sc = load_scenario(ROOT / "configs" / f"{name}.yaml")
    t0 = time.perf_counter()
    ctrl = build_controller(sc, "optimal")
    traj = simulate(ctrl, sc.trace, sc.preset, PerfectForecast(sc.trace), sc.spec.target.initial_gap_m,
                    sc.spec.ego.initial_speed_mps)
    s = kinematic_summary(traj)
    print(f"{name}: {ctrl.plan.message}; closed loop total {time.perf_counter() - t0:.1f} s; "
          f"model energy {s['model_energy_kWh']:.4f} kWh (plan {ctrl.plan.cost_J / 3.6e6:.4f}); "
          f"gap {s['min_gap_m']:.3f}-{s['max_gap_m']:.3f} m")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--full-info", action="store_true")
    args = ap.parse_args()
    for c in ("offline_200m_24s.yaml", "offline_tight.yaml"):
        bench_chapter5(ROOT / "configs" / c)
    if args.full_info:
        for n in ("hwfet", "udds"):
            bench_full_info(n)
