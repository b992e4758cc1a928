"""Ambient temperature in the evaluator: cabin climate load, driveline warm-up, battery resistance.

Three relations, each with its source in the Field descriptions of
:mod:`ecocacc.qss.params`:

- cabin (:class:`~ecocacc.qss.params.ClimateParams`): one thermal node,
  ``C·dT/dt = Q − UA·(T − T_amb)``; below the heating set point the heater,
  above the cooling one the A/C, delivers the Q that brings the cabin to its
  set point within one step, capped at its capacity (and never reversed);
  electric power Q/η_heater (heating) or |Q|/COP (cooling);
- driveline (:class:`~ecocacc.qss.params.TransmissionParams`): the parasitic
  force ``F_T·(exp(−b·(θ − T_ref)) − 1)`` at the wheels, θ = T_amb − ΔT_w·w,
  where the warm-up deficit w is 1 at a cold start and decays as exp(−t/τ_w)
  while the car is on (and recovers towards 1 while it is parked);
- battery (:class:`~ecocacc.qss.params.BatteryParams`): the Arrhenius factor
  ``exp(Ea/R_gas·(1/T − 1/T_ref))`` on the internal resistance, battery at ambient.

The states are integrated step by step (explicit Euler for the cabin, exact
exponential for the warm-up deficit) on any increasing time grid, with an
optional ``on`` mask: parked (key-off) steps draw no climate power and let the
cabin and driveline relax towards ambient (the 10-minute soak of the Argonne
tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ClimateParams, QSSParams, TransmissionParams

R_GAS = 8.314462618  # J/(mol·K)
KELVIN = 273.15


@dataclass(frozen=True)
class ThermalProfile:
    """Per step (over [t_k, t_k+1]) of a time grid."""

    t_s: np.ndarray
    climate_power_W: np.ndarray
    """Electric power of heating/cooling at the battery terminals."""
    cabin_C: np.ndarray
    """Cabin temperature at the start of each step."""
    drag_force_N: np.ndarray
    """Temperature-dependent parasitic force at the wheels (applied while the wheels turn)."""
    warm_deficit: np.ndarray
    """w in [0, 1]: 1 cold (soaked), 0 warm."""

    def at(self, t_s) -> "ThermalProfile":
        """The profile sampled at other step times (previous-value hold; for sub-stretches of a test)."""
        t = np.asarray(t_s, float)
        i = np.clip(np.searchsorted(self.t_s, t + 1e-9, side="right") - 1, 0, len(self.t_s) - 1)
        return ThermalProfile(t, self.climate_power_W[i], self.cabin_C[i], self.drag_force_N[i],
                              self.warm_deficit[i])


def battery_resistance_factor(temperature_C: float, activation_energy_J_per_mol: float, reference_C: float) -> float:
    """Arrhenius factor R(T)/R(T_ref)."""
    if activation_energy_J_per_mol == 0.0:
        return 1.0
    return float(np.exp(activation_energy_J_per_mol / R_GAS
                        * (1.0 / (temperature_C + KELVIN) - 1.0 / (reference_C + KELVIN))))


def parasitic_drag_N(theta_C, q: TransmissionParams):
    """F_T·(exp(−b·(θ − T_ref)) − 1): > 0 colder than T_ref, < 0 warmer."""
    th = np.asarray(theta_C, float)
    return q.temperature_drag_N * (np.exp(-q.temperature_drag_per_K * (th - q.temperature_reference_C)) - 1.0)


def cabin_steady_power_W(ambient_C: float, c: ClimateParams) -> float:
    """Electric climate power once the cabin holds its set point (no transient)."""
    if not c.enabled:
        return 0.0
    if ambient_C < c.heating_set_point_C:
        return min(c.cabin_conductance_W_per_K * (c.heating_set_point_C - ambient_C), c.heater_max_W) / c.heater_efficiency
    if ambient_C > c.cooling_set_point_C:
        return min(c.cabin_conductance_W_per_K * (ambient_C - c.cooling_set_point_C), c.cooling_max_W) / c.cooling_cop
    return 0.0


def thermal_profile(t_s, q: QSSParams, on=None, ambient_C: float | None = None) -> ThermalProfile:
    """Climate power, cabin temperature and parasitic drag on the step times ``t_s`` (t = 0 is key-on).

    ``on`` (bool per step, default all True): False = parked, key off. ``ambient_C``
    overrides ``q.ambient_C``. A warm start (``q.climate.cold_start`` false) holds the
    steady state throughout when the car is always on.
    """
    t = np.asarray(t_s, float)
    n = len(t)
    amb = q.ambient_C if ambient_C is None else float(ambient_C)
    c, tr = q.climate, q.transmission
    on_mask = np.ones(n, bool) if on is None else np.asarray(on, bool)
    if n == 0:
        e = np.zeros(0)
        return ThermalProfile(t, e, e, e, e)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if n > 1 else 0.1))
    cold = c.cold_start
    # --- driveline warm-up deficit w: exact first-order steps
    decay = np.exp(-np.maximum(dt, 0.0) / tr.warm_time_constant_s)
    if not cold and on_mask.all():
        w = np.zeros(n)
    else:
        w = np.empty(n)
        wk = 1.0 if cold else 0.0
        for k in range(n):
            w[k] = wk
            wk = wk * decay[k] if on_mask[k] else 1.0 - (1.0 - wk) * decay[k]
    theta = amb - tr.warm_rise_K * w
    drag = parasitic_drag_N(theta, tr) if tr.temperature_drag_N else np.zeros(n)
    # --- cabin
    if not c.enabled:
        z = np.zeros(n)
        return ThermalProfile(t, z, np.full(n, amb), drag, w)
    heat_sp, cool_sp = c.heating_set_point_C, c.cooling_set_point_C
    steady_cabin = heat_sp if amb < heat_sp else (cool_sp if amb > cool_sp else amb)
    if not cold and on_mask.all():
        p = np.full(n, cabin_steady_power_W(amb, c))
        return ThermalProfile(t, p, np.full(n, steady_cabin), drag, w)
    UA, C = c.cabin_conductance_W_per_K, c.cabin_capacity_J_per_K
    qh, qc = c.heater_max_W, c.cooling_max_W
    T = amb if cold else steady_cabin
    # the mode follows the ambient (an automatic climate heats below the heating set point, cools above
    # the cooling one); the heat flow never reverses within a mode
    heating, cooling = amb < heat_sp, amb > cool_sp
    cabin = np.empty(n)
    power = np.zeros(n)
    for k in range(n):
        cabin[k] = T
        h = dt[k]
        loss = UA * (T - amb)
        Q = 0.0
        if on_mask[k] and h > 0:
            if heating:
                Q = min(max(loss + C * (heat_sp - T) / h, 0.0), qh)
                power[k] = Q / c.heater_efficiency
            elif cooling:
                Q = max(min(loss + C * (cool_sp - T) / h, 0.0), -qc)
                power[k] = -Q / c.cooling_cop
        T = T + (Q - loss) * h / C
    return ThermalProfile(t, power, cabin, drag, w)
