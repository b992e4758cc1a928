"""Direct transcription with CasADi and IPOPT (thesis §5.4, YALMIP there).

N intervals of length h = tf/N with piecewise-constant inputs, one RK4 step
per interval (exact without air drag: the speed is then linear and the
position quadratic within an interval, and the power integrand is linear in
v). The sign-dependent efficiency η^sign(T) of eq. 5.11 is made smooth by
splitting the torque into a driving part Tp ∈ [0, Tmax] and a regenerating
magnitude Tn ∈ [0, −Tmin], T = Tp − Tn, with the wheel force
traction(Tp)·η − traction(Tn)/η and the power model evaluated as
``P(Tp) + P(−Tn)`` minus the constant terms once. At Tp·Tn = 0 this is the
exact model; using both at once is strictly more expensive than the single
torque giving the same force (for v ≥ 0), so the optimum does not mix —
the solver reports the largest Tp·Tn it left, and the cost stated is
recomputed on the net torque T.

With ``air_drag`` the term ½ρ·Af·cd0·v² (no slipstream: the car is alone)
enters the dynamics; RK4 is then an approximation of order h⁴.

CasADi is imported lazily, so the rest of the tool loads without it.
"""

from __future__ import annotations

import time

import numpy as np

from ..powertrain import motor_power_model_W
from ..vehicle import aero_drag_force_N, motor_speed_radps, rk4_step, rolling_resistance_N, traction_force_N
from .problem import NlpSpec, OfflineProblem
from .result import OfflineSolution, failed


def _rhs(problem: OfflineProblem, v, tp, tn, fb):
    """(dv/dt, power W) for split torque; works on CasADi symbols."""
    p = problem.vehicle
    eta = problem.eta
    force = traction_force_N(tp, p) * eta - traction_force_N(tn, p) / eta - fb
    if problem.spec.rolling_resistance:
        force = force - rolling_resistance_N(p)
    if problem.air_drag:
        force = force - aero_drag_force_N(v, p.cd0, p)
    w = motor_speed_radps(v, p)
    pm = problem.power
    power = motor_power_model_W(tp, w, pm) + motor_power_model_W(-tn, w, pm) - (pm.b0 * w + pm.b0p)
    return force / p.mass_kg, power


def solve_nlp(problem: OfflineProblem, spec: NlpSpec = NlpSpec(), initial=None) -> OfflineSolution:
    """Solve the offline problem; never raises on solver failure (status recorded)."""
    method = "nlp_drag" if problem.air_drag else "nlp"
    t_start = time.perf_counter()
    try:
        import casadi as ca
    except ImportError as exc:  # pragma: no cover - casadi is a dependency
        return failed(method, f"casadi not available: {exc}")
    N = spec.intervals
    tf = problem.spec.duration_s
    sf = problem.spec.distance_m
    h = tf / N
    opti = ca.Opti()
    V = opti.variable(N + 1)
    S = opti.variable(N + 1)
    TP = opti.variable(N)
    TN = opti.variable(N)
    FB = opti.variable(N)
    cost = 0
    # One RK4 step as a CasADi function, mapped over the intervals (sparse, vectorised).
    v, s, tp, tn, fb = (ca.SX.sym(n) for n in ("v", "s", "tp", "tn", "fb"))

    def f(_t, y):
        a, pw = _rhs(problem, y[0], tp, tn, fb)
        return a, y[0], pw

    v_next, s_next, e_step = rk4_step(f, 0.0, (v, s, 0.0), h)
    step = ca.Function("step", [v, s, tp, tn, fb], [v_next, s_next, e_step]).map(N)
    vn, sn, en = step(V[:-1].T, S[:-1].T, TP.T, TN.T, FB.T)
    opti.subject_to(V[1:] == vn.T)
    opti.subject_to(S[1:] == sn.T)
    cost = ca.sum2(en)
    tmax, tmin = problem.torque_max_Nm, problem.torque_min_Nm
    opti.subject_to(opti.bounded(0, TP, tmax))
    opti.subject_to(opti.bounded(0, TN, -tmin))
    opti.subject_to(opti.bounded(0, FB, problem.vehicle.brake_force_max_N))
    opti.subject_to(V >= 0)
    opti.subject_to(V[0] == problem.spec.initial_speed_mps)
    opti.subject_to(S[0] == 0)
    opti.subject_to(V[-1] == problem.spec.final_speed_mps)
    opti.subject_to(S[-1] == sf)
    opti.minimize(cost / 1e5)  # scaled: costs are ~1e5 J
    # Initial guess: a given trajectory, or a trapezoid-free sine-shaped speed profile.
    t_grid = np.linspace(0, tf, N + 1)
    if initial is not None and len(initial.t_s):
        vg = np.interp(t_grid, initial.t_s, initial.speed_mps)
        sg = np.interp(t_grid, initial.t_s, initial.pos_m)
        tg = np.interp(t_grid[:-1], initial.t_s, initial.torque_Nm)
    else:
        vmean = sf / tf
        vg = vmean * (1 - np.cos(2 * np.pi * t_grid / tf))
        sg = vmean * (t_grid - tf / (2 * np.pi) * np.sin(2 * np.pi * t_grid / tf))
        tg = np.gradient(vg, t_grid)[:-1] * problem.vehicle.mass_kg / problem.k_radpm
    opti.set_initial(V, vg)
    opti.set_initial(S, sg)
    opti.set_initial(TP, np.clip(tg, 0, tmax))
    opti.set_initial(TN, np.clip(-tg, 0, -tmin))
    opti.set_initial(FB, 0.0)
    opti.solver("ipopt", {"print_time": False, "expand": True},
                {"print_level": 0, "sb": "yes", "linear_solver": spec.linear_solver,
                 "max_iter": spec.max_iter, "tol": spec.tolerance})
    try:
        sol = opti.solve()
        stats = sol.stats()
        get = sol.value
    except RuntimeError as exc:
        stats = opti.stats()
        get = opti.debug.value
        if not stats.get("return_status"):
            return failed(method, f"IPOPT raised: {exc}", time.perf_counter() - t_start)
    status = str(stats.get("return_status", "unknown"))
    ok = bool(stats.get("success", False))
    v_sol, s_sol = np.asarray(get(V)).ravel(), np.asarray(get(S)).ravel()
    tp_sol, tn_sol, fb_sol = (np.asarray(get(x)).ravel() for x in (TP, TN, FB))
    torque = np.append(tp_sol - tn_sol, tp_sol[-1] - tn_sol[-1])
    brake = np.append(fb_sol, fb_sol[-1])
    # Cost on the net torque (the physical model), by the same RK4 integration.
    cost_net = _net_cost(problem, h, v_sol, torque[:-1], brake[:-1])
    elapsed = time.perf_counter() - t_start
    return OfflineSolution(
        method, t_grid, v_sol, s_sol, torque, brake, cost_net, ok, status, elapsed,
        f"IPOPT {status} after {stats.get('iter_count', '?')} iterations ({spec.linear_solver})",
        extra={"intervals": N, "iterations": int(stats.get("iter_count", -1)),
               "max_split_product_Nm2": float(np.max(tp_sol * tn_sol)),
               "split_cost_J": float(get(cost)) if ok else None},
    )


def _net_cost(problem: OfflineProblem, h: float, v, torque, brake) -> float:
    """Σ RK4 energy of each interval with the net torque (numpy)."""
    tp = np.maximum(torque, 0.0)
    tn = np.maximum(-torque, 0.0)
    vv = np.asarray(v[:-1], dtype=float)

    def f(_t, y):
        a, pw = _rhs(problem, y[0], tp, tn, brake)
        return a, pw

    _, e = rk4_step(f, 0.0, (vv, 0.0), h)
    return float(np.sum(e))
