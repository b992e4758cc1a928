"""Motor block: efficiency map scaled to the vehicle's motor, rotor inertia, envelope, regeneration.

The map (``ecocacc/data/maps/*.csv``, made by ``scripts/make_motor_map.py``) is a
regular torque × speed grid over the first quadrant of a reference motor,
holding its loss groups and efficiency. The generating quadrant is its
mirror image (thesis §4.2).

Scaling to the vehicle's motor (thesis §4.2: "the efficiency map ... can be
scaled ... simply modifying accordingly the torque scale"): the torque axis
is stretched by s_T = T_max/T_max,ref and the speed axis by
s_ω = ω_base/ω_base,ref, and the losses by s_T·s_ω, so the efficiency at
corresponding points is unchanged and the envelope of the map lands on the
vehicle's envelope. s_T·s_ω is the power ratio (60/12 = 5 for the thesis);
when the base speeds agree this is exactly the thesis's torque scaling; a
differing base speed is the view of the same motor through a lossless gear
(the thesis's wheel-equivalent motor, DESIGN §5).

Interpolation: bilinear (:class:`Bilinear`: the arithmetic of scipy's ``RegularGridInterpolator``, bit for
bit, without importing scipy) in the loss power, not in the efficiency: at the grid points both carry the same
information (η = Tω/(Tω + loss)), but η → 0 at zero torque or speed, where
Tω/η is 0/0; the loss is smooth there. Motoring: P_e = T·ω + loss(T, ω)
= T·ω/η (eq. 4.15). Generating (``MotorParams.generating_model``): by
default the mirrored point's loss, P_e = T·ω + loss(|T|, ω) (light
regeneration still pays the iron and standby losses); or, as thesis eq.
4.16, P_e = T·ω·η(|T|, ω). A step at rest with zero torque costs nothing
(the inverter is off).

Envelope (:func:`ecocacc.vehicle.motor_torque_limit_Nm`: T_max to base
speed, then P_max/ω, nothing above ω_max): a demand outside it is counted
and reported, never clipped. Regenerative torque is limited by the envelope,
by the battery's charge power, and fades out linearly between two low
speeds; the rest of the braking goes to the friction brakes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError, Problem
from ..params import VehicleParams
from .params import MotorParams

GROUPS = ("copper_W", "iron_W", "friction_W", "inverter_W")
META_KEYS = ("power_W", "torque_max_Nm", "base_speed_radps", "max_speed_radps")


@dataclass(frozen=True)
class MotorMap:
    """A reference map on a regular grid: loss groups [i_torque, i_speed]."""

    path: str
    torque_Nm: np.ndarray
    speed_radps: np.ndarray
    groups: dict[str, np.ndarray]
    efficiency: np.ndarray
    power_W: float
    torque_max_Nm: float
    base_speed_radps: float
    max_speed_radps: float

    def interpolators(self):
        # scipy's arithmetic exactly (Bilinear): a numpy bilinear equal to 1e-13 moved the controller model's fit
        # enough that the cold first IPOPT solve of configs/terminal_costs.yaml's eco_none went from 86
        # iterations to its limit of 300 (a first step without a plan; tests/test_mpc_closedloop.py)
        return {g: Bilinear(self.torque_Nm, self.speed_radps, a) for g, a in self.groups.items()}


class Bilinear:
    """Bilinear interpolation on a rectilinear grid, linear extrapolation beyond it, NaN for a NaN point: the
    arithmetic of scipy's ``RegularGridInterpolator((x, y), values, method="linear", bounds_error=False,
    fill_value=None)`` operation for operation (scipy 1.17: ``find_indices``, then the sum over the cell's
    corners in its order), so every value is the same to the bit (tests/test_qss.py compares them). scipy
    weighs a corner in one of two ways, by whether ``values`` is writeable (its Cython path
    ``evaluate_linear_2d``: ``(v·w0)·w1``; else ``_evaluate_linear``: ``v·(w0·w1)``); so does this (the map's
    loss groups come from pandas as read-only views except the last, so both occur). Why not scipy's:
    importing ``scipy.interpolate`` took 0.48 s of CPU, most of the evaluator's 0.54 s in
    ``simulate configs/highway1.yaml``, on the run's critical path after the closed loops; nothing else in a
    run imports scipy."""

    def __init__(self, x, y, values):
        self.grid = (np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        self.values = np.asarray(values, dtype=float)
        v = np.asarray(values)
        self.left_to_right = bool(v.flags.writeable and v.dtype == np.float64 and v.dtype.byteorder == "=")
        if any(len(g) < 2 or np.any(np.diff(g) <= 0) for g in self.grid) or self.values.shape != tuple(
                len(g) for g in self.grid):
            raise ValueError("Bilinear: needs strictly ascending axes of 2 or more points and values on their grid")

    def __call__(self, points) -> np.ndarray:
        """Values at ``points`` (..., 2): shape ``points.shape[:-1]``."""
        pts = np.asarray(points, dtype=float)
        shape = pts.shape[:-1]
        pts = pts.reshape(-1, 2)
        idx, lo_w, hi_w = [], [], []
        for g, x in zip(self.grid, pts.T):
            i = np.clip(np.searchsorted(g, x, side="right") - 1, 0, len(g) - 2)   # g[i] <= x < g[i+1], clamped
            d = (x - g[i]) / (g[i + 1] - g[i])
            idx.append(i)
            lo_w.append(1 - d)
            hi_w.append(d)
        (i0, i1), v = idx, self.values
        value = np.array([0.0])   # the corners in scipy's order: (lo, lo), (lo, hi), (hi, lo), (hi, hi)
        for a, wa in ((i0, lo_w[0]), (i0 + 1, hi_w[0])):
            for b, wb in ((i1, lo_w[1]), (i1 + 1, hi_w[1])):
                value = value + (v[a, b] * wa * wb if self.left_to_right else v[a, b] * (np.array([1.0]) * wa * wb))
        value = np.broadcast_to(value, (len(pts),)).copy()
        value[np.isnan(pts).any(axis=1)] = np.nan
        return value.reshape(shape)


def read_map(path: str | Path) -> MotorMap:
    """Read a map file; InputError naming the file and the key/column on any problem."""
    path = Path(path)
    return _read_map_cached(str(path.resolve()) if path.exists() else str(path),
                            path.stat().st_mtime if path.exists() else 0.0)


@lru_cache(maxsize=8)
def _read_map_cached(name: str, _mtime: float) -> MotorMap:
    path = Path(name)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "an existing motor map CSV (see ecocacc/data/maps/)")
    meta: dict[str, float] = {}
    with path.open() as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            if ":" in line:
                k, _, v = line[1:].partition(":")
                try:
                    meta[k.strip()] = float(v)
                except ValueError:
                    pass
    for k in META_KEYS:
        if k not in meta or not np.isfinite(meta[k]) or meta[k] <= 0:
            raise InputError(name, f"# {k}", meta.get(k, "missing"), "a positive number in a '# key: value' header line")
    import pandas as pd

    try:
        df = pd.read_csv(path, comment="#")
    except Exception as exc:
        raise InputError(name, None, f"unreadable ({type(exc).__name__})", "a CSV map made like scripts/make_motor_map.py") from None
    for col in ("torque_Nm", "speed_radps", *GROUPS):
        if col not in df.columns:
            raise InputError(name, col, Problem("missing column"), f"columns torque_Nm, speed_radps, {', '.join(GROUPS)}")
        vals = pd.to_numeric(df[col], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise InputError(name, f"{col}[row {bad[0]}]", df[col].iloc[bad[0]], "finite numbers")
    torque = np.unique(df["torque_Nm"].to_numpy(float))
    speed = np.unique(df["speed_radps"].to_numpy(float))
    if len(torque) < 2 or len(speed) < 2 or len(df) != len(torque) * len(speed):
        raise InputError(name, "torque_Nm/speed_radps", f"{len(df)} rows", "a full regular grid (every torque at every speed)")
    if torque[0] != 0.0 or speed[0] != 0.0:
        raise InputError(name, "torque_Nm/speed_radps", f"grid starts at ({torque[0]}, {speed[0]})", "a grid starting at torque 0 and speed 0")
    df = df.sort_values(["torque_Nm", "speed_radps"])
    shape = (len(torque), len(speed))
    groups = {g: df[g].to_numpy(float).reshape(shape) for g in GROUPS}
    if any(np.any(a < 0) for a in groups.values()):
        raise InputError(name, "loss columns", "negative loss", "losses ≥ 0 W")
    T, W = np.meshgrid(torque, speed, indexing="ij")
    loss = sum(groups.values())
    eff = np.where(T * W > 0, T * W / np.maximum(T * W + loss, 1e-300), 0.0)
    if torque[-1] < meta["torque_max_Nm"] - 1e-9 or speed[-1] < meta["max_speed_radps"] - 1e-9:
        raise InputError(name, "grid", f"up to ({torque[-1]}, {speed[-1]})", "a grid covering torque_max_Nm and max_speed_radps")
    return MotorMap(name, torque, speed, groups, eff, meta["power_W"], meta["torque_max_Nm"],
                    meta["base_speed_radps"], meta["max_speed_radps"])


class ScaledMotor:
    """The reference map scaled onto a vehicle's motor envelope, with calibration factors."""

    def __init__(self, p: VehicleParams, q: MotorParams, motor_map: MotorMap | None = None):
        self.p = p
        self.q = q
        self.map = motor_map or read_map(q.map_path())
        self.s_torque = p.motor_torque_max_Nm / self.map.torque_max_Nm
        self.s_speed = p.base_speed_radps / self.map.base_speed_radps
        self._interp = self.map.interpolators()
        self._weights = {"copper_W": q.copper_loss_scale, "iron_W": q.speed_loss_scale,
                         "friction_W": q.speed_loss_scale, "inverter_W": q.inverter_loss_scale}

    def loss_groups_W(self, torque_Nm, speed_radps, weighted: bool = True) -> dict[str, np.ndarray]:
        """The loss groups (copper, iron, friction, inverter) at shaft torque and speed, scaled; ≥ 0.

        ``weighted=False`` leaves out the calibration factors (used by the calibration itself).
        """
        t = np.abs(np.asarray(torque_Nm, float))
        w = np.abs(np.asarray(speed_radps, float))
        t, w = np.broadcast_arrays(t, w)
        pts = np.stack([t / self.s_torque, w / self.s_speed], axis=-1)
        off = (t == 0.0) & (w == 0.0)
        out = {}
        for g, f in self._interp.items():
            k = self._weights[g] if weighted else 1.0
            vals = (np.maximum(f(pts.reshape(-1, 2)).reshape(t.shape), 0.0) * (k * self.s_torque * self.s_speed)
                    if k else np.zeros(t.shape))
            out[g] = np.where(off, 0.0, vals)
        return out

    def map_loss_W(self, torque_Nm, speed_radps) -> np.ndarray:
        """The scaled map's loss at (|T|, ω) (sum of the weighted groups)."""
        return sum(self.loss_groups_W(torque_Nm, speed_radps).values())

    def loss_W(self, torque_Nm, speed_radps) -> np.ndarray:
        """Motor + inverter loss at signed shaft torque and speed (≥ 0), by ``MotorParams.generating_model``.

        Motoring: the map's loss (P_e = T·ω/η). Generating: ``mirrored-loss`` takes the loss of the
        mirrored motoring point; ``mirrored-efficiency`` (thesis eq. 4.16) uses P_e = T·ω·η at the
        mirrored point, i.e. loss = |T·ω|·(1 − η). ``constant_efficiency`` replaces the map by a
        constant η in both directions (for checks).
        """
        t = np.asarray(torque_Nm, float)
        w = np.asarray(speed_radps, float)
        mech = np.abs(t * w)
        if self.q.constant_efficiency is not None:
            eta = self.q.constant_efficiency
            return np.where(t * w >= 0, mech * (1.0 / eta - 1.0), mech * (1.0 - eta))
        loss = self.map_loss_W(t, w)
        if self.q.generating_model == "mirrored-efficiency":
            gen = mech * loss / np.maximum(mech + loss, 1e-300)
            return np.where(t < 0, gen, loss)
        return loss

    def electric_power_W(self, torque_Nm, speed_radps) -> np.ndarray:
        t = np.asarray(torque_Nm, float)
        w = np.asarray(speed_radps, float)
        return t * w + self.loss_W(t, w)

    def efficiency(self, torque_Nm, speed_radps) -> np.ndarray:
        """η(T, ω) of the scaled map at the mirrored (motoring) point; 0 where T·ω = 0."""
        t = np.abs(np.asarray(torque_Nm, float))
        w = np.abs(np.asarray(speed_radps, float))
        mech = t * w
        if self.q.constant_efficiency is not None:
            return np.where(mech > 0, self.q.constant_efficiency, 0.0)
        loss = self.map_loss_W(t, w)
        return np.where(mech > 0, mech / np.maximum(mech + loss, 1e-300), 0.0)

    def torque_limit_Nm(self, speed_radps) -> np.ndarray:
        from ..vehicle import motor_torque_limit_Nm
        return np.asarray(motor_torque_limit_Nm(speed_radps, self.p), float)

    def regen_fade(self, vehicle_speed_mps) -> np.ndarray:
        v = np.asarray(vehicle_speed_mps, float)
        lo, hi = self.q.regen_fade_zero_mps, self.q.regen_fade_full_mps
        if hi <= lo:
            return (v > lo).astype(float)
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)

    def regen_torque_for_power_Nm(self, speed_radps, electric_power_W, t_lo_Nm) -> np.ndarray:
        """Least negative... the most negative torque in [t_lo, 0] whose electric power is ≥ the given
        (negative) power, by vectorised bisection (P_e falls monotonically with T over [t_lo, 0] in
        the usable range)."""
        w = np.asarray(speed_radps, float)
        target = np.asarray(electric_power_W, float)
        lo = np.asarray(t_lo_Nm, float).copy()   # P_e(lo) < target
        hi = np.zeros_like(lo)                   # P_e(0) = loss ≥ target
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            ok = self.electric_power_W(mid, w) >= target
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        return hi
