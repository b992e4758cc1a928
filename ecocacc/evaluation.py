"""Energy evaluation of closed-loop runs: the QSS evaluator on every trajectory, savings.

:func:`evaluate` (pure) gives an :class:`Evaluation` of a set of
trajectories: one :class:`~ecocacc.qss.EnergyResult` per controller, the per-step
table written as ``energy.parquet``, and the energy keys of every summary
(DESIGN §6): ``energy_kWh`` (battery electrochemical energy drawn,
Σ Voc·I·Ts), ``wh_per_km``, and for every controller but the baseline
``savings_pct`` and ``savings_corrected_pct``.

End-state correction (:func:`end_state_correction`). Runs end in different
states: a controller may end closer to the target (further along) and
faster than the baseline. To compare at equal end states, the candidate's
energy is charged with what it would still need to reach the baseline's
end state, valued by its own chain:

    ΔE_kin = ½·m_eff·(v_b² − v_c²) + ½·J_r·(ω_b² − ω_c²)
    ΔE_kin,batt = ΔE_kin / η_drive   if ΔE_kin > 0   (must still accelerate)
                = ΔE_kin · η_regen   if ΔE_kin < 0   (could recover the surplus)
    ΔE_dist     = (s_b − s_c) · E_b / s_b            (distance at the baseline's
                                                      average battery energy per metre)
    E_c,corr = E_c + ΔE_kin,batt + ΔE_dist
    savings_corrected_pct = 100 · (E_b − E_c,corr) / E_b

with m_eff including the wheels, η_drive the candidate run's average
efficiency from battery (electrochemical) to wheel over its driving steps,
η_regen from wheel to battery over its braking steps (friction braking
included, as a real deceleration would blend them). E_b/s_b already is
battery energy, so it is not converted again. Identical end states give a
zero correction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
import pandas as pd

from .closedloop import Trajectory
from .qss import ENERGY_TERMS, J_PER_KWH, EnergyResult, QSSParams
from .qss import evaluate as qss_evaluate

ENERGY_COLUMNS = (
    "t_s", "wheel_force_N", "brake_force_N", "motor_torque_Nm", "motor_speed_radps", "motor_torque_limit_Nm",
    "motor_efficiency", "motor_power_W", "battery_power_W", "battery_current_A", "battery_voltage_V",
    "battery_chem_power_W", "soc", "cd", "speed_mean_mps", "accel_mps2", "gap_mean_m", "climate_power_W",
    *ENERGY_TERMS, "battery_chem_J", "battery_terminal_J", "regen_J", "over_torque", "over_brake",
)


@dataclass(frozen=True)
class EndState:
    speed_mps: float
    pos_m: float


def evaluate_trajectory(traj: Trajectory, qss_params: QSSParams | None = None, *,
                        nominal_drag: bool = False) -> EnergyResult:
    """The evaluator on a closed-loop trajectory (its ego speed and gap, its preset)."""
    c = traj.columns
    v = np.asarray(c["ego_speed_mps"], float)
    # round-off below zero (|v| < 1 nm/s) is rest; anything more negative is an error the evaluator reports
    v = np.where((v < 0) & (v > -1e-9), 0.0, v)
    return qss_evaluate(v, c["gap_m"], traj.ts_s, traj.preset, qss_params,
                        nominal_drag=nominal_drag, t0_s=float(c["t_s"][0]))


def chain_efficiencies(r: EnergyResult) -> tuple[float, float]:
    """(η_drive, η_regen) of a run: battery → wheel over driving steps, wheel → battery over braking steps.

    The motor's share of the electrochemical power is P_motor·Voc/V (the
    current it draws, times Voc). A run without driving (braking) steps gets
    η = 1 for that direction (nothing to average).
    """
    s = r.steps
    wheel_J = s["wheel_force_N"] * s["speed_mean_mps"] * r.ts_s
    with np.errstate(divide="ignore", invalid="ignore"):
        chem_motor_J = s["motor_power_W"] * np.where(s["battery_voltage_V"] > 0,
                                                     s["battery_voc_V"] / s["battery_voltage_V"], 1.0) * r.ts_s
    drive = wheel_J > 0
    brake = wheel_J < 0
    e_in = float(np.sum(chem_motor_J[drive]))
    eta_drive = float(np.sum(wheel_J[drive]) / e_in) if drive.any() and e_in > 0 else 1.0
    w_out = float(-np.sum(wheel_J[brake]))
    eta_regen = float(-np.sum(chem_motor_J[brake]) / w_out) if brake.any() and w_out > 0 else 1.0
    return eta_drive, max(eta_regen, 0.0)


def end_state_correction(candidate: EnergyResult, cand_end: EndState, baseline: EnergyResult,
                         base_end: EndState) -> dict[str, float]:
    """Energy (J) the candidate would still need to reach the baseline's end state (see module doc)."""
    p = candidate.preset.vehicle
    q = candidate.params
    m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m**2
    j_rot = q.motor.rotor_inertia_kgm2 * (p.gear_ratio / p.wheel_radius_m) ** 2
    d_kin = 0.5 * (m_eff + j_rot) * (base_end.speed_mps**2 - cand_end.speed_mps**2)
    eta_drive, eta_regen = chain_efficiencies(candidate)
    d_kin_batt = d_kin / eta_drive if d_kin > 0 else d_kin * eta_regen
    base_dist = baseline.totals["distance_m"]
    per_m = baseline.totals["battery_chem_J"] / base_dist if base_dist > 0 else 0.0
    d_dist = (base_end.pos_m - cand_end.pos_m) * per_m
    return {"kinetic_J": float(d_kin), "kinetic_battery_J": float(d_kin_batt), "distance_J": float(d_dist),
            "total_J": float(d_kin_batt + d_dist), "eta_drive": eta_drive, "eta_regen": eta_regen,
            "baseline_J_per_m": float(per_m)}


def savings_pct(energy_J: float, baseline_energy_J: float) -> float:
    """100·(E_b − E)/E_b; NaN when the baseline used no energy."""
    return 100.0 * (baseline_energy_J - energy_J) / baseline_energy_J if baseline_energy_J != 0 else float("nan")


def corrected_savings(candidate: EnergyResult, cand_end: EndState, baseline: EnergyResult,
                      base_end: EndState) -> dict[str, float]:
    """Savings against the baseline, raw and at equal end state."""
    corr = end_state_correction(candidate, cand_end, baseline, base_end)
    e_c = candidate.totals["battery_chem_J"]
    e_b = baseline.totals["battery_chem_J"]
    return {"savings_pct": savings_pct(e_c, e_b),
            "savings_corrected_pct": savings_pct(e_c + corr["total_J"], e_b),
            "energy_corrected_J": e_c + corr["total_J"], **{f"correction_{k}": v for k, v in corr.items()}}


def end_state_of(traj: Trajectory) -> EndState:
    c = traj.columns
    return EndState(float(c["ego_speed_mps"][-1]), float(c["ego_pos_m"][-1] - c["ego_pos_m"][0]))


def energy_summary(r: EnergyResult, nominal: EnergyResult | None = None) -> dict:
    t = r.totals
    out = {
        "energy_kWh": t["battery_chem_J"] / J_PER_KWH,
        "wh_per_km": t["wh_per_km"] if np.isfinite(t["wh_per_km"]) else None,
        "terminal_energy_kWh": t["battery_terminal_J"] / J_PER_KWH,
        "regen_kWh": t["regen_J"] / J_PER_KWH,
        "energy_breakdown_kWh": {k[:-2]: t[k] / J_PER_KWH for k in ENERGY_TERMS},
        "energy_balance_relative": t["balance_relative"],
        "soc_initial": t["soc_initial"],
        "soc_final": t["soc_final"],
        **{f"qss_{k}": v for k, v in r.counts.items()},
    }
    if nominal is not None:
        out["energy_nominal_drag_kWh"] = nominal.totals["battery_chem_J"] / J_PER_KWH
    return out


@dataclass(frozen=True)
class Evaluation:
    """The evaluator's verdict on a set of trajectories (read-only mappings).

    ``energies``: EnergyResult per controller; ``summaries``: the energy keys
    of each controller's summary (and savings against the baseline);
    ``frame``: the per-step table written as ``energy.parquet``;
    ``messages``: the evaluator's warnings per controller.
    """

    energies: Mapping[str, EnergyResult]
    summaries: Mapping[str, Mapping[str, Any]]
    frame: pd.DataFrame = field(repr=False)
    messages: Mapping[str, tuple[str, ...]]


def prepare() -> None:
    """Load what :func:`evaluate` needs on first use (the motor map: its CSV read by pandas), so that a process
    with nothing else to do (waiting for the workers of ``simulate --jobs``: :func:`ecocacc.runner.run_scenario`)
    pays it. (It imported scipy's interpolator, ~0.4 s of CPU, until the map's interpolation became numpy's:
    :class:`ecocacc.qss.motor.Bilinear`.)"""
    from .qss.motor import read_map
    from .qss.params import MotorParams

    read_map(MotorParams().map_path())   # the default map (memoised); a preset's own map is read when it is used


def evaluate(trajectories: Mapping[str, Trajectory], baseline: str | None,
             qss_params: QSSParams | None = None) -> Evaluation:
    """Evaluate every trajectory (pure: nothing passed in is changed); savings against ``baseline``."""
    energies: dict[str, EnergyResult] = {}
    summaries: dict[str, dict] = {}
    for name, traj in trajectories.items():
        energies[name] = evaluate_trajectory(traj, qss_params)
        nominal = evaluate_trajectory(traj, qss_params, nominal_drag=True)
        summaries[name] = energy_summary(energies[name], nominal)
    if baseline in energies:
        b_end = end_state_of(trajectories[baseline])
        for name, r in energies.items():
            if name == baseline:
                continue
            sv = corrected_savings(r, end_state_of(trajectories[name]), energies[baseline], b_end)
            summaries[name].update({
                "savings_pct": sv["savings_pct"],
                "savings_corrected_pct": sv["savings_corrected_pct"],
                "energy_corrected_kWh": sv["energy_corrected_J"] / J_PER_KWH,
                "end_state_correction_kWh": sv["correction_total_J"] / J_PER_KWH,
            })
    frames = []
    for name, r in energies.items():
        df = pd.DataFrame({k: r.steps[k] for k in ENERGY_COLUMNS})
        df.insert(0, "controller", name)
        frames.append(df)
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["controller", *ENERGY_COLUMNS])
    return Evaluation(MappingProxyType(energies), MappingProxyType({k: MappingProxyType(v) for k, v in summaries.items()}),
                      frame, MappingProxyType({n: tuple(r.messages) for n, r in energies.items()}))
