"""The plant: eq. 4.11 integrated with RK4 and zero-order-hold inputs.

The plant uses the nonlinear drag reduction cd(d) of eq. 4.8 at the actual
gap. Over one step the target moves with a linearly changing speed (how
traces are resampled), so its position inside the step is known exactly and
the gap seen by the drag term is exact at every RK4 stage.

Actuators saturate in the plant, at the speed at the start of the step: the
brake force to [0, Fb_max], the motor torque to the regenerative limit (the
motor envelope of eq. 4.5) and to the drive limit. The drive limit is the
plant's :class:`PlantEnvelope` when it has one: what the backward evaluator's
motor can deliver (``PLANT_ENVELOPE_NOTE`` below); without one, the motor
envelope of eq. 4.5 (``Tmax`` up to base speed, then ``Pmax/ω``). With an
envelope the total braking force is bounded too, by what the evaluator's
motor and friction brake can take. The speed never goes below zero: when the car would stop inside
a step, the stopping instant is found by bisection on the RK4 sub-step and
the car stays at rest for the rest of the step unless the motor force
overcomes brake and rolling resistance (which, at rest, are static forces
and never push backwards).

Speed: the RK4 step of eq. 4.11 is one straight-line Python function per
plant (:func:`_compiled_rk4`), written at construction by running the very
functions of :mod:`ecocacc.vehicle` (and :func:`ecocacc.vehicle.rk4_step`) on
recording symbols: the same operations in the same order, so its results
are bit for bit those of the generic path, without the calls, tuples and
closures of that path (about 8x faster). Should a future term not be plain
arithmetic, recording fails and the plant uses the generic path. The motor
envelope (numpy) is computed once per speed (a one-entry cache), and
:meth:`Plant.end_speed` gives the end speed alone without the stopping-instant
search (the speed of a car that stops is 0 whatever the instant).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

from .params import VehicleParams
from .vehicle import (
    acceleration_mps2,
    drag_coefficient,
    motor_speed_radps,
    motor_torque_limit_Nm,
    rk4_step,
    rolling_resistance_N,
    traction_force_N,
)


PLANT_ENVELOPE_NOTE = """
The plant's drive envelope is the evaluator's (issue: a time-gap ACC at the eq. 4.5 limit of 700 N·m
needed 795 N·m at the evaluator's motor, 33 flagged steps on highway1).

The plant applies the torque T as the wheel force T·gr/rw (eq. 4.11). The evaluator reads the step
back from its speeds and needs, at its motor shaft, T_m = F·rw/(gr·η) + parasitic drag torque +
J_rotor·gr/rw·a, checked against min(Tmax, Pmax/ω̄) at the step's mean speed. A plant step at the
eq. 4.5 limit therefore needs 1/η more torque plus the rotor's inertia torque (thesis: 795.4 N·m at
700; bmw-i3: 281.7 N·m at 250) and, above base speed, the power at the mean speed, which the
acceleration of the step itself raises above the start speed.

:func:`ecocacc.qss.envelope.plant_envelope` reads the edge E(v_i) from the evaluator itself: for
start speeds v_i every 0.25 m/s (every 5 mm/s just below the corner speed, where the edge turns
from torque to power), the largest force whose plant step of Ts (RK4 of eq. 4.11) the evaluator
accepts, at the worst case (the smallest drag, at a vanishing gap: the largest acceleration of that
force; the start of the trip: the cold parasitic drag). At the knots the plant's limit is that edge
less 1e-7 (round-off room), so at the limit the evaluator's motor torque is Tmax (or Pmax/ω̄) to 2e-7.
Between knots the plant takes max(min(E_i, E_i+1), E_i·v_i/v): E is the smaller of a torque edge
that rises with speed (the rotor torque falls as drag takes more of the force) and a power edge
whose power E·v rises with speed, so E is quasi-concave and E·v increasing, and both bounds are
below E (checked on the evaluator at three points inside every interval when the envelope is
built); they give away at most 0.04 % of the edge. A step with more drag, or later in the trip,
needs less torque than the worst case. The table costs ~0.9-1.0 s of CPU once per (vehicle, evaluator
parameters, Ts) and machine: it is kept in the code cache (a few milliseconds to read) and memoised per process.

Braking: the plant's motor regenerates down to eq. 4.5's limit and its friction brake gives up to Fb_max, but
the evaluator's motor absorbs less where its regenerative edge is below T_lim·gr/rw, and gives the friction
brake the rest: below 3 m/s (the regeneration fade; thesis at 0.8 m/s: 8333 N of friction brake against
Fb_max 6000) and, for the bmw-i3, everywhere (its 83.5 N·m regenerative cap: 16.35 kN against 11.3 kN at
5-15 m/s; its wheel inertia, which the plant's mass leaves out, adds 1.6 %). The offline optimum's final stops
on highway2, urban, stopgo and hwfet did this (8320-8333 N); the bmw-i3's full braking did it at every speed,
so its full-braking stops were 24-28 % shorter than its brakes allow (from 5-25 m/s: 0.99 against 1.37 m,
25.3 against 33.4 m; thesis 0.3-7 %). The evaluator now counts such steps
(``over_brake_steps``, a problem of the run: :mod:`ecocacc.plausibility`), and the plant bounds the total
braking force (motor and friction brake together) by the evaluator's braking edge B(v_i):
:func:`ecocacc.qss.envelope.brake_edge_N` reads, per start speed of the same grid, the largest braking force of
a plant step of Ts the evaluator accepts with its friction brake within Fb_max, at the worst case (the largest
drag, cd0: the wheels' inertia makes more drag ask more of the brakes; and the cold as well as the warm car: the warm driveline's parasitic drag absorbs less), less 1e-7;
``inf`` where the car stops within the step whatever the force (below 0.5 m/s on the thesis car). Between
knots the plant takes min(B_i, B_i+1), beyond the last knot B_n·v_n/v (checked on the evaluator at three
points inside every interval when the envelope is built). :meth:`Plant.saturate` takes an excess off the
motor's regeneration first, then off the brake force. Figures (thesis): B = 6000 N below 0.9 m/s, rising
through the fade to 8346 N at 4 m/s, 8344-8346 N up to 25 m/s (above eq. 4.5's 8333: no change there), then
falling with the motor's power (8008 N at 30 m/s); bmw-i3: 11.1 kN at 1 m/s, 13.33 kN at 3-20 m/s (against
18.2 kN of its actuators). The emergency monitor's braking capacity follows (``BRAKING_CAPACITY_NOTE`` in
:mod:`ecocacc.mpc.safety`).

Cost per step: the limit at a speed is a bisect in the knot list and three float operations, kept
in the one-entry cache below.
"""


def _on_knots(s: tuple[float, ...], e: tuple[float, ...], v: float) -> tuple[int, float]:
    """An edge ``e`` on knots ``s`` at speed v: (-1, the value) at a knot, below the first (e_0) or beyond the last
    (e_n·s_n/v); else (i, nan) with v strictly between knots i and i+1, where each edge takes its own bound."""
    i = bisect_right(s, v) - 1
    if i < 0:
        return -1, e[0]
    if i == len(s) - 1:
        return -1, (e[i] if v == s[i] else e[i] * s[i] / v)
    if v == s[i]:
        return -1, e[i]
    return i, math.nan


class PlantEnvelope:
    """The plant's limits per start speed (``PLANT_ENVELOPE_NOTE``): knots ``speed_mps`` (increasing, from 0)
    with the evaluator's edges at each: ``drive_N`` (largest wheel force of a plant step) and ``brake_N`` (largest
    total braking force, motor and friction brake together, a magnitude; ``inf``: none beyond the actuators';
    None: no braking edge at all); ``max_speed_mps``: the motor's speed limit (no drive above it). Made by
    :func:`ecocacc.qss.envelope.plant_envelope`."""

    __slots__ = ("speed_mps", "drive_N", "max_speed_mps", "source", "brake_N", "safety_cache")

    def __init__(self, speed_mps: tuple[float, ...], drive_N: tuple[float, ...], max_speed_mps: float, source: str,
                 brake_N: tuple[float, ...] | None = None):
        if len(speed_mps) < 2 or len(speed_mps) != len(drive_N) or speed_mps[0] != 0.0:
            raise ValueError("a plant envelope needs ≥ 2 knots from speed 0, one edge force per knot")
        if brake_N is not None and (len(brake_N) != len(speed_mps) or not all(b >= 0.0 for b in brake_N)):
            raise ValueError("a plant envelope's braking edge needs one force ≥ 0 per knot")
        self.speed_mps, self.drive_N = tuple(map(float, speed_mps)), tuple(map(float, drive_N))
        self.max_speed_mps, self.source = float(max_speed_mps), source
        self.brake_N = None if brake_N is None else tuple(map(float, brake_N))
        self.safety_cache = None   # the emergency monitor's braking-capacity table (ecocacc.mpc.safety), built once

    def brake_force_N(self, speed_mps: float) -> float:
        """Largest total braking force (a magnitude) a plant step from this speed may apply: the edge at a knot,
        between knots the smaller of its two, beyond the last knot B_n·v_n/v (``PLANT_ENVELOPE_NOTE``); ``inf``
        without a braking edge."""
        b = self.brake_N
        if b is None:
            return math.inf
        i, at = _on_knots(self.speed_mps, b, speed_mps)
        return at if i < 0 else min(b[i], b[i + 1])

    def drive_force_N(self, speed_mps: float) -> float:
        """Largest wheel force a plant step from this speed may apply: the edge at a knot, between knots
        max(min(E_i, E_i+1), E_i·v_i/v) (``PLANT_ENVELOPE_NOTE``), beyond the last knot E_n·v_n/v, 0 above the
        speed limit."""
        v = speed_mps
        if not v <= self.max_speed_mps:   # above the limit, or NaN
            return 0.0
        e = self.drive_N
        i, at = _on_knots(self.speed_mps, e, v)
        return at if i < 0 else max(min(e[i], e[i + 1]), e[i] * self.speed_mps[i] / v)


@dataclass(frozen=True)
class TargetMotion:
    """Target motion over one step: position at its start, speed at start and end."""

    pos_m: float
    speed0_mps: float
    speed1_mps: float

    def pos_at(self, tau: float, ts: float) -> float:
        acc = (self.speed1_mps - self.speed0_mps) / ts
        return self.pos_m + self.speed0_mps * tau + 0.5 * acc * tau * tau


@dataclass(frozen=True)
class StepResult:
    pos_m: float
    speed_mps: float
    torque_Nm: float
    """Torque actually applied (after the envelope)."""
    brake_N: float
    """Brake force actually applied (after the limits)."""


class _Recorder:
    """Straight-line code of the arithmetic done on :class:`_Symbol` values, one assignment per operation."""

    def __init__(self):
        self.lines: list[str] = []

    def emit(self, expr: str) -> "_Symbol":
        name = f"x{len(self.lines)}"
        self.lines.append(f"    {name} = {expr}")
        return _Symbol(self, name)


def _operand(x) -> str:
    if isinstance(x, _Symbol):
        return x.name
    if type(x) in (float, int) and math.isfinite(x):
        return f"({float(x)!r})"   # repr round-trips a float exactly
    raise TypeError(f"cannot record {type(x).__name__} operand")


class _Symbol:
    """A value whose arithmetic is recorded (what :func:`_compiled_rk4` runs the physics on)."""

    __slots__ = ("rec", "name")

    def __init__(self, rec: _Recorder, name: str):
        self.rec, self.name = rec, name

    def _op(self, other, op, reverse=False):
        a, b = (_operand(other), self.name) if reverse else (self.name, _operand(other))
        return self.rec.emit(f"{a} {op} {b}")

    def __add__(self, o): return self._op(o, "+")
    def __radd__(self, o): return self._op(o, "+", True)
    def __sub__(self, o): return self._op(o, "-")
    def __rsub__(self, o): return self._op(o, "-", True)
    def __mul__(self, o): return self._op(o, "*")
    def __rmul__(self, o): return self._op(o, "*", True)
    def __truediv__(self, o): return self._op(o, "/")
    def __rtruediv__(self, o): return self._op(o, "/", True)
    def __neg__(self): return self.rec.emit(f"-{self.name}")
    def __pos__(self): return self

    def __bool__(self):  # a branch on a state: not straight-line code
        raise TypeError("branch on a recorded value")

    __float__ = __bool__
    __array_ufunc__ = None  # numpy functions on a symbol raise TypeError


_RK4_ARGS = ("tau0", "s", "v", "h", "torque", "brake", "tpos", "tv0", "tv1")


def _compiled_rk4(plant: "Plant"):
    """``rk4(tau0, s, v, h, torque, brake, tpos, tv0, tv1) -> (s1, v1)``: the plant's ``_rk4_generic`` as
    straight-line code (module docstring), or None when the physics cannot be recorded."""
    rec = _Recorder()
    sym = {a: _Symbol(rec, a) for a in _RK4_ARGS}
    target = TargetMotion(sym["tpos"], sym["tv0"], sym["tv1"])
    try:
        s1, v1 = plant._rk4_generic(sym["tau0"], sym["s"], sym["v"], sym["h"], sym["torque"], sym["brake"], target)
        out = (_operand(s1), _operand(v1))
    except (TypeError, ValueError, AttributeError):
        return None
    src = "\n".join([f"def rk4({', '.join(_RK4_ARGS)}):", *rec.lines, f"    return {out[0]}, {out[1]}", ""])
    namespace: dict = {}
    exec(compile(src, f"<plant rk4 of {plant.p.name}>", "exec"), namespace)
    fn = namespace["rk4"]
    fn.source = src
    return fn


_LIMIT_AT: list = [None]
"""(vehicle params, envelope, speed, (drive limit, regenerative limit)) of the last limits asked for (frozen params)."""


class Plant:
    """Nonlinear longitudinal vehicle, one Ts at a time.

    ``envelope``: the drive envelope (:class:`PlantEnvelope`, from :func:`ecocacc.qss.envelope.plant_envelope`:
    what the evaluator can deliver); None: the motor envelope of eq. 4.5 (the thesis's plant)."""

    def __init__(self, p: VehicleParams, ts_s: float, envelope: PlantEnvelope | None = None):
        self.p = p
        self.ts = float(ts_s)
        self.envelope = envelope
        self._rolling_N = float(rolling_resistance_N(p))
        self._rk4_flat = _compiled_rk4(self)

    def _limits(self, speed_mps: float) -> tuple[float, float, float]:
        """(drive torque, regenerative torque, total braking force) limits at this speed, all ≥ 0. The last
        (vehicle, envelope, speed) is kept for every plant: a baseline's own plant model and the closed loop's
        plant ask for the same speed in turn."""
        at = _LIMIT_AT[0]
        if at is not None and at[2] == speed_mps and at[0] is self.p and at[1] is self.envelope:
            return at[3]
        p = self.p
        regen = float(motor_torque_limit_Nm(motor_speed_radps(speed_mps, p), p))
        env = self.envelope
        drive = regen if env is None else min(regen, env.drive_force_N(speed_mps) * (p.wheel_radius_m / p.gear_ratio))
        braking = math.inf if env is None else env.brake_force_N(speed_mps)
        lims = (drive, regen, braking)
        _LIMIT_AT[0] = (p, env, speed_mps, lims)   # holds the objects: their ids are never reused meanwhile
        return lims

    def torque_limits_Nm(self, speed_mps: float) -> tuple[float, float]:
        """(drive, regenerative) torque limits at this speed, both ≥ 0."""
        return self._limits(speed_mps)[:2]

    def braking_limit_N(self, speed_mps: float) -> float:
        """The largest total braking force (motor and friction brake, a magnitude) at this speed: the envelope's
        braking edge (``PLANT_ENVELOPE_NOTE``) and the actuators' (regenerative limit and Fb_max), the smaller."""
        p = self.p
        _, regen, braking = self._limits(speed_mps)
        return min(braking, regen * p.gear_ratio / p.wheel_radius_m + p.brake_force_max_N)

    def torque_limit_Nm(self, speed_mps: float) -> float:
        """The drive limit at this vehicle speed, as a float: the envelope's (``PLANT_ENVELOPE_NOTE``), or without
        one the motor envelope (:func:`ecocacc.vehicle.motor_torque_limit_Nm`)."""
        return self.torque_limits_Nm(speed_mps)[0]

    def regen_limit_Nm(self, speed_mps: float) -> float:
        """The regenerative limit (a magnitude): the motor envelope of eq. 4.5 (``PLANT_ENVELOPE_NOTE``)."""
        return self.torque_limits_Nm(speed_mps)[1]

    def saturate(self, speed_mps: float, torque_Nm: float, brake_N: float) -> tuple[float, float]:
        """Torque within [−regenerative limit, drive limit] at this speed; brake in [0, Fb_max]; their total
        braking force within the envelope's braking edge, the motor's regeneration given up first, then brake
        force (``PLANT_ENVELOPE_NOTE``)."""
        drive, regen, braking = self._limits(speed_mps)
        p = self.p
        torque = min(max(torque_Nm, -regen), drive)
        brake = min(max(brake_N, 0.0), p.brake_force_max_N)
        k = p.gear_ratio / p.wheel_radius_m
        excess = brake - torque * k - braking   # > 0: more braking than the evaluator's car has
        if excess > 0.0:
            if torque < 0.0:
                lift = min(excess, -torque * k)
                torque += lift / k
                excess -= lift
            brake = max(brake - excess, 0.0)
        return torque, brake

    def _deriv(self, tau, s, v, torque, brake, target: TargetMotion):
        gap = target.pos_at(tau, self.ts) - s
        return v, acceleration_mps2(v, drag_coefficient(gap, self.p), torque, brake, self.p)

    def _rk4_generic(self, tau0, s, v, h, torque, brake, target):
        return rk4_step(lambda tau, y: self._deriv(tau, y[0], y[1], torque, brake, target), tau0, (s, v), h)

    def _rk4(self, tau0, s, v, h, torque, brake, target):
        if self._rk4_flat is None:
            return self._rk4_generic(tau0, s, v, h, torque, brake, target)
        return self._rk4_flat(tau0, s, v, h, torque, brake, target.pos_m, target.speed0_mps, target.speed1_mps)

    def _moves_from_rest(self, torque, brake) -> bool:
        return float(traction_force_N(torque, self.p)) > brake + self._rolling_N

    def end_speed(self, pos_m: float, speed_mps: float, torque_Nm: float, brake_N: float,
                  target: TargetMotion) -> float:
        """``step(...).speed_mps``, without the stopping-instant search when the car stops and stays at rest."""
        torque, brake = self.saturate(speed_mps, torque_Nm, brake_N)
        if speed_mps <= 0.0 and not self._moves_from_rest(torque, brake):
            return 0.0
        v1 = self._rk4(0.0, pos_m, max(speed_mps, 0.0), self.ts, torque, brake, target)[1]
        if v1 >= 0.0:
            return v1
        if not self._moves_from_rest(torque, brake):
            return 0.0
        return self.step(pos_m, speed_mps, torque_Nm, brake_N, target).speed_mps

    def step(self, pos_m: float, speed_mps: float, torque_Nm: float, brake_N: float,
             target: TargetMotion) -> StepResult:
        torque, brake = self.saturate(speed_mps, torque_Nm, brake_N)
        ts = self.ts
        if speed_mps <= 0.0 and not self._moves_from_rest(torque, brake):
            return StepResult(pos_m, 0.0, torque, brake)
        s1, v1 = self._rk4(0.0, pos_m, max(speed_mps, 0.0), ts, torque, brake, target)
        if v1 >= 0.0:
            return StepResult(s1, v1, torque, brake)
        # The car stops inside the step: find the stopping instant.
        lo, hi = 0.0, ts
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self._rk4(0.0, pos_m, speed_mps, mid, torque, brake, target)[1] > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-12:
                break
        s_stop, _ = self._rk4(0.0, pos_m, speed_mps, lo, torque, brake, target)
        s_stop = max(s_stop, pos_m)
        if self._moves_from_rest(torque, brake):
            s1, v1 = self._rk4(lo, s_stop, 0.0, ts - lo, torque, brake, target)
            return StepResult(s1, max(v1, 0.0), torque, brake)
        return StepResult(s_stop, 0.0, torque, brake)


def force_root(residual, mass_kg: float, ts_s: float, lo_N: float, hi_N: float) -> tuple[float, str]:
    """(force, status): the wheel force in [lo_N, hi_N] zeroing ``residual(force)`` (the plant's end speed
    minus the wanted one, increasing in the force); status ``"saturated"`` with the nearer bound when
    none does, else ``"ok"``.

    The plant's end speed is nearly linear in the force (slope ≈ Ts / mass), so secant steps from 0
    find the root in 3-4 plant steps where bracketing and Brent took about 12; they stop, and the
    bracketing and Brent take over, when a step leaves (lo_N, hi_N), the residual stalls, or 8 steps
    do not converge (an actuator limit or the motor/brake switch in between). Either way the root is
    found to 1e-9 N. (A car creeping at rest, the fixed-gap ACC's at a stop, stalls the secant at
    once: 0 N stops it inside the step, where the residual is flat; Brent then takes ~40 plant steps.
    Starting from the road load avoids that, 2.5x faster on udds, but moves the ACC's trajectory by
    ~1e-13 and with it the optimum's IPOPT end point, which starts from it: kept from 0.)
    """
    d0, r0 = 0.0, residual(0.0)
    if r0 == 0.0:
        return d0, "ok"
    d1 = d0 - r0 * mass_kg / ts_s
    for _ in range(8):
        if not lo_N < d1 < hi_N:
            break
        r1 = residual(d1)
        if r1 == 0.0 or abs(d1 - d0) <= 1e-9 + 1e-12 * abs(d1):
            return d1, "ok"
        if r1 == r0:
            break
        d0, r0, d1 = d1, r1, d1 - r1 * (d1 - d0) / (r1 - r0)
    if residual(hi_N) <= 0:
        return hi_N, "saturated"
    if residual(lo_N) >= 0:
        return lo_N, "saturated"
    from scipy.optimize import brentq

    return brentq(residual, lo_N, hi_N, xtol=1e-9, rtol=1e-12), "ok"
