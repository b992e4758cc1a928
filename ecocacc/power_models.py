"""The controller power model a scenario chooses (``power_model:`` of eco-cacc and offline-optimal).

``evaluator`` (default)
    The evaluator's own battery energy per step as a smooth B-spline of mean
    speed and wheel force, with its regeneration envelope
    (:class:`ecocacc.controller_model.EvaluatorModel`); not an eq. 4.18
    model, so :func:`resolve_power_model` does not apply to it.
``thesis``
    The vehicle preset's :class:`~ecocacc.params.PowerModelParams` (for the
    thesis car: eqs. 4.20-4.21, b1 = 1.005, b2 = 0.18).
``fitted``
    Eq. 4.19 fitted to the evaluator's efficiency map with the transmission
    efficiency folded in (:func:`ecocacc.qss.fit.fitted_power_model`).
``{b1, b2, b1p, b0, b0p}``
    Explicit eq. 4.18 coefficients (missing b1p, b0, b0p: 0, i.e. eq. 4.19).
"""

from __future__ import annotations

from typing import Literal, Union

from pydantic import Field

from .params import Frozen, PowerModelParams, VehiclePreset


class PowerModelCoefficients(Frozen):
    """Eq. 4.18 coefficients given in the scenario."""

    b1: float = Field(gt=0, description="Eq. 4.18 b1 (-).")
    b2: float = Field(ge=0, description="Eq. 4.18 b2, W/(N·m)².")
    b1p: float = Field(0.0, description="Eq. 4.18 b1', W/(N·m).")
    b0: float = Field(0.0, description="Eq. 4.18 b0, W·s/rad.")
    b0p: float = Field(0.0, description="Eq. 4.18 b0', W.")


PowerModelChoice = Union[Literal["evaluator", "thesis", "fitted"], PowerModelCoefficients]

POWER_MODEL_DESCRIPTION = ("Controller power model: evaluator (default: the evaluator's own battery energy per "
                           "step as a smooth function, ecocacc.controller_model.EvaluatorModel), thesis (the "
                           "vehicle preset's PowerModelParams), fitted "
                           "(eq. 4.19 fitted to the evaluator's map, ecocacc.qss.fit.fitted_power_model), "
                           "or a mapping {b1, b2, b1p, b0, b0p}.")


def resolve_power_model(choice: PowerModelChoice, preset: VehiclePreset) -> PowerModelParams:
    """The :class:`PowerModelParams` that ``choice`` names for ``preset`` (not for ``evaluator``)."""
    if choice == "evaluator":
        raise ValueError("power_model 'evaluator' is not an eq. 4.18 model; use "
                         "ecocacc.controller_model.build_controller_model")
    if choice == "thesis":
        return preset.power_model
    if choice == "fitted":
        from .qss.fit import fitted_power_model  # the evaluator's map; loaded only when asked for

        return fitted_power_model(preset)
    return PowerModelParams(**choice.model_dump(), source="scenario power_model coefficients")
