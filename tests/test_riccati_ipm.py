"""The Riccati IPM of the C RTI step (ecocacc/mpc/riccati_ipm.c): HPIPM's solution on QPs of real steps, HPIPM when it fails.

The default test session runs with compiled code off (conftest.py); these tests build the C step in a temporary
code cache themselves and skip only where no C compiler (or HPIPM's headers) exists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")

from ecocacc.mpc import rti as rti_module  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# the reference: HPIPM on the unshifted QP (the same solution, rti.py SHIFT_NOTE), robust mode solved tightly
TIGHT = {"mode": "robust", "iter_max": 100, "res_g_max": 1e-10, "res_b_max": 1e-10, "res_d_max": 1e-10,
         "res_m_max": 1e-10}


def _run(cycle: str, steps: int, on_step):
    """``steps`` steps of the bundled scenario's Eco-CACC closed loop with the C step; ``on_step(rti)`` before each
    main RTI step (its inputs are then in rti._w_in, _lam_in, _p, _v0)."""
    import sys

    from ecocacc.closedloop import simulate
    from ecocacc.forecast import make_forecast
    from ecocacc.registry import CONTROLLER_TYPES
    from ecocacc.scenario import load_scenario

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_solvers import _truncate

    sc = load_scenario(ROOT / "configs" / f"{cycle}.yaml")
    trace = _truncate(sc.trace, steps)
    _, factory = CONTROLLER_TYPES["eco-cacc"]
    ctrl = factory("eco", sc.controllers["eco"], sc.preset, trace, sc)
    rti = ctrl.rti
    assert rti.direct and rti.shifted
    main = rti._eval

    def step():
        on_step(rti)
        return main()

    rti._eval = step
    simulate(ctrl, trace, sc.preset, make_forecast(sc.spec.forecast.type, trace), sc.spec.target.initial_gap_m,
             sc.spec.ego.initial_speed_mps)
    return ctrl


def _outputs(rti):
    return [np.zeros(a.size) for a in (rti.w_out, rti.lam_out, rti.info, rti.grad_lagrangian, rti.step_extra)]


def _ipm_and_hpipm(rti, memo: dict):
    """The step from the RTI's present inputs by the Riccati IPM and by HPIPM (the two C step variants built on the
    first call and kept in ``memo``): (the IPM's step, its outputs, HPIPM's outputs)."""
    if "steps" not in memo:
        memo["steps"] = (rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED, rti_module.RICCATI_OPTIONS),
                         rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED))
    ipm, hp = memo["steps"]
    args = (rti._w_in, rti._lam_in, rti._p, rti._v0)
    oi, oh = _outputs(rti), _outputs(rti)
    ipm.bind(*args, *oi)()
    hp.bind(*args, *oh)()
    return ipm, oi, oh


def _qp_kkt(rti, dw, lam_a):
    """KKT residuals of (dw, lam_a) on the unshifted QP of the step's inputs (CasADi's QP data, the same as the C
    step's to 1e-10, tests/test_rti_direct.py): the bound multipliers are what stationarity leaves,
    λx = −(H dw + g + Aᵀλa); returned: the largest |λ|·(distance to the bound of its sign) over rows and variables
    (|λ| itself where that bound is infinite: stationarity of a free variable, a wrong-signed multiplier), and the
    largest violation; and the QP's objective."""
    rti._graph_steps()   # the CasADi graphs, and with them the QP data functions, are built on first use
    d = rti._qp_parts["ecocacc_rti_step_plain"][0](w=rti._w_in, lam=rti._lam_in, p=rti._p, v0=float(rti._v0[0]))
    H, g, A = d["h"].full(), d["g"].full().ravel(), d["a"].full()
    lba, uba, lbx, ubx = (d[k].full().ravel() for k in ("lba", "uba", "lbx", "ubx"))
    Ad = A @ dw
    lam_x = -(H @ dw + g + A.T @ lam_a)
    viol = max(np.max(lba - Ad), np.max(Ad - uba), np.max(lbx - dw), np.max(dw - ubx), 0.0)

    def comp(lam, val, lo, hi):
        gap = np.abs(np.where(lam > 0, hi - val, val - lo))
        # an infinite bound: the multiplier itself (it must be 0); finite: the product
        return float(np.max(np.abs(lam) * np.where(np.isfinite(gap), gap, 1.0)))

    return max(comp(lam_a, Ad, lba, uba), comp(lam_x, dw, lbx, ubx)), viol, float(0.5 * dw @ H @ dw + g @ dw)


@pytest.mark.parametrize("cycle,steps", [("highway1", 120), ("udds", 60)])
def test_ipm_solves_the_qps_of_real_steps(direct, cycle, steps):
    """On the QPs of real steps (highway1: closing in to the gap minimum, the gap rows at dmin active; udds: from
    standstill, v >= 0 active), wherever the IPM solves the shifted QP, its step and its shift-corrected multipliers
    solve the unshifted QP (largest complementarity product <= 2e-8, violation <= 1e-9 or HPIPM's)
    and reach HPIPM's objective (speed mode, 12 iterations, whose KKT residuals stagnate at 1e-6..1e-3).
    Where it hands the QP to HPIPM, the step is HPIPM's own, exactly (as with rti.QP_SOLVER = "hpipm")."""
    cases = {"ipm": 0, "hpipm": 0, "dmin": 0, "standstill": 0}
    worst = []

    memo = {}

    def compare(rti):
        ipm, oi, oh = _ipm_and_hpipm(rti, memo)
        if not ipm.ipm_stats["last_by_ipm"]:
            np.testing.assert_array_equal(oi[0], oh[0])     # the QP went to HPIPM: HPIPM's step, exactly
            np.testing.assert_array_equal(oi[1], oh[1])
            cases["hpipm"] += 1
            return
        cases["ipm"] += 1
        dwi, dwh = oi[0] - rti._w_in, oh[0] - rti._w_in
        ki, kh = _qp_kkt(rti, dwi, oi[1]), _qp_kkt(rti, dwh, oh[1])
        # the IPM stops on the largest complementarity product, not the mean (riccati_ipm.c tq_residuals): every
        # product of the unshifted QP within 2x tol_comp (1e-8; the shift's multiplier correction rounds), and its own
        # residuals within its tolerances (stationarity, equality, inequality: largest entries). With the mean
        # (< 1e-8 over ~1200 rows) this residual was up to 7.4e-7 on these QPs (mpc/README.md at 32b9bf9).
        opt = rti_module.RICCATI_OPTIONS
        res = ipm.ipm_stats["last_residuals"]
        assert (res <= [opt["tol_stat"], opt["tol_eq"], opt["tol_ineq"], opt["tol_comp"]]).all(), res
        assert ki[0] <= 2 * opt["tol_comp"] and ki[1] <= max(1e-9, kh[1]), (ki, kh)
        worst.append(ki[:2] + kh[:2] + (abs(ki[2] - kh[2]),))
        # the same minimum: the objectives agree (the minimiser itself is poorly determined where the QP is nearly an
        # LP in some direction, rti.py HPIPM_NOTE: there HPIPM's iterate is 1e-4 away at a complementarity of 1e-6);
        # each solver's objective is within its duality gap, about its complementarity times the active rows
        # (highway1 step 120: 1.4e-6 apart at the IPM's 3.2e-8 and HPIPM's 5.9e-10)
        assert abs(ki[2] - kh[2]) <= 1e-6 * max(1.0, abs(kh[2])) + 100 * max(ki[0], kh[0]), (ki, kh)
        lam = oi[1].reshape(rti.N, rti.ngs)
        g_row = rti.nx + rti.nh                            # the first gap row (dmin − σg ≤ g − F_s)
        cases["dmin"] += bool(np.abs(lam[:, g_row]).max() > 1e-3)
        cases["standstill"] += bool(rti._v0[0] < 1e-3)

    _run(cycle, steps, compare)
    print(cycle, cases, "largest KKT residuals (IPM comp, viol; HPIPM comp, viol; objective difference):", np.max(worst, axis=0))
    assert cases["ipm"] >= 10, cases
    if cycle == "highway1":
        assert cases["dmin"] >= 5, cases
    else:
        assert cases["standstill"] >= 5, cases


def test_ipm_active_slacks_and_hpipm_fallback(direct, monkeypatch):
    """sudden_brake to 24 s (the target brakes at 20 s; the hard gap rows cannot be met, slacks active): every step
    the IPM takes has a violation and stationarity no worse than HPIPM's (up to 1e-2, its acceptance threshold);
    every other QP is HPIPM's step exactly. Measured: the active-slack QPs (21 here) are not convex (the ego cannot
    stop in time: the reduced Hessian is indefinite) and all go to HPIPM; the IPM takes ~140 of the others."""
    seen = {"slack": 0, "ipm": 0, "slack_hpipm": 0}

    memo = {}

    def check(rti):
        ipm, oi, oh = _ipm_and_hpipm(rti, memo)
        if ipm.ipm_stats["last_by_ipm"]:
            seen["ipm"] += 1
            # (the C step itself rejects an IPM step above 1e-6 / 1e-2: test against a bound it does not enforce)
            assert oi[2][0] <= max(oh[2][0], 1e-9) and oi[2][1] <= max(10 * oh[2][1], 1e-4), (oi[2], oh[2])
            if oi[4][1] > 1e-3:
                seen["slack"] += 1
        else:
            np.testing.assert_array_equal(oi[0], oh[0])
            seen["slack_hpipm"] += bool(oi[4][1] > 1e-3)

    _run("sudden_brake", 240, check)
    print("sudden_brake", seen)
    assert seen["slack"] + seen["slack_hpipm"] >= 1 and seen["ipm"] >= 10, seen


def test_ipm_hands_a_nonconvex_qp_to_hpipm(direct):
    """A QP made non-convex (the wheel force's curvature of every stage replaced by a large negative one, through a
    step variant whose IPM must then fail its Riccati pivots): the C step returns HPIPM's step and counts the QP
    as handed over; with the IPM off (QP_SOLVER "hpipm") the step is the same."""
    import casadi as ca  # noqa: F401

    out = {}

    def grab(rti):
        if "done" in out:
            return
        out["done"] = True
        ipm = rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED, rti_module.RICCATI_OPTIONS)
        hp = rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED)
        # a non-convex QP: the multiplier of every stage's power-envelope rows huge, so that the Hessian of the
        # Lagrangian (exact, through the envelope's curvature) has a negative definite block the shift cannot fix
        lam = rti._lam_in.copy().reshape(rti.N, rti.ngs)
        lam[:, rti.nx:rti.nx + rti.nh] = -1e6
        args = (rti._w_in, lam.ravel(), rti._p, rti._v0)
        oi, oh = _outputs(rti), _outputs(rti)
        s1 = ipm.bind(*args, *oi)()
        s2 = hp.bind(*args, *oh)()
        out["stats"], out["status"] = ipm.ipm_stats, (s1, s2)
        out["same"] = (np.array_equal(oi[0], oh[0], equal_nan=True), np.array_equal(oi[1], oh[1], equal_nan=True))

    _run("highway1", 3, grab)
    st = out["stats"]
    assert st["to_hpipm"] == 1 and st["rejected"] == 0 and not st["last_by_ipm"], st   # failed, not rejected
    assert out["same"] == (True, True)
    assert out["status"][0] == out["status"][1]
