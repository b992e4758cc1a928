"""Power-model fit to the evaluator's map (thesis §4.2) and the fit-powertrain command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.params import PowerModelParams, preset
from ecocacc.qss.fit import _eq418, _fit, fit_power_models, fitted_power_model, folded_map_points


def test_fit_recovers_known_coefficients_with_intervals():
    rng = np.random.default_rng(1)
    T = rng.uniform(-200, 200, 400)
    w = rng.uniform(1, 300, 400)
    true = (1.05, 0.12, 3.0, 8.0, -50.0)
    y = _eq418(np.stack([T, w]), *true) + rng.normal(0, 20.0, 400)
    f = _fit(_eq418, np.stack([T, w]), y, ("b1", "b2", "b1p", "b0", "b0p"), "4.18")
    for v, (lo, hi), t in zip(f.values, f.ci95, true):
        assert lo < v < hi
        assert abs(v - t) < 2.0 * (hi - lo) / 2  # within ~4 standard errors
    assert f.r2 > 0.99
    exact = _fit(_eq418, np.stack([T, w]), _eq418(np.stack([T, w]), *true), ("b1", "b2", "b1p", "b0", "b0p"), "4.18")
    assert np.allclose(exact.values, true, rtol=1e-6)


def test_transmission_is_folded_in_as_the_thesis_does():
    pr = preset("thesis")
    pts = folded_map_points(pr)
    assert pts.eta_transmission == 0.9
    mot = pts.torque_Nm > 0
    gen = pts.torque_Nm < 0
    mech = pts.torque_Nm * pts.speed_radps
    # motoring draws more than the mechanical power / 0.9, generating returns less than 0.9 of it
    assert np.all(pts.power_W[mot] > mech[mot] / 0.9)
    assert np.all(pts.power_W[gen] > mech[gen] * 0.9 - 1e-9)
    assert np.all(np.abs(pts.torque_Nm) <= pr.vehicle.motor_torque_max_Nm + 1e-9)


@pytest.mark.parametrize("name", ["thesis", "bmw-i3"])
def test_fits_and_fitted_power_model(name):
    f419, f418, _ = fit_power_models(preset(name))
    for f in (f419, f418):
        assert np.all(f.ci95[:, 0] < f.values) and np.all(f.values < f.ci95[:, 1])
    assert 0.9 < f419.values[0] < 1.2 and f419.values[1] > 0
    pm = fitted_power_model(name)
    assert isinstance(pm, PowerModelParams)
    assert pm.b1 == pytest.approx(f419.values[0]) and pm.b0 == 0.0
    ext = fitted_power_model(name, extended=True)
    assert ext.b0 == pytest.approx(f418.values[3])


def test_fit_powertrain_cli_table_and_json(tmp_path):
    r = CliRunner().invoke(main, ["fit-powertrain", "--vehicle", "thesis"])
    assert r.exit_code == 0, r.output
    assert "eq. 4.19" in r.output and "eq. 4.18" in r.output and "b1" in r.output and "95 %" in r.output
    r = CliRunner().invoke(main, ["fit-powertrain", "--vehicle", "bmw-i3", "--format", "json"])
    data = json.loads(r.output)
    assert set(data["eq_4_19"]["coefficients"]) == {"b1", "b2"}
    assert len(data["eq_4_18"]["coefficients"]["b0"]["ci95"]) == 2


def test_fit_powertrain_bad_map(tmp_path):
    r = CliRunner().invoke(main, ["fit-powertrain", "--map", str(tmp_path / "none.csv")])
    assert r.exit_code == 2 and "missing file" in r.output and "Traceback" not in r.output
    bad = tmp_path / "bad.csv"
    bad.write_text("# power_W: 12000\ntorque_Nm,speed_radps\n0,0\n")
    r = CliRunner().invoke(main, ["fit-powertrain", "--map", str(bad)])
    assert r.exit_code == 2 and "torque_max_Nm" in r.output
    assert len(r.output.strip().splitlines()) == 1
