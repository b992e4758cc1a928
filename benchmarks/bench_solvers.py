"""Benchmark the Eco-CACC solver options on one scenario (default: highway 1).

Not a test: it measures wall-clock time. For every horizon (default N = 50, 100, 200) every
solver runs the same closed loop in the same process, one after the other, and the table
reports per-step time of the whole controller step (wall median / p95 / p99 / max, thread
CPU median and its ratio to IPOPT's at the same horizon), iterations, fallback and
infeasible steps, RTI steps replaced by IPOPT, and the closed-loop energy by the
controller's power model with its difference to IPOPT's (and the difference of the evaluator's
battery energy, `dE ev`); the load average before and
after is printed (the machine may be shared: compare ratios, not absolute times).

    PYTHONPATH=. python benchmarks/bench_solvers.py [configs/highway1.yaml] [--solvers rti,ipopt,...]
        [--horizons 5,10,20] [--controller eco] [--steps N] [--initial-gap M] [--save DIR]
"""

from __future__ import annotations

import argparse
import os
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
from ecocacc.qss import evaluate  # noqa: E402
from ecocacc.registry import CONTROLLER_TYPES  # noqa: E402
from ecocacc.runner import controller_model  # noqa: E402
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
    ap.add_argument("--solvers", default=",".join(SOLVERS),
                    help="comma-separated; rti variants: rti:conic, rti:fullstep, rti:reit=0 (no extra iteration), rti:reit=2, rti:reitlong=1, rti:watchdog, rti:hpipm, rti:noshift, rti:riccati, rti:active, rti:as.accept_stat=1, rti:accept=1e-4, rti:it=8, rti:mode=speed_abs, rti:cond=34, rti:nocse, "
                    "joined with '+' (rti:conic+noshift)")
    ap.add_argument("--steps", type=int, default=None, help="Only the first STEPS steps of the trace")
    ap.add_argument("--jit", action="store_true", help="Also run every solver with jit: true (gcc, slow build)")
    ap.add_argument("--initial-gap", type=float, default=None,
                    help="Initial gap in m instead of the scenario's (a perturbed run: one run's spread is 0.1-0.2 %% on udds)")
    ap.add_argument("--save", default=None, metavar="DIR",
                    help="Write each run's closed loop (time, speeds, gap, commanded torque, per-step model energy J) to "
                    "DIR/<scenario>-<solver>-N<N>-gap<M>.npz, to compare runs step by step")
    ap.add_argument("--horizons", default="5,10,20", help="Horizons in seconds (default 5,10,20: N = 50, 100, 200)")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()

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
    solvers = args.solvers.split(",")
    if "ipopt" in solvers:   # the reference first, so every ratio is against a run of this process
        solvers = ["ipopt"] + [s for s in solvers if s != "ipopt"]
    variants = [(sv, False) for sv in solvers]
    if args.jit:
        variants += [(sv, True) for sv in solvers if sv != "rti"]
    variants = [(float(h), sv, jit) for h in args.horizons.split(",") for sv, jit in variants]
    print(f"{sc.name}, controller {name}, {trace.steps} steps of Ts = {sc.ts_s} s, forecast {sc.spec.forecast.type}; "
          "times in ms per whole controller step; x cpu (thread-CPU median ratio) and dE vs ipopt at the same N")
    hdr = (f"{'N':>4s} {'solver':12s} {'build s':>7s} {'wall med':>8s} {'p95':>7s} {'p99':>7s} {'max':>7s} "
           f"{'cpu med':>7s} {'x cpu':>6s} {'x wall':>6s} {'it med':>6s} {'fallbk':>6s} {'infeas':>6s} {'rti->ip':>7s} "
           f"{'energy kWh':>10s} {'dE %':>8s} {'dE ev %':>8s} {'min gap':>7s} {'max|dv|':>7s}")
    print(hdr)
    print("-" * len(hdr), flush=True)
    for horizon, solver, jit in variants:
        label = solver + ("+jit" if jit else "")
        # rti:riccati = the C step with the Riccati IPM instead of HPIPM for the shifted QP (rti.QP_SOLVER; rti:accept=x
        # its accept_stat); rti:hpipm = HPIPM (the default);
        # rti:noshift = the RTI without its curvature shift; rti:conic = CasADi's conic('hpipm') instead of the C
        # step; rti:hard = the C step with the slacks as QP inputs; rti:it=8 / rti:mode=speed_abs = HPIPM options of the (shifted) step; variants joined by '+'
        solver, _, variant = solver.partition(":")
        spec = base_spec.replace(solver=solver, jit=jit, horizon_s=horizon)
        t_build = time.perf_counter()
        from ecocacc.mpc import rti as rti_module
        saved = {k: getattr(rti_module, k) for k in ("CURVATURE_SHIFT", "QP_INTERFACE", "HPIPM_OPTIONS_SHIFTED",
                                                      "HPIPM_OPTIONS", "HPIPM_SOFT", "HPIPM_BOX_ALL", "QP_SOLVER",
                                                      "RICCATI_OPTIONS", "STAGE_FUNCTION_OPTIONS", "LINESEARCH",
                                                      "ACTIVE_OPTIONS", "REITERATE_MAX", "REITERATE_WHEN", "WATCHDOG")}
        opts = dict(rti_module.HPIPM_OPTIONS_SHIFTED)
        for v in filter(None, variant.split("+")):
            if v == "noshift":
                rti_module.CURVATURE_SHIFT = False
            elif v == "fullstep":   # every step taken in full: no line search on the merit (rti.py LINESEARCH_NOTE)
                rti_module.LINESEARCH = False
            elif v.startswith("reit"):   # rti:reit=K / rti:reitlong=K: up to K more SQP iterations after a shortened /
                # non-descent step (reitlong: after every searched step); rti.py REITERATE_NOTE
                rti_module.REITERATE_WHEN = "long" if v.startswith("reitlong") else "shortened"
                rti_module.REITERATE_MAX = int(v.partition("=")[2] or 1)
            elif v == "watchdog":   # a shortened step replaced by the full step + one iteration if the merit fell
                rti_module.WATCHDOG = True
            elif v == "conic":
                rti_module.QP_INTERFACE = "conic"
            elif v == "hpipm":  # the C step with HPIPM for the shifted QP (the default, rti.QP_SOLVER)
                rti_module.QP_SOLVER = "hpipm"
            elif v == "riccati":  # the C step with the Riccati IPM for the shifted QP (rti.py RICCATI_NOTE)
                rti_module.QP_SOLVER = "riccati"
            elif v == "active":  # the C step with the active-set solver for the shifted QP (rti.py ACTIVE_NOTE)
                rti_module.QP_SOLVER = "active"
            elif v.startswith("as."):   # the active-set solver with this option (rti.ACTIVE_OPTIONS), e.g. rti:as.tail=0
                key, _, val = v[3:].partition("=")
                if key not in rti_module.ACTIVE_OPTIONS:
                    raise SystemExit(f"unknown active-set option {key!r} in {label!r}")
                rti_module.QP_SOLVER = "active"
                rti_module.ACTIVE_OPTIONS = {**rti_module.ACTIVE_OPTIONS, key: float(val)}
            elif v == "hard":   # the C step with the slacks as QP inputs (no HPIPM soft constraints)
                rti_module.HPIPM_SOFT = False
            elif v == "soft":   # the C step with HPIPM's soft constraints for the slacks
                rti_module.HPIPM_SOFT = True
            elif v == "nocse":  # the stage functions without common-subexpression elimination (rti.py STAGE_NOTE)
                rti_module.STAGE_FUNCTION_OPTIONS = {"cse": False}
            elif v == "prune":  # the C step boxing only the variables with a finite bound
                rti_module.HPIPM_BOX_ALL = False
            elif v.split("=")[0] in ("accept", "mu0", "iter_max", "tol_stat", "tol_comp"):
                # the Riccati IPM with this option (rti.RICCATI_OPTIONS, RICCATI_NOTE), e.g. rti:tol_comp=1e-8;
                # accept=x is its accept_stat (its step goes to HPIPM above this stationarity)
                key, _, val = v.partition("=")
                key = {"accept": "accept_stat"}.get(key, key)
                rti_module.QP_SOLVER = "riccati"
                rti_module.RICCATI_OPTIONS = {**rti_module.RICCATI_OPTIONS, key: float(val)}
            elif v.startswith("it="):
                opts["iter_max"] = int(v[3:])
            elif v.startswith("mode="):
                opts["mode"] = v[5:]
            elif v.startswith("cond="):   # HPIPM's partial condensing of the shifted QP into this many blocks (0: none;
                # the condensing by the classical Riccati algorithm: the square-root one needs positive definite blocks)
                opts["part_cond"] = int(v[5:])
                opts["part_cond_ric_alg"] = 0
            else:
                raise SystemExit(f"unknown solver variant {v!r} in {label!r}")
        rti_module.HPIPM_OPTIONS_SHIFTED = opts
        try:
            ctrl = factory(f"{name}-{label}", spec, sc.preset, trace, sc)
        finally:
            for k, val in saved.items():
                setattr(rti_module, k, val)
        t_build = time.perf_counter() - t_build
        cpu = []
        step = ctrl.step

        def timed_step(t, obs, step=step, cpu=cpu):
            cmd = step(t, obs)
            cpu.append(cmd.extra.get("cpu_time_s", np.nan))
            return cmd

        ctrl.step = timed_step
        gap0 = sc.spec.target.initial_gap_m if args.initial_gap is None else args.initial_gap
        traj = simulate(ctrl, trace, sc.preset, forecast, gap0, sc.spec.ego.initial_speed_mps)
        s = kinematic_summary(traj, controller_model(ctrl))   # energy by the controller's own power model
        c = traj.columns
        ev = evaluate(np.maximum(c["ego_speed_mps"], 0.0), c["gap_m"], sc.ts_s, sc.preset, getattr(sc, "qss_params", None))
        if args.save:
            Path(args.save).mkdir(parents=True, exist_ok=True)
            np.savez(Path(args.save) / f"{sc.name}-{label.replace(':', '_')}-N{ctrl.horizon_steps}-gap{gap0:g}.npz",
                     t_s=c["t_s"], ego_speed_mps=c["ego_speed_mps"], target_speed_mps=c["target_speed_mps"],
                     gap_m=c["gap_m"], commanded_torque_Nm=c["commanded_torque_Nm"],
                     energy_J=np.asarray(controller_model(ctrl).trajectory_energy_J(c), float), cpu_ms=1e3 * np.asarray(cpu),
                     solver_status=c["solver_status"])
        it = traj.columns["iterations"][:-1]
        cpu_ms = 1e3 * np.asarray(cpu)
        solve_ms = traj.columns["solve_time_s"][:-1] * 1e3
        extra = ctrl.summary_extra() if hasattr(ctrl, "summary_extra") else {}
        rows.append({"solver": label, "N": ctrl.horizon_steps, "build_s": t_build, "median": s["solve_ms_median"],
                     "p95": s["solve_ms_p95"], "p99": float(np.percentile(solve_ms, 99)),
                     "max": s["solve_ms_max"], "rti_fb": extra.get("rti_fallback_steps"), "cpu_med": float(np.median(cpu_ms)), "cpu_p95": float(np.percentile(cpu_ms, 95)),
                     "it_med": float(np.median(it)), "it_max": int(it.max()),
                     "fallback": s["fallback_steps"], "infeasible": s["infeasible_steps"],
                     "energy_kWh": s["model_energy_kWh"], "eval_kWh": ev.totals["energy_kWh"], "min_gap": s["min_gap_m"], "max_dv": s["max_abs_dv_mps"],
                     "collision": s["collision"]})
        print(f"  done N={ctrl.horizon_steps} {label}: {traj.steps} steps, {traj.wall_time_s:.1f} s", file=sys.stderr)
        r = rows[-1]
        ref = next((q for q in rows if q["solver"] == "ipopt" and q["N"] == r["N"]), r)
        de = 100.0 * (r["energy_kWh"] - ref["energy_kWh"]) / abs(ref["energy_kWh"])
        de_ev = 100.0 * (r["eval_kWh"] - ref["eval_kWh"]) / abs(ref["eval_kWh"])
        fb = "-" if r["rti_fb"] is None else str(r["rti_fb"])
        print(f"{r['N']:4d} {r['solver']:12s} {r['build_s']:7.2f} {r['median']:8.2f} {r['p95']:7.2f} {r['p99']:7.2f} "
              f"{r['max']:7.1f} {r['cpu_med']:7.2f} {r['cpu_med'] / ref['cpu_med']:6.3f} "
              f"{r['median'] / ref['median']:6.3f} {r['it_med']:6.1f} {r['fallback']:6d} {r['infeasible']:6d} {fb:>7s} "
              f"{r['energy_kWh']:10.6f} {de:+8.4f} {de_ev:+8.4f} {r['min_gap']:7.3f} {r['max_dv']:7.3f}"
              + ("  COLLISION" if r["collision"] else ""), flush=True)
        if any(k.startswith("rti_") for k in extra):
            print("     " + ", ".join(f"{k} {v}" for k, v in extra.items()), flush=True)
        dtq = np.diff(np.nan_to_num(c["commanded_torque_Nm"][:-1]))
        jumps = int(np.sum((np.abs(dtq[:-1]) > 200.0) & (np.abs(dtq[1:]) > 200.0) & (dtq[:-1] * dtq[1:] < 0)))
        print(f"     thread CPU per step median {np.median(cpu_ms):.3f} mean {np.mean(cpu_ms):.3f} ms, total "
              f"{np.sum(cpu_ms) / 1e3:.1f} s; closed loop {traj.wall_time_s:.1f} s wall; torque variation "
              f"{np.abs(dtq).sum():.0f} N·m, chatter jumps {jumps} (successive changes > 200 N·m, opposite signs)",
              flush=True)
        c_steps = getattr(getattr(ctrl, "rti", None), "_c_steps", None)
        if c_steps and c_steps[0].ipm_stats["solved"] + c_steps[0].ipm_stats["to_hpipm"]:
            st = c_steps[0].ipm_stats   # the shifted QPs: by the Riccati IPM, or HPIPM (IPM failed / step rejected)
            print(f"     Riccati IPM: {st['solved'] - st['rejected']} QPs, to HPIPM {st['to_hpipm']} (IPM failed) + "
                  f"{st['rejected']} (step above accept_stat)", flush=True)
    load1 = os.getloadavg()
    print(f"load average (1, 5, 15 min) before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after: {load1[0]:.2f} "
          f"{load1[1]:.2f} {load1[2]:.2f} on {os.cpu_count()} CPUs (wall times include waiting for a CPU; cpu = thread "
          "CPU time of the controller step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
