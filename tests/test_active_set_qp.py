"""The active-set QP solver of the C RTI step (ecocacc/mpc/active_set_qp.c): a KKT point of the QPs of real steps,
HPIPM's objective, and HPIPM's own step wherever it hands a QP over.

The default test session runs with compiled code off (conftest.py); these tests build the C step in a temporary
code cache themselves (fixture ``direct``) and skip only where no C compiler (or HPIPM's headers) exists.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from ecocacc.mpc import rti as rti_module  # noqa: E402

from .test_riccati_ipm import _outputs, _qp_kkt, _run  # noqa: E402


def _active_and_hpipm(rti, memo: dict, lam=None):
    """The step from the RTI's present inputs by the active-set solver and by HPIPM (C step variants built on the
    first call and kept in ``memo``): (the active-set step object, its outputs, HPIPM's outputs)."""
    if "steps" not in memo:
        memo["steps"] = (rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED, active_options=rti_module.ACTIVE_OPTIONS),
                         rti.c_step_variant(rti_module.HPIPM_OPTIONS_SHIFTED))
    act, hp = memo["steps"]
    args = (rti._w_in, rti._lam_in if lam is None else lam, rti._p, rti._v0)
    oa, oh = _outputs(rti), _outputs(rti)
    act.bind(*args, *oa)()
    hp.bind(*args, *oh)()
    return act, oa, oh


def _assert_kkt_point(rti, oa, oh):
    """The active-set step (outputs ``oa``) is a KKT point of the unshifted QP to 1e-9 and reaches HPIPM's objective
    (outputs ``oh``) within HPIPM's duality gap (about its complementarity times the active rows); the residuals
    (_qp_kkt: complementarity, violation, objective) of both."""
    ka, kh = _qp_kkt(rti, oa[0] - rti._w_in, oa[1]), _qp_kkt(rti, oh[0] - rti._w_in, oh[1])
    assert ka[0] <= 1e-9 and ka[1] <= 1e-9, (ka, kh)
    assert abs(ka[2] - kh[2]) <= 1e-6 * max(1.0, abs(kh[2])) + 100 * kh[0], (ka, kh)
    return ka, kh


@pytest.mark.parametrize("cycle,steps", [("highway1", 120), ("udds", 60)])
def test_active_set_solves_the_qps_of_real_steps(direct, cycle, steps):
    """On the QPs of real steps (highway1: closing in to the gap minimum, arcs of active gap rows at dmin; udds: from
    standstill, v >= 0 active), wherever the active-set solver returns a step, the step and its shift-corrected
    multipliers are a KKT point of the unshifted QP to rounding (largest |λ|·distance to its bound <= 1e-9,
    violation <= 1e-9: the active rows hold as equalities, the others are checked), where HPIPM (speed mode, 12
    iterations) stops at complementarity products up to ~1e-4; and it reaches HPIPM's objective within HPIPM's
    duality gap. Where it hands the QP to HPIPM, the step is HPIPM's own, exactly."""
    cases = {"active": 0, "hpipm": 0, "dmin": 0, "standstill": 0}
    worst = []
    memo = {}

    def compare(rti):
        act, oa, oh = _active_and_hpipm(rti, memo)
        if not act.active_stats["last_by_active"]:
            np.testing.assert_array_equal(oa[0], oh[0])     # handed over: HPIPM's step, exactly
            np.testing.assert_array_equal(oa[1], oh[1])
            cases["hpipm"] += 1
            return
        cases["active"] += 1
        ka, kh = _assert_kkt_point(rti, oa, oh)
        worst.append(ka[:2] + kh[:2] + (abs(ka[2] - kh[2]),))
        lam = oa[1].reshape(rti.N, rti.ngs)
        g_row = rti.nx + rti.nh                            # the first gap row (dmin − σg ≤ g − F_s)
        cases["dmin"] += bool(np.abs(lam[:, g_row]).max() > 1e-3)
        cases["standstill"] += bool(rti._v0[0] < 1e-3)

    _run(cycle, steps, compare)
    print(cycle, cases, "largest KKT residuals (active set comp, viol; HPIPM comp, viol; objective difference):",
          np.max(worst, axis=0))
    assert cases["active"] >= 0.8 * steps, cases
    if cycle == "highway1":
        assert cases["dmin"] >= 20, cases
    else:
        assert cases["standstill"] >= 5, cases


def test_active_set_with_active_slacks(direct):
    """sudden_brake to 24 s (the target brakes at 20 s; the hard gap rows cannot be met, slacks active): every step
    the active-set solver takes is a KKT point of the unshifted QP, slack steps included, with HPIPM's objective;
    every other QP is HPIPM's step exactly."""
    seen = {"slack": 0, "active": 0, "slack_hpipm": 0}
    memo = {}

    def check(rti):
        act, oa, oh = _active_and_hpipm(rti, memo)
        if act.active_stats["last_by_active"]:
            seen["active"] += 1
            _assert_kkt_point(rti, oa, oh)
            seen["slack"] += bool(oa[4][1] > 1e-3)
        else:
            np.testing.assert_array_equal(oa[0], oh[0])
            seen["slack_hpipm"] += bool(oa[4][1] > 1e-3)

    _run("sudden_brake", 240, check)
    print("sudden_brake", seen)
    assert seen["slack"] + seen["slack_hpipm"] >= 1 and seen["active"] >= 100, seen


def test_active_set_hands_a_nonconvex_qp_to_hpipm(direct):
    """A QP made non-convex (the power-envelope rows' multipliers made huge, so that the Hessian of the Lagrangian has
    a negative definite block the shift cannot fix; from those multipliers the guess also has both envelope rows of
    every stage active): the solver fails (a non-positive pivot of a reduced Hessian, status 2, or dependent active
    rows, status 5), counts the QP as handed on, and the C step returns HPIPM's step, exactly."""
    out = {}

    def grab(rti):
        if "done" in out:
            return
        out["done"] = True
        lam = rti._lam_in.copy().reshape(rti.N, rti.ngs)
        lam[:, rti.nx:rti.nx + rti.nh] = -1e6
        act, oa, oh = _active_and_hpipm(rti, {}, lam=lam.ravel())
        out["stats"] = act.active_stats
        out["same"] = (np.array_equal(oa[0], oh[0], equal_nan=True), np.array_equal(oa[1], oh[1], equal_nan=True))

    _run("highway1", 3, grab)
    st = out["stats"]
    assert st["handed_on"] == 1 and st["solved"] == 0 and not st["last_by_active"] and st["last_status"] in (2, 5), st
    assert out["same"] == (True, True)
