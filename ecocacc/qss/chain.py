"""The backward quasistatic chain (thesis §7.1, after the ETH QSS Toolbox).

speed (and gap) trace → vehicle block → friction brake / regeneration split
→ transmission → motor (map, rotor inertia, envelope) → + auxiliaries →
battery (OCV, resistance, SOC).

Per step k (over [t_k, t_k+1]) everything is evaluated at the mean speed and
mean acceleration of the step (see :mod:`ecocacc.qss.vehicle`). Energy
balance, per step and in total (all J, ``battery_chem_J = Σ Voc·I·Ts``):

    battery_chem = kinetic + drag + rolling + brake + transmission_loss
                   + motor_loss + battery_loss + auxiliary − battery_unmet

``kinetic`` is the change of the kinetic energy of car, wheels and rotor.
``auxiliary`` includes the cabin climate load and ``transmission_loss`` the
temperature-dependent parasitic drag (:mod:`ecocacc.qss.thermal`; also per
step as ``climate_power_W`` and ``parasitic_drag_N``).
``battery_unmet`` is non-zero only on steps beyond the battery's maximum
power Voc²/4R (reported). Every term is computed from its own physical
expression, and :attr:`EnergyResult.balance_residual_J` checks the sum
*without* the unmet term: it closes only when the battery could deliver
(``bookkeeping_residual_J`` is the identity with the unmet term).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..params import VehiclePreset
from . import transmission as tx
from .auxiliary import auxiliary_power_W, warmup_factor
from .battery import battery_block
from .motor import MotorMap, ScaledMotor
from .params import QSSParams, qss_params_for
from .thermal import ThermalProfile, battery_resistance_factor, thermal_profile
from .vehicle import vehicle_block

if TYPE_CHECKING:
    import pandas as pd

J_PER_KWH = 3.6e6

ENERGY_TERMS = ("kinetic_J", "drag_J", "rolling_J", "brake_J", "transmission_loss_J",
                "motor_loss_J", "battery_loss_J", "auxiliary_J")
"""The terms that add up to the battery's electrochemical energy (plus −battery_unmet_J)."""


@dataclass
class EnergyResult:
    """Per-step arrays (length = samples − 1) and totals of one evaluated trace."""

    steps: dict[str, np.ndarray]
    totals: dict[str, float]
    counts: dict[str, int]
    params: QSSParams
    preset: VehiclePreset
    ts_s: float
    soc_final: float
    messages: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        """True when no step left the motor envelope or the battery's limits."""
        return not any(self.counts.values())

    @property
    def balance_residual_J(self) -> float:
        return self.totals["balance_residual_J"]

    @property
    def balance_relative(self) -> float:
        return self.totals["balance_relative"]

    def to_pandas(self) -> "pd.DataFrame":
        import pandas as pd

        return pd.DataFrame(self.steps)

    def breakdown_J(self) -> dict[str, float]:
        return {k: self.totals[k] for k in ENERGY_TERMS}


def _as_array(x, name: str) -> np.ndarray:
    a = np.asarray(x, float)
    if a.ndim != 1 or len(a) < 2:
        raise InputError(None, name, f"shape {a.shape}", "a 1-D array of at least 2 samples")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InputError(None, f"{name}[{bad[0]}]", a[bad[0]], "finite numbers")
    return a


def evaluate(speed_mps, gap_m, ts_s: float, preset: VehiclePreset, qss_params: QSSParams | None = None, *,
             nominal_drag: bool = False, initial_soc: float | None = None, t0_s: float = 0.0,
             motor_map: MotorMap | None = None, thermal: ThermalProfile | None = None) -> EnergyResult:
    """Evaluate one speed trace sampled every ``ts_s`` (speed ≥ 0; gap None = no slipstream).

    ``nominal_drag=True`` evaluates with cd(d) = cd0 whatever the gap (for the
    slipstream / smoothing decomposition). ``initial_soc`` overrides the
    battery's initial SOC. The ambient temperature ``qss_params.ambient_C`` acts
    through :mod:`ecocacc.qss.thermal` (climate load in the auxiliary load,
    parasitic drag at the shaft, battery resistance); ``thermal`` gives that
    profile precomputed (a measured test with parked periods), otherwise it is
    computed for key-on at t = 0.
    """
    p = preset.vehicle
    q = qss_params or qss_params_for(preset)
    v = _as_array(speed_mps, "speed_mps")
    if np.any(v < 0):
        i = int(np.flatnonzero(v < 0)[0])
        raise InputError(None, f"speed_mps[{i}]", float(v[i]), "speeds ≥ 0 m/s")
    g = None if gap_m is None else _as_array(gap_m, "gap_m")
    if g is not None and len(g) != len(v):
        raise InputError(None, "gap_m", f"{len(g)} samples", f"as many samples as speed_mps ({len(v)})")
    if not ts_s > 0:
        raise InputError(None, "ts_s", ts_s, "a positive step in seconds")
    n = len(v) - 1

    # --- vehicle block
    vb = vehicle_block(v, g, ts_s, p, q.vehicle, nominal_drag)
    moving = vb.moving

    # --- motor speeds and rotor inertia
    motor = ScaledMotor(p, q.motor, motor_map)
    w_end = tx.shaft_speed_radps(v / p.wheel_radius_m, p)       # at the samples
    w = 0.5 * (w_end[:-1] + w_end[1:])                          # mean over each step
    J_r = q.motor.rotor_inertia_kgm2
    rotor_torque = J_r * (w_end[1:] - w_end[:-1]) / ts_s
    rotor_kinetic = 0.5 * J_r * (w_end[1:] ** 2 - w_end[:-1] ** 2)

    # --- regeneration limit and friction brakes
    tw_demand = vb.wheel_torque_Nm
    t_env = motor.torque_limit_Nm(w)
    fade = motor.regen_fade(vb.speed_mean_mps)
    t_cap = t_env if q.motor.regen_torque_max_Nm is None else np.minimum(t_env, q.motor.regen_torque_max_Nm)
    t_regen_env = -t_cap * fade                                  # most negative shaft torque by envelope/cap/fade
    t_steps = t0_s + ts_s * np.arange(n)
    th = thermal.at(t_steps) if thermal is not None else thermal_profile(t_steps, q)
    climate = th.climate_power_W
    aux = auxiliary_power_W(t_steps, q.auxiliary) + climate
    cold = warmup_factor(t_steps, q.auxiliary) if q.transmission.cold_drag_torque_Nm else 0.0
    # temperature-dependent parasitic force, as a drag torque at the motor shaft (while the wheels turn)
    extra = th.drag_force_N * p.wheel_radius_m / p.gear_ratio
    # battery charge power: P_e + P_aux ≥ −P_charge_max
    pe_floor = -q.battery.charge_power_max_W - aux
    pe_env = motor.electric_power_W(t_regen_env, w)
    need = (tw_demand < 0) & (pe_env < pe_floor)
    t_regen = t_regen_env.copy()
    if np.any(need):
        t_regen[need] = motor.regen_torque_for_power_Nm(w[need], pe_floor[need], t_regen_env[need])
    # the wheel torque the motor can absorb at that shaft torque (rotor inertia is on the motor side)
    tw_min = np.minimum(tx.wheel_torque_for_shaft_Nm(t_regen - rotor_torque, w, p, q.transmission, cold, extra), 0.0)
    tw_motor = np.where(tw_demand < tw_min, tw_min, tw_demand)
    tw_motor = np.where(moving, tw_motor, 0.0)
    brake_torque = tw_motor - np.where(moving, tw_demand, 0.0)   # ≥ 0
    brake_force = brake_torque / p.wheel_radius_m

    # --- transmission
    t_shaft = np.where(moving, tx.shaft_torque_Nm(tw_motor, w, p, q.transmission, cold, extra), 0.0)
    t_motor = t_shaft + rotor_torque
    wheel_power = tw_motor * vb.wheel_speed_radps
    trans_loss = (t_shaft * w - wheel_power) * ts_s

    # --- motor
    p_mech = t_motor * w
    groups = motor.loss_groups_W(t_motor, w)
    p_loss_m = motor.loss_W(t_motor, w)
    p_elec = p_mech + p_loss_m
    regen_power = np.maximum(-p_elec, 0.0)

    # --- envelope check (never clipped)
    lim_mean = t_env
    lim_start = motor.torque_limit_Nm(w_end[:-1])
    lim_end = motor.torque_limit_Nm(w_end[1:])
    tol = 1e-9 * p.motor_torque_max_Nm
    over_torque = np.abs(t_motor) > np.minimum(lim_mean, np.maximum(lim_start, lim_end)) + tol
    over_speed = np.maximum(w_end[:-1], w_end[1:]) > p.motor_speed_max_radps * (1 + 1e-12)
    over_torque &= ~over_speed
    # friction brake beyond its limit (never clipped): more braking than the car's brakes and motor can give
    over_brake = brake_force > p.brake_force_max_N * (1 + 1e-9)

    # --- battery
    p_term = p_elec + aux
    r_factor = battery_resistance_factor(q.ambient_C, q.battery.resistance_activation_energy_J_per_mol,
                                         q.battery.resistance_reference_C)
    bat = battery_block(p_term, ts_s, q.battery, initial_soc, resistance_factor=r_factor)

    # --- energies per step
    drag_J = vb.drag_force_N * vb.speed_mean_mps * ts_s
    roll_J = vb.rolling_force_N * vb.speed_mean_mps * ts_s
    kin_J = vb.kinetic_J + rotor_kinetic
    brake_J = brake_force * vb.speed_mean_mps * ts_s
    steps = {
        "t_s": t_steps,
        "speed_mean_mps": vb.speed_mean_mps,
        "accel_mps2": vb.accel_mps2,
        "gap_mean_m": vb.gap_mean_m,
        "cd": vb.cd,
        "drag_force_N": vb.drag_force_N,
        "rolling_force_N": vb.rolling_force_N,
        "inertia_force_N": vb.inertia_force_N,
        "wheel_force_N": vb.wheel_force_N,
        "wheel_torque_Nm": vb.wheel_torque_Nm,
        "brake_force_N": brake_force,
        "motor_speed_radps": w,
        "motor_torque_Nm": t_motor,
        "motor_torque_limit_Nm": lim_mean,
        "motor_efficiency": motor.efficiency(t_motor, w),
        "motor_power_W": p_elec,
        "motor_copper_loss_W": groups["copper_W"],
        "motor_iron_loss_W": groups["iron_W"],
        "motor_friction_loss_W": groups["friction_W"],
        "motor_inverter_loss_W": groups["inverter_W"],
        "auxiliary_power_W": aux,
        "climate_power_W": climate,
        "parasitic_drag_N": th.drag_force_N,
        "battery_power_W": p_term,
        "battery_current_A": bat.current_A,
        "battery_voc_V": bat.voc_V,
        "battery_voltage_V": bat.terminal_voltage_V,
        "battery_chem_power_W": bat.chem_power_W,
        "soc": bat.soc,
        "kinetic_J": kin_J,
        "drag_J": drag_J,
        "rolling_J": roll_J,
        "brake_J": brake_J,
        "transmission_loss_J": trans_loss,
        "motor_loss_J": p_loss_m * ts_s,
        "battery_loss_J": bat.loss_W * ts_s,
        "auxiliary_J": aux * ts_s,
        "battery_unmet_J": bat.unmet_power_W * ts_s,
        "battery_chem_J": bat.chem_power_W * ts_s,
        "battery_terminal_J": p_term * ts_s,
        "regen_J": regen_power * ts_s,
        "over_torque": over_torque,
        "over_speed": over_speed,
        "over_brake": over_brake,
        "over_battery_power": bat.over_power,
        "over_battery_current": bat.over_current,
    }
    totals = {k: float(np.sum(steps[k])) for k in (*ENERGY_TERMS, "battery_unmet_J", "battery_chem_J",
                                                   "battery_terminal_J", "regen_J")}
    # Kinetic energy from the end states alone: an independent check of the telescoping sum.
    m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m**2
    totals["kinetic_J"] = float(0.5 * m_eff * (v[-1] ** 2 - v[0] ** 2) + 0.5 * J_r * (w_end[-1] ** 2 - w_end[0] ** 2))
    # The balance the user sees closes only if the battery delivered what the
    # chain needed: the unmet power is *not* added back, so a run beyond the
    # battery's maximum power shows a residual (battery_unmet_J) and fails the
    # check. The book-keeping identity with it added back is kept separately.
    rhs = sum(totals[k] for k in ENERGY_TERMS)
    scale = sum(abs(totals[k]) for k in ENERGY_TERMS) + abs(totals["battery_chem_J"])
    totals["balance_residual_J"] = float(totals["battery_chem_J"] - rhs)
    totals["bookkeeping_residual_J"] = float(totals["battery_chem_J"] - rhs + totals["battery_unmet_J"])
    totals["balance_relative"] = float(abs(totals["balance_residual_J"]) / scale) if scale > 0 else 0.0
    distance = float(np.sum(vb.speed_mean_mps) * ts_s)
    totals["distance_m"] = distance
    totals["duration_s"] = float(n * ts_s)
    totals["energy_kWh"] = totals["battery_chem_J"] / J_PER_KWH
    totals["terminal_energy_kWh"] = totals["battery_terminal_J"] / J_PER_KWH
    totals["wh_per_km"] = (totals["battery_chem_J"] / 3600.0) / (distance / 1000.0) if distance > 0 else float("nan")
    totals["initial_speed_mps"] = float(v[0])
    totals["final_speed_mps"] = float(v[-1])
    totals["soc_initial"] = float(bat.soc[0]) if n else float("nan")
    totals["soc_final"] = float(bat.soc_final)
    counts = {
        "over_torque_steps": int(np.sum(over_torque)),
        "over_speed_steps": int(np.sum(over_speed)),
        "over_brake_steps": int(np.sum(over_brake)),
        "over_battery_power_steps": int(np.sum(bat.over_power)),
        "over_battery_current_steps": int(np.sum(bat.over_current)),
        "nonpositive_gap_steps": int(np.sum(vb.gap_mean_m <= 0)) if g is not None and not nominal_drag else 0,
    }
    messages = []
    if counts["over_torque_steps"]:
        i = int(np.flatnonzero(over_torque)[0])
        messages.append(f"{counts['over_torque_steps']} steps need more motor torque than the envelope "
                        f"(first at t = {steps['t_s'][i]:.1f} s: {t_motor[i]:.1f} Nm > {lim_mean[i]:.1f} Nm); not clipped")
    if counts["over_speed_steps"]:
        messages.append(f"{counts['over_speed_steps']} steps above the motor speed limit {p.motor_speed_max_radps:.1f} rad/s")
    if counts["over_brake_steps"]:
        i = int(np.flatnonzero(over_brake)[0])
        messages.append(f"{counts['over_brake_steps']} steps need more friction brake force than Fb_max "
                        f"(first at t = {steps['t_s'][i]:.1f} s: {brake_force[i]:.0f} N > "
                        f"{p.brake_force_max_N:.0f} N); not clipped")
    if counts["over_battery_power_steps"]:
        messages.append(f"{counts['over_battery_power_steps']} steps beyond the battery's maximum power Voc²/4R")
    if counts["nonpositive_gap_steps"]:
        messages.append(f"{counts['nonpositive_gap_steps']} steps with gap ≤ 0 (collision): drag taken at d = 0 there")
    if counts["over_battery_current_steps"]:
        messages.append(f"{counts['over_battery_current_steps']} steps beyond the battery's current limits")
    return EnergyResult(steps, totals, counts, q, preset, float(ts_s), float(bat.soc_final), messages)
