"""The controller model (issue 8): fidelity of the evaluator-consistent power model, dynamics, split, prices."""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.params import preset
from ecocacc.plant import Plant, TargetMotion
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.scenario import load_scenario

from .paths import CONFIGS

pytest.importorskip("casadi")
from ecocacc.controller_model import EvaluatorModel, build_controller_model  # noqa: E402

TS = 0.1
CYCLES = ("urban", "udds", "highway1", "highway2", "hwfet", "stopgo")


def _follower(v_target: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth follower: the target's speed averaged over ``window_s`` (centred), its gap from 12 m."""
    n = max(int(round(window_s / TS)), 1)
    k = np.ones(n) / n
    pad = np.concatenate([np.full(n, v_target[0]), v_target, np.full(n, v_target[-1])])
    v = np.convolve(pad, k, mode="same")[n:-n]
    gap = 12.0 + np.concatenate([[0.0], np.cumsum(0.5 * ((v_target - v)[1:] + (v_target - v)[:-1]) * TS)])
    return np.maximum(v, 0.0), np.clip(gap, 0.5, None)


@pytest.mark.parametrize("vehicle", ["thesis", "bmw-i3"])
def test_evaluator_model_energy_within_2_percent_on_every_bundled_cycle(vehicle, capsys):
    """Per bundled scenario: the 12 m follower of the target (the ACC's trajectory) and a smooth
    follower (3 s moving average, gap 2-25 m); controller-model energy vs the evaluator's."""
    pr = preset(vehicle)
    model = build_controller_model(pr, "evaluator", TS, 2.0, 20.0)
    rows = []
    for name in CYCLES:
        sc = load_scenario(CONFIGS / f"{name}.yaml")
        vt = sc.trace.speed_mps
        for kind, (v, g) in (("acc", (vt, np.full(len(vt), 12.0))), ("smooth", _follower(vt, 3.0))):
            e_eval = evaluate(v, g, TS, pr).totals["battery_chem_J"]
            e_model = float(np.sum(model.trajectory_energy_J({"ego_speed_mps": v, "gap_m": g})))
            rel = (e_model - e_eval) / abs(e_eval)
            rows.append((name, kind, e_eval / 3600, e_model / 3600, 100 * rel))
    with capsys.disabled():
        print(f"\n{vehicle}: scenario, trajectory, evaluator Wh, model Wh, error %")
        for r in rows:
            print(f"  {r[0]:9s} {r[1]:7s} {r[2]:9.2f} {r[3]:9.2f} {r[4]:+7.3f}")
    worst = max(abs(r[4]) for r in rows)
    assert worst <= 2.0, rows


def test_step_is_the_plant_and_command_splits_at_the_regeneration_edge():
    pr = preset("thesis")
    model = build_controller_model(pr, "evaluator", TS, 2.0, 20.0)
    assert isinstance(model, EvaluatorModel) and model.nu == 1 and model.input_names == ("wheel_force_N",)
    plant = Plant(pr.vehicle, TS)
    rng = np.random.default_rng(3)
    for _ in range(20):
        v = rng.uniform(2.0, 30.0)
        f = rng.uniform(-5000.0, 2000.0)
        torque, brake = model.command(np.array([v, 0.0]), np.array([f]))
        edge = float(model.regen_edge_N(v))
        # motor first, down to the evaluator's regeneration edge; the brake takes the rest
        assert torque * pr.vehicle.gear_ratio / pr.vehicle.wheel_radius_m - brake == pytest.approx(f, abs=1e-9)
        assert (brake == 0.0) == (f >= edge)
        g0, vt0, vt1 = rng.uniform(3.0, 18.0), v + rng.uniform(-1, 1), v + rng.uniform(-1, 1)
        x1 = model.step(np.array([v, 0.0]), np.array([f]), np.array([g0, vt0, vt1]))
        res = plant.step(0.0, v, torque, brake, TargetMotion(g0, vt0, vt1))
        if res.speed_mps > 0.0 and res.torque_Nm == pytest.approx(torque):
            # the same eq. 4.11 with the nonlinear cd(d); the model's rolling resistance is tanh-smoothed
            assert x1[0] == pytest.approx(res.speed_mps, abs=1e-6) and x1[1] == pytest.approx(res.pos_m, abs=1e-6)


def test_regeneration_edge_reads_the_evaluators_envelope():
    pr = preset("bmw-i3")
    model = build_controller_model(pr, "evaluator", TS, 2.0, 20.0)
    q = qss_params_for(pr)
    # no regeneration below the fade speed; near the cap (83.5 Nm shaft) above it
    assert model.regen_edge_N(0.3) == pytest.approx(0.0, abs=1e-6)
    cap_wheel = q.motor.regen_torque_max_Nm * pr.vehicle.gear_ratio / pr.vehicle.transmission_efficiency \
        / pr.vehicle.wheel_radius_m
    assert model.regen_edge_N(10.0) == pytest.approx(-cap_wheel, rel=0.03)


@pytest.mark.parametrize("power_model", ["evaluator", "thesis"])
def test_derived_terminal_prices_make_a_cruise_an_equilibrium(power_model):
    """§6.5 setup (22 m/s, 12 m, no slipstream): with bk and the distance price derived from the power model,
    the plan holds speed and gap exactly, for the evaluator and for the thesis power model alike."""
    from ecocacc.mpc.ocp import EcoOcp
    from ecocacc.mpc.spec import EcoCACCSpec

    pr = preset("thesis")
    pr = pr.replace(vehicle=pr.vehicle.replace(cd1_m=0.0))
    model = build_controller_model(pr, power_model, TS, 2.0, 20.0)
    ocp = EcoOcp(EcoCACCSpec(power_model=power_model), model)
    n = ocp.N
    vt = np.full(n + 1, 22.0)
    g = 12.0 + 22.0 * TS * np.arange(n + 1)
    sol = ocp.solve(22.0, g, vt)
    assert sol.success, sol.status
    assert np.max(np.abs(sol.speed_mps - 22.0)) < 0.01
    assert np.max(np.abs(g - sol.dist_m - 12.0)) < 0.01
    assert 1.0 < model.kinetic_price(22.0) < 1.5


def test_thesis_model_reproduces_eq_4_19():
    pr = preset("thesis")
    model = build_controller_model(pr, "thesis", TS, 2.0, 20.0)
    cols = {"ego_speed_mps": np.array([10.0, 10.5, 11.0]), "motor_torque_Nm": np.array([100.0, -50.0, np.nan])}
    w = np.array([10.0, 10.5, 11.0]) / 0.3
    wm = 0.5 * (w[1:] + w[:-1])
    expected = TS * (1.005 * np.array([100.0, -50.0]) * wm + 0.18 * np.array([100.0, -50.0]) ** 2)
    np.testing.assert_allclose(model.trajectory_energy_J(cols), expected, rtol=1e-12)


def test_one_preset_registry_and_no_silent_inheritance():
    from ecocacc.params import ParameterError, vehicle_from_spec

    assert preset("bmw-i3").evaluator == "bmw-i3" and preset("thesis").evaluator == "thesis"
    assert qss_params_for(preset("bmw-i3")).motor.regen_torque_max_Nm == 83.5
    # a custom vehicle must name its base preset; it then takes that preset's evaluator explicitly
    with pytest.raises(ParameterError) as e:
        vehicle_from_spec({"name": "mycar", "mass_kg": 1800})
    assert e.value.key == "vehicle.preset" and "mycar" in str(e.value)
    custom = vehicle_from_spec({"preset": "bmw-i3", "name": "mycar", "mass_kg": 1800})
    assert custom.vehicle.name == "mycar" and custom.evaluator == "bmw-i3"
    assert qss_params_for(custom) == qss_params_for(preset("bmw-i3"))
    with pytest.raises(ParameterError):
        qss_params_for("mycar")


@pytest.mark.parametrize("v0, gap", [(1.1505710100002406, 8.463959160541329), (1.0188870069108953, 7.16298254106438)])
def test_ipopt_converges_creeping_towards_a_stopped_target(v0, gap):
    """Urban (UDDS 340-630 s), 90-96 s: the ego creeps at ~1 m/s towards a stopped target. With the
    evaluator power model clipped at v̄ = 1 mm/s the cold IPOPT solve (the RTI's fallback) stalled
    on a stationarity residual ~0.1 at the stop (the kink sat where v = 0 is active) and hit
    max_iter; the states are two of those failing steps."""
    from ecocacc.mpc.ocp import EcoOcp
    from ecocacc.mpc.spec import EcoCACCSpec

    spec = EcoCACCSpec()
    model = build_controller_model(preset("thesis"), "evaluator", TS, spec.dmin_m, spec.dmax_m)
    ocp = EcoOcp(spec, model)
    n = ocp.N
    sol = ocp.solve(v0, np.full(n + 1, gap), np.zeros(n + 1))
    assert sol.success, (sol.status, sol.iterations)
    assert sol.iterations < spec.max_iter
    gaps = gap - sol.dist_m
    assert gaps.min() >= spec.dmin_m - 1e-3
    assert sol.speed_mps.min() >= -1e-6
    assert sol.speed_mps[-1] < 1e-2          # it stops behind the stopped target


def test_evaluator_power_is_smooth_through_standstill():
    """P(v̄, F) has a continuous slope through v̄ = 0 (even in v̄, slope 0 at rest) and meets the
    standstill power. The clip at 1 mm/s had slope 0 below and ~600-1400 W/(m/s) just above."""
    model = build_controller_model(preset("thesis"), "evaluator", TS, 2.0, 20.0)
    d = 1e-3
    for f in (-500.0, 0.0, 200.0):
        slopes = [(float(model.power_W(v + d, f)) - float(model.power_W(v, f))) / d for v in (0.0, d, 2 * d)]
        assert max(abs(s) for s in slopes[:2]) < 100.0, slopes        # W per m/s: no step in slope
        assert slopes[0] < slopes[1] < slopes[2]                       # and it grows continuously
        assert float(model.power_W(-d, f)) == pytest.approx(float(model.power_W(d, f)), abs=1e-9)
    # at rest with no force: the evaluator's standstill power (auxiliaries only, inverter off)
    assert float(model.power_W(0.0, 0.0)) == pytest.approx(float(model._P[0][np.argmin(np.abs(model._fk))]), rel=0.02)


def test_evaluator_surface_from_the_cache_is_the_computed_one(tmp_path, monkeypatch):
    """The smoothed evaluator surface and its B-spline, stored in the code cache by one build, are read back
    by the next (another process's) build as the same arrays and a B-spline giving the same values to the
    bit; with the cache off nothing is stored."""
    import casadi as ca

    import ecocacc.controller_model as cm

    pr = preset("thesis")
    monkeypatch.setattr(cm, "_TABLES", {})
    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path))
    vg, fk, P, edge, spline, _, drive = cm._evaluator_surface(pr, None)
    assert len(list(tmp_path.glob("evaluator_surface_*.npz"))) == 1
    monkeypatch.setattr(cm, "_TABLES", {})
    vg2, fk2, P2, edge2, spline2, _, drive2 = cm._evaluator_surface(pr, None)
    assert spline2 is not spline and drive2 == drive
    for a, b in ((vg, vg2), (fk, fk2), (P, P2), (edge, edge2)):
        assert np.array_equal(a, b)
    rng = np.random.default_rng(0)
    X = np.vstack([rng.uniform(0.0, vg[-1], 500), rng.uniform(fk[0], fk[-1], 500)])
    assert np.array_equal(np.array(spline(X)), np.array(spline2(X)))
    x = ca.SX.sym("x", 2)
    d1, d2 = (ca.Function("d", [x], [ca.hessian(s(x), x)[0]])(X[:, 3]) for s in (spline, spline2))
    assert np.array_equal(np.array(d1), np.array(d2))
    monkeypatch.setattr(cm, "_TABLES", {})
    monkeypatch.setenv("ECOCACC_CACHE_DIR", "off")
    assert cm._surface_file("k", qss_params_for(pr)) is None
