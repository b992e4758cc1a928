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


def test_study_table_prints_the_study_tables_figures(tmp_path):
    """scripts/study_table.py on a 2-run study (the ACC and an Eco-CACC at two horizons, computed in this process)."""
    import yaml

    from ecocacc.study import execute_run, load_study, prepare, study_table

    t = np.arange(0, 20.1, 1.0)
    (tmp_path / "trace.csv").write_text(trace_csv(t, 14 + 4 * np.sin(t / 5)))
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("  optimal: {type: offline-optimal}\n", ""))
    (tmp_path / "study.yaml").write_text(yaml.safe_dump({
        "name": "t", "scenarios": ["s.yaml"], "grid": {"controllers.eco.horizon_s": [3, 5]}}))
    st = load_study(tmp_path / "study.yaml")
    todo, _ = prepare(st, tmp_path / "out")
    for rid in todo:
        assert execute_run(rid, str(tmp_path / "out" / "scenarios" / f"{rid}.yaml"), str(tmp_path / "out"),
                           plots=False)["status"] == "ok"
    df = study_table(st, tmp_path / "out").set_index(["controller", "controllers.eco.horizon_s"])
    text = _script("study_table").table(tmp_path / "study.yaml", tmp_path / "out")
    eco3, eco5 = df.loc[("eco", 3.0)], df.loc[("eco", 5.0)]
    assert f"| `controllers.eco.horizon_s` | 3.0 | {eco3['savings_corrected_pct']:.2f} | 0 | " in text
    assert f"| | 5.0 | {eco5['savings_corrected_pct']:.2f} | 0 | " in text.replace("|  |", "| |")
    assert eco3["emergency_steps"] is not None and eco3["gap_rule_shortfall_m"] == 0.0
    assert f"{int(eco3['fallback_steps'])} ({int(eco3['emergency_steps'])})" in text and "| held |" in text
    assert "(2 of 2 distinct runs read from" in text


@pytest.mark.parametrize("name", ["savings_table", "baseline_table"])
def test_table_scripts_name_a_path_that_is_not_a_run_folder(name, tmp_path, capsys):
    """A file instead of a run folder: the one-line error of the CLI (the path, what is expected), exit status 2,
    nothing on stdout."""
    f = tmp_path / "run.log"
    f.write_text("not a run\n")
    assert _script(name).main([str(f)]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and "run folder" in lines[0]
