"""The full-information optimum: one NLP over a whole target trace (CasADi + IPOPT).

The same controller model as the Eco-CACC (:mod:`ecocacc.controller_model`:
dynamics, stage energy, envelope rows; by default ``power_model: evaluator``,
the evaluator's own battery energy per step) and the Eco-CACC's constraints,
but with the whole future of the target known and no terminal costs (the
problem sees the end). By default it ends in a given end state (the
baseline's final speed and gap), so that its raw savings are savings at equal
end state and its evaluator energy is a bound for every controller that ends
there too.

* constraints: dmin ≤ gap ≤ dmax and |Δv| ≤ δ as L1 exact-penalty soft
  constraints (the MPC's slack handling; a converged solution with zero
  slack satisfies them hard), tightened by a tracking margin so that the
  closed loop, which tracks this plan through the plant, keeps them; the
  model's input bounds and envelope rows; 0 ≤ v ≤ vmax; optionally
  v_N = v_end and gap_N = gap_end.

Decision variables are vectors over the whole trace (speed, gap, the model's
inputs, two slacks); the model's step, stage energy and envelope rows are
CasADi functions mapped over all intervals, so the NLP is built in about a
second and its Jacobian and Hessian are banded; IPOPT factorises them with
MUMPS. Initial guess: a given trajectory (the runner passes the baseline's
closed-loop trajectory, which is feasible and close to the optimum's speed
profile), else the target-following trajectory (ego speed = target speed, gap
constant).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

D_SCALE = 10.0
COST_SCALE = 1.0e4
SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass
class FullInfoPlan:
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    cost_J: float
    """Model energy of the plan (stage costs only, no penalties)."""
    speed_mps: np.ndarray
    gap_m: np.ndarray
    torque_Nm: np.ndarray
    brake_N: np.ndarray
    max_slack: float
    message: str = ""
    extra: dict = field(default_factory=dict)
    inputs: np.ndarray | None = None


def solve_full_info(model, target_pos_m: np.ndarray, target_speed_mps: np.ndarray, v0_mps: float, gap0_m: float,
                    dv_max_mps: float, margin_gap_m: float, margin_dv_mps: float,
                    gap_penalty: float, dv_penalty: float, max_iter: int = 1000, tol: float = 1e-8,
                    linear_solver: str = "mumps", guess: dict | None = None,
                    end_state: tuple[float, float] | None = None) -> FullInfoPlan:
    """Solve the whole-trace NLP with ``model`` (a ControllerModel); never raises on solver failure.

    ``end_state``: (final speed m/s, final gap m) imposed as equalities, or None (free end).
    ``guess``: {speed_mps, gap_m, torque_Nm, brake_N} arrays (N+1, N+1, N, N).
    """
    import casadi as ca

    t0 = time.perf_counter()
    h = float(model.ts_s)
    p = model.vehicle
    P = np.asarray(target_pos_m, dtype=float)
    VT = np.asarray(target_speed_mps, dtype=float)
    N = len(P) - 1
    nu = model.nu
    dmin_m, dmax_m = model.dmin_m, model.dmax_m
    vs_, us_ = float(model.x_scale[0]), np.asarray(model.u_scale, float)

    v, d, vt0, vt1 = (ca.SX.sym(n) for n in ("v", "d", "vt0", "vt1"))
    u = ca.SX.sym("u", nu)
    x = ca.vertcat(v, 0.0)
    pk = ca.vertcat(d, vt0, vt1)
    # the controller model's step from s = 0: x1 = [v_next, distance travelled in the step]
    x1 = model.step(x, u, pk)
    e = model.stage_energy(x, u, pk)
    nh = len(model.lbh)
    hrow = model.path(x, u, pk) if nh else ca.SX(0, 1)
    stage = ca.Function("stage", [v, d, u, vt0, vt1], [x1[0], x1[1], e, hrow]).map(N, "serial")

    Vh = ca.MX.sym("V", N + 1)
    Dh = ca.MX.sym("D", N + 1)
    Uh = ca.MX.sym("U", nu, N)
    SG = ca.MX.sym("SG", N)
    SV = ca.MX.sym("SV", N)
    Vv, Dv = Vh * vs_, Dh * D_SCALE
    Uv = Uh * ca.DM(us_)
    vn, dsn, en, hn = stage(Vv[:-1].T, Dv[:-1].T, Uv, VT[:-1][None, :], VT[1:][None, :])
    dP = np.diff(P)
    g_dyn_v = (Vv[1:] - vn.T) / vs_
    g_dyn_d = (Dv[1:] - (Dv[:-1] + dP - dsn.T)) / D_SCALE
    dvv = VT[1:] - Vv[1:]
    g_glo = Dv[1:] + SG
    g_ghi = Dv[1:] - SG
    g_dlo = dvv + SV
    g_dhi = dvv - SV
    energy = ca.sum2(en)
    obj = energy / COST_SCALE + (gap_penalty * ca.sum1(SG) + dv_penalty * ca.sum1(SV)) / COST_SCALE
    z = ca.vertcat(Vh, Dh, ca.vec(Uh), SG, SV)
    rows = [g_dyn_v, g_dyn_d]
    inf = np.inf
    lbg_parts, ubg_parts = [np.zeros(N), np.zeros(N)], [np.zeros(N), np.zeros(N)]
    if nh:
        hs = np.asarray(model.h_scale, float)
        rows.append(ca.vec(hn / ca.DM(hs)))
        lbg_parts.append(np.tile(model.lbh / hs, N))
        ubg_parts.append(np.tile(model.ubh / hs, N))
    rows += [g_glo, g_ghi, g_dlo, g_dhi]
    dlo, dhi = dmin_m + margin_gap_m, dmax_m - margin_gap_m
    dvm = dv_max_mps - margin_dv_mps
    lbg_parts += [np.full(N, dlo), np.full(N, -inf), np.full(N, -dvm), np.full(N, -inf)]
    ubg_parts += [np.full(N, inf), np.full(N, dhi), np.full(N, inf), np.full(N, dvm)]
    g = ca.vertcat(*rows)
    lbg, ubg = np.concatenate(lbg_parts), np.concatenate(ubg_parts)
    iv, idd = np.arange(N + 1), N + 1 + np.arange(N + 1)
    iu = 2 * N + 2 + np.arange(nu * N)
    lbx = np.full(len(iu) + 2 * N + 2 + 2 * N, -inf)
    ubx = np.full_like(lbx, inf)
    lbx[iv], ubx[iv] = model.lbx[0] / vs_, model.ubx[0] / vs_
    lbx[iu] = np.tile(model.lbu / us_, N)
    ubx[iu] = np.tile(model.ubu / us_, N)
    isl = 2 * N + 2 + nu * N + np.arange(2 * N)
    lbx[isl] = 0.0
    lbx[0] = ubx[0] = v0_mps / vs_
    lbx[N + 1] = ubx[N + 1] = gap0_m / D_SCALE
    if end_state is not None:
        v_end, gap_end = float(end_state[0]), float(np.clip(end_state[1], dlo, dhi))
        lbx[N] = ubx[N] = min(max(v_end, 0.0), model.ubx[0]) / vs_
        lbx[2 * N + 1] = ubx[2 * N + 1] = gap_end / D_SCALE
    # initial guess
    if guess is None:
        vg = VT.copy()
        vg[0] = v0_mps
        dg = np.full(N + 1, gap0_m)
        acc = np.diff(vg) / h
        cruise = model.cruise_input(vg[:-1], np.clip(dg[:-1], dmin_m, dmax_m)).reshape(N, nu)
        f_cruise = model.input_force_N(cruise.T) if nu > 1 else cruise[:, 0]
        f_req = p.mass_kg * acc + np.asarray(f_cruise, float).ravel()
        k = p.gear_ratio / p.wheel_radius_m
        tq = np.clip(f_req / k, -p.motor_torque_max_Nm, p.motor_torque_max_Nm)
        br = np.clip(tq * k - f_req, 0.0, p.brake_force_max_N)
        ug = model.input_from_command(tq, br).reshape(N, nu)
    else:
        vg, dg = (np.asarray(guess[k], dtype=float) for k in ("speed_mps", "gap_m"))
        ug = model.input_from_command(np.asarray(guess["torque_Nm"], float),
                                      np.asarray(guess["brake_N"], float)).reshape(N, nu)
    if end_state is not None:
        dg = dg.copy()
        vg = vg.copy()
        vg[-1], dg[-1] = lbx[N] * vs_, lbx[2 * N + 1] * D_SCALE
    x0 = np.concatenate([vg / vs_, dg / D_SCALE, (ug / us_).ravel(), np.zeros(2 * N)])
    x0 = np.clip(x0, lbx, ubx)
    nlp = {"x": z, "f": obj, "g": g}
    opts = {"print_time": False, "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "linear_solver": linear_solver, "max_iter": max_iter,
                      "tol": tol, "acceptable_tol": 1e-6, "mu_strategy": "adaptive"}}
    t_build0 = time.perf_counter()
    solver = ca.nlpsol("full_info", "ipopt", nlp, opts)
    t_build = time.perf_counter() - t_build0
    try:
        res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError as exc:  # pragma: no cover - error_on_fail is False
        nanu = np.full(N, np.nan)
        return FullInfoPlan(False, "exception", 0, time.perf_counter() - t0, float("nan"), vg, dg, nanu, nanu,
                            float("nan"), f"IPOPT raised: {exc}")
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    xs = np.asarray(res["x"]).ravel()
    vs = xs[iv] * vs_
    gs = xs[idd] * D_SCALE
    us = xs[iu].reshape(N, nu) * us_
    sg = xs[isl[:N]]
    sv = xs[isl[N:]]
    torque, brake = model.commands(vs, us)
    max_slack = float(max(sg.max(initial=0.0), sv.max(initial=0.0)))
    e_fn = ca.Function("energy", [z], [energy])
    cost = float(e_fn(xs))
    ok = status in SUCCESS and np.all(np.isfinite(xs))
    elapsed = time.perf_counter() - t0
    return FullInfoPlan(ok, status, int(stats.get("iter_count", -1)), elapsed, cost, vs, gs, torque, brake,
                        max_slack,
                        f"IPOPT {status}, {stats.get('iter_count', '?')} iterations, {elapsed:.1f} s "
                        f"(build {t_build:.1f} s), {N} intervals, {len(xs)} variables",
                        extra={"build_time_s": t_build, "intervals": N, "variables": int(len(xs))}, inputs=us)
