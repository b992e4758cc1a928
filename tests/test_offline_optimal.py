"""``offline-optimal``: the full-information optimum through the plant."""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.acc.fixed_gap import FixedGapACC, FixedGapSpec
from ecocacc.closedloop import simulate
from ecocacc.errors import InputError
from ecocacc.forecast import PerfectForecast
from ecocacc.metrics import kinematic_summary, model_energy_J
from ecocacc.optimum.controller import OfflineOptimal, OfflineOptimalSpec
from ecocacc.params import preset
from ecocacc.scenario import load_scenario
from ecocacc.traces import trace_from_arrays

from .paths import CONFIGS, trace_csv


@pytest.fixture(scope="module")
def stop_and_go():
    """60 s: accelerate to 15 m/s, cruise, brake to rest, stand, pull away again."""
    t = [0, 10, 25, 35, 42, 50, 60]
    v = [0, 15, 15, 0, 0, 10, 10]
    return trace_from_arrays(t, v, 0.1)


@pytest.fixture(scope="module")
def runs(stop_and_go):
    pr = preset("thesis")
    fc = PerfectForecast(stop_and_go)
    acc = simulate(FixedGapACC("acc", FixedGapSpec(), pr.vehicle, 0.1), stop_and_go, pr, fc, 12.0)
    c = acc.columns
    # as the runner does (optimum.controller.baseline_run): start from the baseline, end in its state
    guess = {"speed_mps": c["ego_speed_mps"], "gap_m": c["gap_m"], "torque_Nm": c["motor_torque_Nm"][:-1],
             "brake_N": c["brake_force_N"][:-1]}
    ctrl = OfflineOptimal("optimal", OfflineOptimalSpec(), pr, stop_and_go, 0.1, guess=guess,
                          end_state=(float(c["ego_speed_mps"][-1]), float(c["gap_m"][-1])))
    opt = simulate(ctrl, stop_and_go, pr, fc, 12.0)
    return acc, opt, ctrl


def test_constraints_hold_in_closed_loop(runs):
    _, opt, ctrl = runs
    assert ctrl.plan.success, ctrl.plan.message
    c = opt.columns
    s = kinematic_summary(opt)
    assert 2.0 <= s["min_gap_m"] and s["max_gap_m"] <= 20.0
    assert s["max_abs_dv_mps"] <= 4.0
    assert np.all(c["ego_speed_mps"] >= 0)
    assert s["fallback_steps"] == 0 and s["infeasible_steps"] == 0
    assert c["command_source"][0] == "ok" and c["solver_status"][0] == "Solve_Succeeded"
    lim = 700.0
    assert np.all(np.abs(c["motor_torque_Nm"][:-1]) <= lim + 1e-9)
    assert np.all(np.abs(c["motor_torque_Nm"][:-1] * c["ego_speed_mps"][:-1] / 0.3) <= 60_000 * (1 + 1e-6))


def test_tracks_its_plan_and_energy_matches(runs):
    _, opt, ctrl = runs
    c = opt.columns
    plan_pos = ctrl.plan_pos_m
    lag = plan_pos - c["ego_pos_m"]
    err = np.abs(lag)
    # The plan pulls away from rest on its drive edge F_max (the evaluator's, and so the plant's: no reserve
    # left), and its model's smoothed rolling resistance (tanh(v/0.1 m/s)) promises ~36 N more than the plant's
    # static one gives in the first steps: the ego lags the plan there (measured 19.3 mm at 6.4 s, with 67
    # steps at the plant's drive limit), never leads it (the gap only grows), and catches up once the plan
    # leaves the edge. Everywhere else well inside the plan's 5 mm tracking margin (measured: 0.06 mm).
    at_limit = np.flatnonzero(c["commanded_torque_Nm"][:-1] > c["motor_torque_Nm"][:-1] + 1e-9)
    assert lag.min() > -1e-3, f"ahead of the plan by {-lag.min():.5f} m"
    assert at_limit.size and at_limit[-1] < 100, at_limit        # only the start from rest
    assert err.max() < 0.025, f"largest tracking error {err.max():.5f} m"
    assert err[at_limit[-1] + 20:].max() < 1e-3, f"tracking error after the start {err[at_limit[-1] + 20:].max():.5f} m"
    e_cl = model_energy_J(opt, ctrl.model)
    assert abs(e_cl - ctrl.plan.cost_J) < 0.005 * abs(ctrl.plan.cost_J) + 2e3, (e_cl, ctrl.plan.cost_J)


def test_beats_the_acc(runs):
    from ecocacc.qss import evaluate

    acc, opt, ctrl = runs
    assert model_energy_J(opt, ctrl.model) < model_energy_J(acc, ctrl.model)
    # ends in the ACC's state, and the evaluator confirms the saving
    assert opt.columns["gap_m"][-1] == pytest.approx(acc.columns["gap_m"][-1], abs=0.01)
    assert opt.columns["ego_speed_mps"][-1] == pytest.approx(acc.columns["ego_speed_mps"][-1], abs=0.01)
    e = {n: evaluate(t.columns["ego_speed_mps"], t.columns["gap_m"], 0.1, preset("thesis")).totals["battery_chem_J"]
         for n, t in (("acc", acc), ("opt", opt))}
    assert e["opt"] < 0.95 * e["acc"]


def test_plan_speeds_are_never_negative_and_evaluate(runs):
    """IPOPT may end a hair outside its bounds (−3e-38 m/s at stopgo's standstill start, where the evaluator
    refused the plan): the plan's speeds are clipped at 0, so the plan itself can be evaluated."""
    from ecocacc.qss import evaluate

    _, _, ctrl = runs
    plan = ctrl.plan
    assert plan.speed_mps.min() >= 0.0 and plan.speed_mps[0] == 0.0
    e = evaluate(plan.speed_mps, plan.gap_m, 0.1, preset("thesis"))
    assert e.totals["battery_chem_J"] > 0


def test_iteration_callback_stops_quietly_when_ctrl_c_lands_inside_it(monkeypatch):
    """A SIGINT whose KeyboardInterrupt is raised inside the IPOPT callback (CI: while CasADi converted an
    argument) stops the solve (returns 1) instead of escaping into CasADi, which printed a traceback."""
    import casadi as ca

    from ecocacc import interrupt
    from ecocacc.optimum.nlp import _IterationMonitor

    def report(it, infeasibility):
        interrupt.request()
        raise KeyboardInterrupt

    monkeypatch.setattr(interrupt, "_requested", False)
    cb = _IterationMonitor(2, 1, np.zeros(1), np.ones(1), report)
    args = {n: ca.DM.zeros(cb.sparsity_in(i)) for i, n in enumerate(ca.nlpsol_out())}
    assert float(cb(**args)["ret"]) == 1.0
    monkeypatch.setattr(interrupt, "_requested", False)

    def broken(it, infeasibility):
        raise ValueError("a real bug is not swallowed")

    cb2 = _IterationMonitor(2, 1, np.zeros(1), np.ones(1), broken)
    with pytest.raises(RuntimeError, match="a real bug"):
        cb2(**args)


def test_solver_failure_falls_back_without_crashing(stop_and_go):
    pr = preset("thesis")
    ctrl = OfflineOptimal("optimal", OfflineOptimalSpec(max_iter=10), pr, stop_and_go, 0.1)
    traj = simulate(ctrl, stop_and_go, pr, PerfectForecast(stop_and_go), 12.0)
    s = kinematic_summary(traj)
    assert not ctrl.plan.success
    assert s["fallback_steps"] == traj.steps
    st = traj.columns["command_source"]
    assert set(st[:-1]) == {"fallback-safe"}
    assert "Succeeded" not in traj.columns["solver_status"][0] and traj.columns["solver_status"][0]
    assert s["min_gap_m"] > 0


def test_nlp_reports_iterations_and_progress_lines(stop_and_go):
    """Issue 10 item 7: every NLP iteration reaches the reporter (count, infeasibility), and
    off a terminal the progress reporter prints a first and a last status line."""
    import io

    from ecocacc.cli.progress import Progress

    pr = preset("thesis")
    seen = []
    from ecocacc.controller_model import build_controller_model
    from ecocacc.optimum.nlp import solve_full_info

    model = build_controller_model(pr, "evaluator", 0.1, 2.0, 20.0)
    tr = stop_and_go
    plan = solve_full_info(model, tr.pos_m + 12.0, tr.speed_mps, 0.0, 12.0, 4.0, 0.05, 0.02, 1e6, 1e6,
                           max_iter=15, on_iteration=lambda it, inf, phase: seen.append((it, inf)))
    assert [it for it, _ in seen] == list(range(len(seen))) and len(seen) == plan.iterations + 1
    assert all(np.isfinite(inf) and inf >= 0 for _, inf in seen)
    assert seen[0][1] > seen[-1][1] or seen[-1][1] < 1e-6  # the guess is not feasible; iterations improve it
    buf = io.StringIO()
    ctrl = OfflineOptimal("optimal", OfflineOptimalSpec(max_iter=12), pr, tr, 0.1)
    with Progress("t", {"optimal": tr.steps}, stream=buf, tty=False, min_steps=0) as bar:
        bar.start("optimal")
        simulate(ctrl, tr, pr, PerfectForecast(tr), 12.0, progress=bar.update)
    lines = buf.getvalue().splitlines()
    assert "t/optimal: solving the whole-trace NLP (600 intervals, ipopt)" in lines, lines
    assert any(ln.startswith("t/optimal: NLP ") and "12 iterations" in ln for ln in lines), lines


def _nlp_args(tr) -> tuple:
    from ecocacc.controller_model import build_controller_model

    model = build_controller_model(preset("thesis"), "evaluator", 0.1, 2.0, 20.0)
    return model, tr.pos_m + 12.0, tr.speed_mps, 0.0, 12.0, 4.0, 0.005, 0.02, 1e6, 1e6


def _nlp(tr, **kw):
    from ecocacc.optimum.nlp import solve_full_info

    return solve_full_info(*_nlp_args(tr), end_state=(10.0, 12.0), **kw)


def test_windows_then_whole_trace_reach_the_direct_optimum(stop_and_go):
    """Long traces are solved in overlapping windows first (here 36 s windows on 60 s), each started from
    and ending in the states of the same NLP on a 10× coarser grid; the whole-trace NLP from the stitched
    plan ends at least as low as one direct solve. The NLP is not convex: the windows started from the
    ACC's run instead (the method before the coarse grid) take more iterations and land 0.70 % higher
    (measured: 113 against 140 window iterations; 260.07 kJ, the direct solve's optimum, against 261.90)."""
    direct = _nlp(stop_and_go, window_s=None)
    win = _nlp(stop_and_go, window_s=36.0, stride_s=24.0, direct_up_to_s=0.0)
    assert direct.success and win.success, (direct.message, win.message)
    assert win.extra["windows"] == 2 and win.extra["windows_ok"]  # starting at 0 and 24 s
    assert win.extra["coarse_ok"] and win.extra["coarse_iterations"] > 0
    assert win.iterations < direct.iterations
    assert win.cost_J <= direct.cost_J * (1 + 1e-6)
    assert win.speed_mps[-1] == pytest.approx(10.0, abs=1e-6) and win.gap_m[-1] == pytest.approx(12.0, abs=1e-6)
    base = _nlp(stop_and_go, window_s=36.0, stride_s=24.0, direct_up_to_s=0.0, coarse_factor=None)
    assert base.success and "coarse_iterations" not in base.extra
    assert win.extra["window_iterations"] < base.extra["window_iterations"]
    assert win.cost_J < base.cost_J * (1 - 1e-3)
    # started from the windows' multipliers or from their primal plan alone, the whole-trace solve reaches the
    # same plan (19 and 18 iterations)
    primal = _nlp(stop_and_go, window_s=36.0, stride_s=24.0, direct_up_to_s=0.0, warm_duals=False)
    assert primal.success and primal.cost_J == pytest.approx(win.cost_J, rel=1e-6)


def test_long_trace_warm_start_reaches_the_same_plan(stop_and_go, monkeypatch):
    """The whole-trace solve of a long trace (``WHOLE_TRACE_LARGE_MIN`` intervals and more) starts at
    μ = 1e-7 with pushes of 1e-6 and MUMPS's AMD ordering, a shorter one at μ = 1e-5 with pushes of 1e-5:
    from the same stitched windows both reach the same plan and end-state prices."""
    from ecocacc.optimum import nlp

    kw = {"window_s": 36.0, "stride_s": 24.0, "direct_up_to_s": 0.0}
    small = _nlp(stop_and_go, **kw)
    # the fine whole trace's 600 intervals only: the coarse grid's whole trace (60) keeps its start, so the
    # windows start from the same coarse plan
    monkeypatch.setattr(nlp, "WHOLE_TRACE_LARGE_MIN", stop_and_go.steps)
    large = _nlp(stop_and_go, **kw)
    assert small.success and large.success and large.status == "Solve_Succeeded", large.message
    assert large.extra["window_iterations"] == small.extra["window_iterations"]   # the same windows
    assert large.max_slack < 1e-6
    assert large.cost_J == pytest.approx(small.cost_J, rel=1e-7)
    for k in ("end_gap_price_J_per_m", "end_speed_price_J_per_mps"):
        assert large.extra[k] == pytest.approx(small.extra[k], rel=1e-4, abs=1e-3)


def test_window_chains_are_independent_and_the_first_is_the_single_chain(stop_and_go):
    """The windows run in two chains (WINDOWS_NOTE): the second chain's first window starts on the coarse plan,
    so the chains do not depend on one another. Solved in a forked worker or one after the other here, the
    same windows and plan to the bit; the first chain's windows are the single chain's (main's method)."""
    kw = {"window_s": 15.0, "stride_s": 10.0, "direct_up_to_s": 0.0}
    par = _nlp(stop_and_go, **kw)
    seq = _nlp(stop_and_go, window_workers=1, **kw)
    one = _nlp(stop_and_go, window_chains=1, **kw)
    assert par.success and seq.success and one.success
    assert par.extra["windows"] == 6 and par.extra["window_chains"] == 2 and one.extra["window_chains"] == 1
    assert par.extra["window_iterations_each"] == seq.extra["window_iterations_each"]
    assert par.cost_J == seq.cost_J and np.array_equal(par.speed_mps, seq.speed_mps)
    assert par.extra["window_iterations_each"][:3] == one.extra["window_iterations_each"][:3]
    assert par.cost_J == pytest.approx(one.cost_J, rel=1e-4)   # the same local optimum, or one close by


def test_a_failed_coarse_grid_leaves_the_windows_on_the_guess(monkeypatch):
    """If the coarse-grid NLP does not converge, the windows start from the guess as without it: the same
    windows, iterations and plan as ``coarse_factor=None``."""
    from ecocacc.optimum import nlp
    from ecocacc.traces import trace_from_arrays

    tr = trace_from_arrays([0, 8, 20], [0, 10, 10], 0.1)
    kw = {"window_s": 8.0, "stride_s": 6.0, "direct_up_to_s": 0.0}
    ref = _nlp(tr, coarse_factor=None, **kw)
    ok = _nlp(tr, **kw)
    assert ok.extra["coarse_ok"] and ok.extra["coarse_iterations"] > 0
    real = nlp.solve_full_info

    def failing_coarse(model, *a, **k):
        if k.get("coarse_factor", "") is None and model.ts_s > 0.5:   # the coarse grid's solve: one iteration
            k["solver_options"] = {"max_iter": 1}
        return real(model, *a, **k)

    monkeypatch.setattr(nlp, "solve_full_info", failing_coarse)
    plan = nlp.solve_full_info(*_nlp_args(tr), end_state=(10.0, 12.0), **kw)
    assert plan.extra["coarse_ok"] is False and plan.extra["windows_ok"]
    assert plan.extra["window_iterations"] == ref.extra["window_iterations"]
    assert plan.iterations == ref.iterations and plan.cost_J == pytest.approx(ref.cost_J, rel=1e-12)


def test_a_guess_ending_elsewhere_is_moved_onto_the_end_state_without_breaking_its_motion():
    """A guess that ends 10 m closer than the pinned end gap (the Eco-CACC behind a stopping target, the
    end state the ACC's) is shifted back over its last stretch of road: it then ends at the end gap, its
    start is untouched, its speeds stay ≥ 0 and are the time derivative of its shifted positions."""
    from ecocacc.optimum.nlp import _blend_to_end_state

    h = 0.1
    t = np.arange(0.0, 60.0 + h / 2, h)
    vt = np.clip(15.0 - np.maximum(t - 40.0, 0.0), 0.0, None)       # cruise, then brake to a stop at 55 s
    P = 12.0 + np.concatenate([[0.0], np.cumsum(0.5 * (vt[1:] + vt[:-1]) * h)])
    vg, dg = vt.copy(), np.full_like(t, 2.0)                         # the guess: 2 m behind, same speed
    _blend_to_end_state(P, vg, dg, (0.0, 12.0))
    assert dg[-1] == pytest.approx(12.0, abs=1e-9) and dg[0] == 2.0 and vg[0] == vt[0]
    assert np.all(vg >= 0.0) and np.all(np.diff(dg) >= -1e-12)
    ego = P - dg
    np.testing.assert_allclose(np.diff(ego) / h, 0.5 * (vg[1:] + vg[:-1]), atol=0.02)
    v2, d2 = vt.copy(), np.full_like(t, 12.0)                        # a guess that ends there already
    _blend_to_end_state(P, v2, d2, (0.0, 12.0))
    assert np.array_equal(v2, vt) and np.all(d2 == 12.0)


def test_a_window_that_stalls_is_retried_from_the_guess(stop_and_go):
    """A window that IPOPT does not solve in ``window_max_iter`` iterations is solved again from the guess
    with the whole ``max_iter`` (udds 225-325 s stalled from the previous plan's overlap), instead of
    sending the whole trace back to one solve from the guess. From the guess (the ACC's run) IPOPT lands
    in another local optimum of this non-convex NLP: 0.74 % above the windows' plan since the drive
    envelope is read from the evaluator (equal before)."""
    plan = _nlp(stop_and_go, window_s=36.0, stride_s=24.0, direct_up_to_s=0.0, window_max_iter=3)
    assert plan.success and plan.extra["windows_ok"] and plan.extra["window_retries"] == 2, plan.message
    ref = _nlp(stop_and_go, window_s=36.0, stride_s=24.0, direct_up_to_s=0.0)
    assert ref.extra["window_retries"] == 0
    assert plan.cost_J == pytest.approx(ref.cost_J, rel=1e-2)


def test_failed_whole_trace_solve_keeps_the_stitched_windows(stop_and_go, monkeypatch):
    from ecocacc.optimum import nlp

    monkeypatch.setitem(nlp.WARM_OPTIONS, "ipopt", {"max_iter": 1})
    plan = _nlp(stop_and_go, window_s=15.0, stride_s=10.0, direct_up_to_s=0.0)
    assert plan.success and plan.status.startswith("Stitched_Windows (whole trace: Maximum_Iterations"), plan.status
    # the end-state prices are the last window's (its plan is the stitched plan's last piece)
    assert np.isfinite(plan.extra["end_gap_price_J_per_m"]) and np.isfinite(plan.extra["end_speed_price_J_per_mps"])
    assert plan.speed_mps[-1] == pytest.approx(10.0, abs=1e-6) and plan.gap_m[-1] == pytest.approx(12.0, abs=1e-6)
    assert 2.0 <= plan.gap_m.min() and plan.gap_m.max() <= 20.0 and np.isfinite(plan.cost_J)
    # the stitched pieces join: the model's step from each planned state with the planned input
    from ecocacc.controller_model import build_controller_model

    m = build_controller_model(preset("thesis"), "evaluator", 0.1, 2.0, 20.0)
    P = stop_and_go.pos_m + 12.0
    for k in (99, 100, 101, 199, 200, 201):
        x1 = m.step(np.array([plan.speed_mps[k], 0.0]), plan.inputs[k],
                    np.array([plan.gap_m[k], stop_and_go.speed_mps[k], stop_and_go.speed_mps[k + 1]]))
        assert x1[0] == pytest.approx(plan.speed_mps[k + 1], abs=1e-6)
        assert plan.gap_m[k] + (P[k + 1] - P[k]) - x1[1] == pytest.approx(plan.gap_m[k + 1], abs=1e-6)


INTERRUPT_SCENARIO = """\
name: intr
target:
  trace: trace.csv
  initial_gap_m: 12
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  optimal: {type: offline-optimal}
"""


def test_sigint_inside_the_optimum_nlp_exits_130_and_writes_nothing(tmp_path):
    """Issue 10 items 2 and 7: Ctrl-C while IPOPT solves the whole-trace NLP stops the run (exit 130)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    t = np.arange(0, 300.1, 1.0)
    v = np.clip(12 + 8 * np.sin(t / 20), 0, None)
    (tmp_path / "trace.csv").write_text(trace_csv(t, v))
    (tmp_path / "s.yaml").write_text(INTERRUPT_SCENARIO)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ecocacc", "simulate", "s.yaml", "-o", str(out), "--no-plots"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = []
    while True:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "solving the whole-trace NLP" in line:
            break
    assert any("solving the whole-trace NLP" in ln for ln in lines), "".join(lines)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)  # a hang guard; it stops at the next iteration
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "optimal: NLP Solve" not in err
    assert not out.exists()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["s.yaml", "trace.csv"]


def test_spec_errors(tmp_path):
    text = (CONFIGS / "highway1.yaml").read_text().replace("{type: offline-optimal}",
                                                            "{type: offline-optimal, dv_max_mps: -1}")
    path = tmp_path / "h.yaml"
    path.write_text(text.replace("../traces/", str(CONFIGS.parent / "traces") + "/"))
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    assert "controllers.optimal.dv_max_mps" in str(exc.value) and "-1" in str(exc.value)
    with pytest.raises(ValueError):
        OfflineOptimalSpec(dmin_m=10, dmax_m=5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hwfet", "udds"])
def test_full_cycles_beat_the_acc(name, bundled_runs):
    res = bundled_runs(name)
    acc, opt = res.summaries["acc"], res.summaries["optimal"]
    assert opt["fallback_steps"] == 0
    assert 2.0 <= opt["min_gap_m"] and opt["max_gap_m"] <= 20.0 and opt["max_abs_dv_mps"] <= 4.0
    # priced by the optimum's own model, the baseline's trajectory costs more (model_energy_kWh of the
    # ACC is priced by the preset's model, another model); and by the evaluator too
    assert opt["model_energy_kWh"] < opt["baseline_model_energy_kWh"]
    assert opt["energy_kWh"] < acc["energy_kWh"]
    for run in res.summaries.values():
        if run["type"] == "eco-cacc":  # the optimum is the lower bound of what the MPC can reach
            assert opt["model_energy_kWh"] <= run["model_energy_kWh"] * (1 + 1e-3)


def _with_optimum() -> list[str]:
    import yaml

    from .paths import closed_loop_scenarios

    out = []
    for name in closed_loop_scenarios():
        raw = yaml.safe_load((CONFIGS / name).read_text())
        if any(c.get("type") == "offline-optimal" for c in raw["controllers"].values()):
            out.append(name)
    return out


def optimum_at_end_state_kWh(opt: dict, base: dict, other: dict) -> float:
    """The optimum's evaluator energy moved to ``other``'s end state, to first order.

    The multipliers of the optimum's end-state equalities are d(optimal energy)/d(final gap)
    and /d(final speed) (by the controller model, which is the evaluator's energy within 2 %):
    E_opt + p_gap·(gap_other − gap_base) + p_speed·(v_other − v_base). This is the energy the
    optimum needs to end where ``other`` ends; the evaluation's linear end-state price (the
    baseline's average energy per metre) instead moves ``other`` to the baseline's end state,
    and credits a controller ending 10 m further along (2 m behind the target instead of 12 m)
    with more than ending there costs the optimum (highway1: 0.5 points).
    """
    d_gap = other["final_gap_m"] - base["final_gap_m"]
    d_v = other["final_speed_mps"] - base["final_speed_mps"]
    shift_J = opt["optimum_end_gap_price_J_per_m"] * d_gap + opt["optimum_end_speed_price_J_per_mps"] * d_v
    return opt["energy_kWh"] + shift_J / 3.6e6


def optimum_ending_at_kWh(res, o: str, end_state: tuple[float, float], start_from: str | None = None) -> float:
    """Evaluator energy of the optimum's plan re-solved to end in ``end_state`` (final speed, gap).

    The plan's own speed and gap profile is evaluated (the closed loop tracks it within mm).
    ``start_from``: a controller of the run whose closed-loop trajectory is IPOPT's initial guess
    instead of the baseline's (no windows: one solve from it)."""
    from ecocacc.optimum.controller import guess_from
    from ecocacc.optimum.nlp import solve_full_info
    from ecocacc.qss import evaluate

    sc = res.scenario
    spec = sc.controllers[o]
    ctrl = OfflineOptimal(o, spec, sc.preset, sc.trace, sc.ts_s, qss_params=getattr(sc, "qss_params", None))
    # the baseline's run in ``res`` is the one baseline_run simulates (the runner reuses that very run)
    guess = guess_from(res.trajectories[start_from or sc.baseline])
    window = {} if start_from is None else {"window_s": None}
    gap0 = sc.spec.target.initial_gap_m
    v0 = float(sc.trace.speed_mps[0] if sc.spec.ego.initial_speed_mps is None else sc.spec.ego.initial_speed_mps)
    plan = solve_full_info(ctrl.model, sc.trace.pos_m + gap0, sc.trace.speed_mps, v0, gap0, spec.dv_max_mps,
                           spec.tracking_margin_gap_m, spec.tracking_margin_dv_mps, spec.gap_penalty_J_per_m,
                           spec.dv_penalty_J_per_mps, spec.max_iter, spec.tolerance, guess=guess,
                           end_state=end_state, solver=spec.solver, **window)
    assert plan.success, plan.message
    e = evaluate(plan.speed_mps, plan.gap_m, sc.ts_s, sc.preset, getattr(sc, "qss_params", None))
    return e.totals["battery_chem_J"] / 3.6e6


# the first-order end-state shift neglects the curvature of the optimal energy in the end state; measured
# margins are in the README (issue 8 section); 0.1 % of the compared energy covers the model-vs-evaluator
# difference of the shift (the model is within 2 % of the evaluator, the shift is a few Wh)
BOUND_TOLERANCE = 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("config", _with_optimum())
def test_optimum_is_a_bound_at_equal_end_state(config, bundled_runs):
    """Issue 8: the optimum ends in the baseline's final state (raw = corrected savings), and at every other
    controller's end state its evaluator energy is not above that controller's."""
    res = bundled_runs(config)
    s = res.summaries
    opt = [n for n, r in s.items() if r["type"] == "offline-optimal"]
    base = res.scenario.baseline
    for o in opt:
        print(f"{config} {o}: plan {s[o].get('optimum_plan_status')}, {s[o].get('optimum_plan_iterations')} "
              f"iterations after {s[o].get('optimum_plan_window_iterations', 0)} in windows, "
              f"{s[o].get('optimum_plan_solve_time_s', float('nan')):.1f} s; {1e3 * s[o]['energy_kWh']:.2f} Wh")
        assert s[o]["fallback_steps"] == 0
        # the plan ends at the baseline's gap, but its model brakes with eq. 4.5's regeneration plus Fb_max where the
        # plant (the evaluator's braking edge, PLANT_ENVELOPE_NOTE) has less at its final stop below 3 m/s: the tracked
        # car ends 4-5 cm closer (highway2, urban, hwfet, udds: 11.95-11.96 m). The savings at equal end state price
        # that difference; the model's braking edge as a path row would remove it (not done yet)
        assert s[o]["final_gap_m"] == pytest.approx(s[base]["final_gap_m"], abs=0.1)
        assert s[o]["final_speed_mps"] == pytest.approx(s[base]["final_speed_mps"], abs=0.02)
        assert s[o]["savings_pct"] == pytest.approx(s[o]["savings_corrected_pct"], abs=0.05)
        assert s[o]["energy_kWh"] <= s[base]["energy_kWh"]
        for name, r in s.items():
            if name != base and name not in opt:
                e_opt = optimum_at_end_state_kWh(s[o], s[base], r)
                if e_opt > r["energy_kWh"]:
                    # the first-order shift is not enough (a large end-gap difference): solve the optimum
                    # ending exactly where this controller ends
                    e_opt = optimum_ending_at_kWh(res, o, (r["final_speed_mps"], r["final_gap_m"]))
                if e_opt > r["energy_kWh"] * (1 + BOUND_TOLERANCE):
                    # the NLP is not convex: from the baseline's trajectory IPOPT can end in a local optimum
                    # above this controller (stopgo: 0.2622 kWh from the ACC's run, 0.2605 from the
                    # Eco-CACC's, which used 0.2616). Started from this controller's own run it must find a
                    # plan at most as costly, unless the controller did something the optimum's model
                    # forbids (envelope, gap limits): that is what remains checked.
                    e_opt = min(e_opt, optimum_ending_at_kWh(res, o, (r["final_speed_mps"], r["final_gap_m"]),
                                                             start_from=name))
                print(f"{config} {name}: optimum at its end state {1e3 * e_opt:.2f} Wh, {name} "
                      f"{1e3 * r['energy_kWh']:.2f} Wh, margin {100 * (r['energy_kWh'] - e_opt) / r['energy_kWh']:+.3f} %")
                assert e_opt <= r["energy_kWh"] * (1 + BOUND_TOLERANCE), (name, e_opt, r["energy_kWh"], r)


@pytest.mark.slow
def test_compare_prints_the_captured_fraction(bundled_runs, tmp_path):
    import json

    from click.testing import CliRunner

    from ecocacc.cli import main
    from ecocacc.report import write_run

    dirs = [str(write_run(bundled_runs(n), tmp_path / n, plots=False)) for n in ("hwfet", "udds")]
    res = CliRunner().invoke(main, ["compare", *dirs, "--format", "json"])
    assert res.exit_code == 0, res.output
    rows = {(r["scenario"], r["controller"]): r for r in json.loads(res.output)}
    for scen in ("hwfet", "udds"):
        eco, opt = rows[(scen, "eco")], rows[(scen, "optimal")]
        if opt["savings_corrected_pct"] is not None and opt["savings_corrected_pct"] > 0:
            assert eco["captured_pct"] == pytest.approx(100 * eco["savings_corrected_pct"] / opt["savings_corrected_pct"])
        else:  # an optimum that saves nothing gives no captured share
            assert eco["captured_pct"] is None
        assert opt["captured_pct"] is None
    table = CliRunner().invoke(main, ["compare", *dirs])
    assert "of optimum %" in table.output


def test_compiled_nlp_functions_give_the_same_plan(monkeypatch, tmp_path):
    """IPOPT's derivative functions compiled through the code cache: the same iterations and plan,
    the trace's data passed as parameters (one build serves every trace of that length)."""
    from ecocacc.optimum import nlp
    from ecocacc.traces import trace_from_arrays

    short = trace_from_arrays([0, 8, 20], [0, 10, 10], 0.1)
    plain = _nlp(short, window_s=None)
    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(nlp, "COMPILE_MIN_INTERVALS", 1)
    monkeypatch.setattr(nlp, "_COMPILED", {})
    fast = _nlp(short, window_s=None)
    # the gradient, the constraint Jacobian, the Hessian of the Lagrangian and the oracle (objective, constraints)
    assert len(list((tmp_path / "cache").glob("ecocacc_optimum_*.so"))) == 4
    assert fast.success and fast.iterations == plain.iterations
    assert fast.cost_J == pytest.approx(plain.cost_J, rel=1e-9)
    np.testing.assert_allclose(fast.speed_mps, plain.speed_mps, atol=1e-7)
    # another trace of the same length reuses the four libraries
    moved = _nlp(trace_from_arrays([0, 10, 20], [0, 10, 10], 0.1), window_s=None)
    assert moved.success and len(list((tmp_path / "cache").glob("ecocacc_optimum_*.so"))) == 4
    # a new process (empty memo) finds the four libraries through the index the first build wrote,
    # without making and serialising the derivative functions (the code cache's own key)
    index = list((tmp_path / "cache").glob("ecocacc_optimum_index_*.txt"))
    assert len(index) == 1 and len(index[0].read_text().split("\n")) == 4
    from ecocacc.mpc import codecache

    monkeypatch.setattr(nlp, "_COMPILED", {})
    monkeypatch.setattr(codecache, "structure_hash", lambda fun: pytest.fail("hashed a function"))
    again = _nlp(short, window_s=None)
    assert again.iterations == fast.iterations and again.cost_J == fast.cost_J
    np.testing.assert_array_equal(again.speed_mps, fast.speed_mps)
    # an index naming a library that is gone: the functions are built (and hashed) again, same plan
    monkeypatch.undo()
    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(nlp, "COMPILE_MIN_INTERVALS", 1)
    monkeypatch.setattr(nlp, "_COMPILED", {})
    for lib in (tmp_path / "cache").glob("ecocacc_optimum_hess_l_*.so"):
        lib.unlink()
    rebuilt = _nlp(short, window_s=None)
    assert rebuilt.iterations == fast.iterations and rebuilt.cost_J == pytest.approx(fast.cost_J, rel=1e-12)
    assert len(list((tmp_path / "cache").glob("ecocacc_optimum_*.so"))) == 4
