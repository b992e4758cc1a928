"""The plant's total braking is what the evaluator's motor and friction brake can take (ecocacc.plant
PLANT_ENVELOPE_NOTE), and the emergency monitor's braking capacity holds for the whole stop with it
(ecocacc.mpc.safety BRAKING_CAPACITY_NOTE)."""

import math

import numpy as np
import pytest

from ecocacc.mpc.safety import braking_capacity_mps2
from ecocacc.params import preset
from ecocacc.plant import Plant, PlantEnvelope, TargetMotion
from ecocacc.plausibility import result_problems
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.qss.envelope import BRAKE_EDGE_GAP_M, plant_envelope, plant_step_speed

TS = 0.1


def _flags(pr, v0s, forces):
    """The evaluator's over_brake flag and friction brake force of one plant step per start speed under a total
    wheel force (a trace of separate pairs at the worst-case drag, cd0; the steps between pairs discarded)."""
    v0s = np.asarray(v0s, float)
    v1 = plant_step_speed(pr, v0s, np.asarray(forces, float), TS, BRAKE_EDGE_GAP_M)
    trace = np.stack([v0s, v1], 1).ravel()
    res = evaluate(trace, None, TS, pr, qss_params_for(pr))
    return np.asarray(res.steps["over_brake"][0::2], bool), np.asarray(res.steps["brake_force_N"][0::2])


def test_evaluator_counts_friction_brake_beyond_fb_max():
    """A constant deceleration of 8 m/s² from 20 m/s needs ~12 kN at the thesis car's wheels (1200 kg) against
    its 6000 N brake and ~2.3 kN of regeneration: every braking step is counted, and the run has a problem;
    2 m/s² needs none."""
    pr = preset("thesis")
    t = np.arange(0.0, 2.01, TS)
    hard = evaluate(np.maximum(20.0 - 8.0 * t, 0.0), None, TS, pr)
    soft = evaluate(np.maximum(20.0 - 2.0 * t, 0.0), None, TS, pr)
    assert hard.counts["over_brake_steps"] == 20
    assert np.all(hard.steps["brake_force_N"][hard.steps["over_brake"]] > pr.vehicle.brake_force_max_N)
    assert any("friction brake force than Fb_max" in m for m in hard.messages)
    assert soft.counts["over_brake_steps"] == 0
    assert result_problems({"qss_over_brake_steps": 3}) == [
        "3 steps need more friction brake force than the brakes have (Fb_max)"]


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_full_braking_is_at_the_evaluators_edge(name):
    """At a knot the plant's full braking (−T_lim, Fb_max) is the braking edge B itself where B is below the
    actuators': the evaluator's friction brake is then at Fb_max to 2e-7, not over; 1e-6 more braking is
    flagged. Where B is above the actuators (the thesis car at 10 m/s) the plant applies the actuators'."""
    pr = preset(name)
    p = pr.vehicle
    env = plant_envelope(pr, None, TS)
    plant = Plant(p, TS, env)
    k = p.gear_ratio / p.wheel_radius_m
    knots = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]
    applied = []
    for v in knots:
        tq, fb = plant.saturate(v, -1e6, 1e6)
        applied.append(fb - tq * k)
        assert applied[-1] == pytest.approx(min(env.brake_force_N(v), plant.regen_limit_Nm(v) * k + p.brake_force_max_N),
                                            rel=1e-12)
        assert applied[-1] == pytest.approx(plant.braking_limit_N(v), rel=1e-12)
    applied = np.array(applied)
    over, friction = _flags(pr, knots, -applied)
    assert not over.any()
    at_edge = applied < np.array([plant.regen_limit_Nm(v) * k + p.brake_force_max_N for v in knots]) - 1.0
    assert at_edge[:3].all()            # the fade (and the bmw-i3's regenerative cap) bound the braking there
    np.testing.assert_allclose(friction[at_edge], p.brake_force_max_N, rtol=2e-7)
    over_out, _ = _flags(pr, np.array(knots)[at_edge], -applied[at_edge] * (1 + 1e-6))
    assert over_out.all()


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_saturate_gives_up_regeneration_first_then_brake(name):
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    k = p.gear_ratio / p.wheel_radius_m
    v = 1.0
    b = plant.braking_limit_N(v)
    # brake alone within the edge: kept; the motor's share is what is left of the edge (within its own limit)
    tq, fb = plant.saturate(v, -1e6, 0.5 * b)
    assert fb == 0.5 * b and tq * k == pytest.approx(max(-0.5 * b, -plant.regen_limit_Nm(v) * k), rel=1e-12)
    # a brake force beyond the edge: no regeneration, the brake at the edge
    if b < p.brake_force_max_N:
        tq, fb = plant.saturate(v, -1e6, p.brake_force_max_N)
        assert tq == 0.0 and fb == pytest.approx(b, rel=1e-12)
    # driving and light braking untouched
    assert plant.saturate(v, 50.0, 0.0) == (50.0, 0.0)
    assert plant.saturate(v, -1.0, 10.0) == (-1.0, 10.0)


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_braking_between_knots_is_accepted(name):
    """On 400 speeds between the knots (and beyond the last one) the plant's full braking is accepted."""
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    v = np.linspace(0.01, p.max_speed_mps - 0.5, 400) + 0.0123
    over, _ = _flags(pr, v, [-plant.braking_limit_N(float(x)) for x in v])
    assert not over.any()


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_capacity_holds_for_the_whole_stop(name):
    """From every start speed the plant's full-braking stop (drag included, target far away) is within
    v²/(2·a_cap) of the capacity with the envelope; the capacity is never above eq. 4.5's."""
    pr = preset(name)
    p = pr.vehicle
    env = plant_envelope(pr, None, TS)
    plant = Plant(p, TS, env)
    for v0 in np.linspace(0.3, p.max_speed_mps - 1.0, 23):
        a = braking_capacity_mps2(float(v0), p, env)
        assert 0.0 < a <= braking_capacity_mps2(float(v0), p) + 1e-12
        s, v = 0.0, float(v0)
        while v > 0.0:
            tq, fb = -plant.regen_limit_Nm(v), p.brake_force_max_N
            r = plant.step(s, v, tq, fb, TargetMotion(s + 1e4, 0.0, 0.0))
            s, v = r.pos_m, r.speed_mps
        assert s <= v0 * v0 / (2.0 * a) + 1e-9, (v0, s, v0 * v0 / (2.0 * a))


def test_capacity_without_a_braking_edge_is_eq_4_5s():
    pr = preset("thesis")
    p = pr.vehicle
    env = plant_envelope(pr, None, TS)
    bare = PlantEnvelope(env.speed_mps, env.drive_N, env.max_speed_mps, env.source)
    assert bare.brake_force_N(3.0) == math.inf
    for v in (0.0, 5.0, 25.0, 35.0):
        assert braking_capacity_mps2(v, p, bare) == braking_capacity_mps2(v, p, None)
    with pytest.raises(ValueError):
        PlantEnvelope(env.speed_mps, env.drive_N, env.max_speed_mps, env.source, (-1.0,) * len(env.speed_mps))


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
@pytest.mark.parametrize("gap", [0.5, 7.4, 50.0])
def test_full_braking_of_the_plant_is_accepted_at_any_gap(name, gap):
    """The plant's own full-braking step (its RK4 with the drag of the actual gap behind a target that keeps its
    speed), evaluated at that gap, is never over Fb_max: urban's Eco-CACC stops at 7.4 m ended 1e-3 N over it
    while the edge was read at the slipstream's smallest drag instead of the largest."""
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    v0s = np.linspace(0.05, p.max_speed_mps - 1.0, 120)
    pairs, gaps = [], []
    for v0 in v0s:
        r = plant.step(0.0, float(v0), -1e6, 1e6, TargetMotion(gap, float(v0), float(v0)))
        pairs += [v0, r.speed_mps]
        gaps += [gap, gap + v0 * TS - r.pos_m]
    res = evaluate(np.array(pairs), np.array(gaps), TS, pr, qss_params_for(pr))
    assert not np.asarray(res.steps["over_brake"][0::2]).any()
