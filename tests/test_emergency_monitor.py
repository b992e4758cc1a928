"""The Eco-CACC's emergency monitor (ecocacc/mpc/safety.py, issue 11): exact kinematics, and the gap it keeps.

The closed loops here drive the plant with commands that ignore the target
(full throttle, a creeping MPC fooled by noise) and let only the monitor keep
the distance: the gap must stay ≥ its margin (dmin − 1 cm) at every sample
whenever the measured state allows it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecocacc.mpc.safety import (
    GAP_TOLERANCE_M,
    EmergencyMonitor,
    braking_capacity_mps2,
    first_impossible_sample,
    min_gap_m,
    required_deceleration_mps2,
)
from ecocacc.params import preset
from ecocacc.plant import Plant, TargetMotion

P = preset("thesis").vehicle
TS = 0.1
MARGIN = 2.0 - GAP_TOLERANCE_M


def brute_min_gap(gap, ve, vt, ae, at, dt=1e-4, t_end=200.0):
    t = np.arange(0.0, t_end, dt)

    def travel(v0, a):
        if a <= 0:
            return v0 * t
        tt = np.minimum(t, v0 / a)
        return v0 * tt - 0.5 * a * tt * tt

    return float(np.min(gap + travel(vt, at) - travel(ve, ae)))


CASES = [  # gap, ego speed, target speed, target deceleration
    (10.0, 20.0, 20.0, 6.0), (5.0, 22.0, 20.0, 0.0), (5.0, 20.0, 10.0, 1.0), (3.0, 25.0, 24.0, 0.5),
    (8.0, 15.0, 18.0, 3.0), (2.5, 2.0, 0.0, 0.0), (4.0, 30.0, 5.0, 8.0), (2.2, 12.0, 11.9, 0.2),
]


@pytest.mark.parametrize("gap, ve, vt, at", CASES)
def test_min_gap_matches_a_fine_simulation(gap, ve, vt, at):
    for ae in (0.5, 2.0, 5.0, 9.0):
        assert min_gap_m(gap, ve, vt, ae, at) == pytest.approx(brute_min_gap(gap, ve, vt, ae, at), abs=1e-5)


@pytest.mark.parametrize("gap, ve, vt, at", CASES)
def test_required_deceleration_is_the_smallest_that_keeps_the_margin(gap, ve, vt, at):
    m = 2.0
    a = required_deceleration_mps2(gap, ve, vt, at, m)
    assert math.isfinite(a)
    assert brute_min_gap(gap, ve, vt, a, at) >= m - 1e-4                    # enough
    if a > 1e-6:
        assert brute_min_gap(gap, ve, vt, 0.99 * a, at) < m                  # and not more than needed


def test_required_deceleration_when_the_ego_is_much_faster_than_a_gently_braking_target():
    # 5 m behind a target at 10 m/s braking at 1 m/s², ego at 20 m/s: the speeds meet long before either stops.
    # Stopping-distance reasoning alone (a_B = v_e²/(2·room)) gives 3.77 m/s² and a crash 13 m deep.
    a_b = 20.0 ** 2 / (2 * (5.0 + 10.0 ** 2 / 2.0 - 2.0))
    assert brute_min_gap(5.0, 20.0, 10.0, a_b, 1.0) < -10
    a = required_deceleration_mps2(5.0, 20.0, 10.0, 1.0, 2.0)
    assert a == pytest.approx(1.0 + 10.0 ** 2 / (2 * 3.0))                  # equal speeds exactly 2 m apart


def test_required_deceleration_edge_cases():
    assert required_deceleration_mps2(1.0, 0.0, 0.0, 0.0, 2.0) == 0.0       # standing still: nothing to brake
    assert required_deceleration_mps2(1.5, 20.0, 22.0, 0.0, 2.0) == 0.0     # below the margin but opening
    assert required_deceleration_mps2(1.5, 22.0, 20.0, 0.0, 2.0) == math.inf
    assert braking_capacity_mps2(25.0, P) == pytest.approx((6000 + 700 / 0.3 + 0.008 * 1200 * 9.81) / 1200)


def _closed_loop(target_speed, command_of, gap0=12.0, ego0=None, margin=MARGIN):
    """The plant behind a target speed trace, each step's command overridden by the monitor when it says so."""
    plant = Plant(P, TS)
    mon = EmergencyMonitor(P, TS, margin_m=margin)
    st, se, ve = gap0, 0.0, target_speed[0] if ego0 is None else ego0
    gaps, ego, overrides = [gap0], [ve], 0
    for k in range(len(target_speed) - 1):
        vt, vt1 = target_speed[k], target_speed[k + 1]
        cmd = command_of(k, st - se, ve, vt)
        if mon.update(st - se, ve, vt, cmd):
            cmd = mon.command(ve)
            overrides += 1
        r = plant.step(se, ve, *cmd, TargetMotion(st, vt, vt1))
        se, ve = r.pos_m, r.speed_mps
        st += 0.5 * (vt + vt1) * TS
        gaps.append(st - se)
        ego.append(ve)
    return np.array(gaps), np.array(ego), overrides


def _sudden_brake(decel=6.0):
    t = np.arange(0, 40.0 + TS / 2, TS)
    return np.clip(25.0 - decel * np.clip(t - 10.0, 0, None), 0.0, None)


def full_throttle(k, gap, ve, vt):
    return 700.0, 0.0


def first_impossible_step(gaps, ego, target, margin=MARGIN):
    return first_impossible_sample(gaps, ego, target, TS, margin, P)


def assert_margin_kept_where_possible(gaps, ego, target, margin=MARGIN):
    """gap ≥ margin at every sample before the first whose measured state made it impossible.

    (That sample itself can be below: the target changed its braking inside the step before it, which no
    measurement showed yet.)
    """
    k = first_impossible_step(gaps, ego, target, margin)
    upto = len(gaps) if k is None else k
    assert gaps[:upto].min() >= margin - 1e-9, (gaps[:upto].min(), k)
    return k


def test_monitor_alone_keeps_dmin_behind_a_sudden_stop():
    """−6 m/s² to rest, unannounced, while the commands would cruise close behind (or floor it)."""
    target = _sudden_brake()

    def follow(k, gap, ve, vt):          # a P-controller aiming at 3 m: it reacts to the braking too slowly
        return float(np.clip(400 * (gap - 3.0) + 600 * (vt - ve) + 100, -700, 700)), 0.0

    gaps, ego, overrides = _closed_loop(target, follow, gap0=3.0)
    assert overrides > 0 and first_impossible_step(gaps, ego, target) is None
    assert gaps.min() >= MARGIN - 1e-9
    assert gaps[-1] < MARGIN + 0.05          # least braking: it stops close to the margin, not far behind
    # flooring it from 12 m behind: the ego arrives on the edge of what full braking can handle, the target's
    # braking then makes the margin impossible for a moment; up to that moment the margin holds, and no crash
    gaps, ego, overrides = _closed_loop(target, full_throttle)
    assert assert_margin_kept_where_possible(gaps, ego, target) is not None
    assert gaps.min() > 1.0


def test_monitor_stops_an_mpc_creeping_up_on_a_stopped_target():
    """The failing case of issue 11: sinusoid forecast with 1 m/s noise made the MPC creep (630 Nm at rest)."""
    stopped = np.zeros(200)

    def creep(k, gap, ve, vt):
        return (630.0, 0.0) if ve == 0.0 else (0.0, 0.0)

    gaps, ego, overrides = _closed_loop(stopped, creep, gap0=2.05, ego0=0.0)
    assert overrides > 0 and gaps.min() >= MARGIN - 1e-9
    # the old monitor let every creep step through at rest (it released at ego speed 0): 0.84 m lost in 20 s
    mon = EmergencyMonitor(P, TS, margin_m=MARGIN)
    assert mon.update(MARGIN + 0.001, 0.0, 0.0, (630.0, 0.0))            # the creep step itself is refused
    torque, brake = mon.command(0.0)
    assert Plant(P, TS).step(0.0, 0.0, torque, brake, TargetMotion(MARGIN, 0.0, 0.0)).pos_m < 0.001 + 1e-12


def test_monitor_leaves_a_safe_command_alone_and_brakes_no_more_than_needed():
    mon = EmergencyMonitor(P, TS, margin_m=MARGIN)
    assert not mon.update(12.0, 20.0, 20.0, (100.0, 0.0))
    # 3 m behind a target 3 m/s slower: some braking is needed, not all of it
    mon.reset()
    assert mon.update(3.0, 20.0, 17.0, (100.0, 0.0))
    torque, brake = mon.command(20.0)
    full = mon.full_braking(20.0)
    assert (torque, brake) != full and torque <= 100.0
    assert mon.last_ratio <= mon.enter + 1e-9


def test_monitor_ignores_what_the_forecast_might_say():
    """Measurements only: the signature has no forecast, and the same measurements give the same decision."""
    import inspect

    assert list(inspect.signature(EmergencyMonitor.update).parameters) == [
        "self", "gap_m", "ego_speed_mps", "target_speed_mps", "command"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_monitor_keeps_the_margin_against_random_commands_and_a_stop_and_go_target(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(0, 120.0 + TS / 2, TS)
    # a stop-and-go target: acceleration up to ±3 m/s², changing smoothly, speed clipped at rest
    acc = 3.0 * np.sin(2 * np.pi * t / rng.uniform(15, 30) + rng.uniform(0, 6))
    vt = np.empty_like(t)
    vt[0] = 12.0
    for k in range(1, len(t)):
        vt[k] = max(vt[k - 1] + acc[k] * TS, 0.0)
    cmds = rng.uniform([-200, 0], [700, 500], size=(len(t), 2))
    gaps, ego, overrides = _closed_loop(vt, lambda k, *_: tuple(cmds[k]), gap0=4.0)
    assert overrides > 0
    assert_margin_kept_where_possible(gaps, ego, vt)


def _decel_jumps(jump_at_s=5.0, a0=0.4, a1=1.48):
    """15 m/s, braking at a0 from 2 s, at a1 from ``jump_at_s`` (a 1-Hz cycle's piecewise-constant acceleration)."""
    t = np.arange(0, 12.0 + TS / 2, TS)
    a = np.where(t >= jump_at_s, a1, np.where(t >= 2.0, a0, 0.0))
    vt = np.empty_like(t)
    vt[0] = 15.0
    for k in range(1, len(t)):
        vt[k] = max(vt[k - 1] - a[k] * TS, 0.0)
    return vt


def test_step_reserve_keeps_the_margin_when_the_target_brakes_harder_within_the_step():
    """The study run of issue 11: an MPC that, misled by a delayed forecast, keeps pushing towards the
    target is held at the margin; the target's deceleration then rises from 0.40 to 1.48 m/s² inside a
    step the monitor approved. With the step reserve the gap stays ≥ the margin; without it (the old
    monitor) it ends that step 5 mm below."""
    vt = _decel_jumps()

    def push(k, gap, ve, vt_):
        return 300.0, 0.0

    gaps, ego, overrides = _closed_loop(vt, push, gap0=2.5)
    assert overrides > 0 and first_impossible_step(gaps, ego, vt) is None
    assert gaps.min() >= MARGIN - 1e-9
    assert gaps[-1] < MARGIN + 0.05                  # still the least braking: it rides close to the margin

    plant = Plant(P, TS)
    mon = EmergencyMonitor(P, TS, margin_m=MARGIN, decel_rise_mps2=0.0)
    st, se, ve, worst = 2.5, 0.0, vt[0], np.inf
    for k in range(len(vt) - 1):
        cmd = push(k, st - se, ve, vt[k])
        if mon.update(st - se, ve, vt[k], cmd):
            cmd = mon.command(ve)
        r = plant.step(se, ve, *cmd, TargetMotion(st, vt[k], vt[k + 1]))
        se, ve = r.pos_m, r.speed_mps
        st += 0.5 * (vt[k] + vt[k + 1]) * TS
        worst = min(worst, st - se)
    assert MARGIN - 0.01 < worst < MARGIN - 0.003
