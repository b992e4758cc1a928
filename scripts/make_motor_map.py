"""Build the reference 12 kW PMSM efficiency map ``ecocacc/data/maps/pmsm_12kW.csv``.

Run from the project root::

    PYTHONPATH=. python scripts/make_motor_map.py

The map is a regular grid over the first quadrant (torque ≥ 0, speed ≥ 0)
covering the full rectangle [0, T_max] × [0, ω_max]; the generating quadrant
is its mirror image (thesis §4.2: "the behavior as a generator ... can be
considered specular"). Each row holds the loss groups of
:class:`ecocacc.qss.lossmodel.ReferenceMotor`, their sum and the efficiency
η = T·ω / (T·ω + loss) (0 where T·ω = 0). The torque-speed envelope of the
reference motor (constant torque to base speed, then constant power) is in
the header; points above it are kept so that interpolation near the
envelope is well defined, and flagged ``in_envelope = 0``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ecocacc.qss.lossmodel import ReferenceMotor

OUT = Path(__file__).resolve().parents[1] / "ecocacc" / "data" / "maps" / "pmsm_12kW.csv"


def build(motor: ReferenceMotor = ReferenceMotor(), n_torque: int = 41, n_speed: int = 57) -> pd.DataFrame:
    torque = np.linspace(0.0, motor.torque_max_Nm, n_torque)
    speed = np.linspace(0.0, motor.max_speed_radps, n_speed)
    T, W = np.meshgrid(torque, speed, indexing="ij")
    parts = motor.losses_W(T, W)
    loss = sum(parts.values())
    mech = T * W
    with np.errstate(invalid="ignore", divide="ignore"):
        eff = np.where(mech > 0, mech / (mech + loss), 0.0)
    limit = np.minimum(motor.torque_max_Nm, motor.power_W / np.maximum(W, 1e-12))
    df = pd.DataFrame({
        "torque_Nm": T.ravel(), "speed_radps": W.ravel(),
        **{k: v.ravel() for k, v in parts.items()},
        "loss_W": loss.ravel(), "efficiency": eff.ravel(),
        "in_envelope": (T <= limit + 1e-9).ravel().astype(int),
    })
    return df


def main() -> None:
    m = ReferenceMotor()
    df = build(m)
    header = [
        "# Reference permanent-magnet motor + inverter, 12 kW: efficiency/loss map (generated).",
        "# Made by scripts/make_motor_map.py from ecocacc/qss/lossmodel.py (physically based loss model).",
        f"# power_W: {m.power_W}",
        f"# torque_max_Nm: {m.torque_max_Nm}",
        f"# base_speed_radps: {m.base_speed_radps}",
        f"# max_speed_radps: {m.max_speed_radps}",
        "# quadrant: first (torque >= 0, speed >= 0); generating quadrant is the mirror image",
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with OUT.open("w") as fh:
        fh.write("\n".join(header) + "\n")
        df.to_csv(fh, index=False, float_format="%.10g")
    inside = df[df.in_envelope == 1]
    print(f"wrote {OUT}: {len(df)} points, peak efficiency {inside.efficiency.max():.4f}")


if __name__ == "__main__":
    main()
