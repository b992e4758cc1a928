"""Validation against measured dynamometer data (Argonne D3, BMW i3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.errors import InputError
from ecocacc.qss.measured import read_argonne, stretches

from .paths import SHARED_DATA

D3 = SHARED_DATA / "argonne-bmw-i3" / "61505019.txt"
HEADER = "\t".join(["Time[sec]", "Test_Cell_Temp[C]", "Dyno_Speed[mph]", "Dyno_Tractive_Effort[N]", "Phase_#",
                    "HV_Battery_SOC[%]", "HV_Battery_Current[A]", "HV_Battery_Voltage[V]"])


def synthetic(tmp_path, rows=None, header=HEADER):
    if rows is None:
        t = np.arange(0, 60, 0.1)
        mph = np.clip(np.sin(t / 10) * 30, 0, None)
        phase = np.where(t < 1, 0.0, np.where(t < 30, 1.0, 2.0))
        phase[300] = 1.5  # a transition row
        rows = [f"{a:.3f}\t22\t{b:.3f}\t{100 * b:.3f}\t{c:.3f}\t90\t{20 * b:.3f}\t390" for a, b, c in zip(t, mph, phase)]
    p = tmp_path / "d3.txt"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    return p


def test_reader_and_phase_stretches(tmp_path):
    test = read_argonne(synthetic(tmp_path))
    st = stretches(test)
    assert set(st) == {1, 2}
    assert sum(len(s.rows) for s in st[1]) + sum(len(s.rows) for s in st[2]) == len(test.t_s) - 10 - 1
    s = st[1][0]
    assert s.measured_J == pytest.approx(np.trapezoid(s.power_W, s.t_s))
    assert test.speed_mps.max() == pytest.approx(30 * 0.44704, rel=1e-3)


@pytest.mark.parametrize("case,words", [
    ("missing column", ["HV_Battery_Current[A]", "missing column"]),
    ("bad number", ["Dyno_Speed[mph][row 1]", "finite"]),
    ("time backwards", ["Time[sec][row 2]", "increasing"]),
    ("missing file", ["missing file"]),
])
def test_reader_errors(tmp_path, case, words):
    if case == "missing column":
        p = synthetic(tmp_path, header=HEADER.replace("\tHV_Battery_Current[A]", "\tCurrent"))
    elif case == "bad number":
        p = synthetic(tmp_path, rows=["0\t22\t1\t1\t1\t90\t1\t390", "0.1\t22\tx\t1\t1\t90\t1\t390"])
    elif case == "time backwards":
        p = synthetic(tmp_path, rows=["0\t22\t1\t1\t1\t90\t1\t390", "0.2\t22\t1\t1\t1\t90\t1\t390",
                                      "0.1\t22\t1\t1\t1\t90\t1\t390"])
    else:
        p = tmp_path / "none.txt"
    with pytest.raises(InputError) as exc:
        read_argonne(p)
    for w in words:
        assert w in str(exc.value)
    r = CliRunner().invoke(main, ["validate-measured", str(p)])
    assert r.exit_code == 2 and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


TESTS = {name: SHARED_DATA / "argonne-bmw-i3" / f"{name}.txt" for name in ("61505019", "61505024", "61505039")}
README_KWH = {  # the data README's measured energies (integral of V·I per phase)
    "61505019": {1: 0.677, 2: 0.572, 3: 1.898, 4: 0.616, 5: 0.538, 6: 0.454, 7: 1.528},
    "61505024": {1: 0.835, 2: 0.681, 3: 1.936, 4: 0.724, 5: 0.648, 6: 0.511, 7: 1.620},
    "61505039": {1: 1.797, 2: 1.338, 3: 2.837, 4: 1.238, 5: 1.129, 6: 0.666, 7: 1.985},
}
needs_data = pytest.mark.skipif(not D3.exists(), reason="shared Argonne data not present")


@pytest.fixture(scope="module")
def measured_json():
    out = {}
    for name, path in TESTS.items():
        r = CliRunner().invoke(main, ["validate-measured", str(path), "--vehicle", "bmw-i3", "--format", "json"])
        assert r.exit_code == 0, r.output
        out[name] = json.loads(r.output)
    return out


@needs_data
@pytest.mark.parametrize("name", list(TESTS))
def test_validate_measured_bmw_i3_within_acceptance(measured_json, name):
    """The shipped preset predicts each of the three climates: every phase within ±5 %, the total within ±3 %."""
    d = measured_json[name]
    assert set(d["phases"]) == {str(p) for p in range(1, 8)}
    for p, row in d["phases"].items():
        assert {"predicted_kWh", "measured_kWh", "error_pct"} <= set(row)
        assert abs(row["error_pct"]) <= 5.0, (name, p, row)
        assert row["measured_kWh"] == pytest.approx(README_KWH[name][int(p)], abs=0.0015)
    assert {"predicted_kWh", "measured_kWh", "error_pct"} <= set(d["total"])
    assert abs(d["total"]["error_pct"]) <= 3.0
    # the tractive-effort fit's inertia is the test mass
    assert d["road_load_fit"]["inertia_kg"] == pytest.approx(1443, rel=0.03)


@needs_data
def test_climate_load_follows_the_ambient(measured_json):
    clim = {n: sum(r["predicted_climate_kWh"] for r in d["phases"].values()) for n, d in measured_json.items()}
    assert clim["61505019"] == 0.0                   # 22.7 °C: ventilation only
    assert 0 < clim["61505024"] < clim["61505039"]   # cooling at 35 °C, more heating at −6 °C
    assert measured_json["61505039"]["ambient_C"] == pytest.approx(-5.97, abs=0.01)


@needs_data
def test_validate_measured_only_predicts(tmp_path):
    """No fit on the file: the shipped preset named explicitly gives the same numbers, another preset others."""
    from ecocacc.qss.params import BMW_I3_PRESET_FILE

    args = ["validate-measured", str(D3), "--vehicle", "bmw-i3", "--format", "json"]
    a = json.loads(CliRunner().invoke(main, args).output)
    b = json.loads(CliRunner().invoke(main, args + ["--preset", str(BMW_I3_PRESET_FILE)]).output)
    assert a["total"]["predicted_kWh"] == b["total"]["predicted_kWh"]
    other = tmp_path / "p.yaml"
    other.write_text(BMW_I3_PRESET_FILE.read_text().replace("power_W: 210.533", "power_W: 310.533"))
    c = json.loads(CliRunner().invoke(main, args + ["--preset", str(other)]).output)
    extra_kWh = 100.0 * sum(r["duration_s"] for r in a["phases"].values()) / 3.6e6
    assert c["total"]["predicted_kWh"] - a["total"]["predicted_kWh"] == pytest.approx(extra_kWh, rel=1e-3)
    assert c["total"]["measured_kWh"] == a["total"]["measured_kWh"]


@needs_data
def test_calibrate_writes_a_preset_that_validate_measured_uses(tmp_path):
    """`calibrate` on one test: prints values with intervals and phase errors, writes a usable preset file."""
    out = tmp_path / "warm.yaml"
    r = CliRunner().invoke(main, ["calibrate", str(D3), "--vehicle", "bmw-i3", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "motor.copper_loss_scale" in r.output and "95 % interval" in r.output and "RMS" in r.output
    raw = yaml.safe_load(out.read_text())
    assert raw["vehicle"] == "bmw-i3" and raw["fit"]["files"] == ["61505019.txt"]
    assert raw["fit"]["phases"] == list(range(1, 8))
    v = CliRunner().invoke(main, ["validate-measured", str(D3), "--vehicle", "bmw-i3", "--preset", str(out),
                                  "--format", "json"])
    assert v.exit_code == 0, v.output
    d = json.loads(v.output)
    # the file stores 6 significant digits: the same prediction to within their rounding
    assert d["total"]["error_pct"] == pytest.approx(raw["fit"]["phase_error_pct"]["61505019.txt"]["total"], abs=0.01)


@needs_data
@pytest.mark.slow
def test_shipped_preset_is_reproduced_by_its_command(tmp_path):
    """The command in ecocacc/data/presets/bmw-i3.yaml's `source` reproduces its values (20-60 s)."""
    from ecocacc.qss.params import BMW_I3_PRESET_FILE

    shipped = yaml.safe_load(BMW_I3_PRESET_FILE.read_text())
    out = tmp_path / "i3.yaml"
    r = CliRunner().invoke(main, ["calibrate", *(str(p) for p in TESTS.values()), "--vehicle", "bmw-i3", "-o", str(out)])
    assert r.exit_code == 0, r.output
    new = yaml.safe_load(out.read_text())
    for block, fields in shipped["evaluator"].items():
        for k, val in fields.items():
            assert new["evaluator"][block][k] == pytest.approx(val, rel=1e-3), (block, k)


@pytest.mark.parametrize("args,words", [
    (["--phases", "9"], ["--phases", "9"]),
    (["--phases", "x"], ["--phases"]),
])
def test_calibrate_cli_errors_are_one_line(tmp_path, args, words):
    p = synthetic(tmp_path)
    r = CliRunner().invoke(main, ["calibrate", str(p), "-o", str(tmp_path / "o.yaml"), *args])
    assert r.exit_code == 2 and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    for w in words:
        assert w in r.output
    assert not (tmp_path / "o.yaml").exists()
    r = CliRunner().invoke(main, ["calibrate", str(tmp_path / "none.txt"), "-o", str(tmp_path / "o.yaml")])
    assert r.exit_code == 2 and "missing file" in r.output and not (tmp_path / "o.yaml").exists()
