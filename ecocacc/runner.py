"""Run a scenario: every controller in closed loop behind the target."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import pandas as pd

from . import interrupt
from .errors import InputError
from .closedloop import Trajectory, simulate
from .evaluation import evaluate as evaluate_trajectories
from .evaluation import prepare as prepare_evaluator
from .forecast import make_forecast, unimpaired
from .metrics import kinematic_summary
from .optimum.controller import recorded_baseline
from .plausibility import result_problems
from .registry import CONTROLLER_TYPES, run_envelope
from .scenario import Scenario


@dataclass(frozen=True)
class RunResult:
    """One scenario's run, built once by :func:`run_scenario` and read-only after that."""

    scenario: Scenario
    trajectories: Mapping[str, Trajectory]
    summaries: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: MappingProxyType({}))
    frames: Mapping[str, pd.DataFrame] = field(default_factory=lambda: MappingProxyType({}))
    """Further per-step tables written as NAME.parquet (the evaluator's `energy`)."""
    energy: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """The evaluator's EnergyResult per controller (:class:`ecocacc.evaluation.Evaluation`)."""

    def summary(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "baseline": self.scenario.baseline,
            "ts_s": self.scenario.ts_s,
            "vehicle": self.scenario.preset.vehicle.name,
            "vehicle_params": self.scenario.preset.vehicle.model_dump(),
            "power_model": self.scenario.preset.power_model.model_dump(),
            "evaluator_preset": self.scenario.preset.evaluator,
            "scenario_file": str(self.scenario.path),
            "trace": self.scenario.trace.source,
            "forecast": self.scenario.spec.forecast.type,
            "forecast_spec": self.scenario.spec.forecast.model_dump(),
            **({"evaluator_params": self.scenario.qss_params.model_dump()}
               if getattr(self.scenario, "qss_params", None) is not None else {}),
            "runs": {name: dict(s) for name, s in self.summaries.items()},
        }


def controller_model(ctrl):
    """The controller's own model (ecocacc.controller_model.ControllerModel), or None (baselines)."""
    model = getattr(ctrl, "model", None)
    if model is None and getattr(ctrl, "ocp", None) is not None:
        model = getattr(ctrl.ocp, "model", None)
    return model


def build_controller(scenario: Scenario, name: str):
    spec = scenario.controllers[name]
    _, factory = CONTROLLER_TYPES[spec.type]
    return factory(name, spec, scenario.preset, scenario.trace, scenario)


def selected_controllers(scenario: Scenario, only: Sequence[str] | None) -> list[str]:
    """The controllers to run: all, or ``only`` plus the baseline (savings need it), in scenario order."""
    if not only:
        return list(scenario.controllers)
    unknown = [n for n in only if n not in scenario.controllers]
    if unknown:
        raise InputError(str(scenario.path), "controllers", unknown[0],
                         f"one of the scenario's controllers: {', '.join(scenario.controllers)}")
    keep = set(only) | {scenario.baseline}
    return [n for n in scenario.controllers if n in keep]


def run_scenario(scenario: Scenario, progress: Callable[[int], None] | None = None,
                 evaluate: bool = True, only: Sequence[str] | None = None,
                 on_controller: Callable[[str], None] | None = None, jobs: int = 1,
                 display=None) -> RunResult:
    """Simulate the controllers of ``scenario``; kinematic summaries filled.

    ``only`` restricts the run to those controllers (and the baseline). With
    ``evaluate`` (default) the backward evaluator's verdict
    (:func:`ecocacc.evaluation.evaluate`, pure) adds the energy keys to the
    summaries, ``frames['energy']`` and ``energy``, and every summary gets
    ``problems`` and ``plausible``
    (:mod:`ecocacc.plausibility`). ``on_controller(name)`` is called before
    each controller's run (for per-controller progress).

    ``jobs`` > 1 runs the heavy controllers side by side in forked worker
    processes (:mod:`ecocacc.jobs`, JOBS_NOTE), with the same results to the
    bit; 1 (the default, and what a sweep's worker runs) runs them one after
    the other here (and the optimum's window chains too, :mod:`ecocacc.optimum.nlp`
    WINDOWS_NOTE). ``display`` (an :class:`ecocacc.cli.progress.Progress`)
    shows every controller's progress, those of the workers too; it takes
    the place of ``progress`` and ``on_controller``.
    """
    trajectories: dict[str, Trajectory] = {}
    summaries: dict[str, dict] = {}
    forecast = make_forecast(scenario.spec.forecast, scenario.trace, str(scenario.path))
    # The baseline is the reference of every saving: it gets the same forecast type, unimpaired.
    reference = make_forecast(unimpaired(scenario.spec.forecast), scenario.trace)
    # Build every controller before running any, so a bad entry (say a horizon
    # that is not a multiple of Ts) stops the run at once, not after minutes.
    controllers = {name: build_controller(scenario, name) for name in selected_controllers(scenario, only)}
    for ctrl in controllers.values():   # the optimum's window chains use as many processes as the run's lanes
        if hasattr(ctrl, "window_workers"):
            ctrl.window_workers = max(1, int(jobs))
    interrupt.check()

    def run_one(name: str, report: Callable[[int], None] | None) -> tuple[Trajectory, dict]:
        ctrl = controllers[name]
        # an optimum's build has already run the baseline exactly as here (its initial guess)
        traj = recorded_baseline(scenario, name) if name == scenario.baseline else None
        if traj is not None:
            if report is not None:
                report(traj.steps)
        else:
            traj = simulate(ctrl, scenario.trace, scenario.preset,
                            reference if name == scenario.baseline else forecast,
                            scenario.spec.target.initial_gap_m, scenario.spec.ego.initial_speed_mps,
                            progress=report, envelope=run_envelope(scenario.preset, scenario))
        summary = {"type": scenario.controllers[name].type, **kinematic_summary(traj, controller_model(ctrl))}
        extra = getattr(ctrl, "summary_extra", None)   # controller-specific counters (e.g. rti_fallback_steps)
        if extra is not None:
            summary.update(extra())
        return traj, summary

    if display is not None:
        progress, on_controller = display.update, display.start
    done = _run_lanes(controllers, scenario, run_one, jobs, display, prepare_evaluator if evaluate else None)
    if done is None:  # one lane: here, one after the other
        done = {}
        for name in controllers:
            if on_controller is not None:
                on_controller(name)
            done[name] = run_one(name, progress)
    for name in controllers:  # scenario order, whichever lane ran them
        trajectories[name], summaries[name] = done[name]
    # "by the controller's own model": the baseline's trajectory priced by each controller's model
    base = trajectories.get(scenario.baseline)
    for name, ctrl in controllers.items():
        model = controller_model(ctrl)
        if model is not None and base is not None and name != scenario.baseline:
            from .metrics import J_PER_KWH, model_energy_J

            summaries[name]["model_power_model"] = model.power_model_name
            summaries[name]["baseline_model_energy_kWh"] = model_energy_J(base, model) / J_PER_KWH
    frames: dict[str, pd.DataFrame] = {}
    energies: Mapping[str, Any] = {}
    if evaluate:
        ev = evaluate_trajectories(trajectories, scenario.baseline, getattr(scenario, "qss_params", None))
        energies, frames["energy"] = ev.energies, ev.frame
        for name, energy_keys in ev.summaries.items():
            summaries[name].update(energy_keys)
            if ev.messages[name]:
                traj = trajectories[name]
                trajectories[name] = replace(traj, messages=[*traj.messages,
                                                             *(f"evaluator: {m}" for m in ev.messages[name])])
        for summary in summaries.values():
            problems = result_problems(summary)
            summary["problems"] = problems
            summary["plausible"] = not problems
    return RunResult(scenario, MappingProxyType(trajectories),
                     MappingProxyType({n: MappingProxyType(s) for n, s in summaries.items()}),
                     MappingProxyType(frames), MappingProxyType(dict(energies)))


def _run_lanes(controllers: dict, scenario: Scenario, run_one, jobs: int, display,
               while_waiting: Callable[[], None] | None = None) -> dict | None:
    """The controllers run in :func:`ecocacc.jobs.lanes`, the first here, the others in forked workers;
    None when there is one lane (or the process cannot fork: other threads run). ``while_waiting`` is
    called once this process's lane is done, before it waits for the workers (the evaluator's imports:
    a core otherwise idle while the workers run on; just before the evaluator needs them otherwise)."""
    from . import jobs as job_lanes

    groups = job_lanes.lanes({n: scenario.controllers[n].type for n in controllers}, jobs)
    if len(groups) < 2 or not job_lanes.can_fork():
        return None
    workers: list = []
    busy = [False]

    def show(message: tuple) -> None:
        kind, name, *rest = message
        if kind in ("count", "status") and name not in display.items:  # its start was not read in time
            display.start(name, concurrent=True)
        if kind == "start":
            display.start(name, concurrent=True)
        elif kind == "count":
            display.set(rest[0], name=name)
        elif kind == "status":
            display.status(rest[1], force=rest[0], name=name)
        elif kind == "finish":
            display.finish(name)

    def poll() -> None:  # the workers' progress, whenever the display is called here (never re-entered)
        if busy[0]:
            return
        busy[0] = True
        try:
            for w in workers:
                w.read_progress(show)
        finally:
            busy[0] = False

    try:
        for group in groups[1:]:
            workers.append(job_lanes.Worker(group, run_one, progress=display is not None))
        if display is not None:
            display.poll = poll
        done = {}
        for name in groups[0]:
            if display is not None:
                display.start(name, concurrent=True)
            done[name] = run_one(name, (lambda n, _name=name: display.update(n, name=_name))
                                 if display is not None else None)
            if display is not None:
                display.finish(name)
        if while_waiting is not None:
            while_waiting()
        if display is not None:
            display.poll = None
        done.update(job_lanes.wait(workers, show if display is not None else None))
        if display is not None:
            for group in groups[1:]:
                for name in group:
                    display.finish(name)  # (done already unless a worker's last message was not read in time)
        return done
    finally:
        if display is not None:
            display.poll = None
        for w in workers:
            w.stop()
