"""The RTI's globalised step (rti.py LINESEARCH_NOTE): the exact-penalty merit and the backtracking on it."""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.mpc.spec import EcoCACCSpec
from ecocacc.params import preset

ca = pytest.importorskip("casadi")
from ecocacc.controller_model import build_controller_model  # noqa: E402
from ecocacc.mpc import rti as rti_module  # noqa: E402
from ecocacc.mpc.controller import EcoCACC  # noqa: E402

TS = 0.1
THESIS = preset("thesis")


def _ramp(n, v0, a, gap):
    t = np.arange(n + 1) * TS
    return gap + v0 * t + 0.5 * a * t * t, v0 + a * t


def _decelerating_target_optimum():
    """A 5 s Eco-CACC with the evaluator model and IPOPT's optimum behind a decelerating target 1 m beyond dmin:
    (controller, its RTI, target positions, speeds, the optimum)."""
    spec = EcoCACCSpec(horizon_s=5.0)
    model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
    ctrl = EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    g, vt = _ramp(ctrl.horizon_steps, 25.0, -0.2, 3.0)
    exact = ctrl.ocp.solve(25.0, g, vt)
    assert exact.success
    return ctrl, ctrl.rti, g, vt, exact


@pytest.fixture(scope="module")
def stepped():
    """An RTI with the evaluator model after one step from a perturbed IPOPT optimum (a decelerating target
    1 m beyond dmin): its starting point, new iterate and data."""
    ctrl, rti, g, vt, exact = _decelerating_target_optimum()
    ctrl._load_rti(exact)
    rti.w[rti.iu[:, 0]] *= 1.1
    rti.step(25.0, g, vt)
    return rti, g, vt


def test_merit_is_the_step_cost_and_its_slope(stepped):
    """The merit's cost at α = 0 and 1 is the stage and terminal cost at the start and at the new iterate (the
    C step's own figure), its penalty with unit weights the sum of the rows' violations (≥ the largest, which
    the KKT check reports), and the slope the cost's derivative along the step (central difference)."""
    rti, g, vt = stepped
    ev, alphas, cost, pen, slope = rti._merit
    w_new = rti.w_out.copy()
    np.copyto(rti._ls_w0, rti._w_in)
    np.subtract(w_new, rti._ls_w0, out=rti._ls_d)
    rti._ls_nu[:] = 1.0
    alphas[:] = (0.0, 1.0)
    ev()
    assert np.abs(rti._ls_d).max() > 1e-2                  # a real step
    assert cost[1] == pytest.approx(rti.info[3], rel=1e-12)
    assert pen[1] >= rti.info[0] * (1 - 1e-12) and pen[1] <= rti.ng * rti.info[0] + 1e-15
    assert pen[0] > 1e-3 > pen[1]                           # the start violates the rows of the new x0
    c0, s0 = cost[0], slope[0]
    h = 1e-6
    alphas[:] = (-h, h)
    ev()
    assert s0 == pytest.approx((cost[1] - cost[0]) / (2 * h), rel=1e-5)
    assert c0 == pytest.approx(0.5 * (cost[0] + cost[1]), rel=1e-9)


def _searcher(rti, monkeypatch):
    """``run(phi, dphi)``: the line search from the stepped iterate's full step on a fake merit φ(α) with slope
    dphi at 0 (the merit's buffers filled by φ); returns globalise's step size."""
    w_full, lam_full = rti.w_out.copy(), rti.lam_out.copy()
    _, alphas, cost, pen, slope = rti._merit

    def run(phi, dphi):
        def fake():
            for i in range(2):
                cost[i], pen[i] = phi(alphas[i]), 0.0
            slope[0] = dphi
        monkeypatch.setattr(rti, "_merit", (fake, alphas, cost, pen, slope))
        rti.w_out[:], rti.lam_out[:] = w_full, lam_full
        rti.info[2] = 1.0
        return rti.globalise()

    return run


def test_backtracking_takes_the_first_step_size_with_sufficient_decrease(stepped, monkeypatch):
    """With a merit φ(α) = (α − 0.2)² (slope −0.4 at 0), Armijo with η = 1e-4 fails at α = 1 and 0.5
    (φ = 0.64, 0.09 > 0.04) and holds at 0.25 (0.0025): the new iterate and multipliers move a quarter of
    the way from the start; no step size decreasing it takes the shortest, a non-descent one the full step."""
    rti = stepped[0]
    w_in, lam_in = rti._w_in.copy(), rti._lam_in.copy()
    w_full, lam_full = rti.w_out.copy(), rti.lam_out.copy()
    run = _searcher(rti, monkeypatch)

    assert run(lambda a: (a - 0.2) ** 2, -0.4) == 0.25
    w0 = w_in.copy()
    w0[:rti.nx] = w_full[:rti.nx]
    np.testing.assert_allclose(rti.w_out, w0 + 0.25 * (w_full - w0), rtol=0, atol=1e-14)
    np.testing.assert_allclose(rti.lam_out, lam_in + 0.25 * (lam_full - lam_in), rtol=0, atol=1e-12)
    assert rti.w_out[0] == w_full[0]                        # the measured initial state, whatever α
    assert run(lambda a: 1.0 + a, -0.6) == rti_module.LINESEARCH_ALPHAS[-1]
    assert run(lambda a: 1.0 + a, 0.5) == 1.0 and np.array_equal(rti.w_out, w_full)
    assert run(lambda a: -a, -1.0) == 1.0 and np.array_equal(rti.w_out, w_full)
    rti.info[2] = 0.5 * rti_module.LINESEARCH_MIN_STEP      # a short step is not searched
    monkeypatch.setattr(rti, "_merit", None)
    assert rti.globalise() == 1.0


def test_search_outcome_is_recorded(stepped, monkeypatch):
    """globalise records what it did (REITERATE_NOTE's trigger): 1 the full step accepted, 2 shortened (also when no
    step size decreases the merit enough: the shortest), 3 not a descent direction, 0 not searched."""
    rti = stepped[0]
    w_full, lam_full = rti.w_out.copy(), rti.lam_out.copy()
    search = _searcher(rti, monkeypatch)

    def run(phi, dphi):
        search(phi, dphi)
        return rti.last_search

    assert run(lambda a: -a, -1.0) == 1
    assert run(lambda a: (a - 0.2) ** 2, -0.4) == 2
    assert run(lambda a: 1.0 + a, -0.6) == 2
    assert run(lambda a: 1.0 + a, 0.5) == 3
    monkeypatch.setattr(rti, "reiterate_when", "shortened")
    assert rti.wants_another_iteration()
    run(lambda a: -a, -1.0)
    assert not rti.wants_another_iteration()
    monkeypatch.setattr(rti, "reiterate_when", "long")
    assert rti.wants_another_iteration()
    rti.info[2] = 0.5 * rti_module.LINESEARCH_MIN_STEP
    rti.globalise()
    assert rti.last_search == 0 and not rti.wants_another_iteration()
    rti.w_out[:], rti.lam_out[:] = w_full, lam_full


def _fresh_step(ctrl, g, vt, exact):
    """The RTI of ``ctrl`` one step from the perturbed optimum (the fixture's step), globalised."""
    rti = ctrl.rti
    ctrl._load_rti(exact)
    rti.w[rti.iu[:, 0]] *= 1.1
    rti.step(25.0, g, vt)
    rti.globalise()


def test_reiteration_is_another_globalised_step_from_the_new_iterate(monkeypatch):
    """One more iteration (controller._rti_reiterate) is the RTI step on the same data started from the globalised
    new iterate, globalised again: the same iterate as those two calls made by hand; an iteration that fails the
    KKT check leaves the iterate before it."""
    ctrl, rti, g, vt, exact = _decelerating_target_optimum()
    _fresh_step(ctrl, g, vt, exact)
    first = rti.w_out.copy()
    rti.iterate_again()
    assert ctrl._rti_ok(rti.info[0], rti.info[1])
    rti.globalise()
    by_hand, lam_by_hand = rti.w_out.copy(), rti.lam_out.copy()
    assert np.abs(by_hand - first).max() > 1e-6             # the second iteration moved the iterate

    calls = iter([True, False])
    monkeypatch.setattr(rti, "reiterate_max", 3)
    monkeypatch.setattr(rti, "wants_another_iteration", lambda: next(calls))
    _fresh_step(ctrl, g, vt, exact)
    np.testing.assert_array_equal(rti.w_out, first)
    ctrl._rti_reiterate()
    np.testing.assert_array_equal(rti.w_out, by_hand)
    np.testing.assert_array_equal(rti.lam_out, lam_by_hand)
    assert ctrl.rti_reiterations == 1 and ctrl.rti_reiterations_failed == 0

    monkeypatch.setattr(rti, "wants_another_iteration", lambda: True)
    monkeypatch.setattr(ctrl, "_rti_ok", lambda viol, stat: False)
    _fresh_step(ctrl, g, vt, exact)
    lam_first = rti.lam_out.copy()
    ctrl._rti_reiterate()
    np.testing.assert_array_equal(rti.w_out, first)
    np.testing.assert_array_equal(rti.lam_out, lam_first)
    assert ctrl.rti_reiterations == 1 and ctrl.rti_reiterations_failed == 1


def test_watchdog_keeps_the_full_step_and_its_next_iteration_only_if_the_merit_fell(monkeypatch):
    """A shortened step under the watchdog (controller._rti_watchdog): the full step, one more iteration from it and
    its search; kept when the first search's merit at the end is below its start by Armijo's margin, else the
    shortened step comes back. The merit is a stand-in φ(α) = (α − 0.2)² + offset (α = 0.25 chosen each search)."""
    spec = EcoCACCSpec(horizon_s=5.0)
    model = build_controller_model(THESIS, spec.power_model, TS, spec.dmin_m, spec.dmax_m)
    ctrl = EcoCACC("eco", spec, THESIS.vehicle, None, TS, model=model)
    rti, n = ctrl.rti, ctrl.horizon_steps
    monkeypatch.setattr(rti, "watchdog", True)
    g, vt = _ramp(n, 25.0, -0.2, 3.0)
    exact = ctrl.ocp.solve(25.0, g, vt)
    assert exact.success
    _, alphas, cost, pen, slope = rti._merit
    offset = [0.0]

    def fake():
        for i in range(2):
            cost[i], pen[i] = (alphas[i] - 0.2) ** 2 + offset[0], 0.0
        slope[0] = -0.4
    monkeypatch.setattr(rti, "_merit", (fake, alphas, cost, pen, slope))

    def shortened_step():
        offset[0] = 0.0
        ctrl._load_rti(exact)
        rti.w[rti.iu[:, 0]] *= 1.1
        rti.step(25.0, g, vt)
        rti.info[2] = 1.0
        full = rti.w_out.copy()
        assert rti.globalise() == 0.25 and rti.last_search == 2
        return full

    full = shortened_step()
    short = rti.w_out.copy()
    rti.restore_full_step()
    np.testing.assert_array_equal(rti.w_out, full)
    offset[0] = -1.0                                        # the merit fell after the next iteration
    rti.iterate_again()
    rti.info[2] = 1.0
    rti.globalise()
    expected = rti.w_out.copy()

    real_again = rti.iterate_again

    def again():
        info = real_again()
        offset[0] = next(offsets)
        rti.info[2] = 1.0
        return info
    monkeypatch.setattr(rti, "iterate_again", again)
    offsets = iter([-1.0])
    shortened_step()
    ctrl._rti_watchdog()
    np.testing.assert_array_equal(rti.w_out, expected)
    assert ctrl.rti_watchdog_steps == 1 and ctrl.rti_watchdog_rejected == 0
    offsets = iter([0.0])                                   # no decrease: the shortened step is kept
    shortened_step()
    ctrl._rti_watchdog()
    np.testing.assert_array_equal(rti.w_out, short)
    assert ctrl.rti_watchdog_steps == 1 and ctrl.rti_watchdog_rejected == 1 and rti.last_search == 2
