"""`ecocacc evaluate`: output and bad input (CliRunner)."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from click.testing import CliRunner

from ecocacc.cli import main

from .paths import TRACES


def _run(args):
    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_evaluate_table_and_json():
    r = _run(["evaluate", str(TRACES / "udds.csv"), "--vehicle", "bmw-i3"])
    assert r.exit_code == 0, r.output
    for word in ("battery energy", "Wh/km", "drag", "motor loss", "balance"):
        assert word in r.output
    r = _run(["evaluate", str(TRACES / "hwfet.csv"), "--format", "json"])
    d = json.loads(r.output)
    assert d["energy_kWh"] > 0 and d["balance_relative"] < 1e-9
    assert set(d["breakdown_kWh"]) >= {"kinetic", "drag", "rolling", "brake", "motor_loss", "auxiliary"}


def test_evaluate_gap_column_gives_slipstream_and_writes_steps(tmp_path):
    df = pd.read_csv(TRACES / "hwfet.csv")
    df["gap_m"] = 5.0
    df.to_csv(tmp_path / "g.csv", index=False)
    a = json.loads(_run(["evaluate", str(TRACES / "hwfet.csv"), "--format", "json"]).output)
    out = tmp_path / "steps.parquet"
    r = _run(["evaluate", str(tmp_path / "g.csv"), "--format", "json", "-o", str(out)])
    b = json.loads(r.stdout if hasattr(r, "stdout") else r.output)
    assert b["breakdown_kWh"]["drag"] < a["breakdown_kWh"]["drag"]
    steps = pd.read_parquet(out)
    assert {"t_s", "wheel_force_N", "battery_power_W", "soc"} <= set(steps.columns)


BAD = {
    "missing file": (None, "nope.csv", [], ["nope.csv", "missing file"]),
    "missing column": ("t_s,v\n0,1\n1,2\n", "t.csv", [], ["speed_mps", "missing column"]),
    "nan gap": ("t_s,speed_mps,gap_m\n0,1,5\n1,2,nan\n", "t.csv", [], ["gap_m (line 3)", "finite"]),
    "negative gap": ("t_s,speed_mps,gap_m\n0,1,5\n1,2,-1\n", "t.csv", [], ["gap_m (line 3)", "-1.0", "> 0"]),
    "negative speed": ("t_s,speed_mps\n0,1\n1,-2\n", "t.csv", [], ["speed_mps (line 3)", "≥ 0"]),
    "bad output": ("t_s,speed_mps\n0,1\n1,2\n", "t.csv", ["-o", "OUT/x.txt"], [".txt", ".parquet or .csv"]),
    "bad vehicle": ("t_s,speed_mps\n0,1\n1,2\n", "t.csv", ["--vehicle", "tesla"], ["tesla"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_evaluate_bad_input(case, tmp_path):
    text, name, extra, words = BAD[case]
    if text is not None:
        (tmp_path / name).write_text(text)
    extra = [e.replace("OUT", str(tmp_path)) for e in extra]
    r = CliRunner().invoke(main, ["evaluate", str(tmp_path / name), *extra])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    for w in words:
        assert w in r.output, (w, r.output)
    assert not list(tmp_path.glob("x.txt")) and not list(tmp_path.glob(".x.txt*"))
