r"""Pontryagin's minimum principle: the analytical optimum (thesis §5.1-5.2).

Derivation (redone from the model implemented in :mod:`.problem`; the
thesis's text writes ``b1·Tm·v`` where the power model has ``b1·Tm·ω`` and
carries a stray ``− h0`` in eq. 5.17).

Model, with k = gr/rw (ω = k·v), h1 = gr/(rw·m), h0 = cr·g, w = Fb/m and
η^± meaning η for Tm > 0 and 1/η for Tm < 0 (eq. 5.11)::

    dv/dt = h1·η^±·T − h0 − w          ds/dt = v
    L     = b1·k·v·T + b2·T² + b1'·T + b0·k·v + b0'      (eq. 4.18; 4.19: b1' = b0 = b0' = 0)

Hamiltonian::

    H = L + λv·(h1·η^±·T − h0 − w) + λs·v

Costates (−∂H/∂x)::

    dλs/dt = 0                         → λs constant
    dλv/dt = −(b1·k·T + b0·k + λs)

Minimising H over the inputs:

* brake: H is linear in w with slope −λv, so w = W (= Fb,max/m) when λv > 0
  and w = 0 when λv < 0 (eq. 5.19; λv ≡ 0 on an interval would be a singular
  arc, which does not occur here);
* torque: on each side of zero H is a parabola in T, stationary at::

      T⁺ = −(b1·k·v + b1' + η·h1·λv) / (2·b2)      (T > 0 side; eq. 5.17 without the stray −h0)
      T⁻ = −(b1·k·v + b1' + h1·λv/η) / (2·b2)      (T < 0 side; eq. 5.18, same correction)

  For λv ≤ 0, T⁺ ≤ T⁻ and H is convex in T, so T* = min(T⁺, Tmax) if T⁺ > 0,
  max(T⁻, Tmin) if T⁻ < 0, and 0 (coasting) if T⁺ ≤ 0 ≤ T⁻ (eqs. 5.22-5.24).
  For λv > 0 the kink at zero is concave, and T* is the better (smaller H) of
  clip(T⁺, 0, Tmax) and clip(T⁻, Tmin, 0); the code uses this comparison for
  every λv, which reduces to the convex rule when λv ≤ 0.

Inside every phase the torque is linear in time. On a T⁺ arc, differentiating
T⁺ along the dynamics and the costate equation, the T-terms cancel::

    dT⁺/dt = (b1·k·(h0 + w) + η·h1·(b0·k + λs)) / (2·b2)
    dT⁻/dt = (b1·k·(h0 + w) + h1·(b0·k + λs)/η) / (2·b2)

(thesis eq. 5.29/5.31 with ω in place of v), and on the saturated and
coasting arcs it is constant. Hence v and λv are quadratic and s cubic in
time within a phase, and every switching function (T⁺ − Tmax, T⁺, T⁻,
T⁻ − Tmin, λv) is a polynomial of degree ≤ 2 whose roots give the switching
times exactly. :func:`propagate` integrates phase by phase in closed form;
:func:`solve_pmp` finds the two unknown constants (λv(0), λs) by root
finding on the terminal conditions v(tf) = vf, s(tf) = sf (eq. 5.34).

The phases in the order they can appear from rest to rest: full torque,
T⁺ ramp, coasting, T⁻ ramp, minimum torque, braking (w = W, with the torque
on its T⁻ ramp or at Tmin). Which ones appear depends on the data.

Note (differs from the thesis's narrative): with λv < 0 the regenerative
torque satisfies |T⁻| < b1·k·v/(2·b2), which reaches 700 Nm only above
75 m/s for the thesis data. So at these speeds a minimum-torque arc can only
occur together with the friction brake (λv > 0), after the brake has come
on, never before it as the thesis's phase 5 describes.

The air-drag term has no closed form here; with ``air_drag`` on, the solver
returns a "not applicable" result.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from ..powertrain import motor_power_model_W
from .problem import OfflineProblem, PmpSpec
from .result import OfflineSolution, failed

PHASE_NAMES = {
    ("max", False): "full torque",
    ("T+", False): "T+ ramp",
    ("coast", False): "coasting",
    ("T-", False): "T- ramp",
    ("min", False): "minimum torque",
    ("max", True): "braking, full torque",
    ("T+", True): "braking, T+ ramp",
    ("coast", True): "braking, coasting",
    ("T-", True): "braking, T- ramp",
    ("min", True): "braking, minimum torque",
}


@dataclass(frozen=True)
class Phase:
    """One arc: time span, the torque law on it (T = T0 + rate·(t − t0)) and the state at its start."""

    t0_s: float
    t1_s: float
    mode: str
    brake: bool
    torque0_Nm: float
    torque_rate_Nmps: float
    v0_mps: float
    s0_m: float
    lam_v0: float

    @property
    def name(self) -> str:
        return PHASE_NAMES[(self.mode, self.brake)]


class PmpModel:
    """The constants of the problem in the symbols of the derivation."""

    def __init__(self, problem: OfflineProblem):
        if problem.air_drag:
            raise ValueError("the Pontryagin solution needs air_drag: false")
        self.problem = problem
        pm = problem.power
        self.b1, self.b2, self.b1p, self.b0, self.b0p = pm.b1, pm.b2, pm.b1p, pm.b0, pm.b0p
        self.k = problem.k_radpm
        self.h1 = problem.h1
        self.h0 = problem.h0
        self.eta = problem.eta
        self.W = problem.w_max
        self.tmax = problem.torque_max_Nm
        self.tmin = problem.torque_min_Nm

    # --- the control law -------------------------------------------------
    def t_plus(self, v, lam_v):
        return -(self.b1 * self.k * v + self.b1p + self.eta * self.h1 * lam_v) / (2 * self.b2)

    def t_minus(self, v, lam_v):
        return -(self.b1 * self.k * v + self.b1p + self.h1 * lam_v / self.eta) / (2 * self.b2)

    def hamiltonian_torque_part(self, T, v, lam_v):
        """The T-dependent part of H: b1·k·v·T + b2·T² + b1'·T + λv·h1·η^±·T."""
        T = np.asarray(T, dtype=float)
        eff = np.where(T >= 0, self.eta, 1.0 / self.eta)
        return self.b1 * self.k * v * T + self.b2 * T * T + self.b1p * T + lam_v * self.h1 * eff * T

    def law(self, v, lam_v):
        """(torque mode, torque, brake on) minimising H at (v, λv) (scalar)."""
        tp, tn = self.t_plus(v, lam_v), self.t_minus(v, lam_v)
        cp = min(max(tp, 0.0), self.tmax)
        cn = min(max(tn, self.tmin), 0.0)
        hp = float(self.hamiltonian_torque_part(cp, v, lam_v))
        hn = float(self.hamiltonian_torque_part(cn, v, lam_v))
        brake = lam_v > 0.0
        if cp > 0.0 and hp <= hn:
            return ("max" if tp >= self.tmax else "T+"), cp, brake
        if cn < 0.0 and hn < hp:
            return ("min" if tn <= self.tmin else "T-"), cn, brake
        return "coast", 0.0, brake

    def accel(self, T, brake):
        eff = self.eta if T > 0 else (1.0 / self.eta if T < 0 else 1.0)
        return self.h1 * eff * T - self.h0 - (self.W if brake else 0.0)

    def torque_rate(self, mode: str, brake: bool) -> float:
        w = self.W if brake else 0.0
        base = self.b1 * self.k * (self.h0 + w)
        if mode == "T+":
            return (base + self.eta * self.h1 * (self.b0 * self.k + self._lam_s)) / (2 * self.b2)
        if mode == "T-":
            return (base + self.h1 * (self.b0 * self.k + self._lam_s) / self.eta) / (2 * self.b2)
        return 0.0

    # --- closed-form propagation ------------------------------------------
    def polys(self, ph: Phase):
        """Coefficients (ascending powers of τ = t − t0) of v, s, λv and T on a phase."""
        eff = {"max": self.eta, "T+": self.eta, "coast": 1.0, "T-": 1.0 / self.eta, "min": 1.0 / self.eta}[ph.mode]
        T0, r = ph.torque0_Nm, ph.torque_rate_Nmps
        w = self.W if ph.brake else 0.0
        a0 = self.h1 * eff * T0 - self.h0 - w
        a1 = self.h1 * eff * r
        v = np.array([ph.v0_mps, a0, a1 / 2])
        s = np.array([ph.s0_m, ph.v0_mps, a0 / 2, a1 / 6])
        c0 = self.b1 * self.k * T0 + self.b0 * self.k + self._lam_s
        lam = np.array([ph.lam_v0, -c0, -self.b1 * self.k * r / 2])
        T = np.array([T0, r, 0.0])
        return v, s, lam, T

    def propagate(self, lam_v0: float, lam_s: float, tf: float, v0: float, s0: float = 0.0,
                  max_phases: int = 40) -> list[Phase]:
        """Phases from t = 0 to tf for the costates (λv(0), λs)."""
        self._lam_s = lam_s
        t, v, s, lv = 0.0, v0, s0, lam_v0
        phases: list[Phase] = []
        nudge = 1e-9 * tf
        for _ in range(max_phases):
            # Classify the arc that starts here by the law a hair later (first-order step:
            # the torque is continuous in time, so the switching functions' signs there are right).
            _, T0, br0 = self.law(v, lv)
            a = self.accel(T0, br0)
            lv_n = lv - nudge * (self.b1 * self.k * T0 + self.b0 * self.k + lam_s)
            mode, _, brake = self.law(v + nudge * a, lv_n)
            T0 = {"max": self.tmax, "min": self.tmin, "coast": 0.0,
                  "T+": self.t_plus(v, lv), "T-": self.t_minus(v, lv)}[mode]
            ph = Phase(t, tf, mode, brake, float(T0), self.torque_rate(mode, brake), v, s, lv)
            vp, sp, lp, _ = self.polys(ph)
            tau_end = self._phase_end(vp, lp, tf - t)
            ph = Phase(t, t + tau_end, mode, brake, ph.torque0_Nm, ph.torque_rate_Nmps, v, s, lv)
            phases.append(ph)
            v = float(np.polynomial.polynomial.polyval(tau_end, vp))
            s = float(np.polynomial.polynomial.polyval(tau_end, sp))
            lv = float(np.polynomial.polynomial.polyval(tau_end, lp))
            t = t + tau_end
            if t >= tf - 1e-12 * tf:
                break
        return phases

    def _phase_end(self, vp, lp, tau_max: float) -> float:
        """Earliest τ in (0, τ_max] where a switching function crosses zero."""
        kb = self.b1 * self.k
        c = 2 * self.b2
        pad = lambda p: np.pad(p, (0, 3 - len(p)))  # noqa: E731
        tp = -(kb * pad(vp) + self.eta * self.h1 * pad(lp)) / c
        tp[0] -= self.b1p / c
        tn = -(kb * pad(vp) + self.h1 * pad(lp) / self.eta) / c
        tn[0] -= self.b1p / c
        funcs = [tp - np.array([self.tmax, 0, 0]), tp, tn, tn - np.array([self.tmin, 0, 0]), pad(lp)]
        best = tau_max
        tiny = 1e-9 * max(tau_max, 1.0)
        for f in funcs:
            for r in _real_roots(f):
                if tiny < r < best:
                    # only a genuine sign change ends the arc
                    lo = np.polynomial.polynomial.polyval(r - tiny, f)
                    hi = np.polynomial.polynomial.polyval(min(r + tiny, tau_max), f)
                    if lo * hi <= 0:
                        best = r
        return best


def _real_roots(c) -> list[float]:
    """Real roots of c0 + c1·τ + c2·τ² (robust for vanishing leading terms)."""
    c0, c1, c2 = (float(x) for x in c)
    scale = max(abs(c0), abs(c1), abs(c2), 1e-300)
    if abs(c2) <= 1e-14 * scale:
        if abs(c1) <= 1e-14 * scale:
            return []
        return [-c0 / c1]
    disc = c1 * c1 - 4 * c2 * c0
    if disc < 0:
        return []
    sq = np.sqrt(disc)
    q = -0.5 * (c1 + np.copysign(sq, c1))
    out = [q / c2]
    if q != 0:
        out.append(c0 / q)
    return out


@dataclass
class PmpTrajectory:
    model: PmpModel
    phases: list[Phase]
    lam_s: float

    def evaluate(self, t):
        """(v, s, λv, T, w) at times t (arrays)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((5, len(t)))
        starts = np.array([p.t0_s for p in self.phases])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.phases) - 1)
        self.model._lam_s = self.lam_s
        pv = np.polynomial.polynomial.polyval
        for i, ph in enumerate(self.phases):
            m = idx == i
            if not m.any():
                continue
            tau = t[m] - ph.t0_s
            vp, sp, lp, Tp = self.model.polys(ph)
            out[0, m] = pv(tau, vp)
            out[1, m] = pv(tau, sp)
            out[2, m] = pv(tau, lp)
            out[3, m] = pv(tau, Tp)
            out[4, m] = self.model.W if ph.brake else 0.0
        return out

    def cost_J(self) -> float:
        """∫ L dt, exact: Gauss-Legendre with 4 nodes per phase (the integrand is cubic)."""
        x, wq = np.polynomial.legendre.leggauss(4)
        pm = self.model.problem.power
        total = 0.0
        for ph in self.phases:
            h = ph.t1_s - ph.t0_s
            if h <= 0:
                continue
            tt = ph.t0_s + 0.5 * h * (x + 1)
            v, _, _, T, _ = self.evaluate(tt)
            total += 0.5 * h * float(np.sum(wq * motor_power_model_W(T, self.model.k * v, pm)))
        return total

    def merged_phases(self) -> list[dict]:
        """Consecutive arcs of the same kind merged: [{name, t0_s, t1_s}]."""
        out: list[dict] = []
        for ph in self.phases:
            if ph.t1_s - ph.t0_s <= 0:
                continue
            if out and out[-1]["name"] == ph.name:
                out[-1]["t1_s"] = ph.t1_s
            else:
                out.append({"name": ph.name, "t0_s": ph.t0_s, "t1_s": ph.t1_s})
        return out


def initial_guess(problem: OfflineProblem) -> tuple[float, float]:
    """(λv(0), λs) of the problem without torque limits and with η = 1 (T linear in t)."""
    m = PmpModel(problem)
    tf, sf = problem.spec.duration_s, problem.spec.distance_m
    v0, vf = problem.spec.initial_speed_mps, problem.spec.final_speed_mps
    # v(tf) = v0 + h1(T0 tf + r tf²/2) − h0 tf ;  s(tf) = v0 tf + h1(T0 tf²/2 + r tf³/6) − h0 tf²/2
    A = np.array([[tf, tf ** 2 / 2], [tf ** 2 / 2, tf ** 3 / 6]]) * m.h1
    b = np.array([vf - v0 + m.h0 * tf, sf - v0 * tf + m.h0 * tf ** 2 / 2])
    T0, r = np.linalg.solve(A, b)
    lam_s = (2 * m.b2 * r - m.b1 * m.k * m.h0) / m.h1 - m.b0 * m.k
    lam_v0 = -(2 * m.b2 * T0 + m.b1 * m.k * v0 + m.b1p) / m.h1
    return float(lam_v0), float(lam_s)


def solve_pmp(problem: OfflineProblem, spec: PmpSpec = PmpSpec(), t_eval=None) -> OfflineSolution:
    """Shooting on (λv(0), λs) with scipy root finding; never raises on solver failure."""
    t_start = time.perf_counter()
    if problem.air_drag:
        return failed("pmp", "not applicable: the analytical law needs air_drag: false", 0.0, "not_applicable")
    model = PmpModel(problem)
    tf, sf = problem.spec.duration_s, problem.spec.distance_m
    v0, vf = problem.spec.initial_speed_mps, problem.spec.final_speed_mps
    g = np.array(initial_guess(problem))
    scale = np.maximum(np.abs(g), 1.0)
    vscale = max(sf / tf, 1.0)

    def residual(z):
        lv0, ls = z * scale
        phases = model.propagate(lv0, ls, tf, v0, 0.0, spec.max_phases)
        traj = PmpTrajectory(model, phases, ls)
        v_end, s_end = traj.evaluate([tf])[:2, 0]
        return np.array([(v_end - vf) / vscale, (s_end - sf) / sf])

    best = None
    for method, start in (("hybr", g / scale), ("lm", g / scale), ("hybr", 0.5 * g / scale), ("hybr", 2 * g / scale)):
        try:
            sol = root(residual, start, method=method, tol=spec.tolerance)
        except (ValueError, FloatingPointError, ZeroDivisionError):  # pragma: no cover - defensive
            continue
        err = float(np.max(np.abs(residual(sol.x))))
        if best is None or err < best[1]:
            best = (sol, err, method)
        if err < 1e-9:
            break
    elapsed = time.perf_counter() - t_start
    if best is None:
        return failed("pmp", "root finding raised on every start", elapsed)
    sol, err, method = best
    lv0, ls = sol.x * scale
    phases = model.propagate(lv0, ls, tf, v0, 0.0, spec.max_phases)
    traj = PmpTrajectory(model, phases, ls)
    if t_eval is None:
        t_eval = np.linspace(0.0, tf, int(round(tf / 0.01)) + 1)
    v, s, lam_v, T, w = traj.evaluate(t_eval)
    cost = traj.cost_J()
    complete = phases[-1].t1_s >= tf * (1 - 1e-9)
    ok = bool(err < 1e-6 and complete)
    elapsed = time.perf_counter() - t_start
    merged = traj.merged_phases()
    return OfflineSolution(
        "pmp", np.asarray(t_eval), v, s, T, w * problem.vehicle.mass_kg, cost, ok,
        "ok" if ok else ("terminal_conditions_not_met" if complete else "max_phases_reached"), elapsed,
        f"scipy.optimize.root({method}): {sol.message}; scaled residual {err:.2e}",
        extra={"lambda_v0": float(lv0), "lambda_s": float(ls), "phases": merged,
               "switching_times_s": [p["t1_s"] for p in merged[:-1]], "costate_v": lam_v,
               "_trajectory": traj},
    )
