"""The evaluator-consistent model's motoring envelope is the evaluator's: inside it, and tight."""

import numpy as np
import pytest

from ecocacc.controller_model import DRIVE_EDGE_GAP_M, EvaluatorModel, evaluator_drive_envelope
from ecocacc.params import preset
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.qss.thermal import thermal_profile
from ecocacc.vehicle import aero_drag_force_N, drag_coefficient, rolling_resistance_N

DT = 1e-4


def _over_torque(pr, v, force):
    """The evaluator's verdict on a short step at speed v with wheel force F at the worst-case acceleration."""
    p, q = pr.vehicle, qss_params_for(pr)
    v = np.atleast_1d(np.asarray(v, float))
    force = np.broadcast_to(np.asarray(force, float), v.shape)
    resist = aero_drag_force_N(v, drag_coefficient(DRIVE_EDGE_GAP_M, p), p) + rolling_resistance_N(p)
    a = (force - resist) / p.mass_kg
    trace = np.stack([v - 0.5 * a * DT, v + 0.5 * a * DT], axis=1).ravel()
    res = evaluate(trace, np.full(trace.size, DRIVE_EDGE_GAP_M), DT, pr, q)
    return np.asarray(res.steps["over_torque"][0::2], bool)


def test_thesis_drive_force_is_the_exact_torque_balance():
    """At the lowest speed: Tmax = F·rw/(gr·η) + parasitic drag + J·gr/rw·(F − rolling)/m, solved for F."""
    pr = preset("thesis")
    p, q = pr.vehicle, qss_params_for(pr)
    r, gr, eta, m = p.wheel_radius_m, p.gear_ratio, p.transmission_efficiency, p.mass_kg
    J = q.motor.rotor_inertia_kgm2
    drag_Nm = thermal_profile(np.array([0.0]), q).drag_force_N[0] * r / gr
    exact = (p.motor_torque_max_Nm - drag_Nm + J * gr * rolling_resistance_N(p) / (r * m)) \
        / (r / (gr * eta) + J * gr / (r * m))
    f_max, _ = evaluator_drive_envelope(pr)
    assert f_max == pytest.approx(exact, abs=1e-3)
    assert f_max < eta * p.motor_torque_max_Nm * gr / r     # the rotor's torque comes off η·Tmax·gr/rw


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_envelope_rows_inside_the_evaluators_envelope_and_tight(name):
    pr = preset(name)
    p = pr.vehicle
    f_max, p_max = evaluator_drive_envelope(pr)
    v = np.linspace(0.05, p.max_speed_mps * 0.999, 400)        # not the grid the envelope was read on
    allowed = np.minimum(f_max, p_max / v)
    assert not _over_torque(pr, v, allowed).any()
    # tight: 0.2 % more force is over the envelope where each row is set (lowest speed; the corner)
    corner = p.motor_power_max_W / (p.motor_torque_max_Nm * p.gear_ratio / p.wheel_radius_m)
    edge_v = np.array([1e-3, corner * 1.001])
    assert _over_torque(pr, edge_v, 1.002 * np.minimum(f_max, p_max / edge_v)).all()


def test_evaluator_model_uses_the_envelope():
    pr = preset("thesis")
    model = EvaluatorModel(pr, 0.1, 2.0, 20.0)
    f_max, p_max = evaluator_drive_envelope(pr)
    assert model.ubu[0] == f_max
    assert model.ubh[0] == p_max
