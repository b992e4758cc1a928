"""Transmission block: fixed ratio, efficiency switching with the power flow, idle loss.

Wheel torque T_w (the part the motor supplies, after friction braking) and
wheel speed ω_w = v̄/rw give the motor-side shaft speed ω = gr·ω_w and torque

    motoring   (T_w ≥ 0):  T = T_w / (gr·η) + P_idle/ω
    generating (T_w < 0):  T = T_w·η / gr    + P_idle/ω

(the idle loss is drawn whenever the wheels turn; an optional cold-start drag
torque T_cold·exp(−t/τ) adds to it). The transmission loss is T·ω − T_w·ω_w ≥ 0.
"""

from __future__ import annotations

import numpy as np

from ..params import VehicleParams
from .params import TransmissionParams


def efficiency(p: VehicleParams, q: TransmissionParams) -> float:
    return p.transmission_efficiency if q.efficiency is None else q.efficiency


def shaft_speed_radps(wheel_speed_radps, p: VehicleParams):
    return np.asarray(wheel_speed_radps, float) * p.gear_ratio


def idle_torque_Nm(shaft_speed_radps, q: TransmissionParams):
    w = np.asarray(shaft_speed_radps, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w > 0, q.idle_loss_W / np.where(w > 0, w, 1.0), 0.0)


def drag_torque_Nm(shaft_speed_radps, q: TransmissionParams, cold_factor=0.0, extra_Nm=0.0):
    """Idle loss as a torque (P_idle/ω) plus the cold-start drag torque × exp(−t/τ) plus ``extra_Nm``
    (the temperature-dependent parasitic drag of :mod:`ecocacc.qss.thermal`), 0 at rest."""
    w = np.asarray(shaft_speed_radps, float)
    cold = q.cold_drag_torque_Nm * np.asarray(cold_factor, float) + np.asarray(extra_Nm, float)
    return idle_torque_Nm(w, q) + np.where(w > 0, cold, 0.0)


def shaft_torque_Nm(wheel_torque_Nm, shaft_speed_radps, p: VehicleParams, q: TransmissionParams, cold_factor=0.0,
                    extra_Nm=0.0):
    """Motor-side torque for a wheel torque (see module docstring)."""
    eta = efficiency(p, q)
    tw = np.asarray(wheel_torque_Nm, float)
    gear = np.where(tw >= 0, tw / (p.gear_ratio * eta), tw * eta / p.gear_ratio)
    return gear + drag_torque_Nm(shaft_speed_radps, q, cold_factor, extra_Nm)


def wheel_torque_for_shaft_Nm(shaft_torque, shaft_speed_radps, p: VehicleParams, q: TransmissionParams,
                              cold_factor=0.0, extra_Nm=0.0):
    """Inverse of :func:`shaft_torque_Nm` (used to split braking between motor and friction brakes)."""
    eta = efficiency(p, q)
    t = np.asarray(shaft_torque, float) - drag_torque_Nm(shaft_speed_radps, q, cold_factor, extra_Nm)
    return np.where(t >= 0, t * p.gear_ratio * eta, t * p.gear_ratio / eta)
