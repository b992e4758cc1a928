"""Validation against measured dynamometer data (Argonne D3, BMW i3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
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


@pytest.fixture(scope="module")
def measured_json():
    r = CliRunner().invoke(main, ["validate-measured", str(D3), "--vehicle", "bmw-i3", "--format", "json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


@pytest.mark.skipif(not D3.exists(), reason="shared Argonne data not present")
def test_validate_measured_bmw_i3_within_acceptance(measured_json):
    d = measured_json
    assert set(d["phases"]) == {str(p) for p in range(1, 8)}
    for p, row in d["phases"].items():
        assert {"predicted_kWh", "measured_kWh", "error_pct"} <= set(row)
        assert abs(row["error_pct"]) <= 5.0, (p, row)
    assert abs(d["total"]["error_pct"]) <= 3.0
    # the README's measured energies (integral of V·I per phase)
    readme = {1: 0.677, 2: 0.572, 3: 1.898, 4: 0.616, 5: 0.538, 6: 0.454, 7: 1.528}
    for p, e in readme.items():
        assert d["phases"][str(p)]["measured_kWh"] == pytest.approx(e, abs=0.0015)
    # the calibration used only phases 1, 3, 6; the others are validation
    assert d["calibration"]["phases"] == [1, 3, 6]
    assert {row["role"] for p, row in d["phases"].items() if int(p) in (2, 4, 5, 7)} == {"validation"}
    # the tractive-effort fit's inertia is the test mass
    assert d["road_load_fit"]["inertia_kg"] == pytest.approx(1443, rel=0.03)


@pytest.mark.skipif(not D3.exists(), reason="shared Argonne data not present")
def test_preset_carries_the_calibrated_values(measured_json):
    from ecocacc.qss.params import qss_params_for

    cal = measured_json["calibration"]["values"]
    q = qss_params_for("bmw-i3")
    assert q.motor.copper_loss_scale == pytest.approx(cal["motor.copper_loss_scale"], abs=0.01)
    assert q.motor.speed_loss_scale == pytest.approx(cal["motor.speed_loss_scale"], abs=0.01)
    assert q.motor.inverter_loss_scale == pytest.approx(cal["motor.inverter_loss_scale"], abs=0.01)
    assert q.motor.regen_torque_max_Nm == pytest.approx(cal["motor.regen_torque_max_Nm"], abs=1.0)
    assert q.auxiliary.power_W == pytest.approx(cal["auxiliary.power_W"], abs=2.0)
