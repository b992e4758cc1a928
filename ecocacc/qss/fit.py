"""Fit the controller's power model (thesis eqs. 4.18, 4.19) to the evaluator's motor map.

As in thesis §4.2: the reference map, scaled to the vehicle's motor, gets
the transmission efficiency η folded in — in the motoring (first) quadrant
the electric power is divided by η, in the generating (second) quadrant it
is multiplied by η — so it becomes a "global" efficiency map
η_g = η_m·η in the controller's coordinates: torque T as the plant applies
it (wheel force T·gr/rw, no separate transmission loss) and motor speed
ω = v·gr/rw. Then, on the map's grid points inside the torque envelope
(T = 0 and ω = 0 left out, where η is undefined),

    eq. 4.19:  Pm = b1·T·ω + b2·T²
    eq. 4.18:  Pm = b1·T·ω + b2·T² + b1'·T + b0·ω + b0'

are fitted by least squares (scipy ``curve_fit``); the 95 % confidence
intervals come from its covariance (scaled by the residual variance) and
Student's t with N − p degrees of freedom.

The fit contains neither the idle loss, nor the auxiliaries, nor the
battery: like the thesis's, it is a motor-plus-transmission model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import stats
from scipy.optimize import curve_fit

from ..params import PowerModelParams, VehiclePreset, preset as get_preset
from ..vehicle import motor_torque_limit_Nm
from . import transmission as tx
from .motor import ScaledMotor, read_map
from .params import QSSParams, qss_params_for


@dataclass(frozen=True)
class MapPoints:
    torque_Nm: np.ndarray
    speed_radps: np.ndarray
    power_W: np.ndarray
    """Electric power with the transmission folded in."""
    eta_transmission: float
    map_file: str


@dataclass(frozen=True)
class FitResult:
    equation: str
    names: tuple[str, ...]
    values: np.ndarray
    ci95: np.ndarray
    """(p, 2) lower and upper bounds."""
    rmse_W: float
    r2: float
    n_points: int

    def as_dict(self) -> dict:
        return {"equation": self.equation, "n_points": self.n_points, "rmse_W": self.rmse_W, "r2": self.r2,
                "coefficients": {n: {"value": float(v), "ci95": [float(lo), float(hi)]}
                                 for n, v, (lo, hi) in zip(self.names, self.values, self.ci95)}}


def folded_map_points(preset: VehiclePreset, qss: QSSParams | None = None) -> MapPoints:
    """Grid points of the scaled map inside the envelope, both quadrants, transmission folded in."""
    p = preset.vehicle
    q = qss or qss_params_for(preset)
    motor = ScaledMotor(p, q.motor, read_map(q.motor.map_path()))
    eta_t = tx.efficiency(p, q.transmission)
    T_ref = motor.map.torque_Nm[1:] * motor.s_torque
    W = motor.map.speed_radps[1:] * motor.s_speed
    W = W[W <= p.motor_speed_max_radps * (1 + 1e-12)]
    TT, WW = np.meshgrid(np.concatenate([-T_ref[::-1], T_ref]), W, indexing="ij")
    inside = np.abs(TT) <= motor_torque_limit_Nm(WW, p) + 1e-9
    T, w = TT[inside], WW[inside]
    eta_m = motor.efficiency(T, w)
    eta_g = eta_m * eta_t
    power = np.where(T > 0, T * w / eta_g, T * w * eta_g)
    return MapPoints(T, w, power, float(eta_t), str(q.motor.map_path()))


def _fit(fn, X, y, names, equation) -> FitResult:
    p0 = np.ones(len(names))
    popt, pcov = curve_fit(fn, X, y, p0=p0)
    dof = max(len(y) - len(names), 1)
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(pcov))
    resid = y - fn(X, *popt)
    r2 = 1.0 - float(resid @ resid) / float(((y - y.mean()) ** 2).sum())
    return FitResult(equation, tuple(names), popt, np.stack([popt - half, popt + half], axis=1),
                     float(np.sqrt(np.mean(resid**2))), r2, len(y))


def _eq419(X, b1, b2):
    T, w = X
    return b1 * T * w + b2 * T * T


def _eq418(X, b1, b2, b1p, b0, b0p):
    T, w = X
    return b1 * T * w + b2 * T * T + b1p * T + b0 * w + b0p


def fit_power_models(preset: VehiclePreset, qss: QSSParams | None = None) -> tuple[FitResult, FitResult, MapPoints]:
    pts = folded_map_points(preset, qss)
    X = np.stack([pts.torque_Nm, pts.speed_radps])
    f419 = _fit(_eq419, X, pts.power_W, ("b1", "b2"), "4.19: Pm = b1·T·ω + b2·T²")
    f418 = _fit(_eq418, X, pts.power_W, ("b1", "b2", "b1p", "b0", "b0p"),
                "4.18: Pm = b1·T·ω + b2·T² + b1'·T + b0·ω + b0'")
    return f419, f418, pts


@lru_cache(maxsize=16)
def _fitted_cached(preset_json: str, qss_json: str | None, extended: bool) -> PowerModelParams:
    pr = VehiclePreset.model_validate_json(preset_json)
    q = QSSParams.model_validate_json(qss_json) if qss_json else None
    f419, f418, pts = fit_power_models(pr, q)
    if extended:
        b1, b2, b1p, b0, b0p = (float(x) for x in f418.values)
        return PowerModelParams(b1=b1, b2=max(b2, 0.0), b1p=b1p, b0=b0, b0p=b0p,
                                source=f"eq. 4.18 fitted to {pts.map_file} scaled to {pr.vehicle.name}, η = {pts.eta_transmission:g} folded in")
    b1, b2 = (float(x) for x in f419.values)
    return PowerModelParams(b1=b1, b2=max(b2, 0.0),
                            source=f"eq. 4.19 fitted to {pts.map_file} scaled to {pr.vehicle.name}, η = {pts.eta_transmission:g} folded in")


def fitted_power_model(preset: VehiclePreset | str, qss: QSSParams | None = None, *,
                       extended: bool = False) -> PowerModelParams:
    """The controller power model fitted to the evaluator's map (``power_model: fitted``).

    ``extended=True`` gives eq. 4.18, otherwise eq. 4.19. Cached per preset.
    """
    pr = get_preset(preset) if isinstance(preset, str) else preset
    return _fitted_cached(pr.model_dump_json(), qss.model_dump_json() if qss else None, extended)
