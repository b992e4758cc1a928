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
from .vehicle import (
    aero_drag_force_N,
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
        at S/T (T the horizon)."""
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
            if getattr(spec, "distance_price", "road-load") == "road-load":
                A = p.cd0 * p.air_density_kgpm3 * p.frontal_area_m2 / (2.0 * T * T)
                c = 3.0 * A * S * S + rolling_resistance_N(p)
            else:
                c = c_f(vclip(S / T))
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


def build_controller_model(preset: VehiclePreset, power_model_choice: Any, ts_s: float, dmin_m: float,
                           dmax_m: float, qss_params=None) -> ControllerModel:
    """The controller model a ``power_model:`` choice names for ``preset``.

    ``power_model_choice``: ``"thesis"``, ``"fitted"``, a coefficient mapping/object
    (:data:`ecocacc.power_models.PowerModelChoice`) or a resolved
    :class:`~ecocacc.params.PowerModelParams`. ``qss_params``: the evaluator's
    parameters (default: the preset's).
    """
    from .power_models import resolve_power_model

    if isinstance(power_model_choice, PowerModelParams):
        power, name = power_model_choice, "coefficients"
    else:
        power = resolve_power_model(power_model_choice, preset)
        name = power_model_choice if isinstance(power_model_choice, str) else "coefficients"
    return TorqueBrakeModel(preset.vehicle, power, ts_s, dmin_m, dmax_m, name)
