"""Dynamic programming on a (speed, position) grid (thesis §5.3).

Backward recursion of the cost-to-go ``J_k(v, s)`` over stages of length
``dt``, with bilinear interpolation of ``J_{k+1}`` between grid nodes, then a
forward pass from the initial state that picks, at every stage, the control
minimising stage cost plus interpolated cost-to-go.

Control. One input per stage: the acceleration ``a`` (from a uniform grid
between full braking and full torque). For a given speed and ``a`` the two
physical inputs follow in closed form, as the cheapest split:

* ``a + h0 ≥ 0`` (driving or coasting): T = m·(a + h0)/(traction per Nm · η),
  no brake;
* ``a + h0 < 0``: the deceleration force D is shared between regeneration and
  the friction brake. Regenerating T < 0 costs ``b1·k·v·T + b2·T²``, least at
  ``T = −b1·k·v/(2·b2)``; so T = clip(−b1·k·v/(2·b2), −η·D·rw/gr, min(0, −η·(D − Fb,max)·rw/gr)),
  and the brake takes the rest. (The thesis's DP used the torque only and
  dropped the brake; this keeps both without a second grid dimension.)

Stage transition with constant acceleration is exact: ``v' = v + a·dt``,
``s' = s + v·dt + a·dt²/2``, and the stage energy is exact too because the
power model is linear in v at constant torque (air drag, when on, is taken
at the stage's mean speed, an approximation). Controls that need more than
the torque or brake limits, or would make v' < 0, are infeasible.

Grids. At every stage the (speed, position) grid covers only the box of
states that can still be feasible (speed reachable from the start and able to
reach the final speed, position within the distance those speed bounds
allow), with a fixed number of nodes. Near the end the box shrinks to the
point (vf, sf), so the grid gets finest exactly where the cost-to-go is
steepest. (A uniform grid over [0, v_max] x [0, sf] was still 1.7 % above
the Pontryagin cost with 161 x 801 nodes; this one is 0.12 % above with
121 x 401.) A query outside the next stage's box is clamped onto it and charged a
penalty P per metre (or m/s) outside; at the last stage the box is the
target itself, so this is the terminal condition. P is far above the
marginal energy of a metre, so the forward pass lands on the target to
within the grid. The reported cost is the energy only.

Vectorisation: for each control value one numpy pass over all (speed,
position) nodes of a stage.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..powertrain import motor_power_model_W
from ..vehicle import aero_drag_force_N, motor_speed_radps, traction_force_N
from .problem import DpGrid, DpSpec, OfflineProblem
from .result import OfflineSolution

INFEASIBLE = 1e15


def split_inputs(problem: OfflineProblem, v, a):
    """(torque, brake force, feasible) giving acceleration ``a`` at speed ``v`` most cheaply (numpy)."""
    p = problem.vehicle
    m = p.mass_kg
    eta = problem.eta
    per_nm = float(traction_force_N(1.0, p))  # wheel force per Nm without losses
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    resist = problem.h0 * m
    if problem.air_drag:
        resist = resist + aero_drag_force_N(np.maximum(v, 0.0), p.cd0, p)
    need = m * a + resist  # wheel force the inputs must supply (N)
    drive = need >= 0
    t_drive = need / (per_nm * eta)
    deficit = np.maximum(-need, 0.0)
    w = motor_speed_radps(v, p)
    pm = problem.power
    t_best = -(pm.b1 * w + pm.b1p) / (2 * pm.b2)
    lo = -eta * deficit / per_nm
    hi = np.minimum(0.0, -eta * (deficit - p.brake_force_max_N) / per_nm)
    t_regen = np.clip(t_best, lo, hi)
    brake = np.where(drive, 0.0, deficit + t_regen * per_nm / eta)
    torque = np.where(drive, t_drive, t_regen)
    feasible = (torque <= problem.torque_max_Nm + 1e-9) & (torque >= problem.torque_min_Nm - 1e-9)
    return torque, np.maximum(brake, 0.0), feasible


@dataclass(frozen=True)
class _Grids:
    """Stage-wise grids: node i of stage k is v_lo[k] + i·hv[k] (same for s)."""

    nv: int
    ns: int
    v_lo: np.ndarray
    v_hi: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    a: np.ndarray
    dt: float
    n_stages: int

    def v(self, k):
        return np.linspace(self.v_lo[k], self.v_hi[k], self.nv)

    def s(self, k):
        return np.linspace(self.s_lo[k], self.s_hi[k], self.ns)


def _accel_limits(problem: OfflineProblem) -> tuple[float, float]:
    """Largest acceleration (full torque, no drag) and deceleration (full regen + brake) magnitudes."""
    p = problem.vehicle
    per_nm = float(traction_force_N(1.0, p))
    a_max = (problem.torque_max_Nm * per_nm * problem.eta) / p.mass_kg - problem.h0
    a_min = -(-problem.torque_min_Nm * per_nm / problem.eta + p.brake_force_max_N) / p.mass_kg - problem.h0
    return a_max, a_min


def _grids(problem: OfflineProblem, spec: DpSpec, grid: DpGrid) -> _Grids:
    """Grids that cover, at every stage, only the states that can still be feasible.

    Necessary conditions (valid with or without drag, which only slows the
    car): v within what full acceleration/deceleration allows from the start
    and towards the end, s within the distance the speed bounds allow. Near
    the end the box shrinks to (vf, sf), so the fixed number of nodes gives
    an ever finer grid where the cost-to-go is steepest.
    """
    sp = problem.spec
    tf = sp.duration_s
    n = max(1, int(round(tf / grid.time_step_s)))
    dt = tf / n
    a_max, a_min = _accel_limits(problem)
    sub = 200
    tt = np.linspace(0.0, tf, n * sub + 1)
    tau = tf - tt
    v_hi = np.minimum.reduce([np.full_like(tt, spec.speed_max_mps), sp.initial_speed_mps + a_max * tt,
                              sp.final_speed_mps - a_min * tau])
    v_lo = np.maximum.reduce([np.zeros_like(tt), sp.initial_speed_mps + a_min * tt, sp.final_speed_mps - a_max * tau])
    seg = lambda x: np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(tt))])  # noqa: E731
    reach_hi, reach_lo = seg(v_hi), seg(v_lo)
    s_hi = np.minimum(reach_hi, sp.distance_m - (reach_lo[-1] - reach_lo))
    s_lo = np.maximum(reach_lo, sp.distance_m - (reach_hi[-1] - reach_hi))
    idx = np.arange(0, n * sub + 1, sub)
    pad_v, pad_s = 1e-9 * max(spec.speed_max_mps, 1.0), 1e-9 * sp.distance_m
    vl, vh = v_lo[idx] - pad_v, v_hi[idx] + pad_v
    sl, sh = s_lo[idx] - pad_s, s_hi[idx] + pad_s
    vl = np.maximum(vl, 0.0)
    sl = np.maximum(sl, 0.0)
    a = np.linspace(a_min, a_max, grid.accel_points)
    if not np.any(a == 0.0):
        a = np.sort(np.append(a, 0.0))
    return _Grids(grid.speed_points, grid.position_points, vl, vh, sl, sh, a, dt, n)


def _lookup(J, lo, h, n, x, penalty):
    """Index/weight of x on a grid lo + i·h (i < n), and the penalty for lying outside it."""
    u = (x - lo) / h
    outside = np.maximum(-u, 0.0) + np.maximum(u - (n - 1), 0.0)
    i0 = np.clip(np.floor(u).astype(np.int64), 0, n - 2)
    w = np.clip(u - i0, 0.0, 1.0)
    return i0, w, outside * h * penalty


def _bilinear(J, iv, wv, js, ws):
    a = J[iv, js] * (1 - ws) + J[iv, js + 1] * ws
    b = J[iv + 1, js] * (1 - ws) + J[iv + 1, js + 1] * ws
    return a * (1 - wv) + b * wv


def _stage(problem: OfflineProblem, v, a, dt):
    """Next speed, position offset, energy, torque, brake and feasibility of (v, a) pairs."""
    v_mid = v + 0.5 * a * dt
    torque, brake, ok = split_inputs(problem, v_mid, a)
    vn = v + a * dt
    ds = v * dt + 0.5 * a * dt * dt
    energy = motor_power_model_W(torque, motor_speed_radps(v_mid, problem.vehicle), problem.power) * dt
    ok = ok & (vn >= -1e-12)
    return np.maximum(vn, 0.0), ds, energy, torque, brake, ok


def _value_next(problem, g: _Grids, J, k1, vn, sn, penalty):
    """Interpolated cost-to-go at stage k1 plus the penalty for leaving its box."""
    if k1 == g.n_stages:  # the box is the point (vf, sf)
        return penalty * (np.abs(vn - problem.spec.final_speed_mps) + np.abs(sn - problem.spec.distance_m))
    hv = (g.v_hi[k1] - g.v_lo[k1]) / (g.nv - 1)
    hs = (g.s_hi[k1] - g.s_lo[k1]) / (g.ns - 1)
    iv, wv, pv = _lookup(J, g.v_lo[k1], hv, g.nv, vn, penalty)
    js, ws, ps = _lookup(J, g.s_lo[k1], hs, g.ns, sn, penalty)
    return _bilinear(J, iv, wv, js, ws) + pv + ps


def backward(problem: OfflineProblem, spec: DpSpec, grid: DpGrid, progress=None):
    """Cost-to-go tables J[k] (k = 0..N−1) on the stage grids, shape (N, Nv, Ns).

    ``progress(done, total)`` is called after every stage.
    """
    g = _grids(problem, spec, grid)
    P = spec.terminal_penalty_per_m
    J = np.empty((g.n_stages, g.nv, g.ns))
    nxt = None
    for k in range(g.n_stages - 1, -1, -1):
        if progress is not None:
            progress(g.n_stages - 1 - k, g.n_stages)
        v = g.v(k)[:, None]
        s = g.s(k)[None, :]
        best = np.full((g.nv, g.ns), INFEASIBLE)
        vn, ds, energy, _, _, ok = _stage(problem, v, g.a[None, :], g.dt)  # (Nv, Na)
        for m in range(len(g.a)):
            val = _value_next(problem, g, nxt, k + 1, vn[:, m:m + 1], s + ds[:, m:m + 1], P) + energy[:, m:m + 1]
            val = np.where(ok[:, m:m + 1], val, INFEASIBLE)
            np.minimum(best, val, out=best)
        J[k] = best
        nxt = best
    return g, J


def forward(problem: OfflineProblem, spec: DpSpec, g: _Grids, J, refine: int = 8):
    """Simulate from the initial state choosing the best control on a grid ``refine`` times finer."""
    a_fine = np.linspace(g.a[0], g.a[-1], (len(g.a) - 1) * refine + 1)
    if not np.any(a_fine == 0.0):
        a_fine = np.sort(np.append(a_fine, 0.0))
    n = g.n_stages
    t = np.linspace(0.0, n * g.dt, n + 1)
    v = np.zeros(n + 1)
    s = np.zeros(n + 1)
    torque = np.zeros(n + 1)
    brake = np.zeros(n + 1)
    v[0] = problem.spec.initial_speed_mps
    cost = 0.0
    P = spec.terminal_penalty_per_m
    for k in range(n):
        vn, ds, e, T, B, ok = _stage(problem, np.full_like(a_fine, v[k]), a_fine, g.dt)
        sn = s[k] + ds
        val = _value_next(problem, g, J[k + 1] if k + 1 < n else None, k + 1, vn, sn, P) + e
        val = np.where(ok, val, np.inf)
        m = int(np.argmin(val))
        torque[k], brake[k] = T[m], B[m]
        v[k + 1], s[k + 1] = vn[m], sn[m]
        cost += float(e[m])
    torque[-1], brake[-1] = torque[-2], brake[-2]
    return t, v, s, torque, brake, cost


def solve_dp(problem: OfflineProblem, spec: DpSpec = DpSpec(), grid: DpGrid | None = None,
             name: str = "dp", progress=None) -> OfflineSolution:
    """``progress(done, total)``: called after each backward stage."""
    grid = grid or spec.grid
    t0 = time.perf_counter()
    g, J = backward(problem, spec, grid, progress)
    t_back = time.perf_counter() - t0
    t, v, s, torque, brake, cost = forward(problem, spec, g, J)
    elapsed = time.perf_counter() - t0
    ds_err = s[-1] - problem.spec.distance_m
    dv_err = v[-1] - problem.spec.final_speed_mps
    hs = problem.spec.distance_m / (g.ns - 1)
    hv = (g.v_hi.max() - g.v_lo.min()) / (g.nv - 1)
    ok = bool(abs(ds_err) <= hs and abs(dv_err) <= hv and np.isfinite(cost))
    return OfflineSolution(
        name, t, v, s, torque, brake, cost, ok, "ok" if ok else "terminal_state_missed", elapsed,
        f"grid {grid.speed_points}x{grid.position_points} (v x s), {len(g.a)} controls, "
        f"{g.n_stages} stages of {g.dt:.3g} s; backward {t_back:.2f} s",
        extra={"grid": grid.model_dump(), "backward_time_s": t_back, "cost_to_go_J0": float(J[0, 0, 0]), "stages": g.n_stages},
    )
