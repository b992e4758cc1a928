"""Physical plausibility: inputs the vehicle cannot follow, results that are impossible or unsafe.

Inputs (checked when a scenario or a trace is loaded; :class:`InputError`):

- a target trace or an initial speed above the vehicle's top speed
  (``VehicleParams.max_speed_mps``, the speed at the motor speed limit);
- a vehicle mass outside [MASS_MIN_KG, MASS_MAX_KG];
- more than MAX_SAMPLES samples after resampling (a tiny ``ts_s`` on a long
  trace would otherwise allocate gigabytes before anything useful happens).

Results (checked after the evaluator ran; a list of problems per controller,
stored in ``summary.json`` as ``problems`` and ``plausible``, printed as one
warning line per controller, exit 1 with ``simulate --strict``):

- a collision (gap ≤ 0 at some sample);
- steps on which the battery could not deliver the power the chain needed;
- steps outside the motor's torque or speed envelope or the battery's
  current limits;
- an energy balance that does not close (it fails by design when the battery
  could not deliver, see :mod:`ecocacc.qss.chain`).
"""

from __future__ import annotations

from typing import Any

from .errors import InputError, Problem

MAX_SAMPLES = 2_000_000
"""Our choice: 55 h at Ts = 0.1 s (the longest bundled trace has 7 700), about 16 MB per column."""
MASS_MIN_KG = 50.0
MASS_MAX_KG = 100_000.0
"""Our choice: from a light quadricycle to a heavy lorry; anything outside is a typo."""
BALANCE_TOL = 1e-6
"""Relative energy-balance residual above which a result is flagged (it closes to ~1e-12 when sound)."""


def check_sample_count(duration_s: float, ts_s: float, file: str | None, key: str) -> int:
    """The number of samples of ``duration_s`` at ``ts_s``; InputError above MAX_SAMPLES."""
    n = int(duration_s / ts_s) + 1 if ts_s > 0 else MAX_SAMPLES + 1
    if n > MAX_SAMPLES:
        raise InputError(file, key, Problem(f"gives {n:.3g} samples ({duration_s:g} s at Ts = {ts_s:g} s)"),
                         f"at most {MAX_SAMPLES:,} samples: a larger step or a shorter window")
    return n


def check_vehicle(vehicle, file: str | None, key: str = "vehicle") -> None:
    m = float(vehicle.mass_kg)
    if not MASS_MIN_KG <= m <= MASS_MAX_KG:
        raise InputError(file, f"{key}.mass_kg", m, f"a vehicle mass in [{MASS_MIN_KG:g}, {MASS_MAX_KG:g}] kg")


def check_speeds(vehicle, max_target_mps: float, initial_speed_mps: float | None, file: str | None,
                 trace_key: str = "target.trace", trace_name: str | None = None) -> None:
    """Target and initial speeds within what the vehicle can drive (its top speed at the motor speed limit)."""
    top = float(vehicle.max_speed_mps)
    if max_target_mps > top:
        where = f" ({trace_name})" if trace_name else ""
        raise InputError(file, trace_key, Problem(f"reaches {max_target_mps:.4g} m/s{where}"),
                         f"speeds up to the vehicle's top speed {top:.1f} m/s (motor speed limit "
                         f"{vehicle.motor_speed_max_radps:g} rad/s at gear ratio {vehicle.gear_ratio:g})")
    if initial_speed_mps is not None and initial_speed_mps > top:
        raise InputError(file, "ego.initial_speed_mps", float(initial_speed_mps),
                         f"a speed up to the vehicle's top speed {top:.1f} m/s")


ENVELOPE_PROBLEMS = (
    ("qss_over_battery_power_steps",
     "the battery could not deliver the power needed on {steps} (energy figures are not physical)"),
    ("qss_over_torque_steps", "{steps} need more motor torque than the envelope"),
    ("qss_over_speed_steps", "{steps} above the motor speed limit"),
    ("qss_over_brake_steps", "{steps} need more friction brake force than the brakes have (Fb_max)"),
    ("qss_over_battery_current_steps", "{steps} beyond the battery's current limits"),
)
"""The evaluator's envelope counters of a summary and the warning each non-zero count gives."""


def result_problems(run: dict[str, Any]) -> list[str]:
    """What is impossible or unsafe in one controller's summary (empty: plausible)."""
    out = []
    if run.get("collision"):
        out.append(f"collision (minimum gap {run.get('min_gap_m', float('nan')):.2f} m)")
    for key, message in ENVELOPE_PROBLEMS:
        n = run.get(key, 0)
        if n:
            out.append(message.format(steps=f"{n} step" if n == 1 else f"{n} steps"))
    bal = run.get("energy_balance_relative")
    if bal is not None and not (bal <= BALANCE_TOL):
        out.append(f"the energy balance does not close (relative residual {bal:.2g})")
    return out
