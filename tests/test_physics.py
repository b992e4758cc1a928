"""Physics against exact answers: cruise, constant force, cd(d), linear fit, standstill."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecocacc.params import VehicleParams, preset
from ecocacc.plant import Plant, TargetMotion
from ecocacc.vehicle import (
    acceleration_mps2,
    aero_drag_force_N,
    drag_coefficient,
    linear_drag_fit,
    motor_torque_limit_Nm,
    road_load_force_N,
    rolling_resistance_N,
    traction_force_N,
)

P = VehicleParams()


def test_drag_coefficient_hand_values():
    # cd0·(1 − 4.144/(7.538 + d)) worked by hand: 0.22·(1 − 4.144/9.538) etc.
    assert drag_coefficient(2.0, P) == pytest.approx(0.124416020, abs=1e-9)
    assert drag_coefficient(12.0, P) == pytest.approx(0.173338110, abs=1e-9)
    assert drag_coefficient(20.0, P) == pytest.approx(0.186893747, abs=1e-9)
    # DESIGN §5: about 43 %, 21 %, 15 % reduction
    red = 1 - drag_coefficient(np.array([2.0, 12.0, 20.0]), P) / P.cd0
    assert np.round(red * 100).tolist() == [43.0, 21.0, 15.0]


def test_no_slipstream_gives_cd0():
    p = P.replace(cd1_m=0.0)
    assert np.all(drag_coefficient(np.array([2.0, 50.0]), p) == p.cd0)


def test_linear_fit_is_least_squares_and_bounded():
    fit = linear_drag_fit(P, 2.0, 20.0)
    d = np.linspace(2, 20, 200_001)
    r = drag_coefficient(d, P) - fit(d)
    # normal equations of the continuous least-squares problem: residual ⟂ 1 and d
    assert abs(np.trapezoid(r, d)) < 1e-9
    assert abs(np.trapezoid(r * d, d)) < 1e-8
    # reported error bound is the true maximum error, and it is small
    assert fit.max_abs_error == pytest.approx(np.abs(r).max(), rel=1e-4)
    # ... and below the interpolation bound max|cd''|·(b − a)²/8 of the chord
    curv = 2 * P.cd0 * P.cd1_m / (P.cd2_m + 2.0) ** 3
    assert fit.max_abs_error < curv * 18.0 ** 2 / 8
    # the worst point is the short-gap end: 0.0139, 11 % of cd(2 m)
    assert np.argmax(np.abs(r)) == 0
    assert fit.max_abs_error == pytest.approx(0.013932, abs=1e-6)
    # cd is concave in d, so the fit is increasing and lies below it at both ends
    assert fit.a1 > 0
    assert r[0] < 0 and r[-1] < 0


def test_traction_force_with_efficiency_switches_direction():
    assert traction_force_N(100.0, P) == pytest.approx(100.0 / 0.3)
    assert traction_force_N(100.0, P, efficiency=0.9) == pytest.approx(0.9 * 100 / 0.3)
    assert traction_force_N(-100.0, P, efficiency=0.9) == pytest.approx(-100 / 0.3 / 0.9)


def test_torque_envelope():
    assert motor_torque_limit_Nm(10.0, P) == pytest.approx(700.0)
    base = P.motor_power_max_W / P.motor_torque_max_Nm
    assert base * 0.3 == pytest.approx(25.714, abs=1e-3)  # DESIGN §5: base speed 25.7 m/s
    assert motor_torque_limit_Nm(120.0, P) == pytest.approx(60_000 / 120.0)
    assert motor_torque_limit_Nm(P.motor_speed_max_radps + 1, P) == 0.0


def test_torque_envelope_of_a_float_is_the_arrays_bit_for_bit():
    """The float path (the plant's and the monitor's per-step call) gives numpy's value to the last bit."""
    rng = np.random.default_rng(1)
    w = np.concatenate([rng.uniform(-1.3, 1.3, 2000) * P.motor_speed_max_radps, [0.0, -0.0, 1e-13, 1e-12,
                        P.motor_speed_max_radps, -P.motor_speed_max_radps, np.nextafter(P.motor_speed_max_radps, 1e9),
                        P.motor_power_max_W / P.motor_torque_max_Nm, np.inf, -np.inf, np.nan]])
    want = motor_torque_limit_Nm(w, P)
    got = np.array([motor_torque_limit_Nm(float(x), P) for x in w])
    assert all(type(motor_torque_limit_Nm(float(x), P)) is float for x in w[:5])
    assert np.array_equal(got.view(np.int64), want.view(np.int64))


def test_constant_speed_cruise_needs_exactly_road_load():
    plant = Plant(P, 0.1)
    v, gap = 22.0, 12.0
    cd = drag_coefficient(gap, P)
    torque = road_load_force_N(v, cd, P) * P.wheel_radius_m / P.gear_ratio
    assert acceleration_mps2(v, cd, torque, 0.0, P) == pytest.approx(0.0, abs=1e-15)
    s, target = 0.0, gap
    for _ in range(1000):
        r = plant.step(s, v, torque, 0.0, TargetMotion(target, v, v))
        assert r.speed_mps == pytest.approx(22.0, abs=1e-12)
        assert r.pos_m - s == pytest.approx(2.2, abs=1e-12)
        s, target = r.pos_m, target + 2.2


def test_constant_force_run_matches_closed_form():
    """m dv/dt = F − c − k v²  ⇒  v = V tanh(t/τ + atanh(v0/V)), V = √((F−c)/k), τ = m/√(k(F−c))."""
    p = P.replace(cd1_m=0.0)
    plant = Plant(p, 0.1)
    torque = 500.0
    F = traction_force_N(torque, p)
    c = rolling_resistance_N(p)
    k = aero_drag_force_N(1.0, p.cd0, p)
    V = math.sqrt((F - c) / k)
    tau = p.mass_kg / math.sqrt(k * (F - c))
    v0 = 5.0
    phi0 = math.atanh(v0 / V)
    s, v = 0.0, v0
    for i in range(1, 151):  # 15 s, stays below base speed (full 500 Nm available)
        r = plant.step(s, v, torque, 0.0, TargetMotion(1e3, 0, 0))
        s, v = r.pos_m, r.speed_mps
        t = 0.1 * i
        v_exact = V * math.tanh(t / tau + phi0)
        s_exact = p.mass_kg / k * (math.log(math.cosh(t / tau + phi0)) - math.log(math.cosh(phi0)))
        assert v == pytest.approx(v_exact, rel=1e-9)
        assert s == pytest.approx(s_exact, rel=1e-9)


def test_brake_stops_and_never_pushes_backwards():
    plant = Plant(P, 0.1)
    # at rest with full brake: nothing moves
    r = plant.step(5.0, 0.0, 0.0, 6000.0, TargetMotion(20, 0, 0))
    assert (r.pos_m, r.speed_mps) == (5.0, 0.0)
    # stopping inside the step: ends at rest having travelled about v²/(2a)
    v0 = 0.3
    r = plant.step(0.0, v0, 0.0, 6000.0, TargetMotion(20, 0, 0))
    decel = (6000 + rolling_resistance_N(P)) / P.mass_kg
    assert r.speed_mps == 0.0
    assert r.pos_m == pytest.approx(v0 ** 2 / (2 * decel), rel=1e-3)


def test_actuators_saturate_in_plant():
    plant = Plant(P, 0.1)
    assert plant.saturate(10.0, 1e6, -5.0) == (700.0, 0.0)
    assert plant.saturate(120 * 0.3, -1e6, 1e6) == (pytest.approx(-500.0), 6000.0)


@settings(max_examples=200, deadline=None)
@given(v=st.floats(0, 40), torque=st.floats(-800, 800), brake=st.floats(0, 8000))
def test_speed_never_negative_and_no_backwards_motion(v, torque, brake):
    plant = Plant(P, 0.1)
    r = plant.step(0.0, v, torque, brake, TargetMotion(12.0, v, v))
    assert r.speed_mps >= 0.0
    assert r.pos_m >= 0.0


@settings(max_examples=300, deadline=None)
@given(preset_name=st.sampled_from(["thesis", "bmw-i3"]), tau0=st.floats(0, 0.1), s=st.floats(-50, 50),
       v=st.floats(0, 45), h=st.floats(0, 0.1), torque=st.floats(-800, 800), brake=st.floats(0, 8000),
       tpos=st.floats(-10, 200), tv0=st.floats(0, 45), tv1=st.floats(0, 45))
def test_recorded_rk4_is_the_generic_rk4_bit_for_bit(preset_name, tau0, s, v, h, torque, brake, tpos, tv0, tv1):
    """The plant's straight-line RK4 (recorded from ecocacc.vehicle) gives exactly what the generic path gives."""
    plant = Plant(preset(preset_name).vehicle, 0.1)
    assert plant._rk4_flat is not None  # the physics is plain arithmetic: recording works
    target = TargetMotion(tpos, tv0, tv1)
    args = (tau0, s, v, h, torque, brake)
    assert plant._rk4(*args, target) == plant._rk4_generic(*args, target)


@settings(max_examples=200, deadline=None)
@given(pos=st.floats(-5, 5), v=st.floats(0, 40), torque=st.floats(-800, 800), brake=st.floats(0, 8000))
def test_end_speed_is_the_step_speed(pos, v, torque, brake):
    plant = Plant(P, 0.1)
    target = TargetMotion(12.0, v, 0.9 * v)
    assert plant.end_speed(pos, v, torque, brake, target) == plant.step(pos, v, torque, brake, target).speed_mps


def test_plant_falls_back_to_the_generic_rk4_when_the_physics_cannot_be_recorded(monkeypatch):
    import ecocacc.plant as plant_mod

    def branching_drag(gap_m, p):  # a branch on the state: not straight-line code
        return p.cd0 if gap_m > 100 else p.cd0 * (1.0 - p.cd1_m / (p.cd2_m + gap_m))

    monkeypatch.setattr(plant_mod, "drag_coefficient", branching_drag)
    plant = Plant(P, 0.1)
    assert plant._rk4_flat is None
    r = plant.step(0.0, 10.0, 100.0, 0.0, TargetMotion(12.0, 10.0, 10.0))
    assert r.speed_mps > 10.0


def test_presets_validate_and_name_fields():
    from ecocacc.params import ParameterError, vehicle_from_spec

    i3 = preset("bmw-i3").vehicle
    assert i3.gear_ratio / i3.wheel_radius_m == pytest.approx(27.63, abs=0.01)
    assert i3.motor_power_max_W / i3.motor_torque_max_Nm == pytest.approx(500.0)
    with pytest.raises(ParameterError, match="vehicle.mass_kg"):
        vehicle_from_spec({"preset": "thesis", "mass_kg": -1})
    with pytest.raises(ParameterError, match="vehicle.wings"):
        vehicle_from_spec({"wings": 2})
    with pytest.raises(ParameterError, match="accepted presets"):
        vehicle_from_spec("tesla")
