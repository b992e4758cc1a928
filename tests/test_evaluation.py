"""Run evaluation: energy frame and summary keys, savings and the end-state correction."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from ecocacc.evaluation import (EndState, corrected_savings, end_state_correction, savings_pct)
from ecocacc.params import preset
from ecocacc.qss import evaluate, qss_params_for
from ecocacc.report import write_run
from ecocacc.runner import run_scenario
from ecocacc.scenario import load_scenario

from .paths import TRACES, closed_loop_scenarios

TWO = """\
name: two
target:
  trace: trace.csv
  window_s: [0, 120]
  initial_gap_m: 12
vehicle: thesis
ts_s: 0.1
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  close: {type: fixed-gap, gap_m: 6}
"""


@pytest.fixture(scope="module")
def two_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("two")
    shutil.copy(TRACES / "hwfet.csv", d / "trace.csv")
    (d / "s.yaml").write_text(TWO)
    return run_scenario(load_scenario(d / "s.yaml")), d


def test_every_run_gets_energy_keys_and_frame(two_run):
    result, _ = two_run
    for name, s in result.summaries.items():
        assert s["energy_kWh"] > 0 and s["wh_per_km"] > 0
        assert s["energy_balance_relative"] < 1e-9
        assert s["energy_kWh"] == pytest.approx(result.energy[name].totals["battery_chem_J"] / 3.6e6)
    assert "savings_pct" not in result.summaries["acc"]
    close = result.summaries["close"]
    assert np.isfinite(close["savings_pct"]) and np.isfinite(close["savings_corrected_pct"])
    # following closer saves energy (slipstream), and the close follower ends 6 m further along
    assert close["savings_pct"] > 0
    assert close["end_state_correction_kWh"] < 0
    frame = result.frames["energy"]
    for col in ("controller", "t_s", "wheel_force_N", "motor_torque_Nm", "motor_speed_radps", "battery_power_W", "soc",
                "drag_J", "rolling_J", "brake_J", "transmission_loss_J", "motor_loss_J", "battery_loss_J", "auxiliary_J"):
        assert col in frame.columns, col
    assert set(frame["controller"]) == {"acc", "close"}
    assert len(frame) == sum(t.steps for t in result.trajectories.values())
    assert not frame[["wheel_force_N", "battery_power_W", "soc"]].isna().any().any()


def test_run_folder_has_energy_parquet_and_plots(two_run, tmp_path):
    result, _ = two_run
    out = write_run(result, tmp_path / "run")
    df = pd.read_parquet(out / "energy.parquet")
    assert {"controller", "soc", "battery_power_W"} <= set(df.columns)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"]["close"]["savings_pct"] == pytest.approx(result.summaries["close"]["savings_pct"])
    for png in ("energy_cumulative.png", "soc.png", "energy_breakdown.png"):
        assert (out / "plots" / png).stat().st_size > 1000


def _pair(v_c_end=0.0, extra_m=0.0):
    pr = preset("thesis")
    v = np.concatenate([np.linspace(0, 20, 101), np.full(300, 20.0), np.linspace(20, 0, 101)])
    base = evaluate(v, None, 0.1, pr)
    return pr, base


def test_identical_end_states_give_zero_correction():
    pr, base = _pair()
    end = EndState(0.0, base.totals["distance_m"])
    corr = end_state_correction(base, end, base, end)
    assert corr["total_J"] == 0.0
    sv = corrected_savings(base, end, base, end)
    assert sv["savings_pct"] == 0.0 and sv["savings_corrected_pct"] == 0.0


def test_distance_shortfall_is_charged_at_the_baselines_energy_per_metre():
    pr, base = _pair()
    s_b = base.totals["distance_m"]
    corr = end_state_correction(base, EndState(0.0, s_b - 10.0), base, EndState(0.0, s_b))
    assert corr["distance_J"] == pytest.approx(10.0 * base.totals["battery_chem_J"] / s_b, rel=1e-12)
    assert corr["kinetic_J"] == 0.0


def test_kinetic_surplus_is_credited_at_regeneration_efficiency_and_deficit_charged_at_drive_efficiency():
    pr, base = _pair()
    q = qss_params_for(pr)
    p = pr.vehicle
    m_eff = p.mass_kg + q.vehicle.wheel_inertia_kgm2 / p.wheel_radius_m**2 + q.motor.rotor_inertia_kgm2 * (p.gear_ratio / p.wheel_radius_m) ** 2
    s = base.totals["distance_m"]
    faster = end_state_correction(base, EndState(5.0, s), base, EndState(0.0, s))
    assert faster["kinetic_J"] == pytest.approx(-0.5 * m_eff * 25.0, rel=1e-12)
    assert faster["total_J"] == pytest.approx(faster["kinetic_J"] * faster["eta_regen"], rel=1e-12)
    slower = end_state_correction(base, EndState(0.0, s), base, EndState(5.0, s))
    assert slower["total_J"] == pytest.approx(0.5 * m_eff * 25.0 / slower["eta_drive"], rel=1e-12)
    assert 0.5 < slower["eta_drive"] < 1.0 and 0.3 < faster["eta_regen"] < 1.0


def test_savings_pct():
    assert savings_pct(90.0, 100.0) == pytest.approx(10.0)
    assert np.isnan(savings_pct(1.0, 0.0))


def test_scenario_evaluator_overrides_reach_the_evaluation(tmp_path):
    shutil.copy(TRACES / "hwfet.csv", tmp_path / "trace.csv")
    (tmp_path / "s.yaml").write_text(TWO.replace("  close: {type: fixed-gap, gap_m: 6}\n", "")
                                     + "evaluator:\n  auxiliary: {power_W: 1000}\n")
    sc = load_scenario(tmp_path / "s.yaml")
    assert sc.qss_params.auxiliary.power_W == 1000
    r = run_scenario(sc)
    assert r.summaries["acc"]["energy_breakdown_kWh"]["auxiliary"] == pytest.approx(1000 * 120 / 3.6e6, rel=1e-9)


def test_bad_evaluator_override_is_an_input_error(tmp_path):
    from ecocacc.errors import InputError

    shutil.copy(TRACES / "hwfet.csv", tmp_path / "trace.csv")
    (tmp_path / "s.yaml").write_text(TWO + "evaluator:\n  motor: {copper: 2}\n")
    with pytest.raises(InputError, match=r"evaluator\.motor\.copper.*unknown key"):
        load_scenario(tmp_path / "s.yaml")


@pytest.mark.slow
@pytest.mark.parametrize("config", closed_loop_scenarios())
def test_full_runs_of_bundled_scenarios_close_the_balance(config, bundled_runs):
    result = bundled_runs(config)
    for name, r in result.energy.items():
        assert r.totals["balance_relative"] < 1e-9, name
        assert result.summaries[name]["energy_kWh"] > 0
