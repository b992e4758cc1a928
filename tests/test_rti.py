"""The real-time-iteration Eco-CACC (``solver: rti``), its compiled-code cache and the lazy CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ecocacc.control import Observation
from ecocacc.forecast import Forecast
from ecocacc.mpc.spec import EcoCACCSpec
from ecocacc.params import preset

ROOT = Path(__file__).resolve().parents[1]
ca = pytest.importorskip("casadi")
from ecocacc.mpc.controller import EcoCACC  # noqa: E402

TS = 0.1
THESIS = preset("thesis")


def _ramp(n, k0=0, v0=20.0, a=0.3, gap=12.0):
    """Forecast (relative positions, speeds) of a target accelerating at a from v0, from sample k0."""
    t = (k0 + np.arange(n + 1)) * TS
    vt = v0 + a * t
    pos = gap + v0 * t + 0.5 * a * t * t
    return pos, vt


def _obs(k, ego_pos, v_ego, pos, vt):
    return Observation(k, ego_pos, v_ego, float(pos[0]), float(vt[0]), Forecast(pos, vt))


def test_rti_converges_to_ipopt_on_a_fixed_problem():
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    g, vt = _ramp(n)
    exact = ctrl.ocp.solve(21.0, g, vt)
    assert exact.success
    # start the RTI from a perturbed copy of the exact solution: repeated steps must return to it
    ctrl._load_rti(exact)
    rti = ctrl.rti
    rti.w[rti.iu[:, 0]] *= 1.05
    for _ in range(8):
        viol, stat, _, cost = rti.step(21.0, g, vt)
        rti.accept()
    # stationarity: HPIPM's accuracy after its 15 iterations (1.7e-6 with 2 refinement solves, below 1e-6 with 1 or 4)
    assert viol < 1e-9 and stat < 1e-5
    np.testing.assert_allclose(rti.inputs()[:, 0], exact.torque_Nm, atol=1e-3)
    np.testing.assert_allclose(rti.speeds(), exact.speed_mps, atol=1e-6)
    # IPOPT's cost carries ~1 J of L1 penalty on its interior-point slacks (~1e-8 m each)
    assert cost * 1e4 == pytest.approx(exact.cost_J, rel=1e-4)


def test_rti_stays_at_ipopt_optimum_with_the_evaluator_model():
    """Repeated RTI steps on one fixed problem, started at IPOPT's optimum, must stay there.

    With the evaluator power model (one input, battery power nearly linear in the wheel force) the QP is
    nearly an LP in some directions; HPIPM in "speed" mode then returned inaccurate steps (stationarity
    0.15-7.8 here, first input 280 N off) and the closed loop lagged IPOPT (issue 9); "robust" mode keeps
    the iterate at the optimum (stationarity 1.5e-6 with its default 4 iterative-refinement solves,
    1.0e-4 with 1; first input within 0.07 N of IPOPT's either way). The RTI's step now has its stage
    blocks made positive definite by the curvature shift (rti.py SHIFT_NOTE) and "speed" mode is accurate
    on it: it has to stay at the optimum too."""
    from ecocacc.controller_model import build_controller_model

    spec = EcoCACCSpec(horizon_s=10.0)
    assert spec.power_model == "evaluator"
    model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
    ctrl = EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    n = ctrl.horizon_steps
    g, vt = _ramp(n, v0=16.0, a=0.8, gap=12.0)   # the target pulls away: the ego closes in from 12 m
    exact = ctrl.ocp.solve(16.0, g, vt)
    assert exact.success
    ctrl._load_rti(exact)
    rti = ctrl.rti
    for _ in range(6):
        viol, stat, _, _ = rti.step(16.0, g, vt)
        rti.accept()
        assert viol < 1e-6 and stat < 1e-3
    np.testing.assert_allclose(rti.inputs()[:, 0], exact.inputs[:, 0], atol=1.0)   # N, of ~1000
    np.testing.assert_allclose(rti.speeds(), exact.speed_mps, atol=1e-3)


def test_rti_closed_loop_agrees_with_ipopt_on_a_few_steps():
    """First step by IPOPT, then one SQP step per sample: the same inputs as full IPOPT solves."""
    runs = {}
    for solver in ("ipopt", "rti"):
        ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0, solver=solver), THESIS.vehicle, THESIS.power_model, TS)
        n = ctrl.horizon_steps
        s, v, torques, statuses = 0.0, 21.0, [], []
        for k in range(6):
            pos, vt = _ramp(n, k0=k)
            cmd = ctrl.step(k * TS, _obs(k, s, v, pos, vt))
            assert not cmd.fallback and cmd.status == "ok", (solver, k, cmd.status)
            torques.append(cmd.torque_Nm)
            statuses.append(cmd.extra["solver_status"])
            # simple Euler plant: the same for both runs
            v += TS * (cmd.torque_Nm / 0.3 - 400.0) / 1200.0
            s += TS * v
        runs[solver] = (np.array(torques), statuses, ctrl)
    rti_torque, rti_status, rti_ctrl = runs["rti"]
    assert rti_status[0] == "Solve_Succeeded" and set(rti_status[1:]) == {"rti"}
    assert rti_ctrl.summary_extra() == {"rti_steps": 5, "rti_fallback_steps": 0, "rti_convex_steps": 0,
                                           "rti_unshifted_steps": 0, "rti_second_iterations": 0,
                                     "rti_shortened_steps": 0,
                                     "rti_reiterations": 0, "rti_reiterations_failed": 0}
    np.testing.assert_allclose(rti_torque, runs["ipopt"][0], atol=0.5)   # N·m, of ~200
    plan = rti_ctrl.step(0.6, _obs(6, 0.0, 21.0, *_ramp(rti_ctrl.horizon_steps, k0=6))).plan
    assert len(plan["t_s"]) == rti_ctrl.horizon_steps + 1 and np.isnan(plan["motor_torque_Nm"][-1])


def test_rti_failed_step_falls_back_to_ipopt_and_is_counted(monkeypatch):
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    first = ctrl.step(0.0, _obs(0, 0.0, 21.0, *_ramp(n)))
    assert first.extra["solver_status"] == "Solve_Succeeded"
    real_step = ctrl.rti.step

    def failing(*a):
        info = real_step(*a).copy()
        info[:2] = np.nan   # what a failed QP looks like
        return info

    monkeypatch.setattr(ctrl.rti, "step", failing)
    monkeypatch.setattr(ctrl.rti, "retry_convex", lambda: np.full(4, np.nan))
    cmd = ctrl.step(0.1, _obs(1, 2.1, 21.0, *_ramp(n, k0=1)))
    assert cmd.status == "ok" and not cmd.fallback and cmd.extra["solver_status"] == "Solve_Succeeded"
    assert ctrl.summary_extra()["rti_fallback_steps"] == 1
    monkeypatch.setattr(ctrl.rti, "step", real_step)
    cmd = ctrl.step(0.2, _obs(2, 4.2, 21.0, *_ramp(n, k0=2)))
    assert cmd.extra["solver_status"] == "rti"
    assert ctrl.summary_extra() == {"rti_steps": 1, "rti_fallback_steps": 1, "rti_convex_steps": 1,
                                     "rti_unshifted_steps": 0, "rti_second_iterations": 0,
                                     "rti_shortened_steps": 0,
                                     "rti_reiterations": 0, "rti_reiterations_failed": 0}


def test_rti_failed_exact_step_retries_convex(monkeypatch):
    from ecocacc.mpc import rti as rti_module

    monkeypatch.setattr(rti_module, "STAGE_HESSIAN", "exact")
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    ctrl.step(0.0, _obs(0, 0.0, 21.0, *_ramp(n)))
    real_step = ctrl.rti.step
    monkeypatch.setattr(ctrl.rti, "step", lambda *a: real_step(*a) * np.nan)
    cmd = ctrl.step(0.1, _obs(1, 2.1, 21.0, *_ramp(n, k0=1)))
    assert cmd.extra["solver_status"] == "rti" and not cmd.fallback
    assert ctrl.summary_extra() == {"rti_steps": 1, "rti_fallback_steps": 0, "rti_convex_steps": 1,
                                     "rti_unshifted_steps": 0, "rti_second_iterations": 0,
                                     "rti_shortened_steps": 0,
                                     "rti_reiterations": 0, "rti_reiterations_failed": 0}


def test_rti_and_ipopt_both_failing_uses_the_policy(monkeypatch):
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    ctrl.step(0.0, _obs(0, 0.0, 21.0, *_ramp(n)))
    ctrl.step(0.1, _obs(1, 2.1, 21.0, *_ramp(n, k0=1)))      # an accepted RTI step: the plan to fall back on
    planned = ctrl.rti.inputs()[1, 0]
    monkeypatch.setattr(ctrl.rti, "step", lambda *a: np.full(4, np.nan))
    monkeypatch.setattr(ctrl.rti, "retry_convex", lambda: np.full(4, np.nan))
    real_solve = ctrl.ocp.solve

    def failing(*a, **k):
        sol = real_solve(*a, **k)
        sol.success, sol.status = False, "Maximum_Iterations_Exceeded"
        return sol

    monkeypatch.setattr(ctrl.ocp, "solve", failing)
    cmd = ctrl.step(0.2, _obs(2, 4.2, 21.0, *_ramp(n, k0=2)))
    assert cmd.status == "fallback-plan" and cmd.fallback and cmd.torque_Nm == pytest.approx(planned)


def test_shift_moves_every_stage_and_rereferences_positions():
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=2.0), THESIS.vehicle, THESIS.power_model, TS)
    rti, n = ctrl.rti, ctrl.horizon_steps
    v = 20.0 + 0.1 * np.arange(n + 1)
    s = 5.0 + np.cumsum(np.r_[0.0, 0.5 * (v[1:] + v[:-1]) * TS])
    u = np.stack([100.0 + np.arange(n), 10.0 * np.arange(n)], axis=1)
    sg, sv = 0.01 * np.arange(n), 0.02 * np.arange(n)
    lam = np.arange(n * rti.nx, dtype=float).reshape(n, rti.nx)
    for by in (1, 3):
        rti.set_solution(v, s, u, sg, sv, lam)
        lam_before = rti.lam.copy()
        rti.shift(by)
        w = rti._w_in          # the shift writes the next step's starting point into its input buffers
        src = np.minimum(np.arange(n + 1) + by, n)
        np.testing.assert_allclose(rti.speeds(w), v[src])
        tail = np.maximum(np.arange(n + 1) + by - n, 0)
        expect_s = s[src] + tail * v[-1] * TS
        np.testing.assert_allclose(rti.dists(w), expect_s - expect_s[0], atol=1e-12)
        usrc = np.minimum(np.arange(n) + by, n - 1)
        np.testing.assert_allclose(rti.inputs(w), u[usrc])
        np.testing.assert_allclose(rti.slacks(w)[0], sg[usrc])
        np.testing.assert_allclose(rti.slacks(w)[1], sv[usrc])
        rows = (usrc[:, None] * rti.ngs + np.arange(rti.ngs)).ravel()
        np.testing.assert_array_equal(rti._lam_in, lam_before[rows])


def test_rti_works_for_a_model_with_other_inputs_and_rows():
    """The RTI only relies on the controller-model API: one input, two envelope rows."""
    from ecocacc.mpc.rti import RtiOcp

    class OneInput:
        nx, nu, np_stage = 2, 1, 3
        input_names = ("wheel_force_N",)
        x_scale, u_scale = np.array([25.0, 250.0]), np.array([3000.0])
        lbu, ubu = np.array([-6000.0]), np.array([3000.0])
        lbx, ubx = np.array([0.0, -np.inf]), np.array([40.0, np.inf])
        lbh, ubh = np.array([-50e3, -np.inf]), np.array([50e3, 4000.0])

        def step(self, x, u, p):
            a = (u[0] - 0.4 * x[0] ** 2 - 100.0) / 1200.0
            return ca.vertcat(x[0] + TS * a, x[1] + TS * x[0] + 0.5 * TS * TS * a)

        def stage_energy(self, x, u, p):
            return TS * (u[0] * x[0] + 1e-4 * u[0] ** 2)

        def path(self, x, u, p):
            return ca.vertcat(u[0] * x[0], u[0])

        def terminal_cost(self, xN, pN, spec):
            return 0.5 * 1200.0 * (pN[1] ** 2 - xN[0] ** 2) * 1.2 + 300.0 * (pN[0] - xN[1])

        def command(self, x0, u0):
            return float(u0[0]) * 0.3, 0.0

    spec = EcoCACCSpec(horizon_s=2.0)
    rti = RtiOcp(OneInput(), spec, TS, 20, compile_code=False)
    g, vt = _ramp(20, v0=20.0, a=0.0)
    v = np.full(21, 20.0)
    rti.set_solution(v, TS * 20.0 * np.arange(21), np.full((20, 1), 260.0), np.zeros(20), np.zeros(20))
    for _ in range(15):
        viol, stat, _, _ = rti.step(20.0, g, vt)
        rti.accept()
    assert viol < 1e-8 and stat < 1e-6
    assert np.all(rti.inputs()[:, 0] <= 4000.0 + 1e-6)


# ---------------------------------------------------------------- compiled-code cache
def test_code_cache_compiles_once_and_reuses(tmp_path, monkeypatch, capsys):
    from ecocacc.mpc import codecache

    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path / "cache"))
    x = ca.SX.sym("x", 3)
    f = ca.Function("ecocacc_test_fun", [x], [ca.sin(x) * x[0]])
    if codecache.shutil.which("gcc") is None and codecache.shutil.which("cc") is None:
        pytest.skip("no C compiler")
    g1 = codecache.compiled(f)
    assert "compiling" in capsys.readouterr().err
    libs = list((tmp_path / "cache").glob("ecocacc_test_fun_*.so"))
    assert len(libs) == 1
    g2 = codecache.compiled(f)
    assert capsys.readouterr().err == ""            # reused: no second build
    xv = np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(np.asarray(g2(xv)).ravel(), np.asarray(f(xv)).ravel(), rtol=1e-14)
    assert g1.name() == f.name()
    # another function (other structure) gets its own library
    codecache.compiled(ca.Function("ecocacc_test_fun", [x], [ca.cos(x)]))
    assert len(list((tmp_path / "cache").glob("ecocacc_test_fun_*.so"))) == 2


def test_code_cache_failure_falls_back_to_the_uncompiled_function(tmp_path, monkeypatch):
    from ecocacc.mpc import codecache

    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", "false")   # a "compiler" that always fails
    x = ca.SX.sym("x")
    f = ca.Function("ecocacc_test_fail", [x], [2 * x])
    with pytest.warns(RuntimeWarning, match="uncompiled"):
        g = codecache.compiled(f)
    assert g is f
    monkeypatch.setenv("ECOCACC_CACHE_DIR", "off")
    assert codecache.compiled(f) is f and codecache.cache_dir() is None


# ---------------------------------------------------------------- lazy CLI
def test_cli_help_and_version_import_no_heavy_module():
    code = ("import sys\nfrom ecocacc.cli import main\n"
            "for args in (['--help'], ['--version']):\n"
            "    try:\n        main(args)\n    except SystemExit:\n        pass\n"
            "print(sorted(m for m in ('pandas', 'scipy', 'matplotlib', 'casadi', 'pyarrow', 'pydantic') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert "simulate" in out.stdout and "offline" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_cli_lazy_help_matches_each_command():
    from ecocacc.cli import LAZY, main

    for name, (_, _, short) in LAZY.items():
        cmd = main.get_command(None, name)
        assert cmd is not None and cmd.get_short_help_str(limit=1000) == short, name


def test_rti_failed_step_warm_starts_ipopt_from_the_shifted_plan_and_keeps_the_rti(monkeypatch):
    """A rejected RTI step is solved by IPOPT started from the RTI's shifted plan (not the cold cruise
    guess, which needs 250+ iterations at the coasting kink, issue 8); if IPOPT fails too, the previous
    plan is applied and the next step is an RTI step again, from the last iterate shifted by two."""
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    ctrl.step(0.0, _obs(0, 0.0, 21.0, *_ramp(n)))
    plan_v = ctrl.rti.speeds().copy()
    real_step, real_solve = ctrl.rti.step, ctrl.ocp.solve
    guesses = []

    def failing_solve(v0, g, vt, guess):
        guesses.append(guess)
        sol = real_solve(v0, g, vt, guess)
        sol.success = False
        return sol

    monkeypatch.setattr(ctrl.rti, "step", lambda *a: real_step(*a) * np.nan)
    monkeypatch.setattr(ctrl.rti, "retry_convex", lambda: np.full(4, np.nan))
    monkeypatch.setattr(ctrl.ocp, "solve", failing_solve)
    cmd = ctrl.step(0.1, _obs(1, 2.1, 21.0, *_ramp(n, k0=1)))
    assert cmd.status == "fallback-plan" and cmd.fallback
    z, lam_x, lam_g = guesses[0]
    assert z[ctrl.ocp.idx["v"][0]] * ctrl.ocp.model.x_scale[0] == pytest.approx(21.0)
    np.testing.assert_allclose(z[ctrl.ocp.idx["v"][1:-1]] * ctrl.ocp.model.x_scale[0], plan_v[2:], atol=1e-12)
    assert np.any(lam_g != 0.0)            # the dynamics multipliers come along
    assert guesses[1] is None              # then the cold retry
    monkeypatch.setattr(ctrl.rti, "step", real_step)
    monkeypatch.setattr(ctrl.ocp, "solve", real_solve)
    cmd = ctrl.step(0.2, _obs(2, 4.2, 21.0, *_ramp(n, k0=2)))
    assert cmd.extra["solver_status"] == "rti" and not cmd.fallback


def test_curvature_shift_keeps_the_step_and_the_multipliers(monkeypatch):
    """The curvature shift (rti.py SHIFT_NOTE) changes the QP's stage blocks, not its solution: with both
    QPs solved tightly, one RTI step from a perturbed optimum gives the same new iterate and the same
    multipliers (after the shift's correction) as the unshifted step; the exact stage blocks all have a
    negative eigenvalue, the shifted ones (after stage 0, whose states are fixed) none."""
    from ecocacc.controller_model import build_controller_model
    from ecocacc.mpc import rti as rti_module

    tight = {"mode": "robust", "iter_max": 100, "warm_start": 0, "res_g_max": 1e-11, "res_b_max": 1e-11,
             "res_d_max": 1e-11, "res_m_max": 1e-11}
    monkeypatch.setattr(rti_module, "HPIPM_OPTIONS", tight)
    monkeypatch.setattr(rti_module, "HPIPM_OPTIONS_SHIFTED", tight)
    monkeypatch.setattr(rti_module, "SHIFT_E_MAX", 1e5)   # the clip (a safeguard, exact anyway) out of the way
    spec = EcoCACCSpec(horizon_s=10.0)
    model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
    ctrl = EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    rti, n = ctrl.rti, ctrl.horizon_steps
    assert rti.shifted and rti.step_fun_plain is not None
    g, vt = _ramp(n, v0=25.0, a=-0.2, gap=3.0)   # a decelerating target, 1 m beyond dmin
    exact = ctrl.ocp.solve(25.0, g, vt)
    assert exact.success
    ctrl._load_rti(exact)
    rti.w[rti.iu[:, 0]] *= 1.02
    rti.step(25.0, g, vt)
    w_shift, lam_shift = rti.w_out.copy(), rti.lam_out.copy()
    rti.retry_plain()
    assert np.abs(rti.w_out - rti.w).max() > 1e-3          # a real step
    np.testing.assert_allclose(w_shift, rti.w_out, atol=1e-7)
    scale = np.abs(rti.lam_out).max()
    assert scale > 1.0
    np.testing.assert_allclose(lam_shift, rti.lam_out, atol=1e-6 * scale)
    p = np.concatenate([g, vt])
    nst, nr = rti.nst, rti.nx + rti.nu
    mins = {}
    for name in ("ecocacc_rti_step", "ecocacc_rti_step_plain"):
        data = rti._qp_parts[name][0](w=rti._w_in, lam=rti._lam_in, p=p, v0=25.0)
        H = np.array(ca.densify(data["h"]))
        mins[name] = [np.linalg.eigvalsh(H[k * nst:k * nst + nr, k * nst:k * nst + nr]).min() for k in range(n)]
    assert max(mins["ecocacc_rti_step_plain"]) < 0.0
    assert min(mins["ecocacc_rti_step"][1:]) > 0.0    # stage 0's states are fixed by bounds


def test_rti_failed_step_gets_a_second_iteration(monkeypatch):
    """A step whose check fails with finite residuals is followed by a second SQP iteration on the same
    data from its new iterate; accepted, it is an RTI step (no convex retry, no IPOPT)."""
    ctrl = EcoCACC("eco", EcoCACCSpec(horizon_s=5.0), THESIS.vehicle, THESIS.power_model, TS)
    n = ctrl.horizon_steps
    ctrl.step(0.0, _obs(0, 0.0, 21.0, *_ramp(n)))
    real_step = ctrl.rti.step

    def too_far(*a):
        info = real_step(*a).copy()
        info[1] = 10.0 * ctrl.spec.rti_tol_du   # finite, above the tolerance: as after a jump in the forecast
        return info

    monkeypatch.setattr(ctrl.rti, "step", too_far)
    cmd = ctrl.step(0.1, _obs(1, 2.1, 21.0, *_ramp(n, k0=1)))
    assert cmd.extra["solver_status"] == "rti" and not cmd.fallback
    extra = ctrl.summary_extra()
    assert extra["rti_second_iterations"] == 1 and extra["rti_steps"] == 1
    assert extra["rti_convex_steps"] == 0 and extra["rti_fallback_steps"] == 0


def test_stage_functions_with_common_subexpressions_merged_are_bit_identical(monkeypatch):
    """rti.py STAGE_NOTE: the stage, KKT and shift functions built with CasADi's common-subexpression elimination
    (fewer instructions) give every output bit for bit as without it, at every stage of an optimal plan."""
    from ecocacc.controller_model import build_controller_model
    from ecocacc.mpc import rti as rti_module
    from ecocacc.mpc.codecache import code_function

    spec = EcoCACCSpec(horizon_s=5.0)
    model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
    ctrl = EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    rti, n = ctrl.rti, ctrl.horizon_steps
    g, vt = _ramp(n, v0=25.0, a=-0.2, gap=3.0)
    exact = ctrl.ocp.solve(25.0, g, vt)
    assert exact.success
    ctrl._load_rti(exact)
    funs = {}
    for cse in (False, True):
        monkeypatch.setattr(rti_module, "STAGE_FUNCTION_OPTIONS", {"cse": cse})
        # the functions the code is generated from (codecache.generated_from: built plain, compiled from the CSE'd)
        funs[cse] = tuple(code_function(f) for f in (*rti._stage_functions("exact")[:2], rti._shift_function()))
    assert funs[True][0].n_instructions() < 0.8 * funs[False][0].n_instructions()
    nst, ngs, nx = rti.nst, rti.ngs, rti.nx
    w, lam = rti.w, rti.lam + 0.1   # nonzero multipliers of every row: the Hessian's constraint terms count
    E1 = np.array([3.0, 0.5, 0.5, 2.0])
    for k in range(n):
        args = [w[k * nst:k * nst + nx], w[k * nst + nx:(k + 1) * nst], w[(k + 1) * nst:(k + 1) * nst + nx],
                [g[k], vt[k], vt[k + 1]], [g[k + 1]], lam[k * ngs:(k + 1) * ngs]]
        for i in range(2):
            for a, b in zip(funs[False][i].call(args), funs[True][i].call(args)):
                np.testing.assert_array_equal(np.array(a), np.array(b))
        h, _, jac, lba, _ = (np.array(o).ravel() for o in funs[True][0].call(args))
        for a, b in zip(funs[False][2].call([E1, h, jac, lba]), funs[True][2].call([E1, h, jac, lba])):
            np.testing.assert_array_equal(np.array(a), np.array(b))
