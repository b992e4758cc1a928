"""Backward evaluator: energy balance, a hand computation, envelope, regeneration, battery, map."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ecocacc.errors import InputError
from ecocacc.params import preset
from ecocacc.qss import ENERGY_TERMS, evaluate, qss_params_for
from ecocacc.qss.battery import battery_block
from ecocacc.qss.motor import ScaledMotor, read_map
from ecocacc.qss.params import BatteryParams, QSSParams
from ecocacc.scenario import load_scenario

from .paths import CONFIGS, closed_loop_scenarios

TS = 0.1


def drive_cycle(n=600, seed=0, accel_max=1.2):
    """A speed trace (m/s, ≥ 0): start from rest, wavy cruise, stop, stand, go again, stop; |a| ≤ accel_max."""
    rng = np.random.default_rng(seed)
    a = 0.8 * accel_max
    top1, top2 = 10 + 10 * rng.random(), 5 + 10 * rng.random()

    def ramp(v0, v1):
        k = max(int(np.ceil(abs(v1 - v0) / (a * TS))), 1)
        return np.linspace(v0, v1, k + 1)[1:]

    def wavy(v0, k):
        t = np.arange(1, k + 1) * TS
        amp = min(0.25 * v0, 0.5 * accel_max * 8 / (2 * np.pi))
        ph = 6 * rng.random()
        return v0 + amp * (np.sin(2 * np.pi * t / 8 + ph) - np.sin(ph))

    m = max(n // 6, 10)
    parts = [np.zeros(1), ramp(0, top1)]
    parts.append(wavy(parts[-1][-1], m))
    parts += [ramp(parts[-1][-1], 0), np.zeros(30), ramp(0, top2)]
    parts.append(wavy(parts[-1][-1], m))
    parts.append(ramp(parts[-1][-1], 0))
    return np.maximum(np.concatenate(parts), 0.0)


def check_balance(r, rel=1e-9):
    t = r.totals
    rhs = sum(t[k] for k in ENERGY_TERMS) - t["battery_unmet_J"]
    scale = sum(abs(t[k]) for k in ENERGY_TERMS)
    assert abs(t["battery_chem_J"] - rhs) <= rel * scale, (t["battery_chem_J"], rhs)
    s = r.steps
    per_step = sum(s[k] for k in ENERGY_TERMS) - s["battery_unmet_J"]
    assert np.allclose(per_step, s["battery_chem_J"], rtol=0, atol=1e-9 * max(1.0, np.abs(s["battery_chem_J"]).max()))
    # the kinetic total comes from the end states alone; the per-step sum must agree
    assert np.sum(s["kinetic_J"]) == pytest.approx(t["kinetic_J"], rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("config", closed_loop_scenarios())
def test_balance_closes_on_every_bundled_scenario(config):
    sc = load_scenario(CONFIGS / config)
    tr = sc.trace
    gap = np.full_like(tr.speed_mps, sc.spec.target.initial_gap_m)
    r = evaluate(tr.speed_mps, gap, tr.ts_s, sc.preset, sc.qss_params)
    check_balance(r)
    assert r.totals["battery_chem_J"] > 0
    assert r.totals["balance_relative"] < 1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), name=st.sampled_from(["thesis", "bmw-i3"]),
       gap=st.floats(2.0, 40.0), scale=st.floats(0.2, 2.5))
def test_balance_property(seed, name, gap, scale):
    v = drive_cycle(300, seed) * scale
    pr = preset(name)
    r = evaluate(v, np.full_like(v, gap), TS, pr)
    check_balance(r)
    assert np.all(r.steps["brake_force_N"] >= -1e-9)
    assert np.all(r.steps["motor_loss_J"] >= 0) and np.all(r.steps["transmission_loss_J"] >= -1e-9)


def constant_chain(pr, eta_t=0.85, eta_m=0.92, aux=0.0):
    q = qss_params_for(pr).with_overrides({
        "transmission": {"efficiency": eta_t, "idle_loss_W": 0.0},
        "motor": {"constant_efficiency": eta_m, "rotor_inertia_kgm2": 0.0, "regen_fade_zero_mps": 0.0,
                  "regen_fade_full_mps": 0.0, "regen_torque_max_Nm": None},
        "vehicle": {"wheel_inertia_kgm2": 0.0},
        "auxiliary": {"power_W": aux},
        "battery": {"cell_resistance_discharge_ohm": [0.0] * 11, "cell_resistance_charge_ohm": [0.0] * 11,
                    "charge_power_max_W": 1e9},
    })
    return q


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_constant_efficiencies_match_hand_computation(name):
    pr = preset(name)
    p = pr.vehicle
    eta_t, eta_m = 0.85, 0.92
    v = drive_cycle(1500, 3, accel_max=0.8)
    assert v.max() > 8 and np.sum(v == 0) > 10
    gap = 5 + 10 * np.abs(np.sin(np.arange(len(v)) / 50))
    r = evaluate(v, gap, TS, pr, constant_chain(pr, eta_t, eta_m))
    # hand computation, independent of the evaluator's code
    vm = 0.5 * (v[1:] + v[:-1])
    a = np.diff(v) / TS
    dm = 0.5 * (gap[1:] + gap[:-1])
    cd = p.cd0 * (1 - p.cd1_m / (p.cd2_m + dm))
    F = p.mass_kg * a + 0.5 * p.air_density_kgpm3 * p.frontal_area_m2 * cd * vm**2 + np.where(vm > 0, p.cr * p.mass_kg * p.gravity_mps2, 0)
    P = F * vm
    eta = eta_t * eta_m
    hand = np.sum(np.where(P > 0, P / eta, P * eta)) * TS
    assert r.totals["battery_chem_J"] == pytest.approx(hand, rel=1e-6)
    assert r.totals["battery_terminal_J"] == pytest.approx(hand, rel=1e-6)
    assert r.totals["brake_J"] == pytest.approx(0.0, abs=1e-6)
    assert r.counts["over_torque_steps"] == 0


def test_standstill_costs_only_auxiliaries():
    pr = preset("thesis")
    v = np.zeros(101)
    r = evaluate(v, None, TS, pr)
    assert r.totals["battery_terminal_J"] == pytest.approx(qss_params_for(pr).auxiliary.power_W * 10.0)
    assert r.totals["motor_loss_J"] == 0.0 and r.totals["drag_J"] == 0.0 and r.totals["rolling_J"] == 0.0


def test_kinetic_energy_of_an_acceleration_is_stored():
    pr = preset("bmw-i3")
    q = qss_params_for(pr)
    v = np.linspace(0, 20, 201)
    r = evaluate(v, None, TS, pr, q)
    p = pr.vehicle
    m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m**2 \
        + q.motor.rotor_inertia_kgm2 * (p.gear_ratio / p.wheel_radius_m) ** 2
    assert r.totals["kinetic_J"] == pytest.approx(0.5 * m_eff * 400, rel=1e-12)
    check_balance(r)


def test_envelope_violations_are_counted_not_clipped():
    pr = preset("thesis")
    v = np.concatenate([np.linspace(0, 30, 31), np.full(20, 30.0)])  # 10 m/s² for 3 s
    r = evaluate(v, None, TS, pr)
    s = r.steps
    over = s["over_torque"]
    assert r.counts["over_torque_steps"] == int(over.sum()) > 0
    assert np.all(np.abs(s["motor_torque_Nm"][over]) > s["motor_torque_limit_Nm"][over])
    # the full demand went through the chain: wheel work equals inertia + road load
    assert r.totals["kinetic_J"] == pytest.approx(0.5 * (pr.vehicle.mass_kg + qss_params_for(pr).motor.rotor_inertia_kgm2
                                                         / pr.vehicle.wheel_radius_m**2) * 900, rel=1e-9)
    assert r.messages and "not clipped" in r.messages[0]
    check_balance(r)


def test_regeneration_limited_by_cap_envelope_and_fade():
    pr = preset("bmw-i3")
    q = qss_params_for(pr)
    v = np.linspace(30, 0, 101)  # 3 m/s² from 30 m/s to rest
    r = evaluate(v, None, TS, pr, q)
    s = r.steps
    cap = q.motor.regen_torque_max_Nm
    assert np.all(s["motor_torque_Nm"] >= -cap - 1e-6 - q.motor.rotor_inertia_kgm2 * 0)  # never beyond the cap
    assert r.totals["brake_J"] > 0 and r.totals["regen_J"] > 0
    slow = s["speed_mean_mps"] < q.motor.regen_fade_zero_mps
    assert slow.any() and np.all(s["motor_power_W"][slow] >= 0)  # no regeneration below the fade speed
    check_balance(r)


def test_battery_charge_power_limits_regeneration():
    pr = preset("thesis")
    q = qss_params_for(pr).with_overrides({"battery": {"charge_power_max_W": 5_000.0}})
    v = np.linspace(25, 5, 81)
    r = evaluate(v, None, TS, pr, q)
    assert np.min(r.steps["battery_power_W"]) >= -5_000.0 - 1e-3
    assert r.totals["brake_J"] > 0
    check_balance(r)


def test_battery_quadratic_soc_and_limits():
    q = BatteryParams()
    P = np.array([0.0, 20e3, -15e3, 60e3, 1e6])
    b = battery_block(P, 1.0, q, initial_soc=0.6)
    ok = ~b.over_power
    assert np.allclose((b.voc_V * b.current_A - b.resistance_ohm * b.current_A**2)[ok], P[ok], rtol=1e-12, atol=1e-9)
    assert b.over_power[-1] and not b.over_power[:-1].any()
    assert b.unmet_power_W[-1] > 0
    cap = q.capacity_Ah * 3600
    assert np.allclose(np.diff(b.soc), -b.current_A[:-1] / cap)
    assert b.over_current[-1]


def test_idle_loss_is_drawn_while_moving():
    pr = preset("thesis")
    base = qss_params_for(pr)
    v = np.full(101, 15.0)
    r0 = evaluate(v, None, TS, pr, base)
    r1 = evaluate(v, None, TS, pr, base.with_overrides({"transmission": {"idle_loss_W": 300.0}}))
    assert r1.totals["transmission_loss_J"] - r0.totals["transmission_loss_J"] == pytest.approx(3000.0, rel=1e-9)


def test_nominal_drag_ignores_the_gap():
    pr = preset("thesis")
    v = np.full(201, 25.0)
    gap = np.full(201, 8.0)
    slip = evaluate(v, gap, TS, pr)
    nominal = evaluate(v, gap, TS, pr, nominal_drag=True)
    alone = evaluate(v, None, TS, pr)
    assert nominal.totals["battery_chem_J"] == pytest.approx(alone.totals["battery_chem_J"], rel=1e-12)
    assert slip.totals["drag_J"] < nominal.totals["drag_J"]
    cd = pr.vehicle.cd0 * (1 - pr.vehicle.cd1_m / (pr.vehicle.cd2_m + 8.0))
    assert slip.totals["drag_J"] / nominal.totals["drag_J"] == pytest.approx(cd / pr.vehicle.cd0, rel=1e-12)


def test_bad_arrays_are_input_errors():
    pr = preset("thesis")
    with pytest.raises(InputError, match=r"speed_mps\[1\]"):
        evaluate([1.0, -1.0, 2.0], None, TS, pr)
    with pytest.raises(InputError, match="gap_m"):
        evaluate([1.0, 1.0, 2.0], [1.0, 2.0], TS, pr)
    with pytest.raises(InputError, match="finite"):
        evaluate([1.0, np.nan, 2.0], None, TS, pr)


def test_map_scaling_preserves_efficiency_and_hits_grid_values():
    m = read_map(QSSParams().motor.map_path())
    pr = preset("thesis")
    motor = ScaledMotor(pr.vehicle, QSSParams().motor, m)
    assert motor.s_torque * motor.s_speed == pytest.approx(60.0 / 12.0, rel=1e-3)  # the thesis's 12 → 60 kW
    i, j = 20, 15
    T_ref, w_ref = m.torque_Nm[i], m.speed_radps[j]
    assert motor.efficiency(T_ref * motor.s_torque, w_ref * motor.s_speed) == pytest.approx(m.efficiency[i, j], rel=1e-9)
    loss = sum(g[i, j] for g in m.groups.values())
    assert motor.loss_W(T_ref * motor.s_torque, w_ref * motor.s_speed) == pytest.approx(loss * 5, rel=1e-3)
    # generating mirrors the loss
    assert motor.loss_W(-T_ref * motor.s_torque, w_ref * motor.s_speed) == pytest.approx(
        motor.loss_W(T_ref * motor.s_torque, w_ref * motor.s_speed))


def test_map_file_errors_name_the_file_and_key(tmp_path):
    src = QSSParams().motor.map_path().read_text().splitlines()
    bad = tmp_path / "nohdr.csv"
    bad.write_text("\n".join(l for l in src if not l.startswith("# torque_max_Nm")))
    with pytest.raises(InputError, match="torque_max_Nm"):
        read_map(bad)
    bad2 = tmp_path / "nocol.csv"
    lines = [l for l in src if l.startswith("#")] + ["torque_Nm,speed_radps,copper_W", "0,0,1"]
    bad2.write_text("\n".join(lines))
    with pytest.raises(InputError, match="iron_W"):
        read_map(bad2)
    with pytest.raises(InputError, match="missing file"):
        read_map(tmp_path / "none.csv")


def test_evaluator_overrides_validate_keys():
    from ecocacc.params import ParameterError

    with pytest.raises(ParameterError, match="evaluator.motor.copper_los"):
        QSSParams().with_overrides({"motor": {"copper_los": 1.0}})
    with pytest.raises(ParameterError, match="evaluator.battery.initial_soc"):
        QSSParams().with_overrides({"battery": {"initial_soc": 1.5}})


def test_collided_gap_is_counted():
    pr = preset("thesis")
    v = np.full(21, 10.0)
    gap = np.linspace(2.0, -2.0, 21)
    r = evaluate(v, gap, TS, pr)
    assert r.counts["nonpositive_gap_steps"] == 10
    assert np.all(np.isfinite(r.steps["cd"]))
    check_balance(r)


def test_stored_map_is_what_the_script_makes():
    import importlib.util

    from .paths import ROOT

    spec = importlib.util.spec_from_file_location("make_motor_map", ROOT / "scripts" / "make_motor_map.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fresh = mod.build()
    stored = read_map(QSSParams().motor.map_path())
    shape = stored.groups["copper_W"].shape
    for g, arr in stored.groups.items():
        new = fresh.sort_values(["torque_Nm", "speed_radps"])[g].to_numpy().reshape(shape)
        assert np.allclose(arr, new, rtol=1e-8, atol=1e-9), g


def test_bilinear_is_scipys_regular_grid_interpolator_to_the_bit():
    """qss/motor.py Bilinear: every value of every loss group of the default map equals scipy's
    RegularGridInterpolator (linear, extrapolating) bit for bit, at grid points, cell edges, inside cells, beyond
    the grid on every side, at zero and at NaN; and at every point a highway1-like speed trace asks for."""
    from scipy.interpolate import RegularGridInterpolator

    from ecocacc.qss.motor import Bilinear, read_map
    from ecocacc.qss.params import MotorParams

    m = read_map(MotorParams().map_path())
    T, W = m.torque_Nm, m.speed_radps
    rng = np.random.default_rng(7)
    t = np.concatenate([T, 0.5 * (T[1:] + T[:-1]), rng.uniform(-0.2 * T[-1], 1.3 * T[-1], 4000), [0.0, -0.0, np.nan,
                        T[-1], T[-1] * (1 + 1e-16), np.nextafter(T[1], 0)]])
    w = rng.permutation(np.resize(np.concatenate([W, rng.uniform(-0.1 * W[-1], 1.2 * W[-1], 3000), [np.nan]]),
                                  len(t)))
    pts = np.stack([np.concatenate([t, rng.permutation(t)]), np.concatenate([w, np.resize(W, len(t))])], axis=-1)
    writeable = {g: a.flags.writeable for g, a in m.groups.items()}
    assert set(writeable.values()) == {True, False}   # both of scipy's ways of weighing a corner are checked
    for g, a in m.groups.items():
        ref = RegularGridInterpolator((T, W), a, method="linear", bounds_error=False, fill_value=None)(pts)
        got = Bilinear(T, W, a)(pts)
        assert got.shape == ref.shape
        np.testing.assert_array_equal(got, ref)   # NaN where scipy gives NaN
        assert np.array_equal(np.signbit(got), np.signbit(ref)), g   # -0.0 too
