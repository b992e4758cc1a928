"""The full-information optimum: one NLP over a whole target trace (CasADi + IPOPT).

The same model, stage cost and constraints as the Eco-CACC (thesis ch. 6,
``ecocacc/mpc``), but with the whole future of the target known and no
terminal costs (the problem sees the end):

* model: eq. 4.11 with the linear cd(d) fit over [dmin, dmax]
  (:func:`ecocacc.vehicle.linear_drag_fit`), no transmission efficiency in
  the dynamics, rolling resistance × tanh(v / 0.1 m/s) (the MPC's smooth
  version of the plant's static rolling resistance at rest); one RK4 step
  per sample with the target moving with linearly changing speed inside the
  step, as in the plant;
* stage cost: Ts·Pm(T_k, ω̄_k), Pm of eq. 4.18/4.19 via
  :func:`ecocacc.powertrain.motor_power_model_W`, ω̄_k the mean motor speed of
  the step (the rule of ``metrics.model_energy_J``);
* constraints: dmin ≤ gap ≤ dmax and |Δv| ≤ δ as L1 exact-penalty soft
  constraints (the MPC's slack handling; a converged solution with zero
  slack satisfies them hard), tightened by a tracking margin so that the
  closed loop, which tracks this plan through the nonlinear-cd plant, keeps
  them; |T| ≤ Tmax, −Pmax ≤ T·ω ≤ Pmax (ω at the start of the step), 0 ≤ F ≤
  Fmax, 0 ≤ v ≤ vmax.

Decision variables are vectors over the whole trace (speed, gap, torque,
brake, two slacks); the RK4 step is one CasADi function mapped over all
intervals, so the NLP is built in well under a second and its Jacobian and
Hessian are banded; IPOPT factorises them with MUMPS. Initial guess: the
target-following trajectory (ego speed = target speed, gap constant), or a
given trajectory.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..params import PowerModelParams, VehicleParams
from ..powertrain import motor_power_model_W
from ..vehicle import aero_drag_force_N, linear_drag_fit, motor_speed_radps, rolling_resistance_N, traction_force_N

V_SCALE = 25.0
D_SCALE = 10.0
COST_SCALE = 1.0e4
ROLL_SMOOTH_MPS = 0.1
# Symbolic type of the whole-trace NLP. SX inlines the mapped RK4 step into one
# expression graph: fast IPOPT callbacks, but building its derivatives takes
# 11-16 s on an idle machine (2200-7650 intervals) and 40 s under load. MX keeps
# the mapped step as one node: built in 1-2 s, callbacks slower. Measured
# back to back: highway1 SX 11.1 s build + 3.4 s solve vs MX 0.7 + 7.0 s;
# HWFET (loaded machine) SX 42 + 49 s vs MX 2 + 71 s. MX by default.
_SYM = "MX"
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


def solve_full_info(vehicle: VehicleParams, power: PowerModelParams, ts_s: float,
                    target_pos_m: np.ndarray, target_speed_mps: np.ndarray, v0_mps: float, gap0_m: float,
                    dmin_m: float, dmax_m: float, dv_max_mps: float, margin_gap_m: float, margin_dv_mps: float,
                    gap_penalty: float, dv_penalty: float, max_iter: int = 1000, tol: float = 1e-8,
                    linear_solver: str = "mumps", guess: dict | None = None) -> FullInfoPlan:
    """Solve the whole-trace NLP; never raises on solver failure (status recorded)."""
    import casadi as ca

    t0 = time.perf_counter()
    p, pm, h = vehicle, power, float(ts_s)
    P = np.asarray(target_pos_m, dtype=float)
    VT = np.asarray(target_speed_mps, dtype=float)
    N = len(P) - 1
    fit = linear_drag_fit(p, dmin_m, dmax_m)

    from ..controller_model import TorqueBrakeModel

    model = TorqueBrakeModel(p, pm, h, dmin_m, dmax_m, "coefficients")
    v, d, T, F, vt0, vt1 = (ca.SX.sym(n) for n in ("v", "d", "T", "F", "vt0", "vt1"))
    # the controller model's RK4 step from s = 0: x1 = [v_next, distance travelled in the step]
    x1 = model.step(ca.vertcat(v, 0.0), ca.vertcat(T, F), ca.vertcat(d, vt0, vt1))
    v_next, ds = x1[0], x1[1]
    step = ca.Function("step", [v, d, T, F, vt0, vt1], [v_next, ds]).map(N, "serial")

    X = ca.MX if _SYM == "MX" else ca.SX
    Vh = X.sym("V", N + 1)
    Dh = X.sym("D", N + 1)
    Th = X.sym("T", N)
    Fh = X.sym("F", N)
    SG = X.sym("SG", N)
    SV = X.sym("SV", N)
    Vv, Dv = Vh * V_SCALE, Dh * D_SCALE
    Tv, Fv = Th * p.motor_torque_max_Nm, Fh * p.brake_force_max_N
    vn, dsn = step(Vv[:-1].T, Dv[:-1].T, Tv.T, Fv.T, VT[:-1][None, :], VT[1:][None, :])
    dP = np.diff(P)
    g_dyn_v = (Vv[1:] - vn.T) / V_SCALE
    g_dyn_d = (Dv[1:] - (Dv[:-1] + dP - dsn.T)) / D_SCALE
    w = motor_speed_radps(Vv, p)
    g_pow = Tv * w[:-1] / p.motor_power_max_W
    dvv = VT[1:] - Vv[1:]
    g_glo = Dv[1:] + SG
    g_ghi = Dv[1:] - SG
    g_dlo = dvv + SV
    g_dhi = dvv - SV
    w_mean = 0.5 * (w[:-1] + w[1:])
    energy = h * ca.sum1(motor_power_model_W(Tv, w_mean, pm))
    obj = energy / COST_SCALE + (gap_penalty * ca.sum1(SG) + dv_penalty * ca.sum1(SV)) / COST_SCALE
    z = ca.vertcat(Vh, Dh, Th, Fh, SG, SV)
    g = ca.vertcat(g_dyn_v, g_dyn_d, g_pow, g_glo, g_ghi, g_dlo, g_dhi)
    inf = np.inf
    dlo, dhi = dmin_m + margin_gap_m, dmax_m - margin_gap_m
    dvm = dv_max_mps - margin_dv_mps
    lbg = np.concatenate([np.zeros(2 * N), -np.ones(N), np.full(N, dlo), np.full(N, -inf), np.full(N, -dvm),
                          np.full(N, -inf)])
    ubg = np.concatenate([np.zeros(2 * N), np.ones(N), np.full(N, inf), np.full(N, dhi), np.full(N, inf),
                          np.full(N, dvm)])
    vmax = p.max_speed_mps
    lbx = np.concatenate([np.zeros(N + 1), np.full(N + 1, -inf), -np.ones(N), np.zeros(N), np.zeros(2 * N)])
    ubx = np.concatenate([np.full(N + 1, vmax / V_SCALE), np.full(N + 1, inf), np.ones(N), np.ones(N),
                          np.full(2 * N, inf)])
    lbx[0] = ubx[0] = v0_mps / V_SCALE
    lbx[N + 1] = ubx[N + 1] = gap0_m / D_SCALE
    # initial guess
    if guess is None:
        vg = VT.copy()
        vg[0] = v0_mps
        dg = np.full(N + 1, gap0_m)
        acc = np.diff(vg) / h
        wheel = p.mass_kg * acc + rolling_resistance_N(p) * (vg[:-1] > 0.05) + aero_drag_force_N(
            vg[:-1], fit(np.clip(gap0_m, dmin_m, dmax_m)), p)
        tq = wheel / float(traction_force_N(1.0, p))
        lim = np.minimum(p.motor_torque_max_Nm, p.motor_power_max_W / np.maximum(motor_speed_radps(vg[:-1], p), 1e-6))
        tg = np.clip(tq, -lim, lim)
        fg = np.clip(-(tq - tg) * float(traction_force_N(1.0, p)), 0, p.brake_force_max_N)
    else:
        vg, dg, tg, fg = (np.asarray(guess[k], dtype=float) for k in ("speed_mps", "gap_m", "torque_Nm", "brake_N"))
    x0 = np.concatenate([vg / V_SCALE, dg / D_SCALE, tg / p.motor_torque_max_Nm, fg / p.brake_force_max_N,
                         np.zeros(2 * N)])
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
        return FullInfoPlan(False, "exception", 0, time.perf_counter() - t0, float("nan"), vg, dg, tg, fg,
                            float("nan"), f"IPOPT raised: {exc}")
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    x = np.asarray(res["x"]).ravel()
    vs = x[:N + 1] * V_SCALE
    gs = x[N + 1:2 * N + 2] * D_SCALE
    ts = x[2 * N + 2:3 * N + 2] * p.motor_torque_max_Nm
    fs = np.maximum(x[3 * N + 2:4 * N + 2] * p.brake_force_max_N, 0.0)
    sg = x[4 * N + 2:5 * N + 2]
    sv = x[5 * N + 2:]
    max_slack = float(max(sg.max(initial=0.0), sv.max(initial=0.0)))
    wv = motor_speed_radps(vs, p)
    cost = float(h * np.sum(motor_power_model_W(ts, 0.5 * (wv[:-1] + wv[1:]), pm)))
    ok = status in SUCCESS and np.all(np.isfinite(x))
    elapsed = time.perf_counter() - t0
    return FullInfoPlan(ok, status, int(stats.get("iter_count", -1)), elapsed, cost, vs, gs, ts, fs, max_slack,
                        f"IPOPT {status}, {stats.get('iter_count', '?')} iterations, {elapsed:.1f} s "
                        f"(build {t_build:.1f} s), {N} intervals, {len(x)} variables",
                        extra={"build_time_s": t_build, "intervals": N, "variables": int(len(x))})
