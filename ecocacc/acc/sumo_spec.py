"""Scenario entry of the ``sumo`` controller (no SUMO import here; see :mod:`ecocacc.acc.sumo`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from ..params import Frozen

VTYPE_DEFAULTS: dict[str, float | str] = {
    "speedFactor": 1.0,
    "speedDev": 0.0,
    "sigma": 0.0,
}
"""vType attributes set unless ``params`` overrides them. Our choice: a deterministic driver whose
desired speed is exactly its maxSpeed (SUMO's defaults draw a speed factor per vehicle,
speedDev 0.1, and let Krauss dawdle, sigma 0.5). Every other attribute keeps SUMO's default
(passenger car: length 5 m, minGap 2.5 m, accel 2.6, decel 4.5, emergencyDecel 9 m/s², tau 1 s)."""


class SumoSpec(Frozen):
    """Scenario entry ``{type: sumo, model: IDM, params: {tau: 1.6, accel: 0.73, ...}}``."""

    type: Literal["sumo"] = "sumo"
    model: Literal["IDM", "ACC", "CACC", "Krauss"] = Field(
        description="SUMO car-following model (vType carFollowModel) that drives the ego.")
    params: dict[str, float | int | str] = Field(
        default_factory=dict,
        description="vType attributes passed to SUMO as they are (tau, accel, decel, emergencyDecel, minGap, "
        "length, maxSpeed, delta, speedControlGain, ...; SUMO's names and units). SUMO rejects unknown ones.")
    step_method: Literal["ballistic", "euler"] = Field(
        "ballistic",
        description="SUMO's position update. Our choice: ballistic (x += (v_k + v_k+1)/2·Ts, what the plant "
        "does for a constant acceleration over the step); SUMO's default is semi-implicit Euler (x += v_k+1·Ts).")

    @field_validator("params")
    @classmethod
    def _no_model_key(cls, p):
        for key in ("carFollowModel", "id"):
            if key in p:
                raise ValueError(f"{key!r} is set by the controller (use 'model')")
        return p
