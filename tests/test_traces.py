from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ecocacc.errors import InputError
from ecocacc.forecast import ConstantSpeedForecast, PerfectForecast
from ecocacc.traces import load_trace, trace_from_arrays

from .paths import TRACES


def test_hwfet_loads_and_resamples_consistently():
    tr = load_trace(TRACES / "hwfet.csv", 0.1)
    assert tr.steps == 7650
    assert tr.t_s[-1] == pytest.approx(765.0)
    raw = pd.read_csv(TRACES / "hwfet.csv")
    # speed on the original 1 s knots is unchanged
    assert np.allclose(tr.speed_mps[::10], raw.speed_mps.to_numpy())
    # position is the exact integral of the piecewise-linear speed
    exact = np.concatenate([[0], np.cumsum(0.5 * (raw.speed_mps.values[1:] + raw.speed_mps.values[:-1]))])
    assert np.allclose(tr.pos_m[::10], exact, atol=1e-9)
    # distance of the EPA HWFET is 16.5 km
    assert tr.pos_m[-1] == pytest.approx(16_507, abs=5)


def test_window_rezeroes_time_and_position():
    tr = load_trace(TRACES / "hwfet.csv", 0.1, window_s=(300, 520))
    assert tr.t_s[0] == 0 and tr.pos_m[0] == 0
    assert tr.steps == 2200
    raw = pd.read_csv(TRACES / "hwfet.csv")
    assert tr.speed_mps[0] == pytest.approx(raw.speed_mps[300])
    assert tr.speed_mps[-1] == pytest.approx(raw.speed_mps[520])


def test_parquet_with_pos_and_other_step(tmp_path):
    t = np.arange(0, 10.5, 0.5)
    v = 10 + np.sin(t)
    f = tmp_path / "x.parquet"
    pd.DataFrame({"t_s": t, "speed_mps": v, "pos_m": 100.0 + 0 * t}).to_parquet(f)
    tr = load_trace(f, 0.1)
    assert tr.steps == 100
    assert tr.pos_m[0] == 100.0
    assert np.allclose(np.diff(tr.pos_m), 0.05 * (tr.speed_mps[1:] + tr.speed_mps[:-1]))


@pytest.mark.parametrize(
    "content, key, fragment",
    [
        ("t_s,speed_mps\n0,1\n1,nan\n2,3\n", "speed_mps (line 3)", "finite"),
        ("t_s,speed_mps\n0,1\n2,1\n1,3\n", "t_s (line 4)", "strictly increasing"),
        ("t_s,speed_mps\n0,1\n1,-2\n", "speed_mps (line 3)", "≥ 0"),
        ("t_s,speed\n0,1\n1,2\n", "speed_mps", "missing column"),
        ("t_s,speed_mps\n0,1\n", "t_s", "at least 2 samples"),
        ("t_s,speed_mps\n0,fast\n1,2\n", "speed_mps", "numbers"),
    ],
)
def test_bad_traces_are_rejected_with_file_and_key(tmp_path, content, key, fragment):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(InputError) as exc:
        load_trace(f, 0.1)
    msg = str(exc.value)
    assert str(f) in msg and key in msg and fragment in msg
    assert "\n" not in msg


def test_empty_and_missing_files(tmp_path):
    f = tmp_path / "empty.csv"
    f.write_text("")
    with pytest.raises(InputError, match="empty file"):
        load_trace(f, 0.1)
    with pytest.raises(InputError, match="missing file"):
        load_trace(tmp_path / "nope.csv", 0.1)


def test_forecasts_hold_last_speed_past_the_end():
    tr = trace_from_arrays([0, 1, 2], [10, 11, 12], 0.1)
    fc = PerfectForecast(tr)(15, 10)
    assert np.allclose(fc.speed_mps[:6], tr.speed_mps[15:21])
    assert np.all(fc.speed_mps[6:] == 12)
    assert np.allclose(np.diff(fc.pos_m[5:]), 1.2)
    cs = ConstantSpeedForecast(tr)(5, 4)
    assert np.all(cs.speed_mps == tr.speed_mps[5])
    assert np.allclose(cs.pos_m, tr.pos_m[5] + tr.speed_mps[5] * 0.1 * np.arange(5))
