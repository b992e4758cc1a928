"""Our IDM and time-gap ACC against SUMO's IDM and ACC with the same parameters (issue 12).

Both run in the same closed loop (plant, envelope, target trace); the SUMO
controller takes the ego's next speed from SUMO's own model via libsumo in
lock-step. Acceptance: speed RMSE ≤ 0.05 m/s and gap RMSE ≤ 0.2 m on a HWFET
and a UDDS window. Skipped only when the optional extra ``ecocacc[sumo]``
is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from ecocacc.runner import run_scenario
from ecocacc.scenario import load_scenario

from .paths import TRACES

pytest.importorskip("libsumo", reason="the optional extra ecocacc[sumo] is not installed")

IDM = {"type": "idm"}
# the same parameters in SUMO's names (IDM defaults of Treiber et al. 2000, as IDMSpec's)
SUMO_IDM = {"type": "sumo", "model": "IDM", "params": {
    "maxSpeed": 120 / 3.6, "tau": 1.6, "accel": 0.73, "decel": 1.67, "minGap": 2.0, "delta": 4,
    "emergencyDecel": 9.0}}
ACC = {"type": "time-gap", "time_gap_s": 1.5, "standstill_m": 2.0, "speed_dependent_margin": True}
SUMO_ACC = {"type": "sumo", "model": "ACC", "params": {
    "tau": 1.5, "minGap": 2.0, "maxSpeed": 36.0, "accel": 2.6, "emergencyDecel": 9.0,
    "speedControlGain": -0.4, "gapClosingControlGainSpeed": 0.8, "gapClosingControlGainSpace": 0.04,
    "gapControlGainSpeed": 0.07, "gapControlGainSpace": 0.23,
    "collisionAvoidanceGainSpeed": 0.23, "collisionAvoidanceGainSpace": 0.8}}

WINDOWS = {
    # HWFET 300-500 s: the highway acceleration from 15 to 27 m/s and the cruise after it
    "hwfet": ("hwfet.csv", [300, 500], 30.0),
    # UDDS 0-330 s: start from rest, the first hill (to 25 m/s) and several stops
    "udds": ("udds.csv", [0, 330], 10.0),
}


def _run(tmp_path, window, ours, theirs):
    trace, win, gap0 = WINDOWS[window]
    doc = {"name": f"xcheck-{window}", "target": {"trace": str(TRACES / trace), "window_s": win, "initial_gap_m": gap0},
           "baseline": "ours", "controllers": {"ours": ours, "sumo": theirs}}
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(doc))
    res = run_scenario(load_scenario(f), evaluate=False)
    a, b = res.trajectories["ours"].columns, res.trajectories["sumo"].columns
    speed_rmse = float(np.sqrt(np.mean((a["ego_speed_mps"] - b["ego_speed_mps"]) ** 2)))
    gap_rmse = float(np.sqrt(np.mean((a["gap_m"] - b["gap_m"]) ** 2)))
    return speed_rmse, gap_rmse, a, b


@pytest.mark.parametrize("window", sorted(WINDOWS))
@pytest.mark.parametrize("model", ["IDM", "ACC"])
def test_ours_matches_sumo(tmp_path, window, model):
    ours, theirs = (IDM, SUMO_IDM) if model == "IDM" else (ACC, SUMO_ACC)
    speed_rmse, gap_rmse, a, b = _run(tmp_path, window, ours, theirs)
    print(f"{model} {window}: speed RMSE {speed_rmse:.2e} m/s, gap RMSE {gap_rmse:.2e} m")
    assert speed_rmse <= 0.05, speed_rmse
    assert gap_rmse <= 0.2, gap_rmse
    # the comparison is not vacuous: the follower did not simply copy the target
    assert np.ptp(a["gap_m"]) > 1.0
