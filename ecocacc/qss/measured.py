"""Check the evaluator against a real car's measured battery energy (Argonne D3 dynamometer data).

Data: ``shared/data/argonne-bmw-i3/615050{19,24,39}.txt`` (one 2016 BMW i3 94 Ah on a
chassis dynamometer, 10 Hz, at 22.7, 35 and −7 °C nominal; see its README). Read in
place, never copied.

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
supplies (the roller's set load is the same in every climate, so the car's
own losses that grow in the cold reach the battery: the evaluator's
temperature-dependent drag). The evaluator therefore uses the car's physical road load from
the datasheet facts (m = 1443 kg, Af = 2.38 m², cd = 0.29, cr = 0.0064) with
the air density of the road-load reference conditions, ρ = 1.167 kg/m³
(SAE J2263 / EPA coast-down correction to 20 °C, 98.21 kPa), and only the
two driven wheels rotating (2 × 0.7 kg·m²). :func:`fit_road_load` fits
F = A + B·v + C·v² + m·a to the tractive-effort column as a diagnostic: its
inertia (≈ 1430 kg) confirms the test mass; its A, B, C are the roller's set
coefficients, not the car's road load.

Temperature. Each test's ambient is the mean of its ``Test_Cell_Temp[C]``
column; the evaluator's thermal profile (:mod:`ecocacc.qss.thermal`) is run
over the whole test as a cold start (the car soaked in the cell), with the
car parked (key off: no climate power, the cabin and driveline cool down)
during every phase-0 stretch longer than ``PARKED_MIN_S`` (the 10-minute soak
between HWFET and the hot UDDS); each stretch then takes its part of that
profile.

Prediction (:func:`validate`) only predicts with the given evaluator
parameters; it never fits. The fit is :func:`calibrate` (``ecocacc
calibrate``), documented there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import least_squares, lsq_linear

from ..errors import InputError, Problem
from ..params import VehiclePreset, preset as get_preset
from .chain import J_PER_KWH, EnergyResult, evaluate
from .params import QSSParams, qss_params_for
from .thermal import KELVIN, R_GAS, ThermalProfile, thermal_profile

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
CELL_TEMP = "Test_Cell_Temp[C]"
PARKED_MIN_S = 300.0            # a phase-0 stretch this long is a key-off soak
PHASE_NAMES = {
    1: "UDDS bag 1 (cold start)", 2: "UDDS bag 2", 3: "HWFET", 4: "UDDS bag 1 (hot)",
    5: "UDDS bag 2 (hot)", 6: "US06 city part", 7: "US06 highway part",
}
DRIVE_PHASES = tuple(PHASE_NAMES)
TS_S = 0.1
ROAD_LOAD_AIR_DENSITY = 1.167   # kg/m³ at 20 °C, 98.21 kPa (SAE J2263 / EPA coast-down reference)
DRIVEN_WHEELS_INERTIA = 2 * 0.7  # kg·m², the two driven wheels on the rollers (front wheels stand still)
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
    current_A: np.ndarray | None = None
    voltage_V: np.ndarray | None = None
    cell_temp_C: np.ndarray | None = None
    """None when the file has no test-cell temperature column."""

    @property
    def ambient_C(self) -> float | None:
        return None if self.cell_temp_C is None else float(np.mean(self.cell_temp_C))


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
    temp = None
    if CELL_TEMP in df.columns:
        temp = pd.to_numeric(df[CELL_TEMP], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(temp))
        if bad.size:
            raise InputError(name, f"{CELL_TEMP}[row {bad[0]}]", df[CELL_TEMP].iloc[bad[0]], "finite numbers")
    return MeasuredTest(name, cols["time"], cols["speed"] * MPH, cols["force"], cols["phase"],
                        cols["soc"] / 100.0, cols["current"] * cols["voltage"], cols["current"], cols["voltage"], temp)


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


def parked(test: MeasuredTest) -> np.ndarray:
    """True on the rows of a key-off soak: phase-0 stretches longer than PARKED_MIN_S."""
    out = np.zeros(len(test.t_s), bool)
    idx = np.flatnonzero(test.phase == 0)
    if idx.size:
        for rows in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            if test.t_s[rows[-1]] - test.t_s[rows[0]] >= PARKED_MIN_S:
                out[rows] = True
    return out


def ambient_of(test: MeasuredTest, ambient_C: float | None = None) -> float:
    """The ambient of a test: ``ambient_C`` if given, else the mean test-cell temperature."""
    if ambient_C is not None:
        return float(ambient_C)
    if test.ambient_C is None:
        raise InputError(test.source, CELL_TEMP, Problem("missing column"),
                         "a test-cell temperature column, or the ambient given with --ambient-C")
    return test.ambient_C


def thermal_setup(test: MeasuredTest, q: QSSParams, ambient_C: float | None = None,
               step_s: float = TS_S) -> tuple[QSSParams, ThermalProfile]:
    """(evaluator parameters at the test's ambient, cold start; thermal profile over the whole test).

    Key-on is the file's first sample (t = -10 s, the car already on); the profile's times are the
    test's.
    """
    amb = ambient_of(test, ambient_C)
    qt = q.with_overrides({"ambient_C": amb, "climate": {"cold_start": True}})
    grid = np.arange(test.t_s[0], test.t_s[-1], step_s)
    off = np.interp(grid, test.t_s, parked(test).astype(float)) > 0.5
    th = thermal_profile(grid - test.t_s[0], qt, on=~off)
    return qt, ThermalProfile(grid, th.climate_power_W, th.cabin_C, th.drag_force_N, th.warm_deficit)


def evaluate_stretch(s: Stretch, pr: VehiclePreset, q: QSSParams,
                     thermal: ThermalProfile | None = None) -> EnergyResult:
    g, v = s.grid()
    return evaluate(v, None, TS_S, pr, q, initial_soc=s.soc0, t0_s=float(g[0]), thermal=thermal)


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



# --------------------------------------------------------------------------- calibration
BLOCK_S = 10.0
"""The fit's residuals are 10-s averages of battery power (within a stretch): fewer, less correlated residuals."""

# name, start, lower, upper, prior sd: the nonlinear (outer) parameters of the joint fit. The priors
# (one prior sd weighs like one 10-s residual of PRIOR_W) keep a parameter that a subset of the tests does
# not inform (the A/C's COP without the hot test) at its literature value, and the driveline's warm-up
# law, which the tests inform weakly, near physical values: without them a fit on the 23 and 35 °C tests
# alone over-predicts the −6 °C test by 12 % (leave-one-test-out; with them, 0.5 %).
OUTER = (
    ("climate.cabin_conductance_W_per_K", 60.0, 10.0, 300.0, 40.0),
    ("climate.cabin_capacity_J_per_K", 1.0e5, 1.0e4, 2.0e6, 1.0e5),
    ("climate.heater_max_W", 5500.0, 1000.0, 12000.0, 2000.0),
    ("climate.cooling_cop", 2.0, 0.5, 6.0, 1.0),
    ("climate.cooling_max_W", 4000.0, 300.0, 10000.0, 2000.0),
    # driveline: gear-oil viscosity about halves per 20-25 K (b ≈ 0.03/K); a gearbox runs some 20 K above
    # ambient once warm and warms up over some 20 minutes (our estimates, as priors)
    ("transmission.temperature_drag_per_K", 0.03, 0.0, 0.1, 0.01),
    ("transmission.warm_rise_K", 20.0, 0.0, 80.0, 10.0),
    ("transmission.warm_time_constant_s", 1200.0, 30.0, 5000.0, 600.0),
)
LINEAR = ("motor.copper_loss_scale", "motor.speed_loss_scale", "motor.inverter_loss_scale",
          "transmission.temperature_drag_N")
PRIOR_W = 1000.0
PHASE_WEIGHT = 3.0
"""Besides the 10-s residuals, each phase's mean residual (its energy error) enters with this weight."""
FIXED = ("motor.regen_torque_max_Nm", "climate.heating_set_point_C", "climate.cooling_set_point_C",
         "climate.heater_efficiency", "transmission.temperature_reference_C")


def _nested(values: dict[str, float]) -> dict:
    out: dict = {}
    for k, v in values.items():
        block, name = k.split(".")
        out.setdefault(block, {})[name] = v
    return out


def _get(q: QSSParams, dotted: str):
    block, name = dotted.split(".")
    return getattr(getattr(q, block), name)


@dataclass
class Calibration:
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    fixed: dict[str, float]
    qss: QSSParams
    files: list[str]
    phases: tuple[int, ...]
    rms_W: dict[str, float]
    method: str
    ambient_C: dict[str, float] = field(default_factory=dict)
    resistance: dict = field(default_factory=dict)
    unidentified: list[str] = field(default_factory=list)
    """Parameters the tests do not inform (kept at their prior value, no interval)."""

    def overrides(self) -> dict:
        """The fitted values as evaluator overrides {block: {field: value}}."""
        return _nested(self.values)


def _zero_q(q: QSSParams) -> QSSParams:
    return q.with_overrides({
        "auxiliary": {"power_W": 0.0, "warmup_extra_W": 0.0},
        "transmission": {"cold_drag_torque_Nm": 0.0, "temperature_drag_N": 0.0},
        "motor": {"copper_loss_scale": 1.0, "speed_loss_scale": 1.0, "inverter_loss_scale": 1.0},
        "climate": {"enabled": False},
    })


def _blocks(test: MeasuredTest, pr: VehiclePreset, q0: QSSParams, phases) -> dict[str, np.ndarray]:
    """10-s block means of measured power and the chain's regressors at unit loss factors, no aux/climate/drag."""
    cols = {k: [] for k in ("t", "meas", "mech", "cu", "speed", "inv", "v", "block", "phase")}
    nb = 0
    for p, strs in stretches(test, phases).items():
        for s in strs:
            st = evaluate_stretch(s, pr, q0).steps
            t = st["t_s"]
            meas = np.interp(t + 0.5 * TS_S, s.t_s, s.power_W)
            b = np.floor((t - t[0]) / BLOCK_S).astype(int)
            cols["t"].append(t)
            cols["meas"].append(meas)
            cols["mech"].append(st["motor_torque_Nm"] * st["motor_speed_radps"])
            cols["cu"].append(st["motor_copper_loss_W"])
            cols["speed"].append(st["motor_iron_loss_W"] + st["motor_friction_loss_W"])
            cols["inv"].append(st["motor_inverter_loss_W"])
            cols["v"].append(np.where(st["motor_speed_radps"] > 0, st["speed_mean_mps"], 0.0))
            cols["block"].append(b + nb)
            cols["phase"].append(np.full(len(t), p))
            nb += int(b.max()) + 1
    return {k: np.concatenate(v) for k, v in cols.items()}


def _block_mean(x: np.ndarray, block: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(block, weights=x, minlength=n) / np.maximum(np.bincount(block, minlength=n), 1)


def fit_resistance_temperature(tests: list[MeasuredTest], window_s: float = 1400.0, lag_s: float = 1.0,
                               min_step_A: float = 30.0) -> dict:
    """Arrhenius fit of the pack's 1-s resistance vs the tests' ambient temperatures.

    R of each test: least squares of ΔV = −R·ΔI over 1-s differences with |ΔI| > 30 A in its first
    1400 s (the battery still near the soak temperature). Then ln R = ln R_ref + Ea/R_gas·(1/T − 1/T_ref)
    by least squares over the tests. Needs two or more distinct temperatures (else empty).
    """
    pts = []
    for t in tests:
        if t.current_A is None or t.ambient_C is None:
            continue
        k = max(int(round(lag_s / TS_S)), 1)
        dI = t.current_A[k:] - t.current_A[:-k]
        dV = t.voltage_V[k:] - t.voltage_V[:-k]
        m = (np.abs(dI) > min_step_A) & (t.t_s[k:] < t.t_s[0] + window_s)
        if m.sum() < 20:
            continue
        R = float(-np.sum(dV[m] * dI[m]) / np.sum(dI[m] ** 2))
        pts.append((t.ambient_C, R, int(m.sum()), Path(t.source).name))
    if len({round(p[0]) for p in pts}) < 2:
        return {}
    x = np.array([1.0 / (p[0] + KELVIN) for p in pts])
    y = np.log([p[1] for p in pts])
    A = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    ea = float(coef[1] * R_GAS)
    out = {"activation_energy_J_per_mol": max(ea, 0.0),
           "points": [{"file": f, "ambient_C": a, "resistance_mohm": 1000 * r, "steps": n} for a, r, n, f in pts]}
    if len(pts) > 2:
        res = y - A @ coef
        cov = np.linalg.inv(A.T @ A) * float(res @ res) / (len(pts) - 2)
        from scipy import stats
        half = float(stats.t.ppf(0.975, len(pts) - 2) * np.sqrt(cov[1, 1]) * R_GAS)
        out["ci95"] = (ea - half, ea + half)
    return out


def _ventilation_aux(tests: list[MeasuredTest], q: QSSParams) -> tuple[float, list[str]]:
    """The auxiliary load: mean standstill battery power of the tests whose ambient needs neither heating
    nor cooling (the climate only ventilates); the preset's value when there is no such test."""
    c = q.climate
    ps, files = [], []
    for t in tests:
        if c.heating_set_point_C <= ambient_of(t) <= c.cooling_set_point_C:
            _, p = standstill_samples([s for v in stretches(t).values() for s in v])
            if p.size:
                ps.append(p)
                files.append(Path(t.source).name)
    if not ps:
        return float(q.auxiliary.power_W), []
    return float(np.mean(np.concatenate(ps))), files


def calibrate(tests: list[MeasuredTest], base: VehiclePreset | None = None, qss: QSSParams | None = None,
              phases=DRIVE_PHASES, thermal_step_s: float = 1.0) -> Calibration:
    """Fit the evaluator's non-datasheet values jointly on the drive ``phases`` of all ``tests``.

    Fitted: the motor's three loss-group factors, the auxiliary load, the parasitic drag's scale (linear,
    non-negative least squares) and the cabin (UA, C, heater and A/C capacity, COP) and driveline
    (b, ΔT_w, τ_w) parameters (nonlinear, ``scipy.optimize.least_squares`` over them with the linear ones
    solved inside: variable projection) on 10-s means of measured minus predicted battery power. The
    battery's activation energy comes from :func:`fit_resistance_temperature`. The regenerative torque
    cap, the set points and the heater's efficiency stay at the preset's values (``FIXED``). 95 %
    intervals: from the Jacobian at the optimum, σ²(JᵀJ)⁻¹, residuals taken as independent (they are
    correlated over minutes, so the intervals are optimistic).
    """
    base = base or get_preset("bmw-i3")
    q_base = qss or qss_params_for(base)
    pr, q_dyno = dyno_setup(base, q_base)
    if not tests:
        raise InputError(None, "FILE", Problem("no test files"), "one or more Argonne D3 test files")
    q0 = _zero_q(q_dyno)
    data = []
    for t in tests:
        b = _blocks(t, pr, q0, phases)
        if b["t"].size == 0:
            raise InputError(t.source, COLUMNS["phase"], f"no rows of phases {list(phases)}", "a D3 file with drive phases")
        ambient_of(t)
        data.append((t, b, int(b["block"].max()) + 1))
    aux, aux_files = _ventilation_aux(tests, q_base)
    names = [o[0] for o in OUTER]
    x0 = np.array([o[1] for o in OUTER])
    lo = np.array([o[2] for o in OUTER])
    hi = np.array([o[3] for o in OUTER])
    prior = np.array([o[1] for o in OUTER])
    sd = np.array([o[4] for o in OUTER])

    def build_q(theta, beta=None):
        vals = dict(zip(names, theta))
        if beta is not None:
            vals.update(dict(zip(LINEAR, beta)))
        else:
            vals["transmission.temperature_drag_N"] = 1.0
        over = _nested(vals)
        over.setdefault("climate", {})["enabled"] = True
        return q_dyno.with_overrides(over)

    def design(theta):
        qθ = build_q(theta)
        Xs, ys = [], []
        for t, b, n in data:
            _, th = thermal_setup(t, qθ, step_s=thermal_step_s)
            at = th.at(b["t"])
            clim = _block_mean(at.climate_power_W, b["block"], n)
            drag = _block_mean(at.drag_force_N * b["v"], b["block"], n)
            X = np.stack([_block_mean(b[k], b["block"], n) for k in ("cu", "speed", "inv")] + [drag], axis=1)
            y = _block_mean(b["meas"] - b["mech"], b["block"], n) - clim - aux
            Xs.append(X)
            ys.append(y)
        return Xs, ys

    phase_of = [np.rint(_block_mean(b["phase"].astype(float), b["block"], n)).astype(int) for _, b, n in data]

    def augmented(Xs, ys):
        # each phase's mean residual (its energy error) enters besides the 10-s residuals, weighted like
        # PHASE_WEIGHT² times its blocks
        rows, rhs = list(Xs), list(ys)
        for X, y, ph in zip(Xs, ys, phase_of):
            for p in np.unique(ph):
                m = ph == p
                w = PHASE_WEIGHT * np.sqrt(m.sum())
                rows.append(w * X[m].mean(axis=0)[None, :])
                rhs.append(np.array([w * y[m].mean()]))
        return np.concatenate(rows), np.concatenate(rhs)

    def inner(theta):
        Xs, ys = design(theta)
        X, y = augmented(Xs, ys)
        beta = lsq_linear(X, y, bounds=(0.0, np.inf)).x
        return beta, X, y

    def resid(theta):
        beta, X, y = inner(theta)
        return np.concatenate([y - X @ beta, PRIOR_W * (theta - prior) / sd])

    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale=sd, diff_step=1e-3)
    theta = sol.x
    beta, _, _ = inner(theta)
    # intervals from the full Jacobian (linear and nonlinear parameters), data residuals only
    full = np.concatenate([beta, theta])
    npar = len(full)

    def r_full(v):
        b, th_ = v[:len(LINEAR)], v[len(LINEAR):]
        Xs_, ys_ = design(th_)
        return np.concatenate([y - X @ b for X, y in zip(Xs_, ys_)])

    r0 = r_full(full)
    J = np.empty((len(r0), npar))
    for i in range(npar):
        h = 1e-4 * max(abs(full[i]), 1e-3)
        v = full.copy()
        v[i] += h
        J[:, i] = (r_full(v) - r0) / h
    dof = max(len(r0) - npar, 1)
    s2 = float(r0 @ r0) / dof
    with np.errstate(invalid="ignore"):
        cov = np.linalg.pinv(J.T @ J) * s2
        half = 1.96 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    allnames = list(LINEAR) + names
    values = {"auxiliary.power_W": aux, **{n: float(v) for n, v in zip(allnames, full)}}
    # a parameter the data do not move (its Jacobian column ~ 0, e.g. the A/C without a hot test) has no
    # interval: it stays at its prior value
    col = np.linalg.norm(J, axis=0) * np.maximum(np.abs(full), 1e-3)
    informed = col > 1e-6 * col.max()
    ci = {n: (float(v - h), float(v + h)) for n, v, h, ok in zip(allnames, full, half, informed) if ok}
    unidentified = [n for n, ok in zip(allnames, informed) if not ok]
    resis = fit_resistance_temperature(tests)
    if resis:
        values["battery.resistance_activation_energy_J_per_mol"] = resis["activation_energy_J_per_mol"]
        if "ci95" in resis:
            ci["battery.resistance_activation_energy_J_per_mol"] = tuple(resis["ci95"])
    rms, i0 = {}, 0
    for t, b, n in data:
        rms[Path(t.source).name] = float(np.sqrt(np.mean(r0[i0:i0 + n] ** 2)))
        i0 += n
    files = [Path(t.source).name for t in tests]
    over = _nested(values)
    q = q_base.with_overrides(over).replace(source=f"{base.vehicle.name} calibrated on phases {list(phases)} of {', '.join(files)}")
    fixed = {n: float(_get(q_base, n)) if _get(q_base, n) is not None else float("nan") for n in FIXED}
    return Calibration(values, ci, fixed, q, files, tuple(phases), rms,
                       "variable projection: non-negative linear least squares inside scipy least_squares, "
                       f"10-s means of battery power, weak priors ({PRIOR_W:g} W per prior sd)",
                       {Path(t.source).name: ambient_of(t) for t in tests}, resis, unidentified)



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
    road_load_fit: dict
    source: str
    ambient_C: float
    preset_source: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "file": self.source,
            "ambient_C": self.ambient_C,
            "evaluator_preset": self.preset_source,
            "phases": {str(r["phase"]): r for r in self.rows},
            "total": self.total,
            "road_load_fit": self.road_load_fit,
            "notes": self.notes,
        }


def _summ(rows: list[dict]) -> dict:
    pred = sum(r["predicted_kWh"] for r in rows)
    meas = sum(r["measured_kWh"] for r in rows)
    return {"predicted_kWh": pred, "measured_kWh": meas,
            "error_pct": 100.0 * (pred - meas) / meas if meas else float("nan"),
            "phases": [r["phase"] for r in rows]}


def phase_rows(test: MeasuredTest, base: VehiclePreset, qss: QSSParams, ambient_C: float | None = None) -> list[dict]:
    """Predicted vs measured terminal battery energy per drive phase (a prediction: nothing is fitted)."""
    pr, q = dyno_setup(base, qss)
    qt, th = thermal_setup(test, q, ambient_C)
    rows = []
    for p, strs in stretches(test).items():
        res = [evaluate_stretch(s, pr, qt, th) for s in strs]
        pred = sum(r.totals["battery_terminal_J"] for r in res)
        meas = sum(s.measured_J for s in strs)
        climate = sum(float(np.sum(r.steps["climate_power_W"])) * TS_S for r in res)
        rows.append({
            "phase": p, "cycle": PHASE_NAMES[p],
            "duration_s": float(sum(s.t_s[-1] - s.t_s[0] for s in strs)),
            "distance_km": float(sum(r.totals["distance_m"] for r in res) / 1000.0),
            "predicted_kWh": pred / J_PER_KWH, "measured_kWh": meas / J_PER_KWH,
            "error_pct": 100.0 * (pred - meas) / meas if meas else float("nan"),
            "predicted_climate_kWh": climate / J_PER_KWH,
            "predicted_electrochemical_kWh": sum(r.totals["battery_chem_J"] for r in res) / J_PER_KWH,
            "over_torque_steps": int(sum(r.counts["over_torque_steps"] for r in res)),
        })
    if not rows:
        raise InputError(test.source, COLUMNS["phase"], "no drive phase rows", f"whole-number phases {list(DRIVE_PHASES)}")
    return rows


def validate(test: MeasuredTest, base: VehiclePreset | None = None, qss: QSSParams | None = None,
             ambient_C: float | None = None) -> ValidationResult:
    """Predicted vs measured battery energy per drive phase and in total, with the given parameters."""
    base = base or get_preset("bmw-i3")
    q = qss or qss_params_for(base)
    rows = phase_rows(test, base, q, ambient_C)
    notes = ["predicted = evaluator's terminal battery energy; measured = ∫ V·I dt over each phase's rows",
             "road load: datasheet physics at rho = 1.167 kg/m³; the tractive-effort fit is a diagnostic",
             "a prediction with the evaluator preset: nothing is fitted on this file"]
    return ValidationResult(rows, _summ(rows), fit_road_load(test), test.source, ambient_of(test, ambient_C),
                            q.source, notes)
