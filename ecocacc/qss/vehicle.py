"""Vehicle block: from the speed (and gap) trace to the force and torque at the wheels.

Discretisation, consistent with the plant's grid: speed samples v[k] at
t = k·Ts; step k spans [t_k, t_k+1] with mean acceleration
a_k = (v[k+1] − v[k])/Ts and mean speed v̄_k = (v[k] + v[k+1])/2. Powers of a
step are forces × v̄_k, so the inertial work m·a_k·v̄_k·Ts equals the exact
kinetic-energy change ½·m·(v[k+1]² − v[k]²): the energy balance telescopes.

Forces (physics from :mod:`ecocacc.vehicle`, the single source of truth):
drag ½ρAf·cd(d̄)·v̄² with the nonlinear cd(d) of eq. 4.8 at the mean gap of
the step (or cd0 when there is no gap or ``nominal_drag``), rolling
resistance cr·m·g (plus an optional coast-down term B·v̄) whenever the car
moves, inertia of the car and of the wheels (J_w/rw²).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import VehicleParams
from ..vehicle import aero_drag_force_N, drag_coefficient, rolling_resistance_N
from .params import VehicleBlockParams


@dataclass(frozen=True)
class VehicleBlockResult:
    speed_mean_mps: np.ndarray
    accel_mps2: np.ndarray
    gap_mean_m: np.ndarray
    cd: np.ndarray
    drag_force_N: np.ndarray
    rolling_force_N: np.ndarray
    inertia_force_N: np.ndarray
    """Translational m·a plus the wheels' J_w·a/rw²."""
    wheel_force_N: np.ndarray
    wheel_torque_Nm: np.ndarray
    wheel_speed_radps: np.ndarray
    moving: np.ndarray
    """False for steps that start and end at rest (no force, no losses but the auxiliaries)."""
    kinetic_J: np.ndarray
    """Change of the kinetic energy of car body and wheels over the step."""


def vehicle_block(speed_mps: np.ndarray, gap_m: np.ndarray | None, ts_s: float, p: VehicleParams,
                  q: VehicleBlockParams, nominal_drag: bool = False) -> VehicleBlockResult:
    v = np.asarray(speed_mps, float)
    v0, v1 = v[:-1], v[1:]
    vm = 0.5 * (v0 + v1)
    a = (v1 - v0) / ts_s
    moving = vm > 0.0
    if gap_m is None or nominal_drag:
        gap_mean = np.full_like(vm, np.nan) if gap_m is None else 0.5 * (np.asarray(gap_m, float)[:-1] + np.asarray(gap_m, float)[1:])
        cd = np.full_like(vm, p.cd0)
    else:
        g = np.asarray(gap_m, float)
        gap_mean = 0.5 * (g[:-1] + g[1:])
        # eq. 4.8 holds for gaps > 0; a trajectory that collided (gap ≤ 0) is evaluated at d = 0 there
        # and the steps are counted by the chain (``nonpositive_gap_steps``).
        cd = np.asarray(drag_coefficient(np.maximum(gap_mean, 0.0), p), float)
    drag = np.asarray(aero_drag_force_N(vm, cd, p), float)
    rolling = np.where(moving, rolling_resistance_N(p) + q.linear_road_load_N_per_mps * vm, 0.0)
    m_eff = p.mass_kg + q.wheel_inertia_kgm2 / p.wheel_radius_m**2
    inertia = m_eff * a
    force = inertia + drag + rolling
    kinetic = 0.5 * m_eff * (v1 * v1 - v0 * v0)
    return VehicleBlockResult(
        speed_mean_mps=vm, accel_mps2=a, gap_mean_m=gap_mean, cd=cd, drag_force_N=drag,
        rolling_force_N=rolling, inertia_force_N=inertia, wheel_force_N=force,
        wheel_torque_Nm=force * p.wheel_radius_m, wheel_speed_radps=vm / p.wheel_radius_m,
        moving=moving, kinetic_J=kinetic,
    )
