"""Fixed-gap ACC: the thesis's baseline (§7.2.2), following at exactly 12 m.

At every step it asks the plant model which command makes the ego's speed at
the end of the step equal the desired speed

    v_des = v_target(t + Ts) + λ · (gap − gap_set)

and applies it (motor torque first; friction brake for what lies beyond the
regenerative torque limit). On the set gap (gap − gap_set = 0) this is the
exact inverse of the plant, so the ego reproduces the target's motion shifted
by the gap. From another gap or speed the gap error obeys de/dt = −λ·e once
the actuators are not saturated, and while they are, the ego's speed stays on
the near side of v_des, so e decays monotonically: no overshoot.

The command is found by a root search on one scalar "wheel force demand" F:
torque = clip(F·rw/gr, −T_regen, T_drive), brake = max(0, −F − T_regen·gr/rw),
with the plant's drive and regenerative limits at the present speed
(:class:`ecocacc.plant.Plant`: the drive limit is what the evaluator's motor
can deliver when the plant has the run's envelope, ``PLANT_ENVELOPE_NOTE``). The
plant's speed at the end of the step is monotonic in F and nearly linear, so
secant steps from F = 0 find the root in 3-4 plant steps; at the envelope or
across the motor/brake switch, bracketing and Brent (about 12), to the same
1e-9 N (:func:`ecocacc.plant.force_root`).
"""

from __future__ import annotations

import time
from typing import Literal

from pydantic import Field

from ..control import Command, Observation
from ..params import Frozen, VehicleParams
from ..plant import Plant, PlantEnvelope, TargetMotion, force_root


class FixedGapSpec(Frozen):
    """Scenario entry ``{type: fixed-gap, gap_m: 12}``."""

    type: Literal["fixed-gap"] = "fixed-gap"
    gap_m: float = Field(12.0, gt=0, description="Set gap. Thesis §7.2.2 (12 m).")
    convergence_rate_per_s: float = Field(
        0.5, gt=0, le=5.0,
        description="λ: rate at which a gap error decays (our choice: 0.5 1/s, a 2 s time constant).",
    )


class FixedGapACC:
    horizon_steps = 1

    def __init__(self, name: str, spec: FixedGapSpec, vehicle: VehicleParams, ts_s: float,
                 envelope: PlantEnvelope | None = None):
        self.name = name
        self.spec = spec
        self.p = vehicle
        self.plant = Plant(vehicle, ts_s, envelope)

    def reset(self) -> None:
        pass

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        v_next_target = float(obs.forecast.speed_mps[1])
        error = obs.gap_m - self.spec.gap_m
        v_des = max(0.0, v_next_target + self.spec.convergence_rate_per_s * error)
        torque, brake, status = command_for_speed(self.plant, obs, v_next_target, v_des)
        return Command(torque, brake, status=status, solve_time_s=time.perf_counter() - t0)


REST_BELOW_MPS = 1e-6
"""Below this speed a baseline asked to stop is at rest (see :func:`command_for_speed`)."""


def _split(p: VehicleParams, force_N: float, drive_Nm: float, regen_Nm: float) -> tuple[float, float]:
    scale = p.gear_ratio / p.wheel_radius_m
    torque = min(max(force_N / scale, -regen_Nm), drive_Nm)
    brake = max(0.0, -force_N - regen_Nm * scale)
    return torque, brake


def command_for_speed(plant: Plant, obs: Observation, v_next_target: float,
                      v_des: float, rest_below_mps: float = 0.0) -> tuple[float, float, str]:
    """(torque, brake, status) that bring the ego to ``v_des`` at the end of the step.

    The bracketing root search of the module docstring, through the vehicle's
    torque and brake envelope; ``status`` is ``"saturated"`` when the envelope
    cannot reach ``v_des`` (the nearest command is returned). Every baseline
    that decides a speed for the next sample (time-gap, IDM, CACC, SUMO's
    models) is applied through this function.

    ``rest_below_mps``: asked to stop while slower than this, the car gets no
    torque and no brake (rolling resistance stops it inside the step) instead
    of the root search for the least braking, which aims a hair (1e-7 m/s)
    above zero and so, step after step, keeps a stopped car creeping at that
    speed (a root search on every step). The fixed-gap ACC keeps
    0 (its results unchanged); the other baselines use 1e-6 m/s.
    """
    p = plant.p
    v_des = max(0.0, float(v_des))
    if v_des == 0.0 and obs.ego_speed_mps <= rest_below_mps:
        return 0.0, 0.0, "ok"  # at rest and staying there: flat road, nothing to hold
    # Aim a hair above zero when stopping, so the root is the least braking
    # that stops the car at the end of the step (not full brake earlier).
    v_des = max(v_des, 1e-7)
    motion = TargetMotion(obs.target_pos_m, obs.target_speed_mps, v_next_target)
    pos, speed = obs.ego_pos_m, obs.ego_speed_mps
    drive, regen = plant.torque_limits_Nm(speed)
    scale = p.gear_ratio / p.wheel_radius_m
    end_speed = plant.end_speed

    def residual(force):
        torque, brake = _split(p, force, drive, regen)
        return end_speed(pos, speed, torque, brake, motion) - v_des

    lo = -(regen * scale + p.brake_force_max_N)
    hi = drive * scale
    force, status = force_root(residual, p.mass_kg, plant.ts, lo, hi)
    torque, brake = _split(p, force, drive, regen)
    return torque, brake, status
