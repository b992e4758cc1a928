"""CACC with the target's transmitted acceleration as feed-forward (Ploeg et al. 2011).

Equations (Ploeg, Scheepers, van Nunen, van de Wouw & Nijmeijer, "Design and
experimental evaluation of cooperative adaptive cruise control", IEEE ITSC
2011, eqs. 2-8), gap d = bumper-to-bumper distance (``gap_m``):

    e     = d − (r + h·v)                   spacing error, constant time gap h
    ė     = v_target − v − h·a              a: the ego's acceleration
    h·u̇   = −u + k_p·e + k_d·ė + u_target   u_target: the target's acceleration, sent over V2V

discretised by forward Euler over one step Ts: u ← u + (Ts/h)·(−u + k_p·e +
k_d·ė + u_target), clipped to [−b_max, a_max], then v_des(t_k+1) =
max(0, v + u·Ts), reached through the vehicle's torque and brake envelope
exactly as the fixed-gap ACC does. a is the ego's acceleration over the last
step and u_target the target's, (v_target,k − v_target,k−1)/Ts: what a V2V
message sent at t_k can carry (it is measured, not forecast, so this
controller needs no forecast and behaves the same under any forecast type).

Defaults: Ploeg et al. (2011)'s experimental values h = 0.7 s, k_p = 0.2 s⁻²,
k_d = 0.7 s⁻¹; r = 2 m is our choice (the MPC's lower gap bound).
"""

from __future__ import annotations

import time
from typing import Literal

from pydantic import Field

from ..control import Command, Observation
from ..params import Frozen, VehicleParams
from ..plant import Plant, PlantEnvelope
from .fixed_gap import REST_BELOW_MPS, command_for_speed


class CACCSpec(Frozen):
    """Scenario entry ``{type: cacc}`` (every key optional)."""

    type: Literal["cacc"] = "cacc"
    time_gap_s: float = Field(0.7, gt=0, le=5.0, description="h: time gap. Ploeg et al. (2011): 0.7 s.")
    standstill_m: float = Field(2.0, ge=0, description="r: standstill gap. Our choice: 2 m, the MPC's lower gap bound.")
    kp_per_s2: float = Field(0.2, ge=0, description="k_p. Ploeg et al. (2011): 0.2 s⁻².")
    kd_per_s: float = Field(0.7, ge=0, description="k_d. Ploeg et al. (2011): 0.7 s⁻¹.")
    a_max_mps2: float = Field(2.6, gt=0, description="Largest commanded acceleration. SUMO's passenger-car accel default (2.6 m/s²).")
    b_max_mps2: float = Field(9.0, gt=0, description="Largest commanded deceleration. SUMO's emergencyDecel default (9 m/s²).")


class CACC:
    horizon_steps = 1

    def __init__(self, name: str, spec: CACCSpec, vehicle: VehicleParams, ts_s: float,
                 envelope: PlantEnvelope | None = None):
        self.name = name
        self.spec = spec
        self.ts = float(ts_s)
        self.plant = Plant(vehicle, ts_s, envelope)
        self.reset()

    def reset(self) -> None:
        self.u = 0.0
        self.prev: tuple[float, float] | None = None  # (ego speed, target speed) at the last step

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        sp = self.spec
        v, vt = obs.ego_speed_mps, obs.target_speed_mps
        if self.prev is None:
            a_ego, a_target = self.u, 0.0
        else:
            a_ego, a_target = (v - self.prev[0]) / self.ts, (vt - self.prev[1]) / self.ts
        self.prev = (v, vt)
        e = obs.gap_m - (sp.standstill_m + sp.time_gap_s * v)
        e_dot = vt - v - sp.time_gap_s * a_ego
        u = self.u + self.ts / sp.time_gap_s * (-self.u + sp.kp_per_s2 * e + sp.kd_per_s * e_dot + a_target)
        self.u = min(max(u, -sp.b_max_mps2), sp.a_max_mps2)
        v_des = max(0.0, v + self.u * self.ts)
        torque, brake, status = command_for_speed(self.plant, obs, float(obs.forecast.speed_mps[1]), v_des, REST_BELOW_MPS)
        return Command(torque, brake, status=status, solve_time_s=time.perf_counter() - t0)
