"""Check the evaluator against a real car's measured battery energy (Argonne D3 dynamometer data).

Data: ``shared/data/argonne-bmw-i3/61505019.txt`` (2016 BMW i3 94 Ah on a
chassis dynamometer, 10 Hz; see its README). Read in place, never copied.

What is compared. For each drive phase (whole-number ``Phase_#`` 1-7; the
fractional values are transition rows and are left out; a phase may consist
of several contiguous stretches, US06 city is split around US06 highway)
the evaluator runs on the measured roller speed, starting each stretch at
the measured SOC, and its predicted *terminal* battery energy
(∫ P_battery dt, what the car's V·I measures) is compared with the measured
∫ V·I dt (trapezoidal rule on the sample times).

Road load. The dynamometer is set so that the car's powertrain works against
its on-road load: the roller's programmed (set) load is the target road
load minus the car's own losses on the rollers (tyres, driveline), so the
measured ``Dyno_Tractive_Effort`` is *less* than what the powertrain
supplies. The evaluator therefore uses the car's physical road load from
the datasheet facts (m = 1443 kg, Af = 2.38 m², cd = 0.29, cr = 0.0064) with
the air density of the road-load reference conditions, ρ = 1.167 kg/m³
(SAE J2263 / EPA coast-down correction to 20 °C, 98.21 kPa), and only the
two driven wheels rotating (2 × 0.7 kg·m²). :func:`fit_road_load` fits
F = A + B·v + C·v² + m·a to the tractive-effort column as a diagnostic: its
inertia (≈ 1430 kg) confirms the test mass; its A, B, C are the roller's set
coefficients, not the car's road load.

Calibration (:func:`calibrate`) — only what a datasheet would not give:

- ``auxiliary.power_W``: the mean measured battery power while the car
  stands still (≥ 2 s at rest either side), where the motor delivers
  nothing (a warm-up excess of the auxiliaries, exp(−t/τ), was tried and
  dropped: it made the result depend on which phases calibrate);
- ``motor.copper_loss_scale``, ``motor.speed_loss_scale`` (iron + friction),
  ``motor.inverter_loss_scale``: factors on the map's loss groups;
- ``transmission.cold_drag_torque_Nm``: the cold-start excess (viscous
  drag decaying as exp(−t/τ) after key-on), τ = ``auxiliary.warmup_time_constant_s``
  chosen from a grid;
- ``motor.regen_torque_max_Nm``: the drive's regenerative torque cap (where
  brake blending starts).

They are fitted on the **calibration phases 1, 3 and 6** (UDDS bag 1 cold
start, HWFET, US06 city: cold start, highway and hard braking; without a
hard-braking phase the regenerative cap is not identifiable) by linear
least squares with non-negative coefficients on the 1-s moving averages of
measured and predicted battery power (at fixed torques the predicted power
is linear in the three loss factors and the cold drag), with a bounded
scalar search over the regenerative cap and a grid over τ. **Phases 2, 4,
5 and 7 are validation**: nothing is fitted on them. Everything else (mass,
drag, rolling resistance, wheel radius, ratio 9.665, transmission
efficiency 0.985·0.93, envelope 250 Nm / 125 kW / 11 400 rpm, battery) is
the datasheet value of the ``bmw-i3`` preset; the reference map is the
physical loss model of :mod:`ecocacc.qss.lossmodel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import lsq_linear, minimize_scalar

from ..errors import InputError, Problem
from ..params import VehiclePreset, preset as get_preset
from .chain import J_PER_KWH, EnergyResult, evaluate
from .params import QSSParams, qss_params_for

MPH = 0.44704
COLUMNS = {
    "time": "Time[sec]",
    "speed": "Dyno_Speed[mph]",
    "force": "Dyno_Tractive_Effort[N]",
    "phase": "Phase_#",
    "soc": "HV_Battery_SOC[%]",
    "current": "HV_Battery_Current[A]",
    "voltage": "HV_Battery_Voltage[V]",
}
PHASE_NAMES = {
    1: "UDDS bag 1 (cold start)", 2: "UDDS bag 2", 3: "HWFET", 4: "UDDS bag 1 (hot)",
    5: "UDDS bag 2 (hot)", 6: "US06 city part", 7: "US06 highway part",
}
DRIVE_PHASES = tuple(PHASE_NAMES)
CALIBRATION_PHASES = (1, 3, 6)
TS_S = 0.1
ROAD_LOAD_AIR_DENSITY = 1.167   # kg/m³ at 20 °C, 98.21 kPa (SAE J2263 / EPA coast-down reference)
DRIVEN_WHEELS_INERTIA = 2 * 0.7  # kg·m², the two driven wheels on the rollers (front wheels stand still)
TAU_GRID_S = (60.0, 120.0, 200.0, 300.0, 450.0, 600.0, 900.0, 1200.0, 1800.0, 3000.0)
SMOOTH_STEPS = 10               # 1 s moving average for the calibration residuals
STILL_MPS = 0.05                # "at rest" on the roller (the speed signal reads ~0.0004 m/s at rest)


@dataclass(frozen=True)
class MeasuredTest:
    """The columns the validation uses, in SI units."""

    source: str
    t_s: np.ndarray
    speed_mps: np.ndarray
    force_N: np.ndarray
    phase: np.ndarray
    soc: np.ndarray
    power_W: np.ndarray


@dataclass(frozen=True)
class Stretch:
    """A contiguous run of rows of one drive phase."""

    phase: int
    rows: np.ndarray
    t_s: np.ndarray
    speed_mps: np.ndarray
    power_W: np.ndarray
    soc0: float

    @property
    def measured_J(self) -> float:
        return float(np.trapezoid(self.power_W, self.t_s))

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(np.floor((self.t_s[-1] - self.t_s[0]) / TS_S + 1e-6))
        g = self.t_s[0] + TS_S * np.arange(n + 1)
        return g, np.interp(g, self.t_s, self.speed_mps)


def read_argonne(path: str | Path) -> MeasuredTest:
    """Read a D3 test file (tab-separated, header names with units). InputError on any problem."""
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "the path of an Argonne D3 test file (tab-separated .txt)")
    try:
        df = pd.read_csv(path, sep="\t")
    except pd.errors.EmptyDataError:
        raise InputError(name, None, Problem("empty file"), "a tab-separated header line and data rows") from None
    except Exception as exc:
        raise InputError(name, None, f"unreadable ({type(exc).__name__})", "a tab-separated Argonne D3 text file") from None
    cols = {}
    for key, col in COLUMNS.items():
        if col not in df.columns:
            found = ", ".join(map(str, df.columns[:8])) or "none"
            raise InputError(name, col, Problem("missing column"), f"the D3 columns {', '.join(COLUMNS.values())} (found: {found})")
        a = pd.to_numeric(df[col], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(name, f"{col}[row {bad[0]}]", df[col].iloc[bad[0]], "finite numbers")
        cols[key] = a
    if len(df) < 2:
        raise InputError(name, COLUMNS["time"], f"{len(df)} rows", "at least 2 data rows")
    back = np.flatnonzero(np.diff(cols["time"]) <= 0)
    if back.size:
        i = back[0] + 1
        raise InputError(name, f"{COLUMNS['time']}[row {i}]", float(cols["time"][i]), "strictly increasing time")
    neg = np.flatnonzero(cols["speed"] < 0)
    if neg.size:
        raise InputError(name, f"{COLUMNS['speed']}[row {neg[0]}]", float(cols["speed"][neg[0]]), "speeds ≥ 0")
    return MeasuredTest(name, cols["time"], cols["speed"] * MPH, cols["force"], cols["phase"],
                        cols["soc"] / 100.0, cols["current"] * cols["voltage"])


def stretches(test: MeasuredTest, phases=DRIVE_PHASES) -> dict[int, list[Stretch]]:
    """The contiguous stretches of every whole-number drive phase present in the test."""
    out: dict[int, list[Stretch]] = {}
    for p in phases:
        idx = np.flatnonzero(test.phase == p)
        if idx.size < 2:
            continue
        for rows in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if rows.size < 2:
                continue
            out.setdefault(p, []).append(Stretch(p, rows, test.t_s[rows], test.speed_mps[rows],
                                                 test.power_W[rows], float(test.soc[rows[0]])))
    return out


def dyno_setup(base: VehiclePreset | None = None, qss: QSSParams | None = None) -> tuple[VehiclePreset, QSSParams]:
    """The bmw-i3 preset as it sits on the dynamometer (road-load air density, driven wheels only)."""
    base = base or get_preset("bmw-i3")
    vehicle = base.vehicle.replace(air_density_kgpm3=ROAD_LOAD_AIR_DENSITY)
    pr = VehiclePreset(vehicle=vehicle, power_model=base.power_model, evaluator=base.evaluator)
    q = (qss or qss_params_for(base)).with_overrides({"vehicle": {"wheel_inertia_kgm2": DRIVEN_WHEELS_INERTIA}})
    return pr, q


def evaluate_stretch(s: Stretch, pr: VehiclePreset, q: QSSParams) -> EnergyResult:
    g, v = s.grid()
    return evaluate(v, None, TS_S, pr, q, initial_soc=s.soc0, t0_s=float(g[0]))


def _smooth(x: np.ndarray) -> np.ndarray:
    return np.convolve(x, np.ones(SMOOTH_STEPS) / SMOOTH_STEPS, mode="same")


@dataclass
class Calibration:
    values: dict[str, float]
    qss: QSSParams
    phases: tuple[int, ...]
    rms_W: float
    description: str = ""


def _design(strs: list[Stretch], pr: VehiclePreset, q: QSSParams):
    """Per-step regressors on the calibration stretches at unit loss scales, zero aux and cold drag."""
    blocks = []
    for s in strs:
        r = evaluate_stretch(s, pr, q)
        st = r.steps
        tm = st["t_s"] + 0.5 * TS_S
        meas = np.interp(tm, s.t_s, s.power_W)
        mech = st["motor_torque_Nm"] * st["motor_speed_radps"]
        blocks.append(dict(t=st["t_s"], meas=meas, mech=mech, cu=st["motor_copper_loss_W"],
                           speed=st["motor_iron_loss_W"] + st["motor_friction_loss_W"],
                           inv=st["motor_inverter_loss_W"],
                           w=st["motor_speed_radps"]))
    return blocks


def standstill_samples(strs: list[Stretch], settle_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """(t, P) of the measured battery power while the car stands (at rest for ``settle_s`` either side).

    With the car at rest the motor delivers nothing: the battery feeds the auxiliaries (and the
    drive electronics' standby, which the map's inverter group counts only while moving).
    """
    ts, ps = [], []
    k = int(round(settle_s / TS_S))
    for s in strs:
        still = (s.speed_mps < STILL_MPS).astype(float)
        win = np.convolve(still, np.ones(2 * k + 1), mode="same") >= 2 * k + 1 - 1e-9
        ts.append(s.t_s[win])
        ps.append(s.power_W[win])
    return (np.concatenate(ts), np.concatenate(ps)) if ts else (np.array([]), np.array([]))


def _linear_fit(blocks, tau: float, aux_W: float):
    """Non-negative least squares of the smoothed residual (per stretch smoothing, none across gaps).

    Regressors: the copper, iron + friction and inverter groups, the cold-start drag power ω·exp(−t/τ); the
    auxiliary load is fixed beforehand (measured at standstill).
    """
    X, y = [], []
    for b in blocks:
        e = np.exp(-np.maximum(b["t"], 0.0) / tau)
        cols = np.stack([b["cu"], b["speed"], b["inv"], b["w"] * e], axis=1)
        X.append(np.stack([_smooth(c) for c in cols.T], axis=1))
        y.append(_smooth(b["meas"] - b["mech"] - aux_W))
    X = np.concatenate(X)
    y = np.concatenate(y)
    res = lsq_linear(X, y, bounds=(0.0, np.inf))
    rms = float(np.sqrt(np.mean((X @ res.x - y) ** 2)))
    return res.x, rms


def calibrate(test: MeasuredTest, phases=CALIBRATION_PHASES, base: VehiclePreset | None = None,
              cap_bounds_Nm: tuple[float, float] = (40.0, 250.0)) -> Calibration:
    """Fit the non-datasheet values (module docstring) on ``phases`` of ``test``."""
    pr, q0 = dyno_setup(base)
    strs = [s for p in phases for s in stretches(test, phases).get(p, [])]
    if not strs:
        raise InputError(test.source, COLUMNS["phase"], f"no rows of phases {list(phases)}",
                         "a D3 file with the calibration drive phases")
    zero = {"auxiliary": {"power_W": 0.0, "warmup_extra_W": 0.0},
            "transmission": {"cold_drag_torque_Nm": 0.0},
            "motor": {"copper_loss_scale": 1.0, "speed_loss_scale": 1.0, "inverter_loss_scale": 1.0}}
    cache: dict[float, tuple] = {}
    t_still, p_still = standstill_samples(strs)
    if t_still.size < 10:
        raise InputError(test.source, COLUMNS["speed"], f"{t_still.size} standstill samples in phases {list(phases)}",
                         "calibration phases with some standstill (to measure the auxiliary load)")
    aux = float(np.mean(p_still))

    def objective(cap: float):
        cap = round(float(cap), 1)
        if cap not in cache:
            q = q0.with_overrides({**zero, "motor": {**zero["motor"], "regen_torque_max_Nm": cap}})
            blocks = _design(strs, pr, q)
            best = min((_linear_fit(blocks, tau, aux) + (tau,) for tau in TAU_GRID_S), key=lambda r: r[1])
            cache[cap] = best
        return cache[cap][1]

    opt = minimize_scalar(objective, bounds=cap_bounds_Nm, method="bounded", options={"xatol": 1.0})
    cap = round(float(opt.x), 1)
    objective(cap)
    (k_cu, k_speed, k_inv, cold), rms, tau = cache[cap]
    values = {
        "motor.copper_loss_scale": float(k_cu),
        "motor.speed_loss_scale": float(k_speed),
        "motor.inverter_loss_scale": float(k_inv),
        "auxiliary.power_W": float(aux),
        "transmission.cold_drag_torque_Nm": float(cold),
        "auxiliary.warmup_time_constant_s": float(tau),
        "motor.regen_torque_max_Nm": cap,
    }
    q = q0.with_overrides({
        "motor": {"copper_loss_scale": k_cu, "speed_loss_scale": k_speed, "inverter_loss_scale": k_inv,
                  "regen_torque_max_Nm": cap},
        "auxiliary": {"power_W": aux, "warmup_extra_W": 0.0, "warmup_time_constant_s": tau},
        "transmission": {"cold_drag_torque_Nm": cold},
    })
    q = q.replace(source=f"bmw-i3 on the dynamometer, calibrated on phases {list(phases)} of {Path(test.source).name}")
    return Calibration(values, q, tuple(phases), rms,
                       "non-negative least squares on 1-s averaged battery power; regen cap by bounded search")


def fit_road_load(test: MeasuredTest, min_speed_mps: float = 1.0) -> dict[str, float]:
    """F = A + B·v + C·v² + m·a fitted to the tractive effort of the drive phases (diagnostic), with 95 % intervals."""
    from scipy import stats

    mask = np.isin(test.phase, DRIVE_PHASES) & (test.speed_mps > min_speed_mps)
    a = np.gradient(test.speed_mps, test.t_s)
    v = test.speed_mps[mask]
    X = np.stack([np.ones_like(v), v, v * v, a[mask]], axis=1)
    y = test.force_N[mask]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    dof = max(len(y) - X.shape[1], 1)
    cov = np.linalg.inv(X.T @ X) * (resid @ resid) / dof
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    names = ("A_N", "B_N_per_mps", "C_N_per_mps2", "inertia_kg")
    out = {n: float(c) for n, c in zip(names, coef)}
    out.update({f"{n}_ci95": [float(c - h), float(c + h)] for n, c, h in zip(names, coef, half)})
    out["rms_N"] = float(np.sqrt(np.mean(resid**2)))
    return out


@dataclass
class ValidationResult:
    rows: list[dict]
    total: dict
    validation_total: dict
    calibration: Calibration | None
    road_load_fit: dict
    source: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "file": self.source,
            "phases": {str(r["phase"]): r for r in self.rows},
            "total": self.total,
            "validation_total": self.validation_total,
            "calibration": None if self.calibration is None else {
                "phases": list(self.calibration.phases), "values": self.calibration.values,
                "rms_W": self.calibration.rms_W, "method": self.calibration.description},
            "road_load_fit": self.road_load_fit,
            "notes": self.notes,
        }


def _summ(rows: list[dict]) -> dict:
    pred = sum(r["predicted_kWh"] for r in rows)
    meas = sum(r["measured_kWh"] for r in rows)
    return {"predicted_kWh": pred, "measured_kWh": meas,
            "error_pct": 100.0 * (pred - meas) / meas if meas else float("nan"),
            "phases": [r["phase"] for r in rows]}


def validate(test: MeasuredTest, base: VehiclePreset | None = None, calibrate_first: bool = True,
             calibration_phases=CALIBRATION_PHASES) -> ValidationResult:
    """Predicted vs measured battery energy per drive phase and in total."""
    base = base or get_preset("bmw-i3")
    cal = calibrate(test, calibration_phases, base) if calibrate_first else None
    pr, q = dyno_setup(base, cal.qss if cal else None)
    if cal:
        q = cal.qss
    rows = []
    for p, strs in stretches(test).items():
        res = [evaluate_stretch(s, pr, q) for s in strs]
        pred = sum(r.totals["battery_terminal_J"] for r in res)
        meas = sum(s.measured_J for s in strs)
        rows.append({
            "phase": p, "cycle": PHASE_NAMES[p],
            "role": "calibration" if p in (cal.phases if cal else CALIBRATION_PHASES) else "validation",
            "duration_s": float(sum(s.t_s[-1] - s.t_s[0] for s in strs)),
            "distance_km": float(sum(r.totals["distance_m"] for r in res) / 1000.0),
            "predicted_kWh": pred / J_PER_KWH, "measured_kWh": meas / J_PER_KWH,
            "error_pct": 100.0 * (pred - meas) / meas if meas else float("nan"),
            "predicted_electrochemical_kWh": sum(r.totals["battery_chem_J"] for r in res) / J_PER_KWH,
            "over_torque_steps": int(sum(r.counts["over_torque_steps"] for r in res)),
        })
    if not rows:
        raise InputError(test.source, COLUMNS["phase"], "no drive phase rows", f"whole-number phases {list(DRIVE_PHASES)}")
    val_rows = [r for r in rows if r["role"] == "validation"]
    notes = ["predicted = evaluator's terminal battery energy; measured = ∫ V·I dt over each phase's rows",
             "road load: datasheet physics at rho = 1.167 kg/m³; the tractive-effort fit is a diagnostic"]
    return ValidationResult(rows, _summ(rows), _summ(val_rows) if val_rows else {}, cal, fit_road_load(test),
                            test.source, notes)
