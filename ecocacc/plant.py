"""The plant: eq. 4.11 integrated with RK4 and zero-order-hold inputs.

The plant uses the nonlinear drag reduction cd(d) of eq. 4.8 at the actual
gap. Over one step the target moves with a linearly changing speed (how
traces are resampled), so its position inside the step is known exactly and
the gap seen by the drag term is exact at every RK4 stage.

Actuators saturate in the plant: the motor torque is limited by the motor
envelope at the speed at the start of the step, the brake force to
[0, Fb_max]. The speed never goes below zero: when the car would stop inside
a step, the stopping instant is found by bisection on the RK4 sub-step and
the car stays at rest for the rest of the step unless the motor force
overcomes brake and rolling resistance (which, at rest, are static forces
and never push backwards).
"""

from __future__ import annotations

from dataclasses import dataclass

from .params import VehicleParams
from .vehicle import (
    acceleration_mps2,
    drag_coefficient,
    motor_speed_radps,
    motor_torque_limit_Nm,
    rk4_step,
    rolling_resistance_N,
    traction_force_N,
)


@dataclass(frozen=True)
class TargetMotion:
    """Target motion over one step: position at its start, speed at start and end."""

    pos_m: float
    speed0_mps: float
    speed1_mps: float

    def pos_at(self, tau: float, ts: float) -> float:
        acc = (self.speed1_mps - self.speed0_mps) / ts
        return self.pos_m + self.speed0_mps * tau + 0.5 * acc * tau * tau


@dataclass(frozen=True)
class StepResult:
    pos_m: float
    speed_mps: float
    torque_Nm: float
    """Torque actually applied (after the envelope)."""
    brake_N: float
    """Brake force actually applied (after the limits)."""


class Plant:
    """Nonlinear longitudinal vehicle, one Ts at a time."""

    def __init__(self, p: VehicleParams, ts_s: float):
        self.p = p
        self.ts = float(ts_s)

    def saturate(self, speed_mps: float, torque_Nm: float, brake_N: float) -> tuple[float, float]:
        """Torque within the motor envelope at this speed; brake in [0, Fb_max]."""
        lim = float(motor_torque_limit_Nm(motor_speed_radps(speed_mps, self.p), self.p))
        torque = min(max(torque_Nm, -lim), lim)
        brake = min(max(brake_N, 0.0), self.p.brake_force_max_N)
        return torque, brake

    def _deriv(self, tau, s, v, torque, brake, target: TargetMotion):
        gap = target.pos_at(tau, self.ts) - s
        return v, float(acceleration_mps2(v, drag_coefficient(gap, self.p), torque, brake, self.p))

    def _rk4(self, tau0, s, v, h, torque, brake, target):
        return rk4_step(lambda tau, y: self._deriv(tau, y[0], y[1], torque, brake, target), tau0, (s, v), h)

    def _moves_from_rest(self, torque, brake) -> bool:
        return float(traction_force_N(torque, self.p)) > brake + rolling_resistance_N(self.p)

    def step(self, pos_m: float, speed_mps: float, torque_Nm: float, brake_N: float,
             target: TargetMotion) -> StepResult:
        torque, brake = self.saturate(speed_mps, torque_Nm, brake_N)
        ts = self.ts
        if speed_mps <= 0.0 and not self._moves_from_rest(torque, brake):
            return StepResult(pos_m, 0.0, torque, brake)
        s1, v1 = self._rk4(0.0, pos_m, max(speed_mps, 0.0), ts, torque, brake, target)
        if v1 >= 0.0:
            return StepResult(s1, v1, torque, brake)
        # The car stops inside the step: find the stopping instant.
        lo, hi = 0.0, ts
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._rk4(0.0, pos_m, speed_mps, mid, torque, brake, target)[1] > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-12:
                break
        s_stop, _ = self._rk4(0.0, pos_m, speed_mps, lo, torque, brake, target)
        s_stop = max(s_stop, pos_m)
        if self._moves_from_rest(torque, brake):
            s1, v1 = self._rk4(lo, s_stop, 0.0, ts - lo, torque, brake, target)
            return StepResult(s1, max(v1, 0.0), torque, brake)
        return StepResult(s_stop, 0.0, torque, brake)


def force_root(residual, mass_kg: float, ts_s: float, lo_N: float, hi_N: float) -> tuple[float, str]:
    """(force, status): the wheel force in [lo_N, hi_N] zeroing ``residual(force)`` (the plant's end speed
    minus the wanted one, increasing in the force); status ``"saturated"`` with the nearer bound when
    none does, else ``"ok"``.

    The plant's end speed is nearly linear in the force (slope ≈ Ts / mass), so secant steps from 0
    find the root in 3-4 plant steps where bracketing and Brent took about 12; they stop, and the
    bracketing and Brent take over, when a step leaves (lo_N, hi_N), the residual stalls, or 8 steps
    do not converge (an actuator limit or the motor/brake switch in between). Either way the root is
    found to 1e-9 N.
    """
    d0, r0 = 0.0, residual(0.0)
    if r0 == 0.0:
        return d0, "ok"
    d1 = d0 - r0 * mass_kg / ts_s
    for _ in range(8):
        if not lo_N < d1 < hi_N:
            break
        r1 = residual(d1)
        if r1 == 0.0 or abs(d1 - d0) <= 1e-9 + 1e-12 * abs(d1):
            return d1, "ok"
        if r1 == r0:
            break
        d0, r0, d1 = d1, r1, d1 - r1 * (d1 - d0) / (r1 - r0)
    if residual(hi_N) <= 0:
        return hi_N, "saturated"
    if residual(lo_N) >= 0:
        return lo_N, "saturated"
    from scipy.optimize import brentq

    return brentq(residual, lo_N, hi_N, xtol=1e-9, rtol=1e-12), "ok"
