"""Where the time of one RTI step goes (thread CPU, median over repeated calls on one step's data).

Not a test. Runs the scenario's Eco-CACC (``solver: rti``) closed loop for ``--steps`` steps, then
times, on the data of the last step: the whole step (the C step of hpipm_shim.c with its own timers per part,
and the same step through CasADi's graph with conic('hpipm')), the stage functions
mapped over the horizon (QP data: Hessian blocks, gradients, Jacobians), the KKT-check functions
mapped over the horizon, and the HPIPM QP alone (with the step's QP data), for the configured
HPIPM options and a few alternatives (iterations, mode), each with its distance to a tightly solved
QP (‖Δx‖∞, scaled units); with the curvature shift (rti.py SHIFT_NOTE) the unshifted retry step and
the shifted QP as well (same solution, so the same reference). Last, the controller step's thread-CPU
median over the run's RTI steps, whose difference to the compiled call is the Python around it, and the same paired per
step (each step's thread CPU minus that of its own C call, timed in the closed loop).

    PYTHONPATH=. python benchmarks/bench_rti_parts.py [configs/highway1.yaml] [--steps 150]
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
sys.path.insert(0, str(ROOT / "benchmarks"))

import casadi as ca  # noqa: E402

from bench_solvers import _truncate  # noqa: E402
from ecocacc.closedloop import simulate  # noqa: E402
from ecocacc.forecast import make_forecast  # noqa: E402
from ecocacc.mpc import rti as rti_module  # noqa: E402
from ecocacc.registry import CONTROLLER_TYPES  # noqa: E402
from ecocacc.scenario import load_scenario  # noqa: E402


def cpu_ms(f, n=200) -> float:
    f()
    t = []
    for _ in range(n):
        t0 = time.thread_time()
        f()
        t.append(time.thread_time() - t0)
    return 1e3 * float(np.median(t))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "configs" / "highway1.yaml"))
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--cond", default="50,34,25",
                    help="comma-separated block counts of HPIPM's partial condensing for the main step (rti:cond=N2)")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    sc = load_scenario(args.scenario)
    name = next(n for n, s in sc.controllers.items() if s.type == "eco-cacc")
    trace = _truncate(sc.trace, args.steps)
    _, factory = CONTROLLER_TYPES["eco-cacc"]
    ctrl = factory(name, sc.controllers[name].replace(solver="rti"), sc.preset, trace, sc)
    cpu_steps, cpu_calls, paired = [], [], []
    step = ctrl.step
    c_call = ctrl.rti._eval

    def timed_call():   # the step's main C call (or graph call), thread CPU, to pair with its controller step
        c0 = time.thread_time()
        try:
            return c_call()
        finally:
            cpu_calls.append(time.thread_time() - c0)

    def timed_step(t, obs):
        cpu_calls.clear()
        cmd = step(t, obs)
        if cmd.extra.get("solver_status") == "rti":
            cpu_steps.append(cmd.extra["cpu_time_s"])
            if len(cpu_calls) == 1:   # steps with a retry excluded
                paired.append(cmd.extra["cpu_time_s"] - cpu_calls[0])
        return cmd

    ctrl.step = timed_step
    ctrl.rti._eval = timed_call
    simulate(ctrl, trace, sc.preset, make_forecast(sc.spec.forecast.type, trace), sc.spec.target.initial_gap_m,
             sc.spec.ego.initial_speed_mps)
    rti = ctrl.rti
    rti._eval = c_call
    N, nst, nx, ngs = rti.N, rti.nst, rti.nx, rti.ngs
    w, lam, p, v0 = rti._w_in.copy(), rti._lam_in.copy(), rti._p.copy(), float(rti._v0[0])
    Z = w[:N * nst].reshape(N, nst).T
    X1 = np.hstack([Z[:nx, 1:], w[N * nst:, None]])
    P = np.vstack([p[:N], p[N + 1:2 * N + 1], p[N + 2:]])
    sargs = [Z[:nx], Z[nx:], X1, P, p[1:N + 1][None, :], lam.reshape(N, ngs).T]
    stage_map, kkt_map = rti.stage_fun.map(N, "serial"), rti.stage_kkt_fun.map(N, "serial")
    rti.step_fun   # the CasADi graphs (and their QP parts) are built on first use
    parts = rti._qp_parts
    plain = "ecocacc_rti_step_plain" if "ecocacc_rti_step_plain" in parts else "ecocacc_rti_step"
    qpdata, qpsol, qp_opts = parts[plain]                 # the unshifted QP
    d = qpdata(w=w, lam=lam, p=p, v0=v0)
    qa = {k: d[k] for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")}
    tight = dict(qp_opts, hpipm={"mode": "robust", "iter_max": 100, "warm_start": 0, "res_g_max": 1e-10,
                                 "res_b_max": 1e-10, "res_d_max": 1e-10, "res_m_max": 1e-10})
    sp = {"h": d["h"].sparsity(), "a": d["a"].sparsity()}
    ref = ca.conic("ref", "hpipm", sp, tight)(**qa)["x"]
    print(f"{sc.name}: N = {N}, data of step {args.steps}; thread-CPU ms per call (median of 200); "
          f"curvature shift {'on' if rti.shifted else 'off'}")
    rti._w_in[:], rti._lam_in[:] = w, lam
    t_step = cpu_ms(rti._eval)
    print(f"  whole RTI step (one call)       {t_step:7.3f}   ({'C step, hpipm_shim.c' if rti.direct else 'CasADi graph'})")
    if rti.direct:   # the C step's own timers (thread CPU), median over 200 calls, and HPIPM's iterations
        soft = rti_module.HPIPM_SOFT
        labels = ("main (shifted" + (", soft)" if soft else ")"), "unshifted (robust)", "convex (robust)",
                  "shifted, slacks as inputs")
        bufs = (rti._w_in, rti._lam_in, rti._p, rti._v0, rti.w_out.copy(), rti.lam_out.copy(), rti.info.copy(),
                rti.grad_lagrangian.copy())
        steps = list(zip(labels, rti._c_steps))
        if rti.shifted:   # the main step with the other QP solvers side by side (rti.QP_SOLVER)
            for other in ("active", "riccati", "hpipm"):
                if other == rti_module.QP_SOLVER:
                    continue
                steps.insert(1, (f"main, QP by {other}", rti.c_step_variant(
                    rti_module.HPIPM_OPTIONS_SHIFTED, rti_module.RICCATI_OPTIONS if other == "riccati" else None,
                    active_options=rti_module.ACTIVE_OPTIONS if other == "active" else None)))
            for n2 in (int(a) for a in args.cond.split(",") if a.strip()):   # HPIPM on the partially condensed QP
                steps.insert(2, (f"main, {n2} blocks (cond)", rti.c_step_variant(
                    dict(rti_module.HPIPM_OPTIONS_SHIFTED, part_cond=n2, part_cond_ric_alg=0))))
        for label, c_step in steps:
            if c_step is None:
                continue
            ev = c_step.bind(*bufs)
            tparts, its = [], []
            for _ in range(200):
                ev()
                tparts.append(c_step.part_times)
                its.append(c_step.iterations)
            pm = 1e3 * np.median(tparts, axis=0)
            st, sa = c_step.ipm_stats, c_step.active_stats
            qp = ("active set" if sa["last_by_active"] else "Riccati IPM" if st["last_by_ipm"] else
                  "HPIPM" + (" (IPM failed)" if st["to_hpipm"] else "") + (" (active set failed)" if sa["handed_on"] else "")
                  + (" (step rejected)" if st["rejected"] else ""))
            print(f"    C {label:28s}: stage functions + shift {pm[0]:.3f}, QP blocks {pm[1]:.3f}, {qp} "
                  f"{pm[2]:.3f} ({int(np.median(its))} iterations, {1e3 * pm[2] / max(np.median(its), 1):.0f} us "
                  f"each), correction + KKT {pm[3]:.3f}, new iterate's stationarity {bufs[6][1]:.1e}")
        rti._w_in[:], rti._lam_in[:] = w, lam
    if rti.shifted:
        print(f"  whole step retry (unshifted)    {cpu_ms(rti._eval_p):7.3f}"
              + ("   (C: shifted with the slacks as inputs first)" if rti.direct and rti_module.HPIPM_SOFT else ""))
    if rti.direct:   # the same step through CasADi's graph (conic('hpipm'), allocation per call)
        buf, ev = rti.step_fun.buffer()
        outs = [np.zeros(a.size) for a in (rti.w_out, rti.lam_out, rti.info, rti.grad_lagrangian)]
        for i, a in enumerate((rti._w_in, rti._lam_in, rti._p, rti._v0)):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            buf.set_res(i, memoryview(a))
        print(f"  same step, CasADi graph (conic) {cpu_ms(ev):7.3f}")
    print(f"  stage functions, mapped (QP data){cpu_ms(lambda: stage_map(*sargs)):7.3f}")
    print(f"  KKT-check functions, mapped     {cpu_ms(lambda: kkt_map(*sargs)):7.3f}")
    print(f"  QP data (stage map + assembly)  {cpu_ms(lambda: qpdata(w=w, lam=lam, p=p, v0=v0)):7.3f}")
    qps = [("unshifted", qa, [("configured", dict(rti_module.HPIPM_OPTIONS))] + [
        (f"{mode}, {it} it", {"mode": mode, "iter_max": it, "warm_start": 0})     # HPIPM's mode defaults
        for mode, it in (("robust", 15), ("speed", 15), ("speed_abs", 15))])]
    if rti.shifted:
        ds = parts["ecocacc_rti_step"][0](w=w, lam=lam, p=p, v0=v0)
        qs = {k: ds[k] for k in qa}
        qps.append(("shifted", qs, [("configured", dict(rti_module.HPIPM_OPTIONS_SHIFTED))] + [
            (f"{mode}, {it} it", {"mode": mode, "iter_max": it, "warm_start": 0})
            for mode, it in (("speed", 8), ("speed", 10), ("speed", 15), ("speed_abs", 15), ("robust", 15))]))
    for qlabel, data, variants in qps:
        for label, hp in variants:
            q = ca.conic("q", "hpipm", sp, dict(qp_opts, hpipm=hp))
            dx = float(ca.norm_inf(q(**data)["x"] - ref))
            t = cpu_ms(lambda q=q, data=data: q(**data))
            st = q.stats()
            print(f"  QP alone, {qlabel:9s} {label:14s} {t:7.3f}   iterations {st.get('iter_count')}, status "
                  f"{st.get('return_status')}, |dx - tight| {dx:.1e}   ({hp})")
    c = 1e3 * np.asarray(cpu_steps)
    print(f"  controller step in the closed loop (RTI steps): thread-CPU median {np.median(c):.3f}, so Python "
          f"and the safety monitor around the call ~{np.median(c) - t_step:.3f}")
    pc = 1e3 * np.asarray(paired)
    print(f"  the same paired per step (controller step minus its C call, {len(pc)} steps without a retry): median "
          f"{np.median(pc):.3f}, mean {np.mean(pc):.3f}")
    load1 = os.getloadavg()
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
