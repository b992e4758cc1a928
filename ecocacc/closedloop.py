"""The closed-loop engine: any controller through the plant, one Ts at a time.

History is one preallocated numpy column per quantity, turned into a
DataFrame once at the end (:meth:`Trajectory.to_pandas`). Row k holds the
state at t_k and the command applied over [t_k, t_k+1]; the last row holds
the final state and no command (NaN torque and brake, empty status).

Two status columns: ``command_source`` (where the applied command came
from: ok / slack / fallback-plan / fallback-safe / emergency / saturated)
and ``solver_status`` (the solver's own return status, from
``Command.extra``; '' without a solver). Every other scalar in
``Command.extra`` becomes a column of its own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from . import interrupt
from .control import Command, Controller, Observation
from .params import VehiclePreset
from .plant import Plant, PlantEnvelope, TargetMotion
from .traces import TargetTrace

FLOAT_COLUMNS = (
    "t_s", "target_pos_m", "target_speed_mps", "ego_pos_m", "ego_speed_mps", "gap_m",
    "motor_torque_Nm", "brake_force_N", "commanded_torque_Nm", "commanded_brake_N", "solve_time_s",
)


SOLVER_STATUS_KEYS = ("solver_status", "plan_status")
"""Where controllers put their solver's own return status in ``Command.extra`` (MPC; optimum)."""


def command_source(status: str) -> str:
    """Where the applied command came from: the controller's status before any ``;`` detail.

    ``ok`` (this step's solve or law), ``slack`` (converged with an active
    slack), ``fallback-plan``, ``fallback-safe``, ``emergency``, ``saturated``
    (a law at its limit), ``end-of-plan``.
    """
    if status == "ok":
        return status
    return str(status).split(";", 1)[0].strip()


def solver_status_of(cmd: Command) -> str:
    """The solver's own status string for this step ('' for controllers without a solver or steps without a solve)."""
    extra = cmd.extra
    if not extra:
        return ""
    for key in SOLVER_STATUS_KEYS:
        if key in extra and extra[key] is not None:
            return str(extra[key])
    return ""


def extra_columns(extras: dict[str, dict[int, Any]], rows: int, taken: set[str]) -> dict[str, np.ndarray]:
    """``Command.extra`` scalars as columns: numbers (and flags) as float with NaN where absent, text with ''.

    Keys that would shadow an engine column are prefixed with ``extra_``.
    """
    out: dict[str, np.ndarray] = {}
    for key, values in extras.items():
        name = key if key not in taken else f"extra_{key}"
        if all(isinstance(v, str) for v in values.values()):
            col = np.full(rows, "", dtype=object)
            for k, v in values.items():
                col[k] = v
            out[name] = col.astype(str)
        elif not any(isinstance(v, str) for v in values.values()):
            col = np.full(rows, np.nan)
            for k, v in values.items():
                col[k] = float(v)
            out[name] = col
        # mixed text and numbers under one key: not a column
    return out


@dataclass
class Trajectory:
    """A closed-loop run of one controller."""

    controller: str
    columns: dict[str, np.ndarray]
    preset: VehiclePreset
    ts_s: float
    wall_time_s: float = 0.0
    plans: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.columns["t_s"]) - 1

    @property
    def success(self) -> bool:
        return bool(np.all(self.columns["gap_m"] > 0))

    def to_pandas(self) -> pd.DataFrame:
        df = pd.DataFrame(self.columns)
        df.insert(0, "controller", self.controller)
        return df


def simulate(controller: Controller, trace: TargetTrace, preset: VehiclePreset, forecast: Callable,
             initial_gap_m: float, initial_speed_mps: float | None = None,
             progress: Callable[[int], None] | None = None, keep_plans: tuple[int, ...] = (0,),
             envelope: PlantEnvelope | None = None) -> Trajectory:
    """Run ``controller`` behind ``trace`` from gap ``initial_gap_m``.

    The plant's drive envelope is ``envelope`` (a scenario's run: :func:`ecocacc.registry.run_envelope`),
    by default what the preset's evaluator can deliver (:func:`ecocacc.qss.envelope.plant_envelope`).

    ``forecast(k, n)`` supplies what the controller is told about the target;
    the plant always sees the true trace. ``progress(n)`` is called with the
    number of steps done since the last call. Plans of the steps in
    ``keep_plans`` are kept for plotting.
    """
    p = preset.vehicle
    ts = trace.ts_s
    if envelope is None:
        from .qss.envelope import plant_envelope

        envelope = plant_envelope(preset, None, ts)
    plant = Plant(p, ts, envelope)
    n = trace.steps
    cols = {c: np.full(n + 1, np.nan) for c in FLOAT_COLUMNS}
    source = np.empty(n + 1, dtype=object)
    solver_status = np.empty(n + 1, dtype=object)
    extras: dict[str, dict[int, Any]] = {}
    iterations = np.zeros(n + 1, dtype=np.int64)
    fallback = np.zeros(n + 1, dtype=bool)
    infeasible = np.zeros(n + 1, dtype=bool)
    plans: dict[int, dict[str, np.ndarray]] = {}

    cols["t_s"][:] = trace.t_s
    cols["target_pos_m"][:] = trace.pos_m + initial_gap_m
    cols["target_speed_mps"][:] = trace.speed_mps
    target_pos = cols["target_pos_m"]
    # the per-step reads as Python floats, once (a numpy scalar per read costs more than the baselines' law)
    t_list, pos_list, speed_list = trace.t_s.tolist(), target_pos.tolist(), cols["target_speed_mps"].tolist()
    ego_pos, ego_speed = cols["ego_pos_m"], cols["ego_speed_mps"]
    cmd_torque, cmd_brake = cols["commanded_torque_Nm"], cols["commanded_brake_N"]
    applied_torque, applied_brake, solve_time = cols["motor_torque_Nm"], cols["brake_force_N"], cols["solve_time_s"]
    scalar = (bool, int, float, str, np.number, np.bool_)

    def shifted_forecast(k, h):
        fc = forecast(k, h)
        return type(fc)(fc.pos_m + initial_gap_m, fc.speed_mps)

    s = 0.0
    v = float(trace.speed_mps[0] if initial_speed_mps is None else initial_speed_mps)
    controller.reset()
    t_wall = time.perf_counter()
    horizon = int(getattr(controller, "horizon_steps", 0))
    for k in range(n):
        ego_pos[k] = s
        ego_speed[k] = v
        tpos, tv = pos_list[k], speed_list[k]
        obs = Observation(k, s, v, tpos, tv, shifted_forecast(k, horizon) if horizon else None)
        cmd: Command = controller.step(t_list[k], obs)
        interrupt.check()  # a solver that swallowed Ctrl-C returned early: never record that step
        res = plant.step(s, v, cmd.torque_Nm, cmd.brake_N, TargetMotion(tpos, tv, speed_list[k + 1]))
        cmd_torque[k] = cmd.torque_Nm
        cmd_brake[k] = cmd.brake_N
        applied_torque[k] = res.torque_Nm
        applied_brake[k] = res.brake_N
        solve_time[k] = cmd.solve_time_s
        source[k], solver_status[k] = command_source(cmd.status), solver_status_of(cmd)
        if cmd.extra:
            for key, val in cmd.extra.items():
                if isinstance(val, scalar):
                    extras.setdefault(key, {})[k] = val
        if cmd.iterations:
            iterations[k] = cmd.iterations
        if cmd.fallback:
            fallback[k] = True
        if cmd.infeasible:
            infeasible[k] = True
        if cmd.plan is not None and k in keep_plans:
            plans[k] = cmd.plan
        s, v = res.pos_m, res.speed_mps
        if progress is not None and (k + 1) % 50 == 0:
            progress(50)
    if progress is not None and n % 50:
        progress(n % 50)
    cols["ego_pos_m"][n] = s
    cols["ego_speed_mps"][n] = v
    source[n] = solver_status[n] = ""
    cols["gap_m"][:] = target_pos - cols["ego_pos_m"]
    columns: dict[str, Any] = dict(cols)
    columns["command_source"] = source.astype(str)
    columns["solver_status"] = solver_status.astype(str)
    columns.update(extra_columns(extras, n + 1, set(columns)))
    columns["iterations"] = iterations
    columns["fallback"] = fallback
    columns["infeasible"] = infeasible
    return Trajectory(getattr(controller, "name", type(controller).__name__), columns, preset, ts,
                      time.perf_counter() - t_wall, plans)
