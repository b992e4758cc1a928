"""Intelligent Driver Model (Treiber, Hennecke & Helbing 2000), as SUMO's ``IDM``.

Equations (Treiber, Hennecke & Helbing, "Congested traffic states in
empirical observations and microscopic simulations", Phys. Rev. E 62 (2000)
1805, eqs. 1-2), with gap s the bumper-to-bumper distance (``gap_m``):

    s*(v, Δv) = s0 + max(0, v·T + v·Δv / (2·√(a·b)))      Δv = v − v_target
    dv/dt     = a · (1 − (v/v0)^δ − (s*/s)²)

discretised as SUMO does with one iteration per step (``MSCFModel_IDM::_v``,
SUMO 1.28, ``stepping`` ≥ Ts): v_des(t_k+1) = max(0, v + a_IDM·Ts), the
deceleration limited to ``b_max_mps2`` (SUMO's emergencyDecel bound in
``finalizeSpeed``). v_des is reached through the vehicle's torque and brake
envelope exactly as the fixed-gap ACC does.

Default parameters: Treiber, Hennecke & Helbing (2000), Table I (highway):
v0 = 120 km/h, T = 1.6 s, a = 0.73 m/s², b = 1.67 m/s², δ = 4, s0 = 2 m.
"""

from __future__ import annotations

import math
import time
from typing import Literal

from pydantic import Field

from ..control import Command, Observation
from ..params import Frozen, VehicleParams
from ..plant import Plant, PlantEnvelope
from .fixed_gap import REST_BELOW_MPS, command_for_speed

GAP_FLOOR_M = 1e-6
"""The gap in (s*/s)² is floored here (SUMO: NUMERICAL_EPS), to avoid the singularity at contact."""


class IDMSpec(Frozen):
    """Scenario entry ``{type: idm}`` (every key optional)."""

    type: Literal["idm"] = "idm"
    v0_mps: float = Field(120 / 3.6, gt=0, description="v0: desired speed. Treiber et al. (2000) Table I: 120 km/h.")
    time_gap_s: float = Field(1.6, ge=0, description="T: safe time headway. Treiber et al. (2000) Table I: 1.6 s.")
    a_max_mps2: float = Field(0.73, gt=0, description="a: maximum acceleration. Treiber et al. (2000) Table I: 0.73 m/s².")
    b_comf_mps2: float = Field(1.67, gt=0, description="b: comfortable deceleration. Treiber et al. (2000) Table I: 1.67 m/s².")
    s0_m: float = Field(2.0, ge=0, description="s0: minimum (jam) gap. Treiber et al. (2000) Table I: 2 m.")
    delta: float = Field(4.0, gt=0, description="δ: acceleration exponent. Treiber et al. (2000) Table I: 4.")
    b_max_mps2: float = Field(9.0, gt=0, description="Largest commanded deceleration. SUMO's emergencyDecel default (9 m/s²); the brakes may allow less.")


def idm_acceleration_mps2(spec: IDMSpec, gap_m: float, v: float, v_target: float) -> float:
    """The IDM acceleration (Treiber et al. 2000, eqs. 1-2)."""
    s_star = spec.s0_m + max(0.0, v * spec.time_gap_s + v * (v - v_target) / (2.0 * math.sqrt(spec.a_max_mps2 * spec.b_comf_mps2)))
    s = max(gap_m, GAP_FLOOR_M)
    return spec.a_max_mps2 * (1.0 - (v / spec.v0_mps) ** spec.delta - (s_star / s) ** 2)


class IDM:
    horizon_steps = 1

    def __init__(self, name: str, spec: IDMSpec, vehicle: VehicleParams, ts_s: float,
                 envelope: PlantEnvelope | None = None):
        self.name = name
        self.spec = spec
        self.ts = float(ts_s)
        self.plant = Plant(vehicle, ts_s, envelope)

    def reset(self) -> None:
        pass

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        a = max(idm_acceleration_mps2(self.spec, obs.gap_m, obs.ego_speed_mps, obs.target_speed_mps), -self.spec.b_max_mps2)
        v_des = max(0.0, obs.ego_speed_mps + a * self.ts)
        torque, brake, status = command_for_speed(self.plant, obs, float(obs.forecast.speed_mps[1]), v_des, REST_BELOW_MPS)
        return Command(torque, brake, status=status, solve_time_s=time.perf_counter() - t0)
