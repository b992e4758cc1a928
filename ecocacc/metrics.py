"""Summary figures of a closed-loop trajectory (kinematics, solver, controller-model energy)."""

from __future__ import annotations

import numpy as np

from .closedloop import Trajectory
from .powertrain import motor_power_model_W
from .qss.chain import J_PER_KWH  # noqa: F401 - the one definition; runner and optimum read it here
from .vehicle import motor_speed_radps


def model_energy_J(traj: Trajectory, model=None) -> float:
    """Energy of the trajectory by a controller model, signed.

    ``model``: an :class:`ecocacc.controller_model.ControllerModel` (the controller's own,
    resolved power model: its ``trajectory_energy_J``, the rule of its stage energy). None:
    the preset's eq. 4.18/4.19 power model, per step the applied torque constant and the
    motor speed the mean of its values at the two ends of the step (trapezoidal rule).
    """
    if model is not None:
        return float(np.sum(model.trajectory_energy_J(traj.columns)))
    c = traj.columns
    p, pm = traj.preset.vehicle, traj.preset.power_model
    w = motor_speed_radps(c["ego_speed_mps"], p)
    w_mid = 0.5 * (w[1:] + w[:-1])
    torque = c["motor_torque_Nm"][:-1]
    return float(np.sum(motor_power_model_W(torque, w_mid, pm)) * traj.ts_s)


def kinematic_summary(traj: Trajectory, model=None) -> dict:
    c = traj.columns
    gap = c["gap_m"]
    dv = c["target_speed_mps"] - c["ego_speed_mps"]
    distance = float(c["ego_pos_m"][-1] - c["ego_pos_m"][0])
    solve_ms = c["solve_time_s"][:-1] * 1e3
    e_model = model_energy_J(traj, model)
    return {
        "steps": int(traj.steps),
        "duration_s": float(c["t_s"][-1] - c["t_s"][0]),
        "distance_m": distance,
        "min_gap_m": float(gap.min()),
        "max_gap_m": float(gap.max()),
        "max_abs_dv_mps": float(np.abs(dv).max()),
        "final_gap_m": float(gap[-1]),
        "final_speed_mps": float(c["ego_speed_mps"][-1]),
        "collision": bool(np.any(gap <= 0.0)),
        "solve_ms_median": float(np.median(solve_ms)),
        "solve_ms_p95": float(np.percentile(solve_ms, 95)),
        "solve_ms_max": float(solve_ms.max()),
        "infeasible_steps": int(np.sum(c["infeasible"][:-1])),
        "fallback_steps": int(np.sum(c["fallback"][:-1])),
        "model_energy_kWh": e_model / J_PER_KWH,
        "model_wh_per_km": (e_model / 3600.0) / (distance / 1000.0) if distance > 0 else None,
        "wall_time_s": float(traj.wall_time_s),
    }
