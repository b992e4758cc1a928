"""The table scripts under scripts/ print what `ecocacc compare` computes (no figures of their own)."""

from __future__ import annotations

import importlib.util as iu
import json

import numpy as np
import pytest
from click.testing import CliRunner

from ecocacc.cli import main

from .paths import ROOT, trace_csv

SCENARIO = """\
name: tiny
target:
  trace: trace.csv
  initial_gap_m: 12
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  eco: {type: eco-cacc, horizon_s: 5}
  optimal: {type: offline-optimal}
"""


def _script(name: str):
    spec = iu.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = iu.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    t = np.arange(0, 30.1, 1.0)
    v = 14 + 4 * np.sin(t / 5)
    (d / "trace.csv").write_text(trace_csv(t, v))
    (d / "s.yaml").write_text(SCENARIO)
    res = CliRunner().invoke(main, ["simulate", str(d / "s.yaml"), "-o", str(d / "run"), "-q", "--no-plots"])
    assert res.exit_code == 0, res.output
    return d / "run"


def test_savings_table_matches_compare(tiny_run):
    mod = _script("savings_table")
    (row,) = mod.rows([tiny_run])
    cmp = {r["controller"]: r for r in json.loads(
        CliRunner().invoke(main, ["compare", str(tiny_run), "--format", "json"]).output)}
    assert row["corrected"] == cmp["eco"]["savings_corrected_pct"]
    assert row["raw"] == cmp["eco"]["savings_pct"]
    assert row["optimum"] == cmp["optimal"]["savings_corrected_pct"]
    assert row["captured"] == cmp["eco"]["captured_pct"]
    summary = json.loads((tiny_run / "summary.json").read_text())["runs"]
    assert row["fallback"] == summary["eco"]["fallback_steps"] and row["steps"] == summary["eco"]["steps"] == 300
    line = mod.table([tiny_run]).splitlines()[2]
    assert line.startswith(f"| tiny | {cmp['eco']['savings_pct']:.1f} % / {cmp['eco']['savings_corrected_pct']:.1f} % |")
    assert f"{row['fallback']} of 300" in line


@pytest.mark.parametrize("field, value, verdict", [
    ("fallback_pct", 0.6, "fallback ≥ 0.5 %"),
    ("corrected", 9.0, "saving < 10 %"),
    ("captured", 80.0, "captured < 85 %"),
    ("optimum_converged", False, "optimum did not converge"),
    ("collision", True, "collision"),
])
def test_savings_table_names_each_missed_goal(field, value, verdict):
    mod = _script("savings_table")
    ok = {"scenario": "highway1", "collision": False, "corrected": 11.0, "fallback_pct": 0.0, "captured": 100.0,
          "optimum_converged": True}
    assert mod._goals(ok) == "met"
    assert mod._goals({**ok, field: value}) == f"missed: {verdict}"
    assert mod._goals({**ok, "scenario": "urban", "captured": 80.0}) == "met"  # 75 % is the urban/udds goal
