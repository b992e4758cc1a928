"""Controller power model (thesis eqs. 4.18 and 4.19).

Plain arithmetic, so it takes floats, numpy arrays or CasADi symbols.
"""

from __future__ import annotations

from .params import PowerModelParams


def motor_power_model_W(torque_Nm, motor_speed_radps, pm: PowerModelParams):
    """Electric power Pm = b1·T·ω + b2·T² + b1'·T + b0·ω + b0' (eq. 4.18; eq. 4.19 when the last three are 0)."""
    return (
        pm.b1 * torque_Nm * motor_speed_radps
        + pm.b2 * torque_Nm * torque_Nm
        + pm.b1p * torque_Nm
        + pm.b0 * motor_speed_radps
        + pm.b0p
    )
