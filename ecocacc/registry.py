"""Controller types a scenario can name: ``type`` -> (spec model, factory).

A factory is called as ``factory(name, spec, preset, trace, scenario)`` and
returns an object following :class:`ecocacc.control.Controller`. Factories
import their modules lazily, so CasADi is only loaded when an MPC is used.
"""

from __future__ import annotations

from typing import Any, Callable

from .acc.cacc import CACCSpec
from .acc.fixed_gap import FixedGapACC, FixedGapSpec
from .acc.idm import IDMSpec
from .acc.sumo_spec import SumoSpec
from .acc.time_gap import TimeGapSpec
from .errors import InputError
from .mpc.spec import EcoCACCSpec
from .optimum.controller import OfflineOptimalSpec


def run_envelope(preset, scenario):
    """The plant's envelope of a run: what the scenario's evaluator can deliver and take in braking
    (:func:`ecocacc.qss.envelope.plant_envelope`, memoised). Every controller's own plant model, the
    closed loop's plant and the Eco-CACC's emergency monitor take this one."""
    from .qss.envelope import plant_envelope

    return plant_envelope(preset, getattr(scenario, "qss_params", None), scenario.ts_s)


def _fixed_gap(name, spec, preset, trace, scenario):
    return FixedGapACC(name, spec, preset.vehicle, scenario.ts_s, run_envelope(preset, scenario))


def _time_gap(name, spec, preset, trace, scenario):
    from .acc.time_gap import TimeGapACC

    return TimeGapACC(name, spec, preset.vehicle, scenario.ts_s, run_envelope(preset, scenario))


def _idm(name, spec, preset, trace, scenario):
    from .acc.idm import IDM

    return IDM(name, spec, preset.vehicle, scenario.ts_s, run_envelope(preset, scenario))


def _cacc(name, spec, preset, trace, scenario):
    from .acc.cacc import CACC

    return CACC(name, spec, preset.vehicle, scenario.ts_s, run_envelope(preset, scenario))


def _sumo(name, spec, preset, trace, scenario):
    # libsumo is imported here, only when a scenario names a sumo controller
    from .acc.sumo import SumoFollower

    return SumoFollower(name, spec, preset.vehicle, trace, scenario, run_envelope(preset, scenario))


def _eco_cacc(name, spec, preset, trace, scenario):
    # CasADi is imported here, only when a scenario names an Eco-CACC
    from .mpc.controller import EcoCACC
    file = str(getattr(scenario, "path", "")) or None
    key = f"controllers.{name}"
    ts = scenario.ts_s
    n = round(spec.horizon_s / ts)
    if n < 2 or abs(n * ts - spec.horizon_s) > 1e-9 * max(1.0, spec.horizon_s):
        raise InputError(file, f"{key}.horizon_s", spec.horizon_s, f"a multiple of ts_s = {ts} s, at least 2 samples")
    from .controller_model import build_controller_model

    model = build_controller_model(preset, spec.power_model, ts, spec.dmin_m, spec.dmax_m,
                                   qss_params=getattr(scenario, "qss_params", None))
    return EcoCACC(name, spec, preset.vehicle, getattr(model, "power", None), ts, model=model,
                   envelope=run_envelope(preset, scenario))


def _offline_optimal(name, spec, preset, trace, scenario):
    from .optimum.controller import OfflineOptimal, baseline_run

    guess, end = baseline_run(scenario, name)
    return OfflineOptimal(name, spec, preset, trace, scenario.ts_s, guess=guess,
                          end_state=end if spec.end_state == "baseline" else None,
                          qss_params=getattr(scenario, "qss_params", None), envelope=run_envelope(preset, scenario))


CONTROLLER_TYPES: dict[str, tuple[type, Callable[..., Any]]] = {
    "fixed-gap": (FixedGapSpec, _fixed_gap),
    "eco-cacc": (EcoCACCSpec, _eco_cacc),
    "offline-optimal": (OfflineOptimalSpec, _offline_optimal),
    "time-gap": (TimeGapSpec, _time_gap),
    "idm": (IDMSpec, _idm),
    "cacc": (CACCSpec, _cacc),
    "sumo": (SumoSpec, _sumo),
}
