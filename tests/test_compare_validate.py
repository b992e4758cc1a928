"""`ecocacc compare` and `ecocacc validate` on real run folders."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from click.testing import CliRunner

from ecocacc.cli import main

from .paths import TRACES

SCEN = """\
name: mini
target:
  trace: {trace}
  window_s: [300, 360]
  initial_gap_m: 12
vehicle: thesis
baseline: acc
controllers:
  acc: {{type: fixed-gap, gap_m: 12}}
  far: {{type: fixed-gap, gap_m: 18, convergence_rate_per_s: 0.3}}
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    (d / "s.yaml").write_text(SCEN.format(trace=TRACES / "hwfet.csv"))
    res = CliRunner().invoke(main, ["simulate", str(d / "s.yaml"), "-o", str(d / "run"), "-q"])
    assert res.exit_code == 0, res.output
    return d / "run"


def test_compare_rows_add_up(run_dir, tmp_path):
    res = CliRunner().invoke(main, ["compare", str(run_dir), "--format", "json", "-o", str(tmp_path / "t.parquet")])
    assert res.exit_code == 0, res.output
    rows = {r["controller"]: r for r in json.loads(res.output)}
    summary = json.loads((run_dir / "summary.json").read_text())["runs"]
    far = rows["far"]
    e_b, e = summary["acc"]["energy_kWh"], summary["far"]["energy_kWh"]
    assert far["savings_pct"] == pytest.approx(100 * (e_b - e) / e_b)
    assert far["slipstream_pct"] + far["smoothing_pct"] == pytest.approx(far["savings_pct"])
    # falling back to 18 m loses slipstream: that part of the "savings" is negative
    assert far["slipstream_pct"] < 0
    assert rows["acc"]["savings_pct"] is None
    assert len(pd.read_parquet(tmp_path / "t.parquet")) == 2
    table = CliRunner().invoke(main, ["compare", str(run_dir)])
    assert table.exit_code == 0 and "slipstream %" in table.output and "far" in table.output


def test_validate_reports_and_attributes(run_dir):
    res = CliRunner().invoke(main, ["validate", str(run_dir), "--format", "json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)["controllers"]["acc"]
    assert out["steps"] == 600
    # the evaluator needs more torque on average (transmission losses the controller's model folds away)
    assert out["bias_Nm"] > 0
    parts = out["contributions"]
    assert sum(p["mean_Nm"] for p in parts.values()) == pytest.approx(out["bias_Nm"], abs=1e-9)
    assert parts["transmission"]["mean_Nm"] > 0
    assert 0.8 < out["r2"] <= 1.0
    assert (run_dir / "plots" / "torque_validation.png").exists()


@pytest.mark.parametrize("cmd", ["compare", "validate"])
def test_not_a_run_folder(tmp_path, cmd):
    res = CliRunner().invoke(main, [cmd, str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and "summary.json" in res.output
