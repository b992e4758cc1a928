"""Ambient temperature in the evaluator: cabin climate, parasitic drag, battery resistance; preset files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.errors import InputError
from ecocacc.params import preset
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.qss.params import BMW_I3_PRESET_FILE, QSSParams
from ecocacc.qss.presets import apply_preset_file, read_preset_file
from ecocacc.qss.thermal import (KELVIN, R_GAS, battery_resistance_factor, cabin_steady_power_W, parasitic_drag_N,
                                 thermal_profile)

from .paths import CONFIGS, ROOT


def q_with(**over) -> QSSParams:
    return QSSParams().with_overrides(over)


def test_steady_climate_power_is_ua_times_difference_over_efficiency():
    c = QSSParams().climate
    cold = q_with(ambient_C=-7.0)
    th = thermal_profile(np.arange(0, 100, 0.1), cold)
    assert th.climate_power_W == pytest.approx(c.cabin_conductance_W_per_K * (c.heating_set_point_C + 7.0) / c.heater_efficiency)
    hot = q_with(ambient_C=35.0)
    expect = c.cabin_conductance_W_per_K * (35.0 - c.cooling_set_point_C) / c.cooling_cop
    assert thermal_profile(np.arange(0, 10, 0.1), hot).climate_power_W == pytest.approx(expect)
    assert cabin_steady_power_W(35.0, c) == pytest.approx(expect)
    # inside the comfort band (the default ambient 23 °C) the climate only ventilates: no load
    assert np.all(thermal_profile(np.arange(0, 10, 0.1), QSSParams()).climate_power_W == 0.0)
    assert cabin_steady_power_W(22.5, c) == 0.0


def test_cold_start_heats_at_capacity_along_the_exponential_then_holds_the_set_point():
    q = q_with(ambient_C=-10.0, climate={"cold_start": True, "cabin_capacity_J_per_K": 2e5,
                                          "cabin_conductance_W_per_K": 50.0, "heater_max_W": 4000.0})
    c = q.climate
    t = np.arange(0, 4000, 0.1)
    th = thermal_profile(t, q)
    tau = c.cabin_capacity_J_per_K / c.cabin_conductance_W_per_K
    t_inf = -10.0 + c.heater_max_W / c.cabin_conductance_W_per_K           # 70 °C: the set point is reached
    t_reach = tau * math.log((t_inf + 10.0) / (t_inf - c.heating_set_point_C))
    before = t < t_reach - 1
    exact = t_inf + (-10.0 - t_inf) * np.exp(-t[before] / tau)
    assert np.max(np.abs(th.cabin_C[before] - exact)) < 2e-3                 # explicit Euler, τ/Ts = 40 000
    assert np.all(th.climate_power_W[before] == c.heater_max_W)
    after = t > t_reach + 1
    assert th.climate_power_W[after] == pytest.approx(c.cabin_conductance_W_per_K * (c.heating_set_point_C + 10.0))
    assert th.cabin_C[after] == pytest.approx(c.heating_set_point_C)


def test_parked_car_draws_no_climate_and_cools_towards_ambient():
    q = q_with(ambient_C=-5.0)            # warm start: cabin at 22 °C
    t = np.arange(0, 600, 1.0)
    on = t >= 300
    th = thermal_profile(t, q, on=on)
    assert np.all(th.climate_power_W[~on] == 0.0)
    c = q.climate
    tau = c.cabin_capacity_J_per_K / c.cabin_conductance_W_per_K
    expect = -5.0 + (22.0 + 5.0) * np.exp(-299.0 / tau)
    assert th.cabin_C[299] == pytest.approx(expect, abs=0.05)
    assert th.climate_power_W[300] == c.heater_max_W / c.heater_efficiency   # re-heating after the soak


def test_arrhenius_factor_and_parasitic_drag_exact():
    assert battery_resistance_factor(23.0, 20_000.0, 23.0) == 1.0
    assert battery_resistance_factor(-7.0, 0.0, 23.0) == 1.0
    f = battery_resistance_factor(-7.0, 20_000.0, 23.0)
    assert f == pytest.approx(math.exp(20_000.0 / R_GAS * (1 / (KELVIN - 7) - 1 / (KELVIN + 23))))
    assert f > 2.0
    tr = QSSParams().transmission.replace(temperature_drag_N=10.0, temperature_drag_per_K=0.05)
    assert parasitic_drag_N(23.0, tr) == 0.0
    assert parasitic_drag_N(-7.0, tr) == pytest.approx(10.0 * (math.exp(1.5) - 1.0))
    assert parasitic_drag_N(35.0, tr) < 0.0


def test_default_ambient_leaves_the_evaluator_unchanged():
    """At 23 °C (default, warm) the thermal terms vanish: identical to the climate switched off."""
    pr = preset("bmw-i3")
    v = 10 + 5 * np.sin(np.arange(0, 200, 0.1) / 10)
    q = qss_params_for(pr)
    a = evaluate(v, None, 0.1, pr, q)
    b = evaluate(v, None, 0.1, pr, q.with_overrides({"climate": {"enabled": False},
                                                     "transmission": {"temperature_drag_N": 0.0},
                                                     "battery": {"resistance_activation_energy_J_per_mol": 0.0}}))
    assert a.totals["battery_chem_J"] == b.totals["battery_chem_J"]


def test_cold_ambient_at_standstill_draws_aux_plus_heating_and_balance_closes():
    pr = preset("bmw-i3")
    q = qss_params_for(pr).with_overrides({"ambient_C": -7.0})
    n = 600
    r = evaluate(np.zeros(n), None, 0.1, pr, q)
    c = q.climate
    heat = c.cabin_conductance_W_per_K * (c.heating_set_point_C + 7.0) / c.heater_efficiency
    assert r.totals["battery_terminal_J"] == pytest.approx((q.auxiliary.power_W + heat) * (n - 1) * 0.1, rel=1e-12)
    v = 12 + 6 * np.sin(np.arange(0, 300, 0.1) / 15)
    cold = evaluate(v, None, 0.1, pr, q.with_overrides({"climate": {"cold_start": True}}))
    warm = evaluate(v, None, 0.1, pr, qss_params_for(pr))
    assert cold.balance_relative < 1e-9
    assert cold.totals["battery_loss_J"] > 1.5 * warm.totals["battery_loss_J"]   # Arrhenius resistance
    assert cold.totals["transmission_loss_J"] > warm.totals["transmission_loss_J"]  # cold driveline


def test_shipped_preset_file_is_the_one_place_of_the_calibrated_values():
    raw = read_preset_file(BMW_I3_PRESET_FILE)
    assert raw["vehicle"] == "bmw-i3" and raw["source"].startswith("ecocacc calibrate ")
    q = qss_params_for("bmw-i3")
    for block, fields in raw["evaluator"].items():
        for k, v in fields.items():
            assert getattr(getattr(q, block), k) == pytest.approx(v), (block, k)
    # the thesis preset borrows the cabin model and the battery's activation energy
    t = qss_params_for("thesis")
    assert t.climate == q.climate
    assert t.battery.resistance_activation_energy_J_per_mol == q.battery.resistance_activation_energy_J_per_mol


@pytest.mark.parametrize("content,words", [
    ("vehicle: bmw-i3\nevaluator: {climate: {cooling_cop: -1}}\n", ["evaluator.climate.cooling_cop", "-1"]),
    ("vehicle: bmw-i3\nevaluator: {cabin: {x: 1}}\n", ["evaluator.cabin"]),
    ("vehicle: bmw-i3\nextra: 1\nevaluator: {}\n", ["extra", "unknown key"]),
    ("vehicle: bmw-i3\n", ["evaluator", "missing"]),
    ("vehicle: thesis\nevaluator: {}\n", ["vehicle", "thesis"]),
])
def test_preset_file_errors_are_one_line(tmp_path, content, words):
    p = tmp_path / "p.yaml"
    p.write_text(content)
    with pytest.raises(InputError) as exc:
        apply_preset_file(qss_params_for("bmw-i3"), p, "bmw-i3")
    for w in words:
        assert w in str(exc.value)
    assert str(p) in str(exc.value)
    r = CliRunner().invoke(main, ["evaluate", str(ROOT / "traces" / "udds.csv"), "--vehicle", "bmw-i3", "--preset", str(p)])
    assert r.exit_code == 2 and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


def _scenario(tmp_path, evaluator: dict) -> str:
    raw = yaml.safe_load((CONFIGS / "highway1.yaml").read_text())
    raw["target"]["trace"] = str(ROOT / "traces" / "hwfet.csv")
    raw["evaluator"] = evaluator
    raw["controllers"] = {"acc": {"type": "fixed-gap", "gap_m": 12}}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(raw))
    return str(p)


def test_scenario_names_a_preset_file_and_an_ambient(tmp_path):
    from ecocacc.scenario import load_scenario

    (tmp_path / "i3.yaml").write_text(BMW_I3_PRESET_FILE.read_text().replace("power_W: 210.533", "power_W: 111.0"))
    sc = load_scenario(_scenario(tmp_path, {"preset": "i3.yaml", "ambient_C": -7}))
    assert sc.qss_params.ambient_C == -7.0
    assert sc.qss_params.auxiliary.power_W == 111.0
    with pytest.raises(InputError) as exc:
        load_scenario(_scenario(tmp_path, {"preset": "none.yaml"}))
    assert "evaluator.preset" in str(exc.value) and "none.yaml" in str(exc.value)
    with pytest.raises(InputError) as exc:
        load_scenario(_scenario(tmp_path, {"ambient_C": 90}))
    assert "evaluator.ambient_C" in str(exc.value)


def test_evaluate_cli_ambient():
    tr = str(ROOT / "traces" / "udds.csv")
    warm = json.loads(CliRunner().invoke(main, ["evaluate", tr, "--vehicle", "bmw-i3", "--format", "json"]).output)
    cold = json.loads(CliRunner().invoke(main, ["evaluate", tr, "--vehicle", "bmw-i3", "--ambient-C", "-7",
                                                "--format", "json"]).output)
    assert warm["climate_kWh"] == 0.0 and cold["climate_kWh"] > 0.3
    assert cold["energy_kWh"] > warm["energy_kWh"] + cold["climate_kWh"]
