"""The plant's drive envelope is what the evaluator's motor can deliver (ecocacc.plant PLANT_ENVELOPE_NOTE)."""

from pathlib import Path

import numpy as np
import pytest

from ecocacc.params import preset
from ecocacc.plant import Plant, TargetMotion
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.qss.envelope import DRIVE_EDGE_GAP_M, PLANT_EDGE_SPEED_STEP_MPS, plant_envelope, plant_step_speed
from ecocacc.vehicle import motor_torque_limit_Nm

TS = 0.1
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _evaluated_steps(pr, plant, v0s, torques, gap0=DRIVE_EDGE_GAP_M):
    """The evaluator's per-step results of one plant step from each start speed (a trace of separate pairs;
    the steps between pairs are discarded). The target moves as the ego would at the worst-case drag, so the
    gap stays ≈ ``gap0`` through the step."""
    p = pr.vehicle
    v0s = np.asarray(v0s, float)
    pairs, gaps = [], []
    for v0, tq in zip(v0s, torques):
        v1_guess = float(plant_step_speed(pr, v0, tq * p.gear_ratio / p.wheel_radius_m, TS))
        r = plant.step(0.0, float(v0), float(tq), 0.0, TargetMotion(gap0, float(v0), v1_guess))
        pairs += [v0, r.speed_mps]
        gaps += [gap0, gap0 + 0.5 * (v0 + v1_guess) * TS - r.pos_m]
    res = evaluate(np.array(pairs), np.array(gaps), TS, pr, qss_params_for(pr))
    return {k: np.asarray(v)[0::2] for k, v in res.steps.items()}, np.array(pairs)


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_at_the_envelope_the_evaluators_motor_is_at_tmax_and_pmax(name):
    """At a knot below base speed the evaluator's motor torque is Tmax, above it Pmax/ω̄ (ω̄ the step's mean
    motor speed), both to 2e-7; the step is not flagged."""
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    corner = p.motor_power_max_W / (p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m)
    v_low, v_high = 10.0, 30.0            # knots (multiples of the 0.25 m/s grid), either side of the corner
    assert v_low < corner < v_high and v_low % PLANT_EDGE_SPEED_STEP_MPS == 0 == v_high % PLANT_EDGE_SPEED_STEP_MPS
    st, v = _evaluated_steps(pr, plant, [v_low, v_high], [plant.torque_limit_Nm(v_low), plant.torque_limit_Nm(v_high)])
    assert not st["over_torque"].any()
    assert st["motor_torque_Nm"][0] == pytest.approx(p.motor_torque_max_Nm, rel=2e-7)
    w_mean = 0.5 * (v[2] + v[3]) * p.gear_ratio / p.wheel_radius_m
    assert st["motor_torque_Nm"][1] == pytest.approx(p.motor_power_max_W / w_mean, rel=2e-7)
    # without the envelope (eq. 4.5's 700 N·m / 250 N·m at the plant) the same step needs 1/η and the rotor's
    # torque more: the issue this envelope fixes
    old = Plant(p, TS)
    st_old, _ = _evaluated_steps(pr, old, [v_low], [old.torque_limit_Nm(v_low)])
    assert st_old["over_torque"][0] and st_old["motor_torque_Nm"][0] > 1.1 * p.motor_torque_max_Nm


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_just_inside_is_accepted_just_outside_is_flagged(name):
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    free = Plant(p, TS)          # eq. 4.5's limit, above the envelope: applies the torque asked for
    knots = np.array([0.0, 5.0, 10.0, 17.0, 25.0, 30.0, 38.0])
    lim = np.array([plant.torque_limit_Nm(v) for v in knots])
    inside, _ = _evaluated_steps(pr, free, knots, lim * (1 - 1e-6))
    outside, _ = _evaluated_steps(pr, free, knots, lim * (1 + 1e-6))
    assert not inside["over_torque"].any()
    assert outside["over_torque"].all()
    # and the plant itself never applies more than its limit
    assert all(plant.saturate(v, 1e6, 0.0)[0] == pytest.approx(li, rel=1e-15) for v, li in zip(knots, lim))


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_between_knots_inside_and_tight(name):
    """At any speed (not the knots) the plant's limit is accepted by the evaluator and gives away < 0.04 % (measured on 4001 speeds: thesis 0.010 %, bmw-i3 0.031 %)."""
    pr = preset(name)
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    rng = np.random.default_rng(7)
    v0 = np.sort(rng.uniform(0.0, 0.97 * p.max_speed_mps, 300))
    lim = np.array([plant.torque_limit_Nm(float(v)) for v in v0])
    st, _ = _evaluated_steps(pr, plant, v0, lim)
    assert not st["over_torque"].any()
    allowed = np.minimum(st["motor_torque_limit_Nm"], p.motor_torque_max_Nm)
    assert np.min(st["motor_torque_Nm"] / allowed) > 1 - 4e-4


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_more_drag_needs_less_torque(name):
    """The envelope is read at a vanishing gap (the largest acceleration of a force): behind a 12 m gap the
    same command needs less torque at the evaluator."""
    pr = preset(name)
    plant = Plant(pr.vehicle, TS, plant_envelope(pr, None, TS))
    v0 = [5.0, 20.0, 35.0]
    lim = [plant.torque_limit_Nm(v) for v in v0]
    near, _ = _evaluated_steps(pr, plant, v0, lim)
    far, _ = _evaluated_steps(pr, plant, v0, lim, gap0=12.0)
    assert np.all(far["motor_torque_Nm"] < near["motor_torque_Nm"])


def test_regeneration_keeps_the_motor_envelope():
    """Regeneration is eq. 4.5's limit (the evaluator flags no braking step); the drive side is the envelope's."""
    pr = preset("thesis")
    p = pr.vehicle
    plant = Plant(p, TS, plant_envelope(pr, None, TS))
    for v in (3.0, 20.0, 36.0):
        w = v * p.gear_ratio / p.wheel_radius_m
        assert plant.regen_limit_Nm(v) == motor_torque_limit_Nm(w, p)
        assert plant.saturate(v, -1e6, 0.0)[0] == -motor_torque_limit_Nm(w, p)
        assert plant.torque_limit_Nm(v) < 0.9 * motor_torque_limit_Nm(w, p)
    assert plant.torque_limit_Nm(p.max_speed_mps * 1.01) == 0.0


def test_envelope_follows_the_scenarios_evaluator():
    """The envelope is the evaluator's with the scenario's parameters: a heavier rotor leaves less for the wheels."""
    pr = preset("thesis")
    q = qss_params_for(pr)
    heavy = q.with_overrides({"motor": {"rotor_inertia_kgm2": 2 * q.motor.rotor_inertia_kgm2}})
    a, b = plant_envelope(pr, q, TS), plant_envelope(pr, heavy, TS)
    assert b.drive_force_N(10.0) < a.drive_force_N(10.0)
    assert plant_envelope(pr, q, TS) is a       # memoised


def _run(config, only):
    from ecocacc.runner import run_scenario
    from ecocacc.scenario import load_scenario

    sc = load_scenario(CONFIGS / config)
    names = [n for n, c in sc.controllers.items() if c.type in only]
    return run_scenario(sc, only=names)


@pytest.mark.parametrize("config", ["highway1.yaml", "highway2.yaml", "urban.yaml", "stopgo.yaml"])
def test_no_baseline_needs_more_torque_than_the_evaluator_has(config):
    """Every baseline of the bundled scenarios (fixed-gap, time-gap, IDM) is plausible at the evaluator's
    motor: highway1's time-gap ACC had 33 steps over it before the plant took the evaluator's envelope."""
    res = _run(config, {"fixed-gap", "time-gap", "idm", "cacc"})
    for name, s in res.summaries.items():
        assert s["qss_over_torque_steps"] == 0, (config, name)
        assert s["qss_over_brake_steps"] == 0, (config, name)


@pytest.mark.slow
@pytest.mark.parametrize("config", ["urban.yaml", "stopgo.yaml"])
def test_eco_cacc_and_optimum_stay_within_the_evaluators_brakes(config):
    """The optimum's final stops needed 8320-8333 N of friction brake against 6000 N before the plant took the
    evaluator's braking edge, and urban's Eco-CACC 6000.001 N while the edge was read at the smallest drag."""
    res = _run(config, {"eco-cacc", "offline-optimal"})
    for name, s in res.summaries.items():
        assert s["qss_over_brake_steps"] == 0, (config, name)
        assert s["qss_over_torque_steps"] == 0, (config, name)


@pytest.mark.slow
@pytest.mark.parametrize("config", ["hwfet.yaml", "udds.yaml", "highway3.yaml", "sudden_brake.yaml"])
def test_no_baseline_over_torque_whole_cycles(config):
    res = _run(config, {"fixed-gap", "time-gap", "idm", "cacc"})
    for name, s in res.summaries.items():
        assert s["qss_over_torque_steps"] == 0, (config, name)
        assert s["qss_over_brake_steps"] == 0, (config, name)


def test_eco_cacc_safety_law_and_monitor_predict_with_the_runs_envelope():
    """The Eco-CACC's own plant models (its safety law's and its emergency monitor's) are built with the
    closed loop's envelope, as the registry builds the controller: at a speed where the evaluator's motor has
    less than eq. 4.5's envelope, they allow what the closed loop's plant allows, not more."""
    from ecocacc.registry import CONTROLLER_TYPES, run_envelope
    from ecocacc.scenario import load_scenario

    sc = load_scenario(CONFIGS / "highway1.yaml")
    name = next(n for n, c in sc.controllers.items() if c.type == "eco-cacc")
    ctrl = CONTROLLER_TYPES["eco-cacc"][1](name, sc.controllers[name], sc.preset, sc.trace, sc)
    run = Plant(sc.preset.vehicle, sc.ts_s, run_envelope(sc.preset, sc))
    bare = Plant(sc.preset.vehicle, sc.ts_s)
    v = 10.0
    assert run.torque_limit_Nm(v) < bare.torque_limit_Nm(v)
    assert ctrl.safe.plant.torque_limit_Nm(v) == run.torque_limit_Nm(v)
    assert ctrl.monitor._plant.torque_limit_Nm(v) == run.torque_limit_Nm(v)


def test_envelope_from_the_cache_is_the_computed_one(tmp_path, monkeypatch):
    """The plant's envelope, stored in the code cache by one process, is read back by the next (memo cleared) as
    the same knots and edges to the bit; with the cache off nothing is stored and it is computed again."""
    import ecocacc.qss.envelope as env_mod

    pr = preset("bmw-i3")
    monkeypatch.setattr(env_mod, "_PLANT_ENVELOPES", {})
    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path))
    a = plant_envelope(pr, None, TS)
    assert len(list(tmp_path.glob("plant_envelope_*.npz"))) == 1
    monkeypatch.setattr(env_mod, "_PLANT_ENVELOPES", {})
    b = plant_envelope(pr, None, TS)
    assert b is not a
    assert (b.speed_mps, b.drive_N, b.brake_N, b.max_speed_mps, b.source) == \
        (a.speed_mps, a.drive_N, a.brake_N, a.max_speed_mps, a.source)
    monkeypatch.setattr(env_mod, "_PLANT_ENVELOPES", {})
    monkeypatch.setenv("ECOCACC_CACHE_DIR", "off")
    c = plant_envelope(pr, None, TS)
    assert c is not a and c.drive_N == a.drive_N
    assert env_mod._envelope_file(("k",), qss_params_for(pr)) is None
