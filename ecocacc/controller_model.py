"""THE controller model: dynamics, stage energy, envelope and terminal prices, defined once.

Used by the IPOPT OCP (:mod:`ecocacc.mpc.ocp`), the RTI solver
(:mod:`ecocacc.mpc.rti`), the full-information optimum and
``metrics.model_energy_J``. Every expression is plain arithmetic or a CasADi
function, so it works on CasADi SX/MX symbols and on numbers.

State ``x = [v_mps, s_m]`` (ego speed, distance travelled since the horizon
start). Stage parameters ``p_k = [g_k, vt_k, vt_{k+1}]``: the target's
position relative to the ego at the horizon start at sample k and its speed
at samples k and k+1 (the target's speed is linear inside a step, as the
plant assumes). For the terminal cost ``p_N = [g_N, vt_N, vt_N]``.

Dynamics (thesis eq. 4.11, the plant's physics from :mod:`ecocacc.vehicle`):
``m dv/dt = F_in − ½ρAf·cd(d)·v² − cr·m·g·tanh(v / 0.1 m/s)``, one RK4 step
(:func:`ecocacc.vehicle.rk4_step`) per sample with the target moving inside
the step. ``tanh`` is the smooth version of the plant's rule that at rest
rolling resistance is a static force that never pushes backwards. F_in is
the force of the inputs at the wheel.

Power models (``power_model:`` of eco-cacc and offline-optimal):

``thesis``, ``fitted``, ``{b1, b2, ...}`` (:class:`TorqueBrakeModel`)
    Inputs ``[motor_torque_Nm, brake_force_N]``, F_in = Tm·gr/rw − Fb; the
    linear fit of cd(d) over [dmin, dmax] (thesis §4.1); stage energy
    Ts·Pm(Tm, ω̄) by eq. 4.18/4.19 with ω̄ the mean motor speed of the step.
    The reproduction options of the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .params import PowerModelParams, VehicleParams, VehiclePreset
from .powertrain import motor_power_model_W
from .qss.envelope import DRIVE_EDGE_BISECTIONS, DRIVE_EDGE_GAP_M  # noqa: F401 - re-exported (tests, callers)
from .vehicle import (
    aero_drag_force_N,
    drag_coefficient,
    linear_drag_fit,
    motor_speed_radps,
    rk4_step,
    rolling_resistance_N,
)

ROLL_SMOOTH_MPS = 0.1
V_SCALE = 25.0
S_SCALE = 250.0


def _smooth_rolling_N(v, p: VehicleParams):
    return rolling_resistance_N(p) * ca.tanh(v / ROLL_SMOOTH_MPS) if _is_symbolic(v) \
        else rolling_resistance_N(p) * np.tanh(np.asarray(v, float) / ROLL_SMOOTH_MPS)


def _is_symbolic(*xs) -> bool:
    return any(isinstance(x, (ca.SX, ca.MX, ca.DM)) for x in xs)


@dataclass
class ControllerModel:
    """Base: the dynamics and the parts every power model shares. See the module docstring."""

    vehicle: VehicleParams
    ts_s: float
    dmin_m: float
    dmax_m: float
    power_model_name: str
    nx: int = 2
    np_stage: int = 3
    x_scale: np.ndarray = field(default_factory=lambda: np.array([V_SCALE, S_SCALE]))
    lbx: np.ndarray = field(default=None)
    ubx: np.ndarray = field(default=None)
    info: dict[str, Any] = field(default_factory=dict)

    # subclasses set: nu, input_names, u_scale, lbu, ubu, lbh, ubh, h_scale
    def __post_init__(self):
        p = self.vehicle
        self.lbx = np.array([0.0, -np.inf])
        self.ubx = np.array([p.max_speed_mps, np.inf])

    # ------------------------------------------------------------ dynamics
    def drag_cd(self, gap):
        """cd used by the dynamics at a gap (subclasses: linear fit or eq. 4.8)."""
        raise NotImplementedError

    def input_force_N(self, u):
        """Force of the inputs at the wheel, F_in."""
        raise NotImplementedError

    def accel(self, v, gap, u):
        p = self.vehicle
        net = self.input_force_N(u) - aero_drag_force_N(v, self.drag_cd(gap), p) - _smooth_rolling_N(v, p)
        return net / p.mass_kg

    def step(self, x, u, p):
        """x_{k+1} from x_k = [v, s], u_k and p_k = [g_k, vt_k, vt_{k+1}] (one RK4 step of Ts)."""
        v, s = x[0], x[1]
        g0, vt0, vt1 = p[0], p[1], p[2]
        h = self.ts_s
        at = (vt1 - vt0) / h

        def f(tau, y):
            ss, vv = y
            gap = g0 + vt0 * tau + 0.5 * at * tau * tau - ss
            return vv, self.accel(vv, gap, u)

        s1, v1 = rk4_step(f, 0.0, (s, v), h)
        if _is_symbolic(v1, s1):
            return ca.vertcat(v1, s1)
        return np.array([float(v1), float(s1)])

    def gap_end(self, x_next, p):
        """Gap at the end of the step: the target moves Ts·(vt_k + vt_{k+1})/2."""
        return p[0] + 0.5 * self.ts_s * (p[1] + p[2]) - x_next[1]

    # ------------------------------------------------------------ energy, envelope
    def stage_energy(self, x, u, p):
        """Everything the power model prices for step k, J."""
        raise NotImplementedError

    def path(self, x, u, p):
        """Envelope rows of stage k, bounds lbh/ubh (physical units, scale h_scale)."""
        raise NotImplementedError

    def command(self, x0, u0) -> tuple[float, float]:
        """(motor torque Nm, brake force N) the plant gets for a plan's input u0 at state x0."""
        raise NotImplementedError

    def commands(self, v, u) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` for a whole plan: speeds v (N or N+1) and inputs u (N × nu)."""
        u = np.atleast_2d(np.asarray(u, float))
        out = [self.command(np.array([float(v[k]), 0.0]), u[k]) for k in range(len(u))]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def cruise_input(self, v, gap) -> np.ndarray:
        """Input holding speed(s) v at gap(s) gap (numpy; rows = samples)."""
        raise NotImplementedError

    def trajectory_energy_J(self, columns: dict) -> np.ndarray:
        """Per-step energy (J) of a recorded closed-loop trajectory by this model (``Trajectory.columns``)."""
        raise NotImplementedError

    def input_from_command(self, torque_Nm, brake_N) -> np.ndarray:
        """Inverse of :meth:`command` for guesses from a recorded trajectory (rows = samples)."""
        raise NotImplementedError

    # ------------------------------------------------------------ terminal prices
    def cruise_power_W(self, v):
        """Battery power (by this model) of a steady cruise at speed v, no slipstream (numpy)."""
        raise NotImplementedError

    def marginal_force_cost(self, v):
        """∂P/∂F_in at the cruise point of speed v, J per N·m travelled... i.e. W per N (numpy)."""
        raise NotImplementedError

    def kinetic_price(self, v):
        """bk rule: marginal battery energy per joule of kinetic energy added at cruise, (∂P/∂F)/v.

        Evaluated at v clipped to [5 m/s, vmax] (below 5 m/s the cruise force is almost only
        rolling resistance and the ratio is dominated by standstill losses) and bounded to
        [1, 3] (eq. 6.9 requires bk > 1)."""
        vv = np.clip(np.asarray(v, float), 5.0, self.vehicle.max_speed_mps)
        return np.clip(self.marginal_force_cost(vv) / vv, 1.0 + 1e-3, 3.0)

    def distance_price(self, v):
        """Price of a metre (J/m) at speed v: d(cruise battery power)/dv (central difference).

        The thesis's eq. 6.17 price 3AS² + B is exactly d/dv of the road-load power
        ½ρAf·cd0·v³ + cr·m·g·v at v = S/T; this is the same rule with the battery power."""
        vv = np.clip(np.asarray(v, float), 1.0, self.vehicle.max_speed_mps - 0.5)
        d = 0.25
        return (self.cruise_power_W(vv + d) - self.cruise_power_W(vv - d)) / (2 * d)

    def _price_interpolants(self):
        if not hasattr(self, "_prices"):
            vg = np.linspace(0.0, self.vehicle.max_speed_mps, 181)
            bk = ca.interpolant("bk_of_v", "linear", [vg], self.kinetic_price(vg))
            c = ca.interpolant("price_of_v", "linear", [vg], self.distance_price(vg))
            self._prices = (vg, bk, c)
        return self._prices

    def terminal_cost(self, xN, pN, spec):
        """p1 (eq. 6.9) and p2 (eq. 6.17 form) per ``spec.terminal_costs``, J.

        p1 = ½·bk·m·(vt_N² − v_N²) with bk = spec.bk, or when that is None the
        model's :meth:`kinetic_price` at vt_N. p2 = c·(S − s_N), S = g_N − dmin the
        largest admissible distance, with c = (3AS² + B) of the thesis when
        ``spec.distance_price == "road-load"``, else the model's :meth:`distance_price`
        at the target's terminal speed vt_N (the speed of the cruise the ego joins; the thesis's
        S/T is the speed of the largest admissible distance, 1 m/s above a 22 m/s cruise 12 m
        behind, and over-prices distance by ~6 %)."""
        vN, sN = xN[0], xN[1]
        gN, vtN = pN[0], pN[1]
        p = self.vehicle
        m = p.mass_kg
        terms = list(getattr(spec, "terminal_costs", ()))
        cost = 0.0
        vg, bk_f, c_f = self._price_interpolants()
        vclip = (lambda z: ca.fmin(ca.fmax(z, vg[0]), vg[-1])) if _is_symbolic(vN, gN, vtN) \
            else (lambda z: float(np.clip(z, vg[0], vg[-1])))
        if "kinetic" in terms:
            bk = spec.bk if getattr(spec, "bk", None) is not None else bk_f(vclip(vtN))
            cost = cost + 0.5 * bk * m * (vtN ** 2 - vN ** 2)
        if "distance" in terms:
            T = spec.horizon_s
            S = gN - self.dmin_m
            if getattr(spec, "distance_price", "model") == "road-load":
                A = p.cd0 * p.air_density_kgpm3 * p.frontal_area_m2 / (2.0 * T * T)
                c = 3.0 * A * S * S + rolling_resistance_N(p)
            else:
                c = c_f(vclip(vtN))
            cost = cost + c * (S - sN)
        if not _is_symbolic(cost):
            return float(cost)
        return cost

    def describe(self) -> dict[str, Any]:
        """The resolved model, for summaries."""
        return {"power_model": self.power_model_name, **self.info}


class TorqueBrakeModel(ControllerModel):
    """Eq. 4.18/4.19 power models; inputs [Tm, Fb]; linear cd(d) fit (thesis §4.1)."""

    def __init__(self, vehicle: VehicleParams, power: PowerModelParams, ts_s: float, dmin_m: float,
                 dmax_m: float, name: str):
        super().__init__(vehicle, float(ts_s), float(dmin_m), float(dmax_m), name)
        p = vehicle
        self.power = power
        self.fit = linear_drag_fit(p, dmin_m, dmax_m)
        self.nu = 2
        self.input_names = ("motor_torque_Nm", "brake_force_N")
        self.u_scale = np.array([p.motor_torque_max_Nm, p.brake_force_max_N])
        self.lbu = np.array([-p.motor_torque_max_Nm, 0.0])
        self.ubu = np.array([p.motor_torque_max_Nm, p.brake_force_max_N])
        # −Pmax ≤ Tm·ω_k ≤ Pmax: the speed-dependent torque limit T ≤ Pmax/ω at the step start (as the plant)
        self.lbh = np.array([-p.motor_power_max_W])
        self.ubh = np.array([p.motor_power_max_W])
        self.h_scale = np.array([p.motor_power_max_W])
        self.info = {"coefficients": power.model_dump(), "drag": "linear fit of eq. 4.8 over [dmin, dmax]"}

    def drag_cd(self, gap):
        return self.fit(gap)

    def input_force_N(self, u):
        p = self.vehicle
        return u[0] * (p.gear_ratio / p.wheel_radius_m) - u[1]

    def stage_energy(self, x, u, p):
        x1 = self.step(x, u, p)
        w_mean = 0.5 * (motor_speed_radps(x[0], self.vehicle) + motor_speed_radps(x1[0], self.vehicle))
        return self.ts_s * motor_power_model_W(u[0], w_mean, self.power)

    def path(self, x, u, p):
        return u[0] * motor_speed_radps(x[0], self.vehicle)

    def command(self, x0, u0):
        return float(u0[0]), float(max(u0[1], 0.0))

    def commands(self, v, u):
        u = np.atleast_2d(np.asarray(u, float))
        return u[:, 0].copy(), np.maximum(u[:, 1], 0.0)

    def trajectory_energy_J(self, columns):
        """Eq. 4.18/4.19 with the applied torque constant over each step and the mean motor speed."""
        w = motor_speed_radps(np.asarray(columns["ego_speed_mps"], float), self.vehicle)
        torque = np.asarray(columns["motor_torque_Nm"], float)[:-1]
        return self.ts_s * motor_power_model_W(torque, 0.5 * (w[1:] + w[:-1]), self.power)

    def cruise_input(self, v, gap):
        p = self.vehicle
        v = np.asarray(v, float)
        force = aero_drag_force_N(v, self.fit(np.asarray(gap, float)), p) + _smooth_rolling_N(v, p)
        torque = np.clip(force * p.wheel_radius_m / p.gear_ratio, -p.motor_torque_max_Nm, p.motor_torque_max_Nm)
        torque = np.broadcast_to(torque, np.broadcast(v, np.asarray(gap)).shape)
        return np.stack([torque, np.zeros_like(torque)], axis=-1)

    def input_from_command(self, torque_Nm, brake_N):
        return np.stack([np.asarray(torque_Nm, float), np.asarray(brake_N, float)], axis=-1)

    def cruise_power_W(self, v):
        p = self.vehicle
        v = np.asarray(v, float)
        torque = (aero_drag_force_N(v, p.cd0, p) + rolling_resistance_N(p)) * p.wheel_radius_m / p.gear_ratio
        return motor_power_model_W(torque, motor_speed_radps(v, p), self.power)

    def marginal_force_cost(self, v):
        p = self.vehicle
        v = np.asarray(v, float)
        torque = (aero_drag_force_N(v, p.cd0, p) + rolling_resistance_N(p)) * p.wheel_radius_m / p.gear_ratio
        w = motor_speed_radps(v, p)
        pm = self.power
        return (pm.b1 * w + 2.0 * pm.b2 * torque + pm.b1p) * p.wheel_radius_m / p.gear_ratio


# ---------------------------------------------------------------- the evaluator-consistent model
EVAL_SPEED_STEP_MPS = 0.5
EVAL_FORCE_STEP_N = 10.0
EVAL_SMOOTH_N = 30.0
EVAL_TABLE_DT_S = 1e-4
# P is read at v̄²/sqrt(v̄² + e²) (= v̄ − e²/(2v̄) + ..., 1.3 mm/s low at 1 m/s): smooth and even
# in v̄ around standstill, where the table steps from the standstill power (inverter off) to the
# moving one. The clip at v̄ = 1 mm/s put a kink exactly where a stopped plan sits (v = 0 active):
# IPOPT stalled there (urban, issue 8). Our choice, e = 0.05 m/s.
STANDSTILL_SMOOTH_MPS = 0.05


def _force_knots(f_lo: float, f_hi: float) -> np.ndarray:
    """Spline knots in wheel force: 40 N apart over [−4000, 1500] N (the regeneration edge and the
    switch of the transmission efficiency at F = 0 lie there), 100 N on the motoring side above,
    250 N in deep friction braking (flat)."""
    parts = [np.arange(f_lo, -4000.0, 250.0), np.arange(max(-4000.0, f_lo), min(1500.0, f_hi), 40.0),
             np.arange(1500.0, f_hi, 100.0), [f_hi]]
    k = np.unique(np.round(np.concatenate(parts), 3))
    return k[(k >= f_lo) & (k <= f_hi)]


def evaluator_power_table(preset: VehiclePreset, qss_params=None):
    """The evaluator's battery power per step as a table over mean speed × wheel force.

    For every grid point (v̄, F) a step of mean speed v̄ whose wheel force demand is F
    (acceleration a = (F − drag(v̄, cd0) − rolling)/m_eff) is put through the evaluator's
    own chain (:func:`ecocacc.qss.evaluate`: vehicle block, regeneration envelope and
    friction brake split, transmission with its efficiency switch, motor map with rotor
    inertia, auxiliaries) with a tiny step (1e-4 s, so a and v̄ are those of the grid point);
    its terminal power then goes through the battery block at the nominal (initial) SOC.
    The steps between grid points that the trace needs are discarded.

    Returns ``(speed_mps, force_N, chem_power_W, regen_edge_N)``: battery electrochemical
    power [i_speed, i_force], and per speed the most negative wheel force the motor
    absorbs (the rest goes to the friction brake).
    """
    from .qss import evaluate, qss_params_for
    from .qss.auxiliary import auxiliary_power_W
    from .qss.battery import battery_block

    q = qss_params or qss_params_for(preset)
    p = preset.vehicle
    vg = np.arange(0.0, p.max_speed_mps + 1e-9, EVAL_SPEED_STEP_MPS)
    vg[0] = 1e-3                       # moving, as the evaluator's steps with v̄ > 0 (row corrected below)
    f_drive = p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m
    f_lo = -1.05 * (f_drive + p.brake_force_max_N)
    f_hi = 1.10 * f_drive
    fg = np.arange(f_lo, f_hi + EVAL_FORCE_STEP_N, EVAL_FORCE_STEP_N)
    V, F = np.meshgrid(vg, fg, indexing="ij")
    m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m ** 2
    roll = rolling_resistance_N(p) + q.vehicle.linear_road_load_N_per_mps * V
    a = (F - aero_drag_force_N(V, p.cd0, p) - roll) / m_eff
    dt = EVAL_TABLE_DT_S
    v0 = np.maximum(V - 0.5 * a * dt, 0.0)
    v1 = np.maximum(V + 0.5 * a * dt, 0.0)
    trace = np.stack([v0.ravel(), v1.ravel()], axis=1).ravel()
    res = evaluate(trace, None, dt, preset, q)
    st = res.steps
    p_term = st["battery_power_W"][0::2]
    bat = battery_block(p_term, 1e-12, q.battery)
    chem = bat.chem_power_W.reshape(V.shape)
    # standing still (v̄ = 0, F = 0) the evaluator charges the auxiliaries only (inverter off); the row
    # v̄ = 0 keeps the force dependence of v̄ = 1 mm/s but starts from that standstill power
    stand = battery_block(np.array([float(auxiliary_power_W(np.zeros(1), q.auxiliary)[0])]), 1e-12, q.battery)
    chem[0] = chem[0] - np.interp(0.0, fg, chem[0]) + float(stand.chem_power_W[0])
    brake = st["brake_force_N"][0::2].reshape(V.shape)
    # the regeneration edge: F + friction brake at the weakest braking that needs the brake
    edge = np.zeros(len(vg))
    for i in range(len(vg)):
        jj = np.flatnonzero(brake[i] > 1e-9)
        edge[i] = min(fg[jj[-1]] + brake[i, jj[-1]], 0.0) if jj.size else 0.0
    return vg, fg, chem, edge


def evaluator_drive_envelope(preset: VehiclePreset, qss_params=None) -> tuple[float, float]:
    """The motoring envelope ``(F_max_N, P_max_W)`` of the evaluator-consistent model, read from the evaluator.

    The evaluator checks the motor torque at the shaft, ``T = F·rw/(gr·η) + drag torque + J_rotor·ω̇``
    (:func:`ecocacc.qss.evaluate`), against ``min(Tmax, Pmax/ω)``; the controller model bounds the
    wheel force ``F ≤ F_max`` and ``F·v ≤ P_max``. Per speed on the table's grid (and the corner
    speed), the largest F the evaluator accepts is found by bisection on the evaluator itself
    (:func:`ecocacc.qss.envelope.edge_force_N`, also behind the plant's envelope), at
    the largest acceleration that force can give the plant (``a = (F − drag − rolling)/m``, eq. 4.11,
    with the drag of a vanishing gap; the evaluator adds the wheels' inertia and its linear road
    load to its demand) and at the start of a trip (the cold parasitic drag). ``F_max`` is the smallest of these edges below
    the corner speed ``Pmax/(Tmax·gr/rw)``, ``P_max`` the smallest edge × speed above it, so both
    rows together stay inside the evaluator's envelope at every grid speed (checked). Without this,
    the model's ``η·Tmax·gr/rw`` let a plan at full torque need the rotor's inertia torque on top
    (udds: 6 steps at 715.5 N·m against 700, flagged implausible by the evaluator).
    """
    from .qss import qss_params_for
    from .qss.envelope import edge_force_N

    q = qss_params or qss_params_for(preset)
    p = preset.vehicle
    f_drive = p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m
    corner = p.motor_power_max_W / f_drive
    vg = np.arange(EVAL_SPEED_STEP_MPS, p.max_speed_mps * (1 - 1e-9), EVAL_SPEED_STEP_MPS)
    vg = np.unique(np.concatenate([[1e-3, corner], vg]))   # each row's edge is smallest at the corner's side
    # the plant's resistance while moving (eq. 4.11: no linear road load), so the largest acceleration the
    # closed loop can show the evaluator at this force
    resist = aero_drag_force_N(vg, drag_coefficient(DRIVE_EDGE_GAP_M, p), p) + rolling_resistance_N(p)
    dt = EVAL_TABLE_DT_S

    def steps(force):
        a = (force - resist) / p.mass_kg    # the plant's dynamics
        return np.maximum(vg - 0.5 * a * dt, 0.0), vg + 0.5 * a * dt

    lo = edge_force_N(preset, q, steps, dt, len(vg))
    f_max = float(np.min(lo[vg <= corner]))
    p_max = float(np.min((lo * vg)[vg >= corner]))
    if np.any(np.minimum(f_max, p_max / vg) > lo * (1 + 1e-12)):
        raise ValueError("the drive envelope rows do not fit inside the evaluator's envelope")
    return f_max, p_max


def _smooth_in_force(P: np.ndarray, step_N: float, sigma_N: float) -> np.ndarray:
    """Gaussian smoothing along the force axis (edges extended linearly): keeps linear pieces exact
    and convexity, rounds the kinks (efficiency switch, regeneration edge) over ~±2σ."""
    half = int(np.ceil(4 * sigma_N / step_N))
    x = np.arange(-half, half + 1) * step_N
    w = np.exp(-0.5 * (x / sigma_N) ** 2)
    w /= w.sum()
    lo = P[:, :1] + (P[:, :1] - P[:, 1:2]) * np.arange(half, 0, -1)[None, :]
    hi = P[:, -1:] + (P[:, -1:] - P[:, -2:-1]) * np.arange(1, half + 1)[None, :]
    ext = np.concatenate([lo, P, hi], axis=1)
    return np.stack([np.convolve(row, w, mode="valid") for row in ext])


_TABLES: dict[str, Any] = {}


def _surface_file(key: str, q):
    """Where the code cache (:func:`ecocacc.mpc.codecache.data_file`) keeps the smoothed evaluator surface of
    ``key``, or None (cache off). The name hashes everything the table is computed from: the vehicle and
    evaluator parameters, the motor map file, the source of the modules that compute it and the numpy, scipy
    and CasADi versions, so any change computes it anew (0.9 s, every Eco-CACC build with the evaluator model; 0.03 s from the cache).
    The drive envelope (:func:`evaluator_drive_envelope`, 0.1 s) is kept with it."""
    from pathlib import Path

    from .mpc.codecache import data_file

    root = Path(__file__).resolve().parent
    sources = [root / f for f in ("controller_model.py", "vehicle.py", "params.py", "powertrain.py", "errors.py")]
    return data_file("evaluator_surface", key, sources + list((root / "qss").glob("*.py")) + [q.motor.map_path()])


def _stored_surface(key: str, q):
    """(vg, fk, P, edge, drive envelope, B-spline) from the cache, or None (not there, cache off, unreadable). The B-spline is
    CasADi's serialisation of the one built from (vg, fk, P): its fit is 0.4 s, its deserialisation 4 ms."""
    from .mpc.codecache import load_data

    try:
        z = load_data(_surface_file(key, q))
        if z is None:
            return None
        spline = ca.Function.deserialize(z["spline"].tobytes().decode("ascii"))
        return z["vg"], z["fk"], z["P"], z["edge"], z["drive"], spline
    except Exception:  # noqa: BLE001 - a cache is an optimisation: compute the surface
        return None


def _store_surface(key: str, q, arrays, spline) -> None:
    from .mpc.codecache import store_data

    try:
        store_data(_surface_file(key, q), {**dict(zip(("vg", "fk", "P", "edge", "drive"), arrays)),
                                           "spline": np.frombuffer(spline.serialize().encode("ascii"), dtype=np.uint8)})
    except Exception:  # noqa: BLE001 - an unreadable source or map file: the next run computes it again
        pass


def _evaluator_surface(preset: VehiclePreset, qss_params):
    """(speed knots, force knots, smoothed P on them, edge(v) knots, CasADi B-spline, qss params,
    drive envelope (F_max, P_max)) — cached."""
    from .qss import qss_params_for

    q = qss_params or qss_params_for(preset)
    key = preset.vehicle.model_dump_json() + q.model_dump_json()
    if key not in _TABLES:
        stored = _stored_surface(key, q)
        if stored is not None:   # the same arrays and the same B-spline (its coefficients) as computed below
            vg, fk, P, edge, drive, spline = stored
        else:
            vg, fg, chem, edge = evaluator_power_table(preset, q)
            vg = vg.copy()
            vg[0] = 0.0   # the row of v̄ = 1 mm/s (standstill corrected) is the knot v = 0: no kink at the clip
            sm = _smooth_in_force(chem, EVAL_FORCE_STEP_N, EVAL_SMOOTH_N)
            fk = _force_knots(fg[0], fg[-1])
            P = np.stack([np.interp(fk, fg, row) for row in sm])
            spline = ca.interpolant("P_batt_W", "bspline", [vg, fk], P.ravel(order="F"))
            drive = np.array(evaluator_drive_envelope(preset, q))
            _store_surface(key, q, (vg, fk, P, edge, drive), spline)
        _TABLES[key] = (vg, fk, P, edge, spline, q, (float(drive[0]), float(drive[1])))
    return _TABLES[key]


class EvaluatorModel(ControllerModel):
    """``power_model: evaluator``: the evaluator's own battery energy per step as a smooth function.

    Input ``[wheel_force_N]``: the force the powertrain and the friction brake apply at the
    wheels (F_in). :meth:`command` splits it as the evaluator does: the motor takes all of it
    down to the regeneration edge (the envelope, the regenerative torque cap, the fade at low
    speed and the battery's charge-power limit, read from the evaluator), the friction brake
    the rest.

    Dynamics: eq. 4.11 with the nonlinear cd(d) of eq. 4.8 (the plant's and the evaluator's),
    at max(gap, 0).

    Stage energy: Ts·P(v̄_k, F_k), v̄_k = (v_k + v_{k+1})/2 and F_k = m_eff·(v_{k+1} − v_k)/Ts
    + ½ρAf·cd(ḡ_k)·v̄_k² + cr·m·g·tanh(v̄_k/0.1) + B·v̄_k, i.e. the evaluator's vehicle block on
    the step (mean gap ḡ_k, the same drag and inertia), and P the B-spline of
    :func:`evaluator_power_table` (the evaluator's chain up to the battery's electrochemical
    power at the nominal SOC), smoothed over ±2·30 N in force. Friction braking beyond the
    regeneration edge gets a flat P: it recovers nothing, so it costs the kinetic energy it
    throws away. Envelope: F_in ≤ F_max, F_in·v_k ≤ P_max (about η·Tmax·gr/rw and η·Pmax: the
    motor envelope behind the transmission with the rotor's inertia torque, read from the
    evaluator by :func:`evaluator_drive_envelope`) and the brake limit.
    """

    def __init__(self, preset: VehiclePreset, ts_s: float, dmin_m: float, dmax_m: float, qss_params=None):
        super().__init__(preset.vehicle, float(ts_s), float(dmin_m), float(dmax_m), "evaluator")
        p = preset.vehicle
        vg, fk, P, edge, spline, q, (f_max, p_max) = _evaluator_surface(preset, qss_params)
        self._vg, self._fk, self._P, self._edge, self._spline, self.qss = vg, fk, P, edge, spline, q
        from .qss.transmission import efficiency

        eta = efficiency(p, q.transmission)
        self.eta = eta
        self.m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m ** 2
        self.b_lin = q.vehicle.linear_road_load_N_per_mps
        f_drive = p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m
        self.nu = 1
        self.input_names = ("wheel_force_N",)
        self.u_scale = np.array([f_drive])
        self.lbu = np.array([-(f_drive + p.brake_force_max_N)])
        self.ubu = np.array([f_max])          # ≈ η·Tmax·gr/rw less the rotor's inertia torque (2.3 % on thesis)
        self.lbh = np.array([-np.inf, -p.motor_power_max_W])
        self.ubh = np.array([p_max, np.inf])   # ≈ η·Pmax, likewise
        self.h_scale = np.array([p.motor_power_max_W, p.motor_power_max_W])
        self.info = {"table": f"{len(vg)} speeds × {len(fk)} forces (B-spline), evaluator params: {q.source}",
                     "smoothing_N": EVAL_SMOOTH_N, "transmission_efficiency": eta,
                     "drive_force_max_N": f_max, "drive_power_max_W": p_max}

    def drag_cd(self, gap):
        from .vehicle import drag_coefficient

        g = ca.fmax(gap, 0.0) if _is_symbolic(gap) else np.maximum(gap, 0.0)
        return drag_coefficient(g, self.vehicle)

    def input_force_N(self, u):
        return u[0]

    def power_W(self, v_mean, force_N):
        """P(v̄, F): the smoothed evaluator battery power (symbolic or numpy)."""
        vg, fk = self._vg, self._fk
        e = STANDSTILL_SMOOTH_MPS
        if _is_symbolic(v_mean, force_N):
            vc = ca.fmin(v_mean * v_mean / ca.sqrt(v_mean * v_mean + e * e), vg[-1])
            fc = ca.fmin(ca.fmax(force_N, fk[0]), fk[-1])
            return self._spline(ca.vertcat(vc, fc))
        v = np.asarray(v_mean, float)
        v = np.clip(v * v / np.sqrt(v * v + e * e), vg[0], vg[-1])
        f = np.clip(np.asarray(force_N, float), fk[0], fk[-1])
        v, f = np.broadcast_arrays(v, f)
        out = self._spline(np.vstack([v.ravel(), f.ravel()]))
        return np.asarray(out).reshape(v.shape)

    def step_force_N(self, v0, v1, gap_mean):
        """The evaluator's wheel force demand of a step (vehicle block)."""
        p = self.vehicle
        vm = 0.5 * (v0 + v1)
        return (self.m_eff * (v1 - v0) / self.ts_s + aero_drag_force_N(vm, self.drag_cd(gap_mean), p)
                + _smooth_rolling_N(vm, p) + self.b_lin * vm)

    def stage_energy(self, x, u, p):
        x1 = self.step(x, u, p)
        gap_mean = 0.5 * ((p[0] - x[1]) + self.gap_end(x1, p))
        vm = 0.5 * (x[0] + x1[0])
        return self.ts_s * self.power_W(vm, self.step_force_N(x[0], x1[0], gap_mean))

    def trajectory_energy_J(self, columns) -> np.ndarray:
        """Per-step energy of a recorded trajectory (speeds and gaps at the samples), J."""
        v = np.asarray(columns["ego_speed_mps"], float)
        g = np.asarray(columns["gap_m"], float)
        f = self.step_force_N(v[:-1], v[1:], 0.5 * (g[:-1] + g[1:]))
        return self.ts_s * self.power_W(0.5 * (v[:-1] + v[1:]), f)

    def path(self, x, u, p):
        v = x[0]
        out = [u[0] * v, (u[0] + self.vehicle.brake_force_max_N) * v]
        return ca.vertcat(*out) if _is_symbolic(v, u[0]) else np.array(out, float)

    def regen_edge_N(self, v):
        """Most negative wheel force the motor absorbs at speed v (evaluator's envelope)."""
        return np.interp(np.asarray(v, float), self._vg, self._edge)

    def command(self, x0, u0):
        p = self.vehicle
        f = float(u0[0])
        if f >= 0.0:   # max(f, min(edge, 0)) is f whatever the edge: no interpolation (every RTI step calls this)
            f_motor = f
        else:
            edge = float(self.regen_edge_N(max(float(x0[0]), 0.0)))
            f_motor = max(f, min(edge, 0.0))
        return f_motor * p.wheel_radius_m / p.gear_ratio, max(f_motor - f, 0.0)

    def commands(self, v, u):
        p = self.vehicle
        u = np.atleast_2d(np.asarray(u, float))
        f = u[:, 0]
        edge = np.minimum(self.regen_edge_N(np.maximum(np.asarray(v, float)[:len(f)], 0.0)), 0.0)
        f_motor = np.maximum(f, edge)
        return f_motor * p.wheel_radius_m / p.gear_ratio, np.maximum(f_motor - f, 0.0)

    def cruise_input(self, v, gap):
        p = self.vehicle
        v = np.asarray(v, float)
        force = aero_drag_force_N(v, self.drag_cd(np.asarray(gap, float)), p) + _smooth_rolling_N(v, p)
        return np.atleast_1d(force)[:, None] if np.ndim(force) else np.array([float(force)])

    def input_from_command(self, torque_Nm, brake_N):
        p = self.vehicle
        return (np.asarray(torque_Nm, float) * p.gear_ratio / p.wheel_radius_m - np.asarray(brake_N, float))[..., None]

    def _road_N(self, v):
        p = self.vehicle
        return aero_drag_force_N(v, p.cd0, p) + rolling_resistance_N(p) + self.b_lin * v

    def cruise_power_W(self, v):
        v = np.asarray(v, float)
        return self.power_W(v, self._road_N(v))

    def marginal_force_cost(self, v):
        v = np.asarray(v, float)
        f = self._road_N(v)
        d = 20.0
        return (self.power_W(v, f + d) - self.power_W(v, f - d)) / (2 * d)


def build_controller_model(preset: VehiclePreset, power_model_choice: Any, ts_s: float, dmin_m: float,
                           dmax_m: float, qss_params=None) -> ControllerModel:
    """The controller model a ``power_model:`` choice names for ``preset``.

    ``power_model_choice``: ``"thesis"``, ``"fitted"``, a coefficient mapping/object
    (:data:`ecocacc.power_models.PowerModelChoice`) or a resolved
    :class:`~ecocacc.params.PowerModelParams`. ``qss_params``: the evaluator's
    parameters (default: the preset's).
    """
    from .power_models import resolve_power_model

    if power_model_choice == "evaluator":
        return EvaluatorModel(preset, ts_s, dmin_m, dmax_m, qss_params)
    if isinstance(power_model_choice, PowerModelParams):
        power, name = power_model_choice, "coefficients"
    else:
        power = resolve_power_model(power_model_choice, preset)
        name = power_model_choice if isinstance(power_model_choice, str) else "coefficients"
    return TorqueBrakeModel(preset.vehicle, power, ts_s, dmin_m, dmax_m, name)
