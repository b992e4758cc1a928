"""Emergency-braking monitor of the Eco-CACC (numpy only).

The MPC is only as safe as its forecast: told that the target keeps its
speed, it plans the gentlest braking that keeps dmin behind a target that
does not slow down, and a target that brakes hard then closes the gap faster
than each re-plan reacts. The monitor checks, every step and independently
of the forecast, whether the ego can still stop behind the target as it is
*measured* to move:

    a_t   = target deceleration, the larger of the measured one (speed change
            since the last step) and the forecast's first step (≥ 0)
    room  = gap + d_t − margin,  d_t = v_t²/(2·a_t) the target's stopping
            distance if it keeps braking at a_t (∞ when a_t ≈ 0)
    a_req = v_e² / (2·room)            when the target brakes,
            (v_e − v_t)² / (2·(gap − margin))  when it does not (closing only)

and compares a_req with the ego's braking capacity a_cap(v_e) = (Fb_max +
T_lim(ω)·gr/rw + cr·m·g)/m (drag ignored: conservative). It enters
emergency braking when a_req > ``enter``·a_cap and leaves it when a_req <
``leave``·a_cap (hysteresis). In emergency the command is full braking:
friction brake at its limit and the motor at its regenerative limit.

The thresholds leave the MPC alone in normal following: with a perfect
forecast on HWFET and UDDS a_req stays below 0.45·a_cap (see the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import VehicleParams
from ..vehicle import motor_speed_radps, motor_torque_limit_Nm, rolling_resistance_N

A_T_MIN_MPS2 = 0.1  # below this the target counts as not braking


def braking_capacity_mps2(speed_mps: float, p: VehicleParams) -> float:
    """Deceleration of full braking (friction brake + regenerative limit + rolling), drag ignored."""
    lim = float(motor_torque_limit_Nm(motor_speed_radps(speed_mps, p), p))
    return (p.brake_force_max_N + lim * p.gear_ratio / p.wheel_radius_m + float(rolling_resistance_N(p))) / p.mass_kg


def required_deceleration_mps2(gap_m: float, ego_speed_mps: float, target_speed_mps: float,
                               target_decel_mps2: float, margin_m: float) -> float:
    """Ego deceleration needed to stop ``margin_m`` behind a target braking at ``target_decel_mps2``."""
    ve, vt = max(ego_speed_mps, 0.0), max(target_speed_mps, 0.0)
    if target_decel_mps2 > A_T_MIN_MPS2:
        room = gap_m + vt * vt / (2.0 * target_decel_mps2) - margin_m
        return np.inf if room <= 0 else ve * ve / (2.0 * room)
    closing = ve - vt
    if closing <= 0:
        return 0.0
    room = gap_m - margin_m
    return np.inf if room <= 0 else closing * closing / (2.0 * room)


@dataclass
class EmergencyMonitor:
    vehicle: VehicleParams
    ts_s: float
    margin_m: float
    enter: float = 0.7
    leave: float = 0.4

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        self.active = False
        self._prev_target_speed: float | None = None
        self.last_ratio = 0.0

    def update(self, gap_m: float, ego_speed_mps: float, target_speed_mps: float,
               forecast_speed_mps: np.ndarray | None = None) -> bool:
        """Feed one observation; True while emergency braking is required."""
        a_meas = 0.0 if self._prev_target_speed is None else (self._prev_target_speed - target_speed_mps) / self.ts_s
        self._prev_target_speed = target_speed_mps
        a_fc = 0.0
        if forecast_speed_mps is not None and len(forecast_speed_mps) > 1:
            a_fc = (forecast_speed_mps[0] - forecast_speed_mps[1]) / self.ts_s
        a_t = max(a_meas, a_fc, 0.0)
        a_req = required_deceleration_mps2(gap_m, ego_speed_mps, target_speed_mps, a_t, self.margin_m)
        ratio = a_req / braking_capacity_mps2(ego_speed_mps, self.vehicle)
        self.last_ratio = float(ratio)
        if ego_speed_mps <= 0.0:
            self.active = False
        elif self.active:
            self.active = ratio > self.leave
        else:
            self.active = ratio > self.enter
        return self.active

    def command(self, ego_speed_mps: float) -> tuple[float, float]:
        """Full braking: (motor torque, brake force)."""
        p = self.vehicle
        lim = float(motor_torque_limit_Nm(motor_speed_radps(ego_speed_mps, p), p))
        return -lim, p.brake_force_max_N
