"""Longitudinal vehicle physics: one pure, vectorised function per term.

These are the single source of truth for the physics. The plant, the MPC
model (with CasADi symbols: every function below that is used there is plain
arithmetic, so it accepts SX/MX as well as floats and numpy arrays), the
backward evaluator and the offline solvers all call them.

Sign conventions (DESIGN §4): motor torque > 0 drives, < 0 regenerates; the
friction brake force is a non-negative magnitude opposing motion; gap is
target position minus ego position.

Model (thesis eq. 4.11, flat road)::

    m dv/dt = Tm·gr/rw − Fb − ½·ρ·Af·cd(d)·v² − cr·m·g
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import VehicleParams


def motor_speed_radps(speed_mps, p: VehicleParams):
    """Motor speed ω = v·gr/rw."""
    return speed_mps * (p.gear_ratio / p.wheel_radius_m)


def traction_force_N(torque_Nm, p: VehicleParams, efficiency: float | None = None):
    """Force at the wheels from motor torque, eq. 4.3.

    ``efficiency=None`` is eq. 4.11 (transmission losses folded into the power
    model). With an efficiency η (thesis eq. 5.11): when the motor drives
    (T > 0) the wheel receives η·T·gr/rw; when it regenerates (T < 0) the
    motor receives η of the wheel's torque, so the wheel force is
    T·gr/(rw·η). numpy only.
    """
    force = torque_Nm * (p.gear_ratio / p.wheel_radius_m)
    if efficiency is None:
        return force
    return np.where(np.asarray(torque_Nm) >= 0, force * efficiency, force / efficiency)


def drag_coefficient(gap_m, p: VehicleParams):
    """Gap-dependent drag coefficient, eq. 4.8: cd0·(1 − cd1/(cd2 + d)).

    ``cd1_m = 0`` (no slipstream) gives cd0 for every gap.
    """
    return p.cd0 * (1.0 - p.cd1_m / (p.cd2_m + gap_m))


@dataclass(frozen=True)
class LinearDragFit:
    """Least-squares line cd ≈ a0 + a1·d over [dmin, dmax] (thesis §4.1)."""

    a0: float
    a1: float
    dmin_m: float
    dmax_m: float
    max_abs_error: float
    """Largest |cd(d) − fit(d)| over [dmin, dmax] (dense evaluation)."""

    def __call__(self, gap_m):
        return self.a0 + self.a1 * gap_m


def linear_drag_fit(p: VehicleParams, dmin_m: float, dmax_m: float) -> LinearDragFit:
    """Continuous least-squares fit of eq. 4.8 by a line over [dmin, dmax].

    Minimises ∫ (cd(d) − a0 − a1·d)² dd, evaluated by Gauss-Legendre
    quadrature of high order (the integrand is smooth), so the fit is exact
    to machine precision rather than dependent on a sample grid.
    """
    if not dmax_m > dmin_m:
        raise ValueError(f"linear_drag_fit needs dmax > dmin, got [{dmin_m}, {dmax_m}]")
    x, w = np.polynomial.legendre.leggauss(64)
    d = 0.5 * (dmax_m - dmin_m) * x + 0.5 * (dmax_m + dmin_m)
    w = w * 0.5 * (dmax_m - dmin_m)
    A = np.stack([np.ones_like(d), d], axis=1)
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A * sw[:, None], drag_coefficient(d, p) * sw, rcond=None)
    dense = np.linspace(dmin_m, dmax_m, 20_001)
    err = np.max(np.abs(drag_coefficient(dense, p) - (coef[0] + coef[1] * dense)))
    return LinearDragFit(float(coef[0]), float(coef[1]), float(dmin_m), float(dmax_m), float(err))


def aero_drag_force_N(speed_mps, cd, p: VehicleParams):
    """Aerodynamic drag ½·ρ·Af·cd·v², eq. 4.7 (cd from eq. 4.8 or its fit)."""
    return 0.5 * p.air_density_kgpm3 * p.frontal_area_m2 * cd * speed_mps * speed_mps


def rolling_resistance_N(p: VehicleParams):
    """Rolling resistance cr·m·g, eq. 4.9 (constant; flat road)."""
    return p.cr * p.mass_kg * p.gravity_mps2


def road_load_force_N(speed_mps, cd, p: VehicleParams):
    """Drag plus rolling resistance: the force a constant-speed cruise needs."""
    return aero_drag_force_N(speed_mps, cd, p) + rolling_resistance_N(p)


def acceleration_mps2(speed_mps, cd, torque_Nm, brake_N, p: VehicleParams):
    """dv/dt of eq. 4.11 for a moving car (see :mod:`ecocacc.plant` for standstill)."""
    net = traction_force_N(torque_Nm, p) - brake_N - road_load_force_N(speed_mps, cd, p)
    return net / p.mass_kg


def motor_torque_limit_Nm(motor_speed_radps, p: VehicleParams):
    """Motor torque envelope: Tmax up to base speed, then Pmax/ω (numpy).

    Symmetric for regeneration (thesis eq. 4.5). Zero above the speed limit.
    A Python float gives a float (the same IEEE operations, so the same value: the plant and the
    emergency monitor ask for one speed per step, where numpy's scalar overhead is most of the cost).
    """
    if type(motor_speed_radps) is float:
        w = abs(motor_speed_radps)
        if not w <= p.motor_speed_max_radps:   # above the limit, or NaN: np.where's 0.0
            return 0.0
        return min(p.motor_torque_max_Nm, p.motor_power_max_W / max(w, 1e-12))
    w = np.abs(np.asarray(motor_speed_radps, dtype=float))
    with np.errstate(divide="ignore"):
        lim = np.minimum(p.motor_torque_max_Nm, p.motor_power_max_W / np.maximum(w, 1e-12))
    return np.where(w <= p.motor_speed_max_radps, lim, 0.0)


def rk4_step(f, t, y, h):
    """One classical Runge-Kutta (RK4) step of dy/dt = f(t, y) from t to t + h.

    ``y`` is a tuple of states and ``f(t, y)`` returns a tuple of their
    derivatives; plain arithmetic only, so floats, numpy arrays and CasADi
    symbols all work. The one RK4 of the project: the plant, the controller
    model (MPC, RTI, full-information optimum) and the chapter 5 NLP call it.
    """
    k1 = f(t, y)
    k2 = f(t + 0.5 * h, tuple(yi + 0.5 * h * ki for yi, ki in zip(y, k1)))
    k3 = f(t + 0.5 * h, tuple(yi + 0.5 * h * ki for yi, ki in zip(y, k2)))
    k4 = f(t + h, tuple(yi + h * ki for yi, ki in zip(y, k3)))
    return tuple(yi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for yi, a, b, c, d in zip(y, k1, k2, k3, k4))
