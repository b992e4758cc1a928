"""Controller types a scenario can name: ``type`` -> (spec model, factory).

A factory is called as ``factory(name, spec, preset, trace, scenario)`` and
returns an object following :class:`ecocacc.control.Controller`. Factories
import their modules lazily, so CasADi is only loaded when an MPC is used.
"""

from __future__ import annotations

from typing import Any, Callable

from .acc.fixed_gap import FixedGapACC, FixedGapSpec
from .offline.optimal import OfflineOptimalSpec


def _fixed_gap(name, spec, preset, trace, scenario):
    return FixedGapACC(name, spec, preset.vehicle, scenario.ts_s)


def _offline_optimal(name, spec, preset, trace, scenario):
    from .offline.optimal import OfflineOptimal

    return OfflineOptimal(name, spec, preset, trace, scenario.ts_s)


CONTROLLER_TYPES: dict[str, tuple[type, Callable[..., Any]]] = {
    "fixed-gap": (FixedGapSpec, _fixed_gap),
    "offline-optimal": (OfflineOptimalSpec, _offline_optimal),
}
