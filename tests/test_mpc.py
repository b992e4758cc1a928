"""Eco-CACC (issue 3): spec, OCP model and cost, terminal costs, slack and fallback policy.

Fast tests; the long closed-loop acceptance runs are in test_mpc_closedloop.py (slow).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ecocacc.control import Observation
from ecocacc.errors import InputError
from ecocacc.forecast import Forecast
from ecocacc.params import preset
from ecocacc.plant import Plant, TargetMotion
from ecocacc.powertrain import motor_power_model_W
from ecocacc.mpc.spec import EcoCACCSpec
from ecocacc.power_models import resolve_power_model
from ecocacc.scenario import load_scenario
from ecocacc.vehicle import motor_speed_radps, road_load_force_N

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("casadi")
from ecocacc.mpc.controller import EcoCACC  # noqa: E402
from ecocacc.mpc.ocp import EcoOcp  # noqa: E402

TS = 0.1
THESIS = preset("thesis")
NO_SLIP = THESIS.vehicle.replace(cd1_m=0.0)


def cruise_forecast(n, v=22.0, gap=12.0):
    vt = np.full(n + 1, v)
    return gap + v * TS * np.arange(n + 1), vt


@pytest.fixture(scope="module")
def plans():
    """The t = 0 plan of the §6.5 scenario for the three terminal-cost variants."""
    out = {}
    for key, tc in (("none", []), ("kinetic", ["kinetic"]), ("both", ["kinetic", "distance"])):
        ocp = EcoOcp(EcoCACCSpec(terminal_costs=tc), NO_SLIP, THESIS.power_model, TS)
        g, vt = cruise_forecast(ocp.N)
        sol = ocp.solve(22.0, g, vt)
        assert sol.success, sol.status
        out[key] = (sol, g - sol.dist_m)
    return out


# ---------------------------------------------------------------- spec / registry
def test_spec_defaults_and_validation():
    s = EcoCACCSpec()
    assert (s.horizon_s, s.dmin_m, s.dmax_m, s.dv_max_mps, s.bk) == (10.0, 2.0, 20.0, 4.0, None)
    assert s.terminal_costs == ["kinetic", "distance"] and s.solver == "rti"
    assert s.power_model == "evaluator" and s.distance_price == "model"
    with pytest.raises(ValueError, match="dmax_m"):
        EcoCACCSpec(dmin_m=5, dmax_m=5)
    with pytest.raises(ValueError, match="twice"):
        EcoCACCSpec(terminal_costs=["kinetic", "kinetic"])
    with pytest.raises(ValueError):
        EcoCACCSpec(bk=1.0)


def _scenario(tmp_path, ctrl: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(f"""name: t
target: {{trace: {ROOT / 'traces' / 'constant_22mps.csv'}}}
baseline: acc
controllers:
  acc: {{type: fixed-gap}}
  eco: {ctrl}
""")
    return path


def test_scenario_rejects_bad_keys(tmp_path):
    with pytest.raises(InputError) as e:
        load_scenario(_scenario(tmp_path, "{type: eco-cacc, solver: snopt}"))
    assert "controllers.eco.solver" in str(e.value) and "snopt" in str(e.value)
    with pytest.raises(InputError) as e:
        load_scenario(_scenario(tmp_path, "{type: eco-cacc, terminal_costs: [speed]}"))
    assert "controllers.eco.terminal_costs" in str(e.value)
    with pytest.raises(InputError) as e:
        load_scenario(_scenario(tmp_path, "{type: eco-cacc, power_model: {b1: 1.0}}"))
    assert "controllers.eco.power_model" in str(e.value)


def test_horizon_must_be_multiple_of_ts(tmp_path):
    from ecocacc.runner import build_controller
    sc = load_scenario(_scenario(tmp_path, "{type: eco-cacc, horizon_s: 1.05}"))
    with pytest.raises(InputError) as e:
        build_controller(sc, "eco")
    assert "controllers.eco.horizon_s" in str(e.value) and "1.05" in str(e.value)


def test_power_model_choices():
    from ecocacc.qss.fit import fitted_power_model

    assert EcoCACCSpec().power_model == "evaluator"
    assert resolve_power_model("thesis", THESIS) == THESIS.power_model
    pm = resolve_power_model(EcoCACCSpec(power_model={"b1": 1.1, "b2": 0.05, "b0p": 300.0}).power_model, THESIS)
    assert (pm.b1, pm.b2, pm.b1p, pm.b0, pm.b0p) == (1.1, 0.05, 0.0, 0.0, 300.0)
    fitted = resolve_power_model(EcoCACCSpec(power_model="fitted").power_model, THESIS)
    assert fitted == fitted_power_model(THESIS)
    assert fitted.b2 < THESIS.power_model.b2  # the evaluator's map is far less lossy than eq. 4.21


def test_casadi_not_loaded_without_mpc():
    code = ("import sys; import ecocacc.scenario, ecocacc.runner, ecocacc.registry, ecocacc.mpc.spec; "
            "print('casadi' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------- OCP model and cost
def test_ocp_model_matches_plant_and_cost_matches_metric():
    """With cd1 = 0 the controller's model is the plant's: the plan replays exactly through the plant,
    and the objective (no terminal cost, no slack) is the metric's energy rule."""
    ocp = EcoOcp(EcoCACCSpec(terminal_costs=[]), NO_SLIP, THESIS.power_model, TS)
    n = ocp.N
    vt = 22.0 + 1.5 * np.sin(np.arange(n + 1) * TS * 0.6)           # a target that varies
    pos = 12.0 + np.concatenate([[0.0], np.cumsum(0.5 * (vt[1:] + vt[:-1]) * TS)])
    sol = ocp.solve(22.0, pos, vt)
    assert sol.success and sol.max_slack < 1e-6
    plant = Plant(NO_SLIP, TS)
    s, v = 0.0, 22.0
    speeds = [v]
    for k in range(n):
        res = plant.step(s, v, sol.torque_Nm[k], sol.brake_N[k], TargetMotion(pos[k], vt[k], vt[k + 1]))
        assert res.torque_Nm == pytest.approx(sol.torque_Nm[k], abs=1e-6)   # inside the envelope
        s, v = res.pos_m, res.speed_mps
        speeds.append(v)
    np.testing.assert_allclose(speeds, sol.speed_mps, atol=2e-5)
    w = motor_speed_radps(sol.speed_mps, NO_SLIP)
    energy = TS * np.sum(motor_power_model_W(sol.torque_Nm, 0.5 * (w[1:] + w[:-1]), THESIS.power_model))
    penalty = 1e6 * (sol.gap_slack_m.sum() + sol.dv_slack_mps.sum())   # interior-point slacks ~1e-8, not 0
    assert sol.cost_J - penalty == pytest.approx(energy, rel=1e-7, abs=1e-3)
    gap = pos - sol.dist_m
    assert gap.min() >= 2.0 - 1e-4 and gap.max() <= 20.0 + 1e-4
    assert np.max(np.abs(vt - sol.speed_mps)) <= 4.0 + 1e-4
    # speed-dependent torque limit T·ω ≤ Pmax holds on the plan
    assert np.max(np.abs(sol.torque_Nm * w[:-1])) <= NO_SLIP.motor_power_max_W * (1 + 1e-6)


@pytest.mark.parametrize("power_model, terminal", [("evaluator", ["kinetic", "distance"]), ("thesis", []),
                                                   ("fitted", ["kinetic"]), ({"b1": 1.1, "b2": 0.05}, ["distance"])])
def test_ocp_stage_function_builds_the_same_nlp(monkeypatch, power_model, terminal):
    """The NLP assembled from the model's stage as one SX function (ocp.STAGE_FUNCTION) is the graph of calling
    the model on every stage, node for node (so the solver computes bit for bit the same)."""
    import casadi as ca

    import ecocacc.mpc.ocp as ocp_mod
    from ecocacc.controller_model import build_controller_model

    spec = EcoCACCSpec(horizon_s=1.0, terminal_costs=terminal, power_model=power_model)
    blobs = []
    for on in (True, False):
        monkeypatch.setattr(ocp_mod, "STAGE_FUNCTION", on)
        model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
        nlp = EcoOcp(spec, model)._warm_args[1]
        blobs.append(ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize())
    assert blobs[0] == blobs[1]


# ---------------------------------------------------------------- terminal costs (thesis §6.5)
def test_plan_without_terminal_costs_slows_and_falls_back_to_dmax(plans):
    sol, gap = plans["none"]
    assert sol.speed_mps[-1] < 22.0 - 2.0          # ends slowing down (19.2 m/s)
    assert gap[-1] == pytest.approx(20.0, abs=0.01)  # ... at dmax


def test_plan_with_kinetic_cost_only_still_falls_back(plans):
    sol, gap = plans["kinetic"]
    none_v = plans["none"][0].speed_mps[-1]
    assert none_v + 1.0 < sol.speed_mps[-1] < 22.0 - 0.3   # much less slowing than without (21.4 m/s)
    assert gap[-1] > 15.0                                 # but still falls back (15.8 m)


def test_plan_with_both_terminal_costs_holds_speed_and_gap(plans):
    sol, gap = plans["both"]
    assert np.max(np.abs(sol.speed_mps - 22.0)) < 0.1
    assert abs(gap[-1] - 12.0) < 0.3
    assert np.max(np.abs(gap - 12.0)) < 0.3
    tc = float(road_load_force_N(22.0, NO_SLIP.cd0, NO_SLIP)) * NO_SLIP.wheel_radius_m
    assert sol.torque_Nm[0] == pytest.approx(tc, abs=0.5)   # first input: the cruise torque


# ---------------------------------------------------------------- slack and fallback policy
def _obs(k, gap, v_ego, vt, fc_gap, fc_v):
    return Observation(k, 0.0, v_ego, gap, vt, Forecast(np.asarray(fc_gap), np.asarray(fc_v)))


def test_slack_only_when_hard_problem_infeasible():
    ctrl = EcoCACC("eco", EcoCACCSpec(), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    g, vt = cruise_forecast(n, gap=12.0)
    cmd = ctrl.step(0.0, _obs(0, 12.0, 22.0, 22.0, g, vt))
    assert cmd.status == "ok" and not cmd.infeasible and not cmd.fallback
    assert cmd.extra["max_slack"] < 1e-6 and cmd.iterations > 0 and cmd.solve_time_s > 0
    assert set(cmd.plan) >= {"t_s", "ego_speed_mps", "gap_m", "motor_torque_Nm"} and len(cmd.plan["t_s"]) == n + 1
    # 1.5 m behind at equal speeds: gap < dmin at the next samples whatever the ego does, but no danger
    ctrl.reset()
    g, vt = cruise_forecast(n, v=22.0, gap=1.5)
    cmd = ctrl.step(0.0, _obs(0, 1.5, 22.0, 22.0, g, vt))
    assert cmd.status == "slack" and cmd.infeasible and not cmd.fallback
    assert cmd.plan["gap_slack_m"][1] == pytest.approx(0.5, abs=0.05)   # violation only as large as needed
    assert cmd.plan["gap_m"][-1] >= 2.0 - 1e-3                           # and back inside by the end
    assert cmd.extra["solver_status"] == "Solve_Succeeded"
    # 1 m behind a target 6 m/s slower: the plan needs slack, and the monitor brakes at full force
    ctrl.reset()
    g, vt = cruise_forecast(n, v=16.0, gap=1.0)
    cmd = ctrl.step(0.0, _obs(0, 1.0, 22.0, 16.0, g, vt))
    assert cmd.status == "emergency" and cmd.infeasible and cmd.fallback
    assert cmd.brake_N == THESIS.vehicle.brake_force_max_N and cmd.torque_Nm == pytest.approx(-700.0)
    assert cmd.plan["gap_slack_m"].max() > 0.5


def test_failed_solve_falls_back_to_plan_then_safety_law(monkeypatch):
    ctrl = EcoCACC("eco", EcoCACCSpec(solver="ipopt"), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    g, vt = cruise_forecast(n)
    first = ctrl.step(0.0, _obs(0, 12.0, 22.0, 22.0, g, vt))
    assert not first.fallback
    real_solve = ctrl.ocp.solve

    def failing(*a, **k):
        sol = real_solve(*a, **k)
        sol.success, sol.status = False, "Maximum_Iterations_Exceeded"
        return sol

    monkeypatch.setattr(ctrl.ocp, "solve", failing)
    cmd = ctrl.step(0.1, _obs(1, 12.0, 22.0, 22.0, g, vt))
    assert cmd.status == "fallback-plan" and cmd.fallback and cmd.infeasible
    assert cmd.torque_Nm == pytest.approx(ctrl._last.torque_Nm[1])
    assert cmd.extra["solver_status"] == "Maximum_Iterations_Exceeded"
    # outside the constraints (gap 1.5 m): the previous plan is not trusted, the safety law brakes
    g1, vt1 = cruise_forecast(n, v=22.0, gap=1.5)
    cmd = ctrl.step(0.2, _obs(2, 1.5, 22.0, 22.0, g1, vt1))
    assert cmd.status == "fallback-safe" and cmd.fallback and cmd.infeasible
    assert cmd.torque_Nm < -100.0 or cmd.brake_N > 0.0


# ---------------------------------------------------------------- short closed loop, every solver
def test_short_closed_loop_every_solver_agrees():
    """5 s behind a 0.5 m/s² ramp with each solver: constraints hold, no fallback, same closed loop."""
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import make_forecast
    from ecocacc.metrics import kinematic_summary
    from ecocacc.traces import trace_from_arrays
    t = np.arange(0, 5.01, 1.0)
    trace = trace_from_arrays(t, 20.0 + 0.5 * t, TS, "ramp")
    runs = {}
    for solver in ("ipopt", "rti", "fatrop", "sqp-ipqp"):
        ctrl = EcoCACC("eco", EcoCACCSpec(solver=solver), THESIS.vehicle, THESIS.power_model, TS)
        traj = simulate(ctrl, trace, THESIS, make_forecast("perfect", trace), 12.0)
        s = kinematic_summary(traj)
        assert s["fallback_steps"] == 0 and s["infeasible_steps"] == 0, solver
        assert 2.0 - 0.01 <= s["min_gap_m"] and s["max_gap_m"] <= 20.0 + 0.01, solver
        assert s["max_abs_dv_mps"] <= 4.0 + 0.01, solver
        assert 0 in traj.plans and np.all(traj.columns["iterations"][:-1] > 0), solver
        assert np.all(traj.columns["solve_time_s"][:-1] > 0), solver
        runs[solver] = (s, traj)
    ref_s, ref = runs["ipopt"]
    assert abs(ref.columns["gap_m"] - 12.0).max() > 0.5     # it does not just copy the target
    for solver, (s, traj) in runs.items():
        assert s["model_energy_kWh"] == pytest.approx(ref_s["model_energy_kWh"], rel=1e-3), solver
        np.testing.assert_allclose(traj.columns["gap_m"], ref.columns["gap_m"], atol=0.01, err_msg=solver)


# ---------------------------------------------------------------- emergency monitor
def test_required_deceleration_analytical():
    from ecocacc.mpc.safety import braking_capacity_mps2, required_deceleration_mps2
    # target braking at 6 m/s² from 20 m/s stops in 33.3 m; ego at 20 m/s, gap 10, margin 1: room 42.33 m
    assert required_deceleration_mps2(10.0, 20.0, 20.0, 6.0, 1.0) == pytest.approx(400.0 / (2 * (9.0 + 400.0 / 12)))
    # target not braking: only the closing speed matters
    assert required_deceleration_mps2(5.0, 22.0, 20.0, 0.0, 1.0) == pytest.approx(4.0 / 8.0)
    assert required_deceleration_mps2(5.0, 20.0, 22.0, 0.0, 1.0) == 0.0
    assert required_deceleration_mps2(0.5, 20.0, 20.0, 6.0, 1.0) > 0       # still finite with a braking target
    assert required_deceleration_mps2(0.5, 22.0, 20.0, 0.0, 1.0) == np.inf
    # capacity of the thesis car at 25 m/s: 6000 N + 700 Nm/0.3 m + rolling, over 1200 kg
    p = THESIS.vehicle
    assert braking_capacity_mps2(25.0, p) == pytest.approx((6000 + 700 / 0.3 + 0.008 * 1200 * 9.81) / 1200)


def test_monitor_triggers_on_hard_braking_only():
    from ecocacc.mpc.safety import EmergencyMonitor
    mon = EmergencyMonitor(THESIS.vehicle, TS, margin_m=1.0)
    # gentle following: target decelerating at 1.5 m/s², 3 m gap, ego 1 m/s faster
    vt = 20.0
    for _ in range(20):
        assert not mon.update(3.0, vt + 1.0, vt)
        vt -= 0.15
    assert mon.last_ratio < 0.45
    # the target brakes at 6 m/s², 7 m ahead, both at 25 m/s: emergency at once
    mon.reset()
    mon.update(7.0, 25.5, 25.0)
    assert mon.update(7.0, 25.5, 24.4)
    torque, brake = mon.command(25.5)
    assert brake == THESIS.vehicle.brake_force_max_N and torque == pytest.approx(-700.0)
    # hysteresis: stays active while the ratio is above `leave`, releases at rest
    assert mon.update(6.9, 24.0, 23.8) == (mon.last_ratio > mon.leave)
    assert not mon.update(5.0, 0.0, 0.0)


def test_solver_error_is_a_failed_solve_not_a_crash():
    ocp = EcoOcp(EcoCACCSpec(), THESIS.vehicle, THESIS.power_model, TS)
    g, vt = cruise_forecast(ocp.N)
    g[5] = np.nan                                        # CasADi rejects NaN bounds
    sol = ocp.solve(22.0, g, vt)
    assert not sol.success and sol.status.startswith("error")


def test_a_failed_cold_start_is_solved_again_with_the_monotone_barrier(monkeypatch):
    """The first step has no plan to hold: when its cold IPOPT solve fails, the same start is solved once more with
    the monotone barrier (ocp.py COLD_RETRY_NOTE) before the safe controller takes over; with that retry failing
    too, the step is the safe controller's. Here the cold solve is made to fail by a 2-iteration limit."""
    from ecocacc.mpc import ocp as ocp_module

    real = ocp_module.solver_options

    def options(fail_retry):
        def so(name, max_iter, warm=True):
            plugin, opts = real(name, max_iter, warm)
            if warm is False or (fail_retry and warm == "cold-retry"):
                opts = {**opts, "ipopt": {**opts["ipopt"], "max_iter": 2}}
            return plugin, opts
        return so

    spec = EcoCACCSpec(power_model="thesis")
    n = round(spec.horizon_s / TS)
    g, vt = cruise_forecast(n, gap=12.0)
    statuses = {}
    for fail_retry in (False, True):
        monkeypatch.setattr(ocp_module, "solver_options", options(fail_retry))
        ctrl = EcoCACC("eco", spec, THESIS.vehicle, THESIS.power_model, TS)
        cmd = ctrl.step(0.0, _obs(0, 12.0, 22.0, 22.0, g, vt))
        statuses[fail_retry] = (cmd.status, cmd.iterations)
    assert statuses[False][0] == "ok" and statuses[False][1] > 2, statuses     # solved by the retry
    assert statuses[True][0] == "fallback-safe", statuses
