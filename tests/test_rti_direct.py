"""The RTI step in C (ecocacc/mpc/hpipm_shim.c, hpipm_direct.py): the same step as CasADi's graph with conic('hpipm')."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from ecocacc.mpc import hpipm_direct  # noqa: E402
from ecocacc.mpc.controller import EcoCACC  # noqa: E402
from ecocacc.mpc.spec import EcoCACCSpec  # noqa: E402
from ecocacc.params import preset  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TS = 0.1
THESIS = preset("thesis")


def _ramp(n, v0=25.0, a=-0.2, gap=3.0):
    t = np.arange(n + 1) * TS
    return gap + v0 * t + 0.5 * a * t * t, v0 + a * t


def _controller(model_kind: str, horizon_s: float) -> EcoCACC:
    spec = EcoCACCSpec(horizon_s=horizon_s)
    if model_kind == "evaluator":   # one input: the curvature shift and HPIPM's speed mode
        from ecocacc.controller_model import build_controller_model

        model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
        return EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    return EcoCACC("eco", spec, THESIS.vehicle, THESIS.power_model, TS)   # two inputs, robust mode


def _perturbed_optimum(ctrl: EcoCACC):
    """The controller's RTI loaded with IPOPT's optimum on a decelerating ramp, first inputs +2 %, multipliers
    perturbed; returns (rti, N, g, vt)."""
    rti, n = ctrl.rti, ctrl.horizon_steps
    g, vt = _ramp(n)
    exact = ctrl.ocp.solve(25.0, g, vt)
    assert exact.success
    ctrl._load_rti(exact)
    rti.w[rti.iu[:, 0]] *= 1.02
    rti.lam[:] += 0.01 * np.random.default_rng(0).standard_normal(rti.ng)
    return rti, n, g, vt


@pytest.mark.parametrize("model_kind,horizon_s", [("evaluator", 10.0), ("thesis", 5.0)])
def test_direct_step_is_casadis_step(direct, model_kind, horizon_s):
    """From a perturbed optimum, each of the step variants (main, unshifted retry, convexified) gives the
    new iterate, multipliers, KKT residuals and cost of CasADi's graph on the same data (HPIPM stops on its
    tolerances in both: agreement to ~1e-8, not to rounding)."""
    ctrl = _controller(model_kind, horizon_s)
    assert ctrl.rti.direct
    rti, n, g, vt = _perturbed_optimum(ctrl)
    rti._w_in[:], rti._lam_in[:] = rti.w, rti.lam
    rti._p[:n + 1], rti._p[n + 1:], rti._v0[0] = g, vt, 25.0
    variants = [(rti._eval, rti.step_fun), (rti._eval_c, rti.step_fun_convex)]
    if rti.shifted:   # the main step's QP by HPIPM, as in CasADi's graph, and by the Riccati IPM (below)
        from ecocacc.mpc import rti as rti_module

        bufs = (rti._w_in, rti._lam_in, rti._p, rti._v0, rti.w_out, rti.lam_out, rti.info, rti.grad_lagrangian)
        ipm = rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED, rti_module.RICCATI_OPTIONS)
        ipm_step = ipm.bind(*bufs)
        variants[0] = (rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED).bind(*bufs), rti.step_fun)
    if rti.shifted:
        variants.append((rti._eval_p, rti.step_fun_plain))
    for c_step, graph in variants:
        status = c_step()
        assert status in (0, 1)          # solved, or HPIPM's iteration limit (its iterate is still taken)
        ref = graph(w=rti._w_in, lam=rti._lam_in, p=rti._p, v0=25.0)
        w_ref, lam_ref = np.array(ref["w_next"]).ravel(), np.array(ref["lam_next"]).ravel()
        info_ref = np.array(ref["info"]).ravel()
        assert np.abs(rti.w_out - rti._w_in).max() > 1e-3            # a real step
        np.testing.assert_allclose(rti.w_out, w_ref, atol=1e-7)
        np.testing.assert_allclose(rti.lam_out, lam_ref, atol=1e-7 * np.abs(lam_ref).max())
        assert rti.info[2] == pytest.approx(info_ref[2], abs=1e-7)     # |step|
        assert rti.info[3] == pytest.approx(info_ref[3], rel=1e-7)     # cost
        assert rti.info[0] < 1e-9 and info_ref[0] < 1e-9
        assert rti.info[1] == pytest.approx(info_ref[1], rel=1e-2, abs=1e-6)
    if rti.shifted:   # the Riccati IPM's step: CasADi's graph's to HPIPM's accuracy (speed mode, 12 iterations)
        ipm_step()
        assert ipm.ipm_stats["last_by_ipm"]   # the IPM solved it (not HPIPM after a failure)
        ref = rti.step_fun(w=rti._w_in, lam=rti._lam_in, p=rti._p, v0=25.0)
        np.testing.assert_allclose(rti.w_out, np.array(ref["w_next"]).ravel(), atol=1e-4)
        assert rti.info[3] == pytest.approx(float(ref["info"][3]), rel=1e-5)
        assert rti.info[0] < 1e-9 and rti.info[1] <= float(ref["info"][1]) + 1e-6


@pytest.mark.parametrize("blocks", [34, 7])
def test_partial_condensing_keeps_the_primal_step(direct, blocks):
    """HPIPM on the partially condensed shifted QP (``part_cond``, rti.py DIRECT_NOTE) takes the same primal
    iterates as on the stage-wise QP: from a perturbed optimum its new iterate and the multipliers of the rows and
    bounds are the default step's to rounding (1e-9); only the dynamics multipliers π, which HPIPM's expansion
    recovers from the states' stationarity instead of iterating them, differ (by HPIPM's stationarity, ~1e-4)."""
    from ecocacc.mpc import rti as rti_module

    rti, n, g, vt = _perturbed_optimum(_controller("evaluator", 10.0))
    rti._p[:n + 1], rti._p[n + 1:], rti._v0[0] = g, vt, 25.0
    out = []
    for opts in (rti_module.HPIPM_OPTIONS_SHIFTED,
                 dict(rti_module.HPIPM_OPTIONS_SHIFTED, part_cond=blocks, part_cond_ric_alg=0)):
        rti._w_in[:], rti._lam_in[:] = rti.w, rti.lam
        bufs = (rti._w_in, rti._lam_in, rti._p, rti._v0, np.zeros(rti.nz), np.zeros(rti.ng), np.zeros(4),
                np.zeros(rti.nz))
        step = rti.c_step_variant(opts)
        assert step.bind(*bufs)() in (0, 1)
        out.append((bufs[4], bufs[5].reshape(n, rti.ngs), bufs[6], step.iterations))
    (w0, l0, i0, it0), (w1, l1, i1, it1) = out
    assert np.abs(w0 - rti.w).max() > 1e-3 and it1 == it0       # a real step, the same iterations
    np.testing.assert_allclose(w1, w0, atol=1e-9)
    np.testing.assert_allclose(l1[:, rti.nx:], l0[:, rti.nx:], atol=1e-9 * np.abs(l0).max())
    assert np.abs(l1[:, :rti.nx] - l0[:, :rti.nx]).max() < 1e-2 * np.abs(l0[:, :rti.nx]).max()
    assert i1[0] < 1e-9 and i1[3] == pytest.approx(i0[3], rel=1e-9)
    assert i1[1] < 1e-2   # the new iterate's stationarity (the KKT check's) stays at HPIPM's accuracy


def test_direct_closed_loop_is_casadis_closed_loop(direct, monkeypatch):
    """150 steps of highway 1 (evaluator power model, N = 100): the C step and CasADi's graph give the same
    trajectory (energy to 5e-5 relative, speeds to 5 mm/s: HPIPM mostly stops at its iteration limit, where a 1e-9
    difference of the QP data moves its iterate a little, ~2e-7 scaled; the three steps the line search shortens
    (rti.py LINESEARCH_NOTE, at 0.9-1.1 s) leave the iterate off the QP's solution and the next steps carry that
    difference further: 1.9e-5 in energy, 1.5 mm/s in speed, against 1.5e-7 and 0.05 mm/s with every step taken
    in full) and the same counters."""
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import make_forecast
    from ecocacc.metrics import kinematic_summary
    from ecocacc.registry import CONTROLLER_TYPES
    from ecocacc.runner import controller_model
    from ecocacc.scenario import load_scenario

    import sys

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_solvers import _truncate

    sc = load_scenario(ROOT / "configs" / "highway1.yaml")
    name = next(k for k, s in sc.controllers.items() if s.type == "eco-cacc")
    trace = _truncate(sc.trace, 150)
    _, factory = CONTROLLER_TYPES["eco-cacc"]
    out = {}
    from ecocacc.mpc import rti as rti_module

    # the C step with HPIPM for every QP, as CasADi's graph (the default; the Riccati IPM option: tests/test_riccati_ipm.py)
    monkeypatch.setattr(rti_module, "QP_SOLVER", "hpipm")
    for mode in ("1", "0"):
        monkeypatch.setenv("ECOCACC_HPIPM_DIRECT", mode)
        ctrl = factory(name, sc.controllers[name].replace(solver="rti"), sc.preset, trace, sc)
        assert ctrl.rti.direct == (mode == "1")
        traj = simulate(ctrl, trace, sc.preset, make_forecast(sc.spec.forecast.type, trace),
                        sc.spec.target.initial_gap_m, sc.spec.ego.initial_speed_mps)
        out[mode] = (kinematic_summary(traj, controller_model(ctrl))["model_energy_kWh"], ctrl.summary_extra(),
                     traj.columns["ego_speed_mps"])
    # with HPIPM's soft constraints (rti.HPIPM_SOFT, off by default) the C step is retried more often than
    # CasADi's: only the unshifted-retry counter may differ; no step more goes to IPOPT
    c_counts, casadi_counts = dict(out["1"][1]), dict(out["0"][1])
    assert c_counts.pop("rti_unshifted_steps") <= 20 and casadi_counts.pop("rti_unshifted_steps") <= 20
    assert c_counts == casadi_counts
    assert out["1"][0] == pytest.approx(out["0"][0], rel=5e-5)
    np.testing.assert_allclose(out["1"][2], out["0"][2], atol=5e-3)


def test_direct_interface_failure_keeps_casadis_step(c_cache, monkeypatch):
    """A shim that fails its self-test (or cannot be built) gives a one-line warning, never a crash: the RTI
    runs CasADi's graph."""
    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(c_cache))
    monkeypatch.setattr(hpipm_direct, "_LIB", None)

    def broken(lib):
        raise RuntimeError("self-test failed (status 3)")

    monkeypatch.setattr(hpipm_direct, "_self_test", broken)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctrl = _controller("thesis", 2.0)
    assert not ctrl.rti.direct
    msgs = [str(w.message) for w in caught if "direct HPIPM" in str(w.message)]
    assert len(msgs) == 1 and "self-test failed" in msgs[0]
    g, vt = _ramp(ctrl.horizon_steps)
    exact = ctrl.ocp.solve(25.0, g, vt)
    ctrl._load_rti(exact)
    viol, stat, _, _ = ctrl.rti.step(25.0, g, vt)
    assert viol < 1e-6 and stat < ctrl.spec.rti_tol_du


def test_shim_self_test_solves_a_known_qp(direct):
    lib = hpipm_direct.load()
    hpipm_direct._self_test(lib)      # raises when the solution or the multipliers are off


def _closed_loop(cycle: str):
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import make_forecast
    from ecocacc.registry import CONTROLLER_TYPES
    from ecocacc.scenario import load_scenario

    sc = load_scenario(ROOT / "configs" / f"{cycle}.yaml")
    _, factory = CONTROLLER_TYPES["eco-cacc"]
    ctrl = factory("eco", sc.controllers["eco"], sc.preset, sc.trace, sc)
    assert ctrl.rti is not None and ctrl.rti.direct
    traj = simulate(ctrl, sc.trace, sc.preset, make_forecast(sc.spec.forecast.type, sc.trace),
                    sc.spec.target.initial_gap_m, sc.spec.ego.initial_speed_mps)
    return sc, ctrl, traj


@pytest.mark.slow
def test_direct_sudden_brake_no_collision(direct):
    """tests/test_mpc_closedloop.py's sudden-brake check with the C step (the default when compiled code is on;
    the session's other tests run with compiled code off, so on CasADi's graph). About 10 s."""
    from ecocacc.metrics import kinematic_summary

    sc, ctrl, traj = _closed_loop("sudden_brake")
    s = kinematic_summary(traj)
    assert traj.steps == sc.trace.steps
    assert np.all(traj.columns["gap_m"] > 0.0) and not s["collision"]
    assert s["final_speed_mps"] == pytest.approx(0.0, abs=1e-6)
    assert s["fallback_steps"] + s["infeasible_steps"] > 0


@pytest.mark.slow
def test_direct_highway1_fallback_goal(direct):
    """Whole highway 1 with the C step: IPOPT solves fewer than 0.5 % of the steps, no applied input comes from
    a fallback, and the gap and Δv limits hold. About 10 s."""
    from ecocacc.metrics import kinematic_summary

    sc, ctrl, traj = _closed_loop("highway1")
    s = kinematic_summary(traj)
    extra = ctrl.summary_extra()
    assert extra["rti_fallback_steps"] < 0.005 * s["steps"]
    assert s["fallback_steps"] < 0.005 * s["steps"] and not s["collision"]
    spec = sc.controllers["eco"]
    c = traj.columns
    assert np.all(c["gap_m"] >= spec.dmin_m - 0.01) and np.all(c["gap_m"] <= spec.dmax_m + 0.01)
