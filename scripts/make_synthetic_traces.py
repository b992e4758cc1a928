"""Make the synthetic target traces under traces/ (deterministic, no inputs but the real cycles).

highway3_sudden_brake.csv
    Thesis §7.3 "highway scenario 3": the target accelerates on a highway
    and then brakes suddenly. No bundled real cycle brakes hard (the
    steepest HWFET deceleration is 1.5 m/s²), so the trace is the real HWFET
    acceleration from t = 300 s to 360 s (14.9 -> 26.4 m/s), 20 s more of the
    real cycle, then a sudden braking at -5 m/s² down to 8 m/s, held for 30 s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent / "traces"


def _write(name: str, t: np.ndarray, v: np.ndarray) -> None:
    path = ROOT / name
    with path.open("w") as fh:
        fh.write("t_s,speed_mps\n")
        for ti, vi in zip(t, v):
            fh.write(f"{ti:.3f},{vi:.6f}\n")
    print(f"{path}: {len(t)} samples, {t[-1]:.1f} s")


def highway3() -> None:
    hw = np.loadtxt(ROOT / "hwfet.csv", delimiter=",", skiprows=1)
    keep = (hw[:, 0] >= 300) & (hw[:, 0] <= 380)
    t = hw[keep, 0] - 300.0
    v = hw[keep, 1]
    decel, v_end, hold = 5.0, 8.0, 30.0
    dt = 0.1
    t_brake = (v[-1] - v_end) / decel
    tb = np.arange(dt, t_brake + 1e-9, dt)
    t = np.concatenate([t, t[-1] + tb, t[-1] + t_brake + np.array([0.0, hold])])
    v = np.concatenate([v, v[-1] - decel * tb, [v_end, v_end]])
    _write("highway3_sudden_brake.csv", t, v)


if __name__ == "__main__":
    highway3()
