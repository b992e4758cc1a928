"""Constant-time-headway ACC: the Milanés & Shladover law, with the modes of SUMO's ``ACC`` model.

Equations (per step of length Ts, state at t_k; gap = bumper-to-bumper
distance, as ``gap_m`` everywhere in ecocacc):

    e   = gap − s0 − t_gap·v − m(v)            spacing error
    Δv  = v_target − v                          speed difference (radar)
    a   = k_gs·Δv + k_gx·e      gap mode        (|e| < 0.2 m and |v − v_set| < 0.1 m/s)
        = k_cs·Δv + k_cx·e      collision avoidance   (e < 0)
        = k_os·Δv + k_ox·e      gap closing           (otherwise)
    a   = k_sc·(v − v_set)      speed (cruise) control when gap > 120 m;
                                between 100 m and 120 m the previous mode is kept
    a  ← clip(a, −b_max, a_max)
    v_des(t_k+1) = max(0, v + a·Ts)

The gap-control law a = k1·e + k2·Δv with k1 = 0.23 s⁻², k2 = 0.07 s⁻¹ is
Milanés & Shladover, "Modeling cooperative and autonomous adaptive cruise
control dynamic responses using experimental data", Transp. Res. C 48
(2014), eq. 4; the gap-closing and collision-avoidance modes with their gains
and the 100/120 m switch to speed control are Xiao, Wang & van Arem, TRR 2623
(2017), exactly as SUMO implements them in ``MSCFModel_ACC`` (SUMO 1.28,
defaults ``speedControlGain`` −0.4, ``gapClosingControlGainSpeed`` 0.8,
``gapClosingControlGainSpace`` 0.04, ``gapControlGainSpeed`` 0.07,
``gapControlGainSpace`` 0.23, ``collisionAvoidanceGainSpeed`` 0.23,
``collisionAvoidanceGainSpace`` 0.8). m(v) is 0 unless
``speed_dependent_margin`` is set: then it is Xiao, Wang, Schakel & van Arem,
Transp. Res. C 96 (2018)'s margin, 2 m below 10.8 m/s, 75/v − 5 m up to
15 m/s, 0 above, as SUMO 1.28 adds it; SUMO's s0 is the vType's minGap
(its leader gap already excludes it). Not reproduced from SUMO: its override
by the Krauss safe speed + 2 m/s (``maximumSafeFollowSpeed``), an emergency
bound. With the same parameters ours and SUMO's agree to 1e-3 m/s in speed
on HWFET and UDDS windows (tests/test_sumo_crosscheck.py).

v_des is then reached through the vehicle's torque and brake envelope
exactly as the fixed-gap ACC does (:func:`ecocacc.acc.fixed_gap.command_for_speed`).
"""

from __future__ import annotations

import time
from typing import Literal

from pydantic import Field

from ..control import Command, Observation
from ..params import Frozen, VehicleParams
from ..plant import Plant, PlantEnvelope
from .fixed_gap import REST_BELOW_MPS, command_for_speed

SPEED_CONTROL_GAP_M = 120.0
"""Above this gap: speed (cruise) control. SUMO MSCFModel_ACC GAP_THRESHOLD_SPEEDCTRL."""
GAP_CONTROL_GAP_M = 100.0
"""Below this gap: gap control. SUMO MSCFModel_ACC GAP_THRESHOLD_GAPCTRL."""


def xiao_margin_m(v: float) -> float:
    """Speed-dependent spacing margin of Xiao et al. (2018), as in SUMO's ACC."""
    if v < 10.8:
        return 2.0
    if v <= 15.0:
        return 75.0 / v - 5.0
    return 0.0


class TimeGapSpec(Frozen):
    """Scenario entry ``{type: time-gap, time_gap_s: 1.5}``."""

    type: Literal["time-gap"] = "time-gap"
    time_gap_s: float = Field(
        1.5, gt=0, le=5.0,
        description="t_gap: desired time headway. 1.5 s: the bottom of the 1.5-2.2 s range in which ISO 15622 "
        "asks every ACC to offer a setting (SUMO's tau default is 1.0 s).")
    standstill_m: float = Field(
        2.0, ge=0,
        description="s0: gap kept at standstill, added to t_gap·v. Our choice: 2 m, the MPC's lower gap bound "
        "and Xiao et al. (2018)'s low-speed margin.")
    speed_dependent_margin: bool = Field(
        False, description="Add Xiao et al. (2018)'s speed-dependent margin m(v) as SUMO's ACC does "
        "(2 m below 10.8 m/s, 75/v − 5 m to 15 m/s). Off by default: s0 alone is the standstill gap.")
    set_speed_mps: float = Field(
        36.0, gt=0, description="v_set: cruise speed the driver set (used in speed control and the gap-mode "
        "test). Our choice: 36 m/s (~130 km/h), above every bundled trace.")
    speed_control_gain: float = Field(-0.4, lt=0, description="k_sc (1/s). SUMO speedControlGain default; Xiao et al. (2017).")
    gap_control_gain_speed: float = Field(0.07, ge=0, description="k_gs (1/s). Milanés & Shladover (2014) k2; SUMO gapControlGainSpeed.")
    gap_control_gain_space: float = Field(0.23, ge=0, description="k_gx (1/s²). Milanés & Shladover (2014) k1; SUMO gapControlGainSpace.")
    gap_closing_gain_speed: float = Field(0.8, ge=0, description="k_os (1/s). Xiao et al. (2017); SUMO gapClosingControlGainSpeed.")
    gap_closing_gain_space: float = Field(0.04, ge=0, description="k_ox (1/s²). Xiao et al. (2017); SUMO gapClosingControlGainSpace.")
    collision_avoidance_gain_speed: float = Field(0.23, ge=0, description="k_cs (1/s). SUMO collisionAvoidanceGainSpeed default.")
    collision_avoidance_gain_space: float = Field(0.8, ge=0, description="k_cx (1/s²). SUMO collisionAvoidanceGainSpace default.")
    a_max_mps2: float = Field(2.6, gt=0, description="Largest commanded acceleration. SUMO's passenger-car accel default (2.6 m/s²); the motor envelope may allow less.")
    b_max_mps2: float = Field(9.0, gt=0, description="Largest commanded deceleration. SUMO's emergencyDecel default (9 m/s²); the brakes may allow less.")


class TimeGapACC:
    horizon_steps = 1

    def __init__(self, name: str, spec: TimeGapSpec, vehicle: VehicleParams, ts_s: float,
                 envelope: PlantEnvelope | None = None):
        self.name = name
        self.spec = spec
        self.p = vehicle
        self.ts = float(ts_s)
        self.plant = Plant(vehicle, ts_s, envelope)
        self.gap_mode = True

    def reset(self) -> None:
        self.gap_mode = True

    def acceleration_mps2(self, gap: float, v: float, v_target: float) -> tuple[float, str]:
        """The law's acceleration and the mode that produced it."""
        sp = self.spec
        v_err = v - sp.set_speed_mps
        if gap > SPEED_CONTROL_GAP_M:
            self.gap_mode = False
        elif gap < GAP_CONTROL_GAP_M:
            self.gap_mode = True
        if not self.gap_mode:
            a, mode = sp.speed_control_gain * v_err, "speed"
        else:
            e = gap - sp.standstill_m - sp.time_gap_s * v - (xiao_margin_m(v) if sp.speed_dependent_margin else 0.0)
            dv = v_target - v
            if abs(e) < 0.2 and abs(v_err) < 0.1:
                a, mode = sp.gap_control_gain_speed * dv + sp.gap_control_gain_space * e, "gap"
            elif e < 0:
                a, mode = sp.collision_avoidance_gain_speed * dv + sp.collision_avoidance_gain_space * e, "collision-avoidance"
            else:
                a, mode = sp.gap_closing_gain_speed * dv + sp.gap_closing_gain_space * e, "gap-closing"
        return min(max(a, -sp.b_max_mps2), sp.a_max_mps2), mode

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        a, mode = self.acceleration_mps2(obs.gap_m, obs.ego_speed_mps, obs.target_speed_mps)
        v_des = max(0.0, obs.ego_speed_mps + a * self.ts)
        torque, brake, status = command_for_speed(self.plant, obs, float(obs.forecast.speed_mps[1]), v_des, REST_BELOW_MPS)
        return Command(torque, brake, status=status, solve_time_s=time.perf_counter() - t0, extra={"mode": mode})
