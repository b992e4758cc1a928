"""Fixed-gap ACC: exact following on HWFET, convergence without overshoot."""

from __future__ import annotations

import numpy as np
import pytest

from ecocacc.acc.fixed_gap import FixedGapACC, FixedGapSpec
from ecocacc.closedloop import simulate
from ecocacc.forecast import PerfectForecast
from ecocacc.params import preset
from ecocacc.runner import run_scenario
from ecocacc.scenario import load_scenario
from ecocacc.traces import trace_from_arrays

from .paths import CONFIGS


def test_hwfet_full_cycle_gap_and_speed_exact():
    sc = load_scenario(CONFIGS / "hwfet.yaml")
    res = run_scenario(sc, only=["acc"])
    c = res.trajectories["acc"].columns
    assert res.trajectories["acc"].steps == 7650
    gap_err = np.abs(c["gap_m"] - 12.0).max()
    dv = np.abs(c["target_speed_mps"] - c["ego_speed_mps"]).max()
    assert gap_err < 0.01, gap_err
    assert dv < 0.001, dv


def _run_from(gap0, v_ego0, v_target=20.0, seconds=60.0):
    pr = preset("thesis")
    tr = trace_from_arrays([0, seconds], [v_target, v_target], 0.1)
    acc = FixedGapACC("acc", FixedGapSpec(), pr.vehicle, 0.1)
    return simulate(acc, tr, pr, PerfectForecast(tr), gap0, v_ego0).columns


@pytest.mark.parametrize("gap0, v0", [(20.0, 20.0), (4.0, 20.0), (12.0, 14.0), (12.0, 26.0), (19.0, 16.0)])
def test_converges_without_overshoot(gap0, v0):
    c = _run_from(gap0, v0)
    e = c["gap_m"] - 12.0
    # converged at the end
    assert abs(e[-1]) < 1e-3
    assert abs(c["ego_speed_mps"][-1] - 20.0) < 1e-3
    # no overshoot: the gap error never changes sign (beyond numerical noise)
    sign = np.sign(e[np.abs(e) > 1e-6])
    if gap0 != 12.0:
        assert np.all(sign == np.sign(gap0 - 12.0))
    else:
        # starting on the set gap with a speed error: it moves one way only and comes back
        assert np.all(sign == sign[0])
    # no collision
    assert c["gap_m"].min() > 0
