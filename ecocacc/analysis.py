"""Savings tables and torque validation over run folders (``compare``, ``validate``).

Savings decomposition (``compare``). With E the battery energy of a
controller and E_b the baseline's, both from the evaluator with the
gap-dependent cd(d), and E⁰, E⁰_b the same trajectories evaluated again with
cd(d) = cd0 (no slipstream):

    savings        = 100·(E_b − E)/E_b
    smoothing      = 100·(E⁰_b − E⁰)/E_b   what the speed profile alone saves
    slipstream     = savings − smoothing    what riding closer saves

Both parts are in percent of the same E_b, so they add up to the savings.
Where a scenario also ran an ``offline-optimal`` controller, ``captured_pct``
is the share of its (end-state corrected) savings that each other controller
reaches. ``model_savings_pct`` is the saving by the controllers' own power
model (eq. 4.19), for comparison with the evaluator's. It is left empty when the optimum saves nothing by the evaluator
(possible: the optimum minimises the controller's own power model, not the
evaluator's energy), since a ratio of two losses is no share.

Torque validation (``validate``, thesis fig. 15): the motor torque the
controller applied against the motor torque the evaluator needs for the same
speed profile. The difference is attributed by re-evaluating the trajectory
with the evaluator's extra physics switched on one at a time:

1. ``model``: ideal transmission (η = 1, no idle or cold-drag loss) and no
   wheel/rotor inertia. What remains against the controller's torque is the
   discretisation (mean acceleration per step vs RK4 with ZOH) and the
   regeneration limit / friction-brake split;
2. ``inertia``: + wheel and rotor inertia;
3. ``transmission``: + the switching transmission efficiency and idle loss
   (the full evaluator).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .qss import evaluate
from .qss.params import QSSParams
from .params import build
from .rundir import RunDir

OPTIMAL_TYPE = "offline-optimal"


def savings_rows(runs: list[RunDir]) -> list[dict[str, Any]]:
    """One row per scenario and controller."""
    rows = []
    for run in runs:
        s = run.summary["runs"]
        base = s[run.baseline]
        e_b = base.get("energy_kWh")
        if e_b is None:
            from .errors import InputError, Problem

            raise InputError(str(run.path / "summary.json"), f"runs.{run.baseline}.energy_kWh", Problem("missing"),
                             "a run evaluated by the energy evaluator (re-run `ecocacc simulate`)")
        e0_b = base.get("energy_nominal_drag_kWh")
        optimal = [n for n, r in s.items() if r.get("type") == OPTIMAL_TYPE]
        opt_sav = s[optimal[0]].get("savings_corrected_pct") if optimal else None
        for name, r in s.items():
            is_base = name == run.baseline
            row = {
                "scenario": run.scenario,
                "controller": name,
                "type": r.get("type"),
                "baseline": is_base,
                "energy_kWh": r["energy_kWh"],
                "wh_per_km": r.get("wh_per_km"),
                "model_energy_kWh": r.get("model_energy_kWh"),
                "distance_m": r.get("distance_m"),
                "savings_pct": None if is_base else r.get("savings_pct"),
                "savings_corrected_pct": None if is_base else r.get("savings_corrected_pct"),
                "smoothing_pct": None,
                "slipstream_pct": None,
                "captured_pct": None,
                "model_savings_pct": None,
                "min_gap_m": r.get("min_gap_m"),
                "fallback_steps": r.get("fallback_steps"),
            }
            # the baseline priced by this controller's own model when recorded (else the preset's)
            m_b, m = r.get("baseline_model_energy_kWh", base.get("model_energy_kWh")), r.get("model_energy_kWh")
            if not is_base and m_b and m is not None:
                row["model_savings_pct"] = 100.0 * (m_b - m) / m_b
            if not is_base and e0_b is not None and r.get("energy_nominal_drag_kWh") is not None:
                row["smoothing_pct"] = 100.0 * (e0_b - r["energy_nominal_drag_kWh"]) / e_b
                row["slipstream_pct"] = row["savings_pct"] - row["smoothing_pct"]
            if (not is_base and opt_sav is not None and opt_sav > 0 and name not in optimal
                    and row["savings_corrected_pct"] is not None):
                row["captured_pct"] = 100.0 * row["savings_corrected_pct"] / opt_sav
            rows.append(row)
    return rows


def _stats(ctrl: np.ndarray, qss: np.ndarray) -> dict[str, float]:
    err = qss - ctrl
    ss_res = float(np.sum(err ** 2))
    ss_tot = float(np.sum((qss - qss.mean()) ** 2))
    return {
        "rmse_Nm": float(np.sqrt(np.mean(err ** 2))),
        "bias_Nm": float(np.mean(err)),
        "max_abs_error_Nm": float(np.max(np.abs(err))),
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
    }


def _ablations(q: QSSParams) -> dict[str, QSSParams]:
    no_tx = q.transmission.replace(efficiency=1.0, idle_loss_W=0.0, cold_drag_torque_Nm=0.0)
    no_inertia_vehicle = q.vehicle.replace(wheel_inertia_kgm2=0.0)
    no_inertia_motor = q.motor.replace(rotor_inertia_kgm2=0.0)
    model = q.replace(transmission=no_tx, vehicle=no_inertia_vehicle, motor=no_inertia_motor)
    inertia = q.replace(transmission=no_tx)
    return {"model": model, "inertia": inertia, "transmission": q}


def torque_validation(run: RunDir) -> dict[str, dict[str, Any]]:
    """Per controller: statistics of evaluator vs controller torque, and the attribution of the difference."""
    ts = run.timeseries
    q = build(QSSParams, run.summary["evaluator_params"])
    dt = float(run.summary["ts_s"])
    out: dict[str, dict[str, Any]] = {}
    steps = _ablations(q)
    for name in run.controllers:
        c = ts[ts.controller == name]
        ctrl = c["motor_torque_Nm"].to_numpy()[:-1]
        speed = c["ego_speed_mps"].to_numpy()
        gap = c["gap_m"].to_numpy()
        t0 = float(c["t_s"].iloc[0])
        torques = {k: evaluate(speed, gap, dt, run.preset, p, t0_s=t0).steps["motor_torque_Nm"]
                   for k, p in steps.items()}
        full = torques["transmission"]
        e_ctrl = run.energy[run.energy.controller == name]["motor_torque_Nm"].to_numpy()
        # the stored evaluator torque is the full chain's
        if len(e_ctrl) == len(full):
            full = e_ctrl
        stats = _stats(ctrl, full)
        prev = ctrl
        parts = {}
        for k in ("model", "inertia", "transmission"):
            cur = full if k == "transmission" else torques[k]
            d = cur - prev
            parts[k] = {"mean_Nm": float(np.mean(d)), "rms_Nm": float(np.sqrt(np.mean(d ** 2)))}
            prev = cur
        out[name] = {**stats, "steps": int(len(ctrl)), "contributions": parts,
                     "t_s": c["t_s"].to_numpy()[:-1], "controller_torque_Nm": ctrl, "evaluator_torque_Nm": full}
    return out
