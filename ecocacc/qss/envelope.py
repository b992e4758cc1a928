"""What the evaluator's motor can deliver, read from the evaluator itself: the drive edge.

The evaluator (:func:`ecocacc.qss.evaluate`) checks every step's motor torque at the shaft,
``T = F_eval·rw/(gr·η) + drag torque + J_rotor·ω̇``, against ``min(Tmax, Pmax/ω)`` (never clipped,
counted as ``over_torque_steps``). The wheel force a controller commands is not that torque: the
transmission efficiency, the rotor's inertia torque (which grows with the acceleration the force
itself causes), the parasitic drag of a cold driveline and the mean speed of the step stand in
between. Rather than writing that chain a second time, :func:`edge_force_N` finds the largest
force the evaluator accepts by bisection on the evaluator (vectorised over many steps at once).
Two users:

- :func:`ecocacc.controller_model.evaluator_drive_envelope`: the controller model's two rows
  ``F ≤ F_max``, ``F·v ≤ P_max`` (steps of 1e-4 s around a mean speed).
- :func:`plant_envelope`: the plant's drive envelope (:class:`ecocacc.plant.PlantEnvelope`), the
  edge of one plant step of Ts from each start speed of a grid, so that every controller's
  applied command is one the evaluator can deliver.

Worst case: the edge is read at the smallest drag (the slipstream at a vanishing gap,
``DRIVE_EDGE_GAP_M``: the largest acceleration, so the largest rotor torque and mean speed, a force
can give) and at the start of a trip (t = 0: the cold parasitic drag, the driveline's warm-up).
A step with more drag (a longer gap) or later in the trip needs less torque for the same force.

The braking edge: the evaluator gives the motor what it can absorb (envelope, regenerative cap,
fade, battery charge power) and the friction brake the rest, and counts a step whose friction
brake exceeds ``Fb_max`` (``over_brake_steps``). :func:`brake_edge_N` finds, by the same bisection,
the largest total braking force (motor and friction brake together) of a plant step the evaluator
accepts, at its worst case: the largest drag (no slipstream, ``BRAKE_EDGE_GAP_M``: through the wheels'
inertia more drag asks more of the brakes), and the warm car as well as the cold one (a warm driveline's
parasitic drag absorbs less; both are read, the smaller edge kept). :func:`plant_envelope` keeps it
per start speed beside the drive edge (``PLANT_ENVELOPE_NOTE`` in :mod:`ecocacc.plant`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..params import VehiclePreset
from ..vehicle import acceleration_mps2, drag_coefficient, rk4_step

DRIVE_EDGE_GAP_M = 1e-3
"""The drive edge is read at the smallest drag (slipstream at a vanishing gap)."""
DRIVE_EDGE_BISECTIONS = 30
"""Bisections on [0, 1.2·Tmax·gr/rw]: 1.2·2333 N / 2^30 = 2.6e-6 N on the thesis car (1.3e-9 relative)."""
PLANT_EDGE_MARGIN = 1e-7
"""The plant's limit at a knot is the edge less this share: the closed loop's step differs from the one the edge
was read on by round-off of the RK4 with a moving target (~1e-9 m/s in end speed), and the evaluator's own
tolerance is 1e-9·Tmax. 2e-4 N on the thesis car."""
PLANT_EDGE_SPEED_STEP_MPS = 0.25
"""Start-speed grid of the plant's envelope. Between two knots the plant takes the conservative bound of
:meth:`ecocacc.plant.PlantEnvelope.drive_force_N`; on this grid (with the finer one around the corner speed) it
gives away at most 0.04 % of the edge (on 4001 speeds: thesis 0.010 %, bmw-i3 0.031 %, just above its corner speed; checked by tests/test_plant_envelope.py)."""
PLANT_EDGE_KINK_STEP_MPS = 0.005
"""Knot spacing where the edge turns from the torque to the power limit (within a_top·Ts below the corner speed):
the 0.25 m/s grid gave away 0.6 % of the bmw-i3's edge in the interval of the kink."""


BRAKE_EDGE_WARM_S = 36_000.0
"""The warm car of the braking edge's worst case: 10 h after key-on, where every warm-up term of the evaluator
(``exp(−t/τ)``, τ of minutes) has decayed."""


BRAKE_EDGE_GAP_M = np.inf
"""The braking edge is read at the largest drag (no slipstream, cd0): the evaluator's wheel force of a plant step
is (m_eff/m)·F − (m_eff/m − 1)·(drag + rolling), so the more drag, the more its brakes must take (the wheels'
inertia, which the plant's mass leaves out; measured: 1e-3 N over Fb_max at urban's stops when read at 1 mm)."""


def _flagged(preset: VehiclePreset, q, v0: np.ndarray, v1: np.ndarray, dt_s: float, flag: str,
             gap_m: float = DRIVE_EDGE_GAP_M, t0_s: float = 0.0) -> np.ndarray:
    """Per step i from ``v0[i]`` to ``v1[i]`` in ``dt_s`` at the drag of ``gap_m`` (inf: none of the slipstream):
    does the evaluator flag it ``flag`` (a boolean step column: ``over_torque``, ``over_brake``)? One evaluator
    call on the trace of the separate pairs from time ``t0_s``; the steps between pairs are not read."""
    from .chain import evaluate

    trace = np.stack([v0, v1], axis=1).ravel()
    gaps = None if np.isinf(gap_m) else np.full(trace.size, gap_m)
    res = evaluate(trace, gaps, dt_s, preset, q, t0_s=t0_s)
    return np.asarray(res.steps[flag][0::2], bool)


def _over_torque(preset: VehiclePreset, q, v0: np.ndarray, v1: np.ndarray, dt_s: float) -> np.ndarray:
    """Per step: does the evaluator flag it ``over_torque`` (:func:`_flagged`, the cold car at t = 0)?"""
    return _flagged(preset, q, v0, v1, dt_s, "over_torque")


def _over_brake(preset: VehiclePreset, q, v0: np.ndarray, v1: np.ndarray, dt_s: float) -> np.ndarray:
    """Per step: does the evaluator flag it ``over_brake`` at ``BRAKE_EDGE_GAP_M``, cold (t = 0) or warm
    (``BRAKE_EDGE_WARM_S``)?"""
    return (_flagged(preset, q, v0, v1, dt_s, "over_brake", BRAKE_EDGE_GAP_M)
            | _flagged(preset, q, v0, v1, dt_s, "over_brake", BRAKE_EDGE_GAP_M, BRAKE_EDGE_WARM_S))


def _brake_bracket_N(p) -> float:
    """Top of the braking edge's bracket: 1.2·(Tmax·gr/rw + Fb_max), above the actuators' total."""
    return 1.2 * (p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m + p.brake_force_max_N)


def _bisect(over: Callable[[np.ndarray], np.ndarray], ok: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """``DRIVE_EDGE_BISECTIONS`` bisections between forces ``ok`` (not flagged) and ``bad`` (flagged); the last
    force not flagged."""
    for _ in range(DRIVE_EDGE_BISECTIONS):
        mid = 0.5 * (ok + bad)
        flagged = over(mid)
        bad = np.where(flagged, mid, bad)
        ok = np.where(flagged, ok, mid)
    return ok


def edge_force_N(preset: VehiclePreset, q, steps: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                 dt_s: float, n: int) -> np.ndarray:
    """Per step i, the largest wheel force F in [0, 1.2·Tmax·gr/rw] whose step ``steps(F) = (v0, v1)``
    (speeds at its start and end, ``dt_s`` apart) the evaluator does not flag ``over_torque``, to
    ``DRIVE_EDGE_BISECTIONS`` bisections. ValueError when the bracket does not hold."""
    p = preset.vehicle

    def over(force):
        return _over_torque(preset, q, *steps(force), dt_s)

    lo, hi = np.zeros(n), np.full(n, 1.2 * p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m)
    if over(lo).any() or not over(hi).all():
        raise ValueError("the evaluator's motor envelope is not bracketed by [0, 1.2·Tmax·gr/rw]")
    return _bisect(over, lo, hi)


def brake_edge_N(preset: VehiclePreset, q, steps: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                 dt_s: float, n: int) -> np.ndarray:
    """Per step i, the largest total braking force B ≥ 0 (motor and friction brake together, a magnitude: the
    step's wheel force is −B) in [0, 1.2·(Tmax·gr/rw + Fb_max)] whose step ``steps(−B)`` the evaluator does not
    flag ``over_brake`` (cold or warm, :func:`_over_brake`), to ``DRIVE_EDGE_BISECTIONS`` bisections; ``inf`` where
    even the bracket's top is not flagged (a car that stops within the step whatever the force). ValueError when
    a step without braking is flagged."""
    p = preset.vehicle

    def over(force):
        return _over_brake(preset, q, *steps(force), dt_s)

    lo, hi = np.zeros(n), np.full(n, -_brake_bracket_N(p))
    if over(lo).any():
        raise ValueError("the evaluator flags a step without braking as over its friction brake")
    free = ~over(hi)
    return np.where(free, np.inf, -_bisect(over, lo, hi))


def plant_step_speed(preset: VehiclePreset, v0, force_N, ts_s: float, gap_m: float = DRIVE_EDGE_GAP_M):
    """End speed of one plant step (eq. 4.11, RK4, :func:`ecocacc.vehicle.rk4_step`) from ``v0`` under a constant
    wheel force (negative: braking; the plant's step depends on the motor's and the brake's sum only), at the drag
    of ``gap_m`` (the drive edge's worst case ``DRIVE_EDGE_GAP_M``; inf: cd0, the braking edge's); numpy. A car
    that the force cannot keep moving ends at rest (the plant's rule: resistance never pushes backwards)."""
    p = preset.vehicle
    cd = drag_coefficient(gap_m, p)
    torque = np.asarray(force_N, float) * (p.wheel_radius_m / p.gear_ratio)
    v1 = rk4_step(lambda t, y: (acceleration_mps2(y[0], cd, torque, 0.0, p),), 0.0, (np.asarray(v0, float),), ts_s)[0]
    return np.maximum(v1, 0.0)


_PLANT_ENVELOPES: dict = {}


def plant_envelope(preset: VehiclePreset, qss_params=None, ts_s: float = 0.1):
    """The plant's envelope (:class:`ecocacc.plant.PlantEnvelope`): per start speed of a grid (0 to the motor's
    speed limit, ``PLANT_EDGE_SPEED_STEP_MPS``), the largest wheel force a plant step of ``ts_s`` may apply so
    that the evaluator (``qss_params``, default the preset's) accepts it, by :func:`edge_force_N` on the plant's
    own step (:func:`plant_step_speed`), and the largest total braking force, by :func:`brake_edge_N`. The
    bounds the plant takes between knots are checked on the evaluator at three points inside every interval
    (ValueError if one fails). Memoised per process
    (vehicle, evaluator parameters, Ts) and kept in the code cache (:func:`_envelope_file`): about 1 s of CPU
    once (thesis 1.03 s, bmw-i3 0.91 s, quiet machine), a few milliseconds from the cache.
    """
    from ..mpc.codecache import load_data, store_data
    from ..plant import PlantEnvelope
    from .params import qss_params_for

    q = qss_params or qss_params_for(preset)
    key = (preset.vehicle.model_dump_json(), q.model_dump_json(), float(ts_s))
    env = _PLANT_ENVELOPES.get(key)
    if env is not None:
        return env
    p = preset.vehicle
    source = (f"evaluator ({q.source}); plant steps of {ts_s} s, drive at gap {DRIVE_EDGE_GAP_M} m and t = 0, "
              f"braking at cd0 and t = 0 or {BRAKE_EDGE_WARM_S:g} s")
    path = _envelope_file(key, q)
    stored = load_data(path)
    if stored is not None:   # the knots and edges computed (and checked) below, as they were stored
        env = PlantEnvelope(tuple(stored["speed_mps"].tolist()), tuple(stored["drive_N"].tolist()), p.max_speed_mps,
                            source, tuple(stored["brake_N"].tolist()))
        _PLANT_ENVELOPES[key] = env
        return env
    # knots up to where a step at the bracket's top force (1.2·Tmax·gr/rw) still ends below the motor's speed
    # limit (beyond it the evaluator flags over_speed, not over_torque); above the last knot, its power bound
    a_top = 1.2 * p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m / p.mass_kg
    top = p.max_speed_mps - a_top * ts_s
    # the edge's kink (torque to power) lies where the step's mean speed reaches the corner speed, at a start
    # speed within a_top·Ts below it: knots every PLANT_EDGE_KINK_STEP_MPS there
    corner = p.motor_power_max_W / (p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m)
    kink = np.arange(max(corner - a_top * ts_s, 0.0), min(corner, top), PLANT_EDGE_KINK_STEP_MPS)
    vg = np.unique(np.concatenate([np.arange(0.0, top, PLANT_EDGE_SPEED_STEP_MPS), kink]))

    def steps_from(v0, gap_m=DRIVE_EDGE_GAP_M):
        return lambda force: (v0, plant_step_speed(preset, v0, force, ts_s, gap_m))

    edge = edge_force_N(preset, q, steps_from(vg), ts_s, len(vg)) * (1.0 - PLANT_EDGE_MARGIN)
    brake = brake_edge_N(preset, q, steps_from(vg, BRAKE_EDGE_GAP_M), ts_s, len(vg)) * (1.0 - PLANT_EDGE_MARGIN)
    env = PlantEnvelope(tuple(vg.tolist()), tuple(edge.tolist()), p.max_speed_mps, source, tuple(brake.tolist()))
    # the bounds between knots rest on the edges' shapes (PLANT_ENVELOPE_NOTE of ecocacc.plant): check them
    vm = (vg[:-1, None] + np.array([0.25, 0.5, 0.75])[None, :] * np.diff(vg)[:, None]).ravel()
    vm = np.concatenate([vm, np.linspace(vg[-1], top, 5)[1:]])
    f = np.array([env.drive_force_N(float(v)) for v in vm])
    b = np.array([env.brake_force_N(float(v)) for v in vm])
    b = np.minimum(b, _brake_bracket_N(p))   # inf (the car stops within the step): the bracket's top
    for what, over, force, gap in (("drive", _over_torque, f, DRIVE_EDGE_GAP_M),
                                   ("braking", _over_brake, -b, BRAKE_EDGE_GAP_M)):
        bad = over(preset, q, vm, plant_step_speed(preset, vm, force, ts_s, gap), ts_s)
        if bad.any():
            raise ValueError(f"the plant's {what} envelope between knots is outside the evaluator's at "
                             f"{vm[bad][0]:.3f} m/s ({p.name}, {q.source})")
    store_data(path, {"speed_mps": vg, "drive_N": edge, "brake_N": brake})
    _PLANT_ENVELOPES[key] = env
    return env


def _envelope_file(key: tuple, q):
    """Where the code cache keeps a plant envelope (:func:`ecocacc.mpc.codecache.data_file`), or None (cache off):
    hashed with the vehicle, the evaluator parameters and Ts (``key``), the motor map file and the source of
    the modules that compute it (the evaluator's, this one's, the vehicle's and the parameters')."""
    from pathlib import Path

    from ..mpc.codecache import data_file

    root = Path(__file__).resolve().parent.parent
    sources = [root / f for f in ("vehicle.py", "params.py", "errors.py")] + list((root / "qss").glob("*.py"))
    try:
        return data_file("plant_envelope", repr(key), sources + [q.motor.map_path()])
    except OSError:   # an unreadable source or map file: computed, not kept
        return None
