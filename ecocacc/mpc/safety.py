"""Emergency-braking monitor of the Eco-CACC (numpy only).

The MPC is only as safe as its forecast: told that the target keeps its
speed (or, with a noisy V2V link, that a stopped target is creeping on), it
plans inputs that close the gap below dmin, and no solver status reveals
that. The monitor therefore checks every step, from **measurements only**
(the gap and the two speeds the ego's own sensors give; never the
forecast), whether the command about to be applied keeps the ego able to
stop behind the target, and overrides it when it does not.

Target motion assumed: it keeps braking at its measured deceleration

    a_t = max((v_t,prev − v_t)/Ts, 0)        (0 on the first step)

until it stops (a target measured not to brake keeps its speed). A forecast
that says otherwise changes nothing here: a noisy forecast made the old
monitor, which took the larger of the measured and the forecast
deceleration, switch between formulas and brake *later* (issue 11).

Required deceleration (:func:`required_deceleration_mps2`): the smallest
constant ego deceleration a_e with which the gap never falls below the
margin m, both cars braking to rest: the gap is smallest either when the
speeds become equal while both move, or when both have stopped, so

    a_B = v_e² / (2·(gap + v_t²/(2·a_t) − m))      (both at rest, ≥ m apart)
    a_A = a_t + (v_e − v_t)² / (2·(gap − m))        (equal speeds, m apart)

a_req = a_B when the gap with a_B stays ≥ m (:func:`min_gap_m`, exact
piecewise kinematics), else max(a_A, a_B); 0 when the ego stands still
(it cannot do better), ∞ when even an instant stop is too late. Below the
margin already (a state the monitor inherited), m is the present gap: the
gap must not shrink further.

Ratio: a_req over the braking capacity a_cap(v_e) = (Fb_max +
T_lim(ω)·gr/rw + cr·m·g)/m, drag ignored (conservative; T_lim only grows
as the car slows, so the capacity at the present speed holds for the whole
stop). With the run's plant envelope, whose braking edge fades at low speed,
the capacity of ``BRAKING_CAPACITY_NOTE`` (:func:`braking_capacity_mps2`).

The check (:meth:`EmergencyMonitor.update` with ``command``): the ego's
state after one step of the command is predicted with the plant's own model
(:class:`ecocacc.plant.Plant` with the run's drive envelope, the ``envelope`` field: the ego
knows its car) and the target's
with a_t; the command is kept when the predicted ratio is ≤ ``enter``.
Otherwise the monitor applies the *least* braking that brings it there: the
blend (1−λ)·command + λ·full braking with the smallest λ in [0, 1]
(bisection; the predicted ratio falls with λ), full braking (friction brake
at its limit, motor at its regenerative limit) when even that is not
enough. The reserve 1 − ``enter`` covers a target that starts braking
harder than measured in the steps after this one (the monitor learns of it
one sample later). Within the step of an override, the same surprise is
covered by ``decel_rise_mps2``: the blend must end the step at least
½·decel_rise·Ts² above the margin (what the target braking that much harder
than measured during the step takes off the gap). The Eco-CACC's margin is
dmin − 1 cm and its decel_rise 2 m/s², so an override ends its step ≥ dmin by
the prediction and ≥ dmin − 1 cm for a target braking up to 2 m/s² harder
than measured. Issue 11: without the reserve, a study run held at the margin
behind a 1 s-delayed forecast ended a step 5.3 mm below it when the target's
deceleration rose from 0.40 to 1.48 m/s². The MPC's own command needs no
reserve (it passes when it ends the step ≥ the margin): with a perfect
forecast the MPC knows the target's motion better than the measured
deceleration does, and a reserve on its commands overrode plans that ride at
dmin (urban, perfect forecast: 10 overrides instead of 2, 0.2 % more energy).
So the gap stays ≥ the margin whenever the measured state allows it, also at
standstill, where a noisy forecast would otherwise make the MPC creep up on
a stopped target.

Without ``command`` (a caller that has none) the monitor can only judge
the present state: emergency braking when its ratio exceeds ``enter``,
released below ``leave`` (hysteresis) or at rest.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np

from ..params import VehicleParams
from ..plant import Plant, PlantEnvelope, TargetMotion
from ..vehicle import motor_speed_radps, motor_torque_limit_Nm, rolling_resistance_N

GAP_TOLERANCE_M = 0.01
"""How far below dmin the monitor lets the gap go (the Eco-CACC's margin is dmin − this). Our choice:
issue 11's acceptance tolerance; it absorbs the MPC's own solver tolerances and the mismatch between
its model (linear drag fit) and the plant, which would otherwise trigger the monitor at dmin."""

DECEL_RISE_MPS2 = 2.0
"""How much harder than measured the target may brake within the step of an override without the gap ending
below the margin (the override's step reserve ½·this·Ts²: 1 cm at Ts = 0.1 s, the whole GAP_TOLERANCE_M). Our
choice: more than the largest deceleration of the standard cycles' targets (UDDS 1.48 m/s², HWFET
1.48 m/s²) rising from zero within one sample; a harder surprise is caught one sample later by the
1 − enter reserve."""


BRAKING_CAPACITY_NOTE = """
With the plant's envelope (:class:`ecocacc.plant.PlantEnvelope`) the car's total braking force B(v) is the
evaluator's braking edge where it is below the actuators' (``PLANT_ENVELOPE_NOTE``): it falls where the
regeneration fades at low speed (thesis: 6000 N below 0.9 m/s against 8346 N at 4-25 m/s) and, above base
speed, with the motor's power. So the deceleration at the present speed no longer holds for the whole stop,
and the monitor's constant-deceleration gap formula (:func:`min_gap_m`) takes a capacity a_cap(v) that is
conservative for any target motion:

- a_low(u): a lower bound of the plant's full-braking deceleration (B + rolling)/m, drag ignored, per knot
  interval (the plant's B there is at least the smaller knot's, the actuators' at least the upper end's),
  lowered to the largest unimodal minorant's shape (non-decreasing up to its peak, non-increasing beyond);
- D(v) = ∫₀^v u/a_low(u) du: the stopping distance of an ego braking at a_low (exact per interval);
- a_cap(v) = min(a_low(v), v²/(2·D(v))).

Why it holds: compare the ego braking at a_low(v(t)) (the real one brakes at least as hard, so it is never
ahead of it) with one braking at the constant a_cap. Their distance δ(t) starts at 0 with δ' = 0; δ'' =
a_low(v(t)) − a_cap, and because a_low is unimodal in speed, δ'' first rises, then falls and changes sign at
most once (from + to −): δ is convex, then concave. It ends at v²/(2a_cap) − D(v) ≥ 0, so it is ≥ 0
throughout: the constant-deceleration ego is never behind the real one, and every gap the formula predicts
is a lower bound. Without an envelope (eq. 4.5's plant) the torque limit only grows as the car slows and the
capacity at the present speed is the one below.
"""


def _actuators_N(v: float, p: VehicleParams) -> float:
    """Total braking force of the actuators at speed v: eq. 4.5's regenerative limit at the wheels and Fb_max."""
    return float(motor_torque_limit_Nm(motor_speed_radps(v, p), p)) * p.gear_ratio / p.wheel_radius_m \
        + p.brake_force_max_N


def _decel_mps2(force_N: float, p: VehicleParams) -> float:
    """Deceleration of a braking force with the rolling resistance, drag ignored."""
    return (force_N + float(rolling_resistance_N(p))) / p.mass_kg


def braking_capacity_mps2(speed_mps: float, p: VehicleParams, envelope: PlantEnvelope | None = None) -> float:
    """Deceleration of full braking that holds for the whole stop, drag ignored: without an envelope
    (friction brake + regenerative limit + rolling)/m at this speed; with the plant's envelope the capacity of
    ``BRAKING_CAPACITY_NOTE``."""
    if envelope is None or envelope.brake_N is None:
        return _decel_mps2(_actuators_N(speed_mps, p), p)
    cached = envelope.safety_cache
    if cached is None or cached[0] is not p:
        cached = envelope.safety_cache = (p, _CapacityTable(envelope, p))
    return cached[1].at(float(speed_mps))


class _CapacityTable:
    """a_low per knot interval, the stopping distance D at the knots (``BRAKING_CAPACITY_NOTE``)."""

    def __init__(self, envelope: PlantEnvelope, p: VehicleParams):
        self.p, self.env = p, envelope
        u = envelope.speed_mps
        self.u = u
        raw = [_decel_mps2(min(min(envelope.brake_N[i], envelope.brake_N[i + 1]), _actuators_N(u[i + 1], p)), p)
               for i in range(len(u) - 1)]
        width = [u[i + 1] - u[i] for i in range(len(raw))]
        low = max((self._unimodal(raw, k) for k in range(len(raw))),
                  key=lambda m: sum(c * w for c, w in zip(m, width)))
        self.low = low
        dist = [0.0]
        for i, c in enumerate(low):
            dist.append(dist[-1] + (u[i + 1] ** 2 - u[i] ** 2) / (2.0 * c))
        self.dist = dist

    @staticmethod
    def _unimodal(raw: list[float], peak: int) -> list[float]:
        """The largest minorant of ``raw`` that is non-decreasing up to index ``peak`` and non-increasing beyond.
        Any peak gives a valid bound; the table keeps the one with the largest area (the fade at low speed and
        the power limit at high speed pull the minorant down least there)."""
        low = list(raw)
        for i in range(peak - 1, -1, -1):
            low[i] = min(low[i], low[i + 1])
        for i in range(peak + 1, len(low)):
            low[i] = min(low[i], low[i - 1])
        return low

    def at(self, v: float) -> float:
        u, low = self.u, self.low
        if v <= 0.0:
            return low[0]
        i = bisect_right(u, v) - 1
        if i < len(low):
            c = low[i]
            d = self.dist[i] + (v * v - u[i] * u[i]) / (2.0 * c)
        else:   # beyond the last knot the plant's B is B_n·u_n/v, non-increasing: its value at v bounds [u_n, v]
            c = min(low[-1], _decel_mps2(min(self.env.brake_force_N(v), _actuators_N(v, self.p)), self.p))
            d = self.dist[-1] + (v * v - u[-1] * u[-1]) / (2.0 * c)
        return min(c, v * v / (2.0 * d))


def _travel(v0: float, a: float, t: float) -> float:
    """Distance covered in time t from speed v0 braking at a ≥ 0 until rest."""
    if a <= 0.0:
        return v0 * t
    t = min(t, v0 / a)
    return v0 * t - 0.5 * a * t * t


def min_gap_m(gap_m: float, ego_speed_mps: float, target_speed_mps: float, ego_decel_mps2: float,
              target_decel_mps2: float) -> float:
    """Smallest gap over t ≥ 0 when both cars brake at constant decelerations to rest (exact).

    A deceleration of 0 means constant speed. The gap's extremes are at t = 0,
    at equal speeds while both move, and where one of the cars stops.
    """
    ve, vt = max(ego_speed_mps, 0.0), max(target_speed_mps, 0.0)
    ae, at = max(ego_decel_mps2, 0.0), max(target_decel_mps2, 0.0)
    te = ve / ae if ae > 0 else math.inf
    tt = vt / at if at > 0 else math.inf
    if te == math.inf and (ve > vt or (at > 0 and ve > 0)):
        return -math.inf              # an ego that never brakes runs into a target that is slower or stops
    times = [0.0]
    if ae != at and 0 < (t := (ve - vt) / (ae - at)) < min(te, tt):
        times.append(t)
    times += [x for x in (te, tt) if math.isfinite(x)]
    return min(gap_m + _travel(vt, at, t) - _travel(ve, ae, t) for t in times)


def required_deceleration_mps2(gap_m: float, ego_speed_mps: float, target_speed_mps: float,
                               target_decel_mps2: float, margin_m: float) -> float:
    """Smallest constant ego deceleration that keeps the gap ≥ ``margin_m`` behind a target braking at
    ``target_decel_mps2`` to rest (0: constant speed); see the module docstring."""
    ve, vt = max(ego_speed_mps, 0.0), max(target_speed_mps, 0.0)
    at = max(target_decel_mps2, 0.0)
    if ve <= 0.0:
        return 0.0
    m = min(margin_m, gap_m)
    if at == 0.0 and ve <= vt:
        return 0.0
    tol = 1e-9 * max(1.0, abs(m))
    room_b = gap_m - m + (vt * vt / (2.0 * at) if at > 0 else math.inf)
    if room_b <= 0:
        return math.inf
    a_b = ve * ve / (2.0 * room_b)
    if a_b > 0 and min_gap_m(gap_m, ve, vt, a_b, at) >= m - tol:
        return a_b
    if ve > vt:
        room_a = gap_m - m
        if room_a <= 0:
            return math.inf
        a = max(at + (ve - vt) ** 2 / (2.0 * room_a), a_b)
        if min_gap_m(gap_m, ve, vt, a, at) >= m - tol:
            return a
    return math.inf


@dataclass
class EmergencyMonitor:
    vehicle: VehicleParams
    ts_s: float
    margin_m: float
    enter: float = 0.7
    leave: float = 0.4
    decel_rise_mps2: float = DECEL_RISE_MPS2
    envelope: PlantEnvelope | None = None
    """The plant's envelope (:class:`ecocacc.plant.Plant`: drive and braking edges); None: the motor envelope of
    eq. 4.5."""
    _plant: Plant = field(init=False, repr=False)

    def __post_init__(self):
        self._plant = Plant(self.vehicle, self.ts_s, self.envelope)
        self.reset()

    def reset(self) -> None:
        self.active = False
        self._prev_target_speed: float | None = None
        self.last_ratio = 0.0
        self._command: tuple[float, float] | None = None

    # -------------------------------------------------------------- pieces
    def full_braking(self, ego_speed_mps: float) -> tuple[float, float]:
        """(motor torque, brake force) of full braking at this speed."""
        return -self._plant.regen_limit_Nm(ego_speed_mps), self.vehicle.brake_force_max_N

    def ratio(self, gap_m: float, ego_speed_mps: float, target_speed_mps: float, target_decel_mps2: float) -> float:
        a_req = required_deceleration_mps2(gap_m, ego_speed_mps, target_speed_mps, target_decel_mps2, self.margin_m)
        return a_req / braking_capacity_mps2(ego_speed_mps, self.vehicle, self.envelope)

    def predicted_ratio(self, gap_m: float, ego_speed_mps: float, target_speed_mps: float, target_decel_mps2: float,
                        torque_Nm: float, brake_N: float, reserve: bool = False) -> float:
        """The ratio one step later, the ego driven by the plant model with this command (∞ when the step
        ends below the margin, plus the step reserve if ``reserve``)."""
        ts, at, vt = self.ts_s, target_decel_mps2, max(target_speed_mps, 0.0)
        vt1 = max(vt - at * ts, 0.0)
        st1 = _travel(vt, at, ts)
        # the plant's drag sees the target moving with a linear speed over the step (its convention)
        step = self._plant.step(0.0, ego_speed_mps, torque_Nm, brake_N, TargetMotion(gap_m, vt, vt1))
        gap1 = gap_m + st1 - step.pos_m
        extra = min(0.5 * self.decel_rise_mps2 * ts * ts, st1) if reserve else 0.0   # at most the target's travel
        if gap1 < min(self.margin_m + extra, gap_m) - 1e-12:
            return math.inf           # the step itself ends below the margin and reserve (or below a gap already short)
        return self.ratio(gap1, step.speed_mps, vt1, at)

    # -------------------------------------------------------------- the check
    def update(self, gap_m: float, ego_speed_mps: float, target_speed_mps: float,
               command: tuple[float, float] | None = None) -> bool:
        """Feed one measurement (and the command about to be applied); True when the monitor overrides it.

        The override is then :meth:`command`.
        """
        a_meas = 0.0 if self._prev_target_speed is None else (self._prev_target_speed - target_speed_mps) / self.ts_s
        self._prev_target_speed = target_speed_mps
        a_t = max(a_meas, 0.0)
        self._command = None
        if command is None:
            ratio = self.ratio(gap_m, ego_speed_mps, target_speed_mps, a_t)
            self.last_ratio = float(ratio)
            if ego_speed_mps <= 0.0:
                self.active = False
            elif self.active:
                self.active = ratio > self.leave
            else:
                self.active = ratio > self.enter
            return self.active
        torque, brake = float(command[0]), float(command[1])
        args = (gap_m, ego_speed_mps, target_speed_mps, a_t)
        r0 = self.predicted_ratio(*args, torque, brake)
        if r0 <= self.enter:
            self.last_ratio, self.active = float(r0), False
            return False
        ft, fb = self.full_braking(ego_speed_mps)

        def blend(lam: float) -> tuple[float, float]:
            return (1.0 - lam) * torque + lam * ft, (1.0 - lam) * brake + lam * fb

        r1 = self.predicted_ratio(*args, *blend(1.0), reserve=True)
        if r1 > self.enter:
            lam, r = 1.0, r1
        else:
            lo, hi, r = 0.0, 1.0, r1
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                rm = self.predicted_ratio(*args, *blend(mid), reserve=True)
                if rm <= self.enter:
                    hi, r = mid, rm
                else:
                    lo = mid
                if hi - lo < 1e-6:
                    break
            lam = hi
        self._command = blend(lam)
        self.last_ratio, self.active = float(r), True
        return True

    def command(self, ego_speed_mps: float) -> tuple[float, float]:
        """The override: the least braking found by :meth:`update`, or full braking (motor torque, brake force)."""
        if self._command is not None:
            return self._command
        return self.full_braking(ego_speed_mps)


def first_impossible_sample(gap_m, ego_speed_mps, target_speed_mps, ts_s: float, margin_m: float,
                            vehicle: VehicleParams, envelope: PlantEnvelope | None = None) -> int | None:
    """First sample of a run whose measured state leaves no way to keep ``margin_m`` (even full braking).

    The target's deceleration is measured as the monitor measures it (speed
    change since the previous sample). The acceptance rule of issue 11 reads:
    gap ≥ margin at every sample before this one (None: at every sample).
    """
    gap = np.asarray(gap_m, dtype=float)
    ve = np.asarray(ego_speed_mps, dtype=float)
    vt = np.asarray(target_speed_mps, dtype=float)
    for k in range(len(gap)):
        a_t = max((vt[k - 1] - vt[k]) / ts_s, 0.0) if k else 0.0
        if required_deceleration_mps2(gap[k], ve[k], vt[k], a_t, margin_m) > braking_capacity_mps2(ve[k], vehicle,
                                                                                                  envelope):
            return k
    return None
