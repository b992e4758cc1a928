"""Timings of the full-information optimum's NLP on leading pieces of UDDS and HWFET (not a test).

    PYTHONPATH=. nice -n 10 python benchmarks/bench_optimum.py                  # udds 200/765/1370 s, hwfet 200/765 s
    PYTHONPATH=. nice -n 10 python benchmarks/bench_optimum.py --variants ipopt,ipopt-w200 --lengths 200,765
    PYTHONPATH=. nice -n 10 python benchmarks/bench_optimum.py --configs udds --lengths 200,1370 --tiles 200

For every trace piece: the scenario's baseline (``acc``) is simulated on the
piece first (as the runner does: it is the initial guess and gives the end
state), then the optimum's NLP is solved with each solver variant. Prints,
per variant and piece: status, iterations, seconds (wall and CPU: this thread's and the forked window
worker's, ecocacc.optimum.nlp WINDOWS_NOTE), seconds per trace second
and the ratio of the longest to the shortest piece's time per trace second
(issue 9 asks for ≤ 1.5), plus the load average before and after (a loaded
machine inflates every figure alike; compare the variants of one run).
A solver failure is printed, never raised. ``--tiles 200`` also solves the cycle cut into 200 s
pieces (each with its own baseline run from the target's speed at its start) and compares the
longest piece with their mean: the work per trace second depends on what the trace does (udds
200-400 s: 1460, 400-600 s: 3220 interval-iterations per trace second), so the first 200 s alone
is not the whole cycle's short-trace figure. The NLP's functions are compiled through the code
cache as in a run (``ECOCACC_CACHE_DIR``; the first run of a length builds them).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

# name -> keyword arguments of solve_full_info (solver and its options)
VARIANTS: dict[str, dict] = {
    # the default: IPOPT, monotone barrier from mu_init 1e-3; above 300 s the whole trace started from
    # 100 s windows every 75 s, which start from the same NLP on a 10× coarser grid
    "ipopt": {"solver": "ipopt"},
    # main's windows before opt8: one chain, each window starting where the previous window's plan was at its stride
    "ipopt-chained": {"solver": "ipopt", "window_chains": 1},
    # every window independent (starting in the coarse plan's state 25 s before its stride)
    "ipopt-independent": {"solver": "ipopt", "window_chains": 10**6},
    # the default's two chains solved one after the other in this process
    "ipopt-seq": {"solver": "ipopt", "window_workers": 1},
    # every window independent and 125 s long (25 s before and 25 s behind its stride; the coarse grid's windows too)
    "ipopt-w125": {"solver": "ipopt", "window_s": 125.0, "window_chains": 10**6},
    # main's method before opt7 (the same windows and plan): the oracle uncompiled, windows compiled only from
    # 1000 intervals, MUMPS's automatic ordering everywhere, the whole-trace solve started at mu 1e-5 with pushes
    # of 1e-5; "_nlp": module constants of ecocacc.optimum.nlp set for the solve
    "ipopt-main": {"solver": "ipopt",
                   "_nlp": {"COMPILE_ORACLE": False, "WINDOW_COMPILE_MIN_INTERVALS": 1000,
                            "WHOLE_TRACE_LARGE_MIN": 10**9}},
    # the windows from the baseline's run (the method before the coarse grid)
    "ipopt-no-coarse": {"solver": "ipopt", "coarse_factor": None},
    # with the coarse grid's start, longer windows with less overlap (udds 765 s: 1343 interval-it/trace-s
    # and 0.61301 kWh against the default's 1278 and 0.61290) and the windows' barrier from 1e-4 instead of 1e-3
    # (1042, but 0.61372 kWh: a worse local optimum)
    "ipopt-w200s175": {"solver": "ipopt", "window_s": 200.0, "stride_s": 175.0},
    "ipopt-wmu4": {"solver": "ipopt", "window_options": {"mu_init": 1e-4}},
    # the previous windows: 200 s every 150 s
    "ipopt-w200": {"solver": "ipopt", "window_s": 200.0, "stride_s": 150.0},
    # windowed at every length (also the 200 s piece)
    "ipopt-w100-always": {"solver": "ipopt", "direct_up_to_s": 0.0},
    # the method before the window retry and the warm-started, capped whole-trace solve: windows with the
    # full max_iter and no retry, the whole trace from the stitched primal plan only, up to max_iter
    "ipopt-before": {"solver": "ipopt", "window_max_iter": None, "warm_duals": False, "polish_max_iter": None},
    # every window started from the baseline's run (not from the previous plan's overlap)
    "ipopt-wguess-base": {"solver": "ipopt", "window_guess": "baseline"},
    "fatrop": {"solver": "fatrop"},                    # structure-exploiting interior point, same NLP and windows
    # one solve of the whole trace from the baseline's trajectory (the previous method; slow on long traces)
    "ipopt-direct": {"solver": "ipopt", "window_s": None},
    "ipopt-direct-adaptive": {"solver": "ipopt", "window_s": None,
                              "solver_options": {"mu_strategy": "adaptive", "mu_init": 0.1}},
}


def piece(config: str, seconds: float, start_s: float = 0.0):
    """(scenario, optimum controller built on ``seconds`` of the trace from ``start_s``, the piece's trace)."""
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import PerfectForecast
    from ecocacc.optimum.controller import OfflineOptimal
    from ecocacc.registry import CONTROLLER_TYPES
    from ecocacc.scenario import load_scenario
    from ecocacc.traces import TargetTrace

    sc = load_scenario(ROOT / "configs" / f"{config}.yaml")
    tr = sc.trace
    a = int(round(start_s / tr.ts_s))
    n = min(int(round(seconds / tr.ts_s)), tr.steps - a)
    tr = TargetTrace(tr.t_s[a:a + n + 1] - tr.t_s[a], tr.pos_m[a:a + n + 1] - tr.pos_m[a], tr.speed_mps[a:a + n + 1],
                     tr.ts_s, tr.source)
    base = sc.baseline
    bspec = sc.controllers[base]
    bctrl = CONTROLLER_TYPES[bspec.type][1](base, bspec, sc.preset, tr, sc)
    btraj = simulate(bctrl, tr, sc.preset, PerfectForecast(tr), sc.spec.target.initial_gap_m,
                     sc.spec.ego.initial_speed_mps)
    c = btraj.columns
    guess = {"speed_mps": c["ego_speed_mps"], "gap_m": c["gap_m"], "torque_Nm": c["motor_torque_Nm"][:-1],
             "brake_N": c["brake_force_N"][:-1]}
    name = next(k for k, s in sc.controllers.items() if s.type == "offline-optimal")
    ctrl = OfflineOptimal(name, sc.controllers[name], sc.preset, tr, sc.ts_s, guess=guess,
                          end_state=(float(c["ego_speed_mps"][-1]), float(c["gap_m"][-1])),
                          qss_params=getattr(sc, "qss_params", None))
    return sc, ctrl, tr


def solve(ctrl, tr, gap0_m: float, v0_mps: float, **kw):
    from ecocacc.optimum.nlp import solve_full_info

    s = ctrl.spec
    return solve_full_info(ctrl.model, tr.pos_m + gap0_m, tr.speed_mps, v0_mps, gap0_m, s.dv_max_mps,
                           s.tracking_margin_gap_m, s.tracking_margin_dv_mps, s.gap_penalty_J_per_m,
                           s.dv_penalty_J_per_mps, s.max_iter, s.tolerance, s.linear_solver, guess=ctrl.guess,
                           end_state=ctrl.end_state, **kw)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="udds,hwfet")
    ap.add_argument("--lengths", default="200,765,1370", help="trace seconds (cut at the trace's length)")
    ap.add_argument("--variants", default="ipopt", help=f"any of {', '.join(VARIANTS)}")
    ap.add_argument("--tiles", type=float, default=0.0, metavar="SECONDS",
                    help="also solve the cycle cut into pieces of SECONDS (each from rest of its own baseline) "
                         "and print their mean work per trace second: the work of short traces along the whole "
                         "cycle, not only its first piece, to compare the long solves with")
    args = ap.parse_args()
    lengths = [float(x) for x in args.lengths.split(",")]
    variants = args.variants.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} (cores {os.cpu_count()})")
    for cfg in args.configs.split(","):
        rows: dict[str, list] = {v: [] for v in variants}
        seen = set()
        for L in lengths:
            sc, ctrl, tr = piece(cfg, L)
            if tr.steps in seen:
                continue
            seen.add(tr.steps)
            for var in variants:
                rows[var].append(run_piece(cfg, var, sc, ctrl, tr))
        tiles: dict[str, list] = {v: [] for v in variants}
        if args.tiles:
            total = piece(cfg, 1e9)[2].duration_s
            starts = np.arange(0.0, total - 0.5 * args.tiles, args.tiles)
            for a in starts:
                sc, ctrl, tr = piece(cfg, args.tiles, a)
                for var in variants:
                    tiles[var].append(run_piece(cfg, var, sc, ctrl, tr, f"from {a:.0f} s"))
        for var, r in rows.items():
            per = [dt / dur for dur, dt, _ in r]
            work = [w / dur for dur, _, w in r]
            if len(per) > 1:
                print(f"{cfg:6s} {var:14s} longest/shortest piece, per trace second: time {per[-1] / per[0]:.2f}, "
                      f"iterations × intervals {work[-1] / max(work[0], 1):.2f}")
            if tiles[var]:
                t = tiles[var]
                tile_work = sum(w for _, _, w in t) / sum(d for d, _, _ in t)
                tile_time = sum(dt for _, dt, _ in t) / sum(d for d, _, _ in t)
                print(f"{cfg:6s} {var:14s} {len(t)} pieces of {args.tiles:g} s along the cycle: {tile_work:.0f} "
                      f"interval-it/trace-s, {1e3 * tile_time:.2f} ms/trace-s; longest piece / them: "
                      f"work {work[-1] / tile_work:.2f}, time {per[-1] / tile_time:.2f}")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")


def run_piece(cfg: str, var: str, sc, ctrl, tr, where: str = "") -> tuple[float, float, float]:
    """Solve one piece with one variant, print its row; (trace seconds, solve seconds, work)."""
    from ecocacc.optimum import nlp

    v0 = float(tr.speed_mps[0] if sc.spec.ego.initial_speed_mps is None else sc.spec.ego.initial_speed_mps)
    kw = dict(VARIANTS[var])
    saved = {k: getattr(nlp, k) for k in kw.get("_nlp", {})}
    for k, v in kw.pop("_nlp", {}).items():
        setattr(nlp, k, v)
    t0 = time.perf_counter()
    c0 = time.thread_time()
    plan = None
    try:
        plan = solve(ctrl, tr, sc.spec.target.initial_gap_m, v0, **kw)
        status, slack, cost = plan.status, plan.max_slack, plan.cost_J
        it = plan.iterations + plan.extra.get("window_iterations", 0)
        # load-independent work: iterations × intervals of every solve
        work = (plan.iterations * tr.steps + plan.extra.get("window_interval_iterations", 0)
                + plan.extra.get("coarse_interval_iterations", 0))
    except Exception as exc:  # noqa: BLE001 - a benchmark reports failures, it does not stop
        status, it, slack, cost = f"raised {type(exc).__name__}: {exc}"[:80], -1, float("nan"), float("nan")
        work = 0
    finally:
        for k, v in saved.items():
            setattr(nlp, k, v)
    dt = time.perf_counter() - t0
    # the thread's CPU and the forked window worker's (ecocacc.optimum.nlp, WINDOWS_NOTE)
    cpu = time.thread_time() - c0 + (plan.extra.get("window_child_cpu_s", 0.0) if plan is not None else 0.0)
    dur = tr.duration_s
    win = (f" ({plan.extra['windows']} windows {plan.extra['window_iterations']} it, "
           f"{plan.extra.get('window_retries', 0)} retried, whole {plan.iterations} it)"
           if plan is not None and "windows" in plan.extra else "")
    if plan is not None and "coarse_iterations" in plan.extra:
        win += f" after a coarse grid's {plan.extra['coarse_iterations']} it, {plan.extra['coarse_time_s']:.1f} s"
    print(f"{cfg:6s} {dur:6.0f} s {where:>11s} {var:14s} {status:24s} it {it:5d}{win}  {dt:8.2f} s  "
          f"thread CPU {cpu:7.2f} s  "
          f"{1e3 * dt / dur:7.2f} ms/trace-s  {work / dur:7.0f} interval-it/trace-s  energy {cost / 3.6e6:.6f} kWh  "
          f"slack {slack:.1e}  load {os.getloadavg()[0]:.2f}", flush=True)
    return dur, dt, work

if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
