"""`ecocacc simulate`: outputs and the ten kinds of bad input (CliRunner)."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest
from click.testing import CliRunner

from ecocacc.cli import main

from .paths import CONFIGS, TRACES

GOOD = """\
name: t
target:
  trace: trace.csv
  initial_gap_m: 12
vehicle: thesis
ts_s: 0.1
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
"""

TS_COLUMNS = ["controller", "t_s", "target_pos_m", "target_speed_mps", "ego_pos_m", "ego_speed_mps",
              "gap_m", "motor_torque_Nm", "brake_force_N", "solve_time_s", "solver_status"]


def _setup(tmp_path, yaml_text=GOOD, trace_text=None):
    (tmp_path / "s.yaml").write_text(yaml_text)
    if trace_text is None:
        shutil.copy(TRACES / "hwfet.csv", tmp_path / "trace.csv")
    else:
        (tmp_path / "trace.csv").write_text(trace_text)
    return tmp_path / "s.yaml"


def _run(args):
    return CliRunner().invoke(main, args, catch_exceptions=False)


BAD_CASES = {
    "missing file": (None, None, "nope.yaml", ["missing file"]),
    "yaml syntax": ("name: t\ntarget: [unclosed\n", None, "s.yaml", ["line", "valid YAML"]),
    "unknown key": (GOOD + "colour: red\n", None, "s.yaml", ["colour", "unknown key"]),
    "wrong type": (GOOD.replace("ts_s: 0.1", "ts_s: fast"), None, "s.yaml", ["ts_s", "'fast'"]),
    "negative gap": (GOOD.replace("initial_gap_m: 12", "initial_gap_m: -3"), None, "s.yaml",
                     ["target.initial_gap_m", "-3", "greater than 0"]),
    "trace NaN": (GOOD, "t_s,speed_mps\n0,1\n1,nan\n2,2\n", "trace.csv", ["speed_mps (line 3)", "nan", "finite"]),
    "time backwards": (GOOD, "t_s,speed_mps\n0,1\n2,1\n1,1\n", "trace.csv", ["t_s (line 4)", "1.0", "increasing"]),
    "negative speed": (GOOD, "t_s,speed_mps\n0,1\n1,-0.5\n", "trace.csv", ["speed_mps (line 3)", "-0.5", "≥ 0"]),
    "empty file": ("", None, "s.yaml", ["empty file"]),
    "missing column": (GOOD, "t_s,v\n0,1\n1,1\n", "trace.csv", ["speed_mps", "missing column"]),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_input_exits_2_with_one_line(tmp_path, monkeypatch, case):
    yaml_text, trace_text, culprit, fragments = BAD_CASES[case]
    monkeypatch.chdir(tmp_path)
    if yaml_text is not None:
        _setup(tmp_path, yaml_text, trace_text)
    target = tmp_path / ("nope.yaml" if case == "missing file" else "s.yaml")
    res = _run(["simulate", str(target), "-o", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    line = lines[0]
    assert line.startswith("Error: ")
    assert "Traceback" not in res.output
    assert culprit in line
    for frag in fragments:
        assert frag in line, line
    assert not (tmp_path / "out").exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_unknown_controller_type_lists_accepted(tmp_path):
    y = _setup(tmp_path, GOOD.replace("fixed-gap", "telepathy"))
    res = _run(["simulate", str(y), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "controllers.acc.type" in res.output and "fixed-gap" in res.output


def test_baseline_must_be_a_controller(tmp_path):
    y = _setup(tmp_path, GOOD.replace("baseline: acc", "baseline: cruise"))
    res = _run(["simulate", str(y), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "baseline" in res.output and "'cruise'" in res.output


def test_simulate_writes_run_folder(tmp_path):
    out = tmp_path / "run"
    res = _run(["simulate", str(CONFIGS / "highway1.yaml"), "-o", str(out), "-q", "--only", "acc"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "highway1" and summary["baseline"] == "acc"
    run = summary["runs"]["acc"]
    for key in ["distance_m", "min_gap_m", "max_gap_m", "max_abs_dv_mps", "final_gap_m", "final_speed_mps",
                "steps", "solve_ms_median", "solve_ms_p95", "solve_ms_max", "infeasible_steps", "fallback_steps"]:
        assert key in run
    assert run["steps"] == 2200
    df = pd.read_parquet(out / "timeseries.parquet")
    assert set(TS_COLUMNS) <= set(df.columns)
    assert df.columns[0] == "controller"
    assert len(df) == 2201
    assert df.gap_m.sub(df.target_pos_m - df.ego_pos_m).abs().max() == 0
    assert (out / "plots" / "speed_gap.png").stat().st_size > 10_000
    # a second run replaces the folder cleanly (only with --overwrite)
    res = _run(["simulate", str(CONFIGS / "highway1.yaml"), "-o", str(out), "-q", "--no-plots", "--only", "acc",
                "--overwrite"])
    assert res.exit_code == 0
    assert not (out / "plots").exists()


def test_only_names_an_unknown_controller(tmp_path):
    res = _run(["simulate", str(CONFIGS / "highway1.yaml"), "-o", str(tmp_path / "o"), "--only", "nope"])
    assert res.exit_code == 2
    assert "controllers" in res.output and "'nope'" in res.output and "acc" in res.output


def test_offline_config_points_to_the_offline_command(tmp_path):
    res = _run(["simulate", str(CONFIGS / "offline_200m_24s.yaml"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "ecocacc offline" in res.output and res.output.count("\n") == 1


def test_every_command_has_help_with_example():
    for cmd in main.commands:
        res = _run([cmd, "--help"])
        assert res.exit_code == 0
        assert "Example" in res.output, cmd
