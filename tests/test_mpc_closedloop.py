"""Eco-CACC closed-loop acceptance runs (issue 3). Slow: minutes each on two cores (runs shared via conftest).

    python -m pytest -q -m slow tests/test_mpc_closedloop.py
"""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.metrics import kinematic_summary

pytest.importorskip("casadi")
pytestmark = pytest.mark.slow


@pytest.mark.parametrize("cycle", ["hwfet", "udds"])
def test_cycle_acceptance(cycle, bundled_runs):
    res = bundled_runs(cycle)
    sc = res.scenario
    traj = res.trajectories["eco"]
    c = traj.columns
    spec = sc.controllers["eco"]
    s = kinematic_summary(traj)
    dv = c["target_speed_mps"] - c["ego_speed_mps"]
    assert np.all(c["gap_m"] >= spec.dmin_m - 0.01) and np.all(c["gap_m"] <= spec.dmax_m + 0.01)
    assert np.max(np.abs(dv)) <= spec.dv_max_mps + 0.01
    assert not s["collision"]
    # the evaluator confirms the saving (equal end state)
    assert res.summaries["eco"]["savings_corrected_pct"] > 0


# Issue 8's acceptance goal: fallback < 0.5 % of steps. The fallbacks were coasting steps near zero
# wheel force: the RTI check failed, then a cold-started IPOPT hit its iteration limit at the evaluator
# model's motoring/generating switch and the previous plan was replayed (highway2 31 of 1650, urban 22
# of 2900, hwfet 70 of 7650, udds 115 of 13690). IPOPT now starts from the RTI's shifted plan and the
# RTI resumes after a failed IPOPT (mpc/controller.py `_rti_guess`); measured at the commit of this
# test: highway2 0, urban 2, hwfet 0, udds 1 (mpc/README.md).
@pytest.mark.parametrize("cycle", ["highway1", "highway2", "urban", "hwfet", "udds"])
def test_cycle_fallback_goal(cycle, bundled_runs):
    s = kinematic_summary(bundled_runs(cycle).trajectories["eco"])
    assert s["fallback_steps"] < 0.005 * s["steps"], s["fallback_steps"]


def test_sudden_brake_without_warning_no_collision(bundled_runs):
    res = bundled_runs("sudden_brake")
    sc = res.scenario
    assert sc.spec.forecast.type == "constant-speed"
    traj = res.trajectories["eco"]
    s = kinematic_summary(traj)
    assert traj.steps == sc.trace.steps                   # the run completed
    assert np.all(traj.columns["gap_m"] > 0.0) and not s["collision"]
    assert s["final_speed_mps"] == pytest.approx(0.0, abs=1e-6)
    handled = s["fallback_steps"] + s["infeasible_steps"]
    assert handled > 0                                    # the wrong forecast was noticed and counted
    status = traj.columns["command_source"][:-1]
    assert np.sum(status == "emergency") == np.sum(traj.columns["fallback"][:-1] & (status == "emergency"))


def test_terminal_costs_closed_loop(bundled_runs):
    res = bundled_runs("terminal_costs")
    gap = {n: t.columns["gap_m"] for n, t in res.trajectories.items()}
    speed = {n: t.columns["ego_speed_mps"] for n, t in res.trajectories.items()}
    assert np.max(np.abs(gap["eco_both"] - 12.0)) < 0.1 and np.max(np.abs(speed["eco_both"] - 22.0)) < 0.05
    assert gap["eco_kinetic"][-1] == pytest.approx(20.0, abs=0.05)    # falls back to dmax and stays
    for name in ("eco_none", "eco_kinetic", "eco_both"):
        plan = res.trajectories[name].plans[0]
        assert len(plan["t_s"]) == 101
    none_plan = res.trajectories["eco_none"].plans[0]
    assert none_plan["gap_m"][-1] == pytest.approx(20.0, abs=0.01)
    assert none_plan["ego_speed_mps"][-1] < 20.0
