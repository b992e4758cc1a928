"""``offline-optimal``: the full-information optimum as a closed-loop controller.

At its first step the controller solves one NLP over the whole target trace
(:mod:`.nlp`: the Eco-CACC's controller model, stage cost and constraints,
perfect knowledge of the target's whole future, no terminal costs; by default
the evaluator-consistent power model and the baseline's end state). It then
drives the plant along that plan. Replaying the planned inputs open loop
would drift (the plant integrates continuously what the plan took piecewise,
and the eq. 4.18 models use the linear cd fit), so every
step it asks the plant model for the command that puts the ego's speed at
the end of the step at::

    v_des = v*_{k+1} + c·(s*_k − s_k),   c = 2·(3 − 2√2)/Ts

(the inverse-plant approach of :mod:`ecocacc.acc.fixed_gap`, applied to the
planned state). With exact inversion the position error then obeys
e_{k+1} = (1 − a)·e_k − a·e_{k−1}, a = c·Ts/2 = 3 − 2√2, a double pole at
0.41: errors die out in a few steps without overshoot. The command keeps
the plan's split between motor and brake: the correction goes to the brake
while the plan brakes, otherwise to the motor torque.

The plan is solved with the gap and speed-difference bounds tightened by
``tracking_margin_gap_m`` / ``tracking_margin_dv_mps`` so that the millimetre
tracking errors cannot cross the real bounds.

Status: the first step's ``solver_status`` carries the IPOPT status of the
plan ("ok; plan Solve_Succeeded"); the others say how the step's command was
found ("ok", or "saturated" when the actuators could not reach v_des).

Failure policy: if the NLP does not converge, the controller
falls back to the fixed-gap law at the middle of [dmin, dmax] for the whole
run (``fallback`` set on every step) instead of crashing the run.

Spec field names and defaults match the Eco-CACC's (``ecocacc/mpc/spec.py``):
dmin_m, dmax_m, dv_max_mps, gap_penalty_J_per_m, dv_penalty_J_per_mps,
power_model, slack_tol.
"""

from __future__ import annotations

import math
import time
from typing import Literal, Mapping

import numpy as np
from pydantic import Field, model_validator

from ..control import Command, Observation
from ..metrics import J_PER_KWH
from ..params import Frozen, VehiclePreset
from ..power_models import POWER_MODEL_DESCRIPTION, PowerModelChoice
from ..plant import Plant, TargetMotion, force_root
from ..traces import TargetTrace

TRACK_A = 3.0 - 2.0 * math.sqrt(2.0)


class OfflineOptimalSpec(Frozen):
    """Scenario entry ``{type: offline-optimal}``; names and defaults as ``eco-cacc``."""

    type: Literal["offline-optimal"] = "offline-optimal"
    dmin_m: float = Field(2.0, gt=0, description="Minimum gap, eq. 6.2. Thesis Table II (2 m).")
    dmax_m: float = Field(20.0, gt=0, description="Maximum gap, eq. 6.2. Thesis Table II (20 m).")
    dv_max_mps: float = Field(
        4.0, gt=0, description="δ of eq. 6.3. Thesis: not given; 4 m/s, the Eco-CACC's default (ecocacc/mpc/spec.py).")
    power_model: PowerModelChoice = Field("evaluator", description=POWER_MODEL_DESCRIPTION)
    end_state: Literal["baseline", "free"] = Field(
        "baseline",
        description="baseline (default): the plan ends at the scenario baseline's final speed and gap (found by "
        "simulating the baseline first), so raw and equal-end-state savings agree and the optimum's energy is a "
        "bound for controllers ending there; free: no end condition (it then 'saves' by ending slower and "
        "farther back).")
    gap_penalty_J_per_m: float = Field(
        1.0e6, gt=0, description="L1 exact-penalty weight on gap slack per sample (the Eco-CACC's default).")
    dv_penalty_J_per_mps: float = Field(
        1.0e6, gt=0, description="L1 exact-penalty weight on speed-difference slack (the Eco-CACC's default).")
    slack_tol: float = Field(
        1e-3, gt=0, description="Plan slack (m or m/s) above which the plan counts as infeasible (as eco-cacc).")
    tracking_margin_gap_m: float = Field(
        0.005, ge=0, description="The plan keeps this far inside [dmin, dmax], so closed-loop tracking errors "
        "cannot cross the bounds. Our choice: 5 mm, above the largest tracking error measured (< 1 mm at the "
        "bounds, where the plan is steady; a few mm in fast transients, tests/test_offline_optimal.py); the "
        "earlier 5 cm kept the optimum out of the last 5 cm of slipstream and cost it 0.1 % on highway1, "
        "enough to lose to the Eco-CACC at the Eco-CACC's end state.")
    tracking_margin_dv_mps: float = Field(
        0.02, ge=0, description="The same for |Δv| ≤ δ. Our choice.")
    max_iter: int = Field(1000, ge=10, le=20000, description="IPOPT iteration limit of the one big solve.")
    tolerance: float = Field(1e-8, gt=0, lt=1e-2, description="IPOPT tol (our choice).")
    linear_solver: str = Field("mumps", description="IPOPT linear solver (ma27 needs HSL; mumps always present).")
    solver: Literal["ipopt", "fatrop"] = Field(
        "ipopt", description="NLP solver of the whole-trace problem: ipopt (sparse MUMPS factorisation of the "
        "banded KKT system) or fatrop (structure-exploiting interior point, stage-wise Riccati). Same NLP, same "
        "stage-ordered variables; benchmarks/bench_optimum.py compares them. Our choice: ipopt, by measurement "
        "(fatrop: as many iterations, 1.5-2.3x IPOPT's CPU per iteration on udds's 1000-interval windows, since "
        "CasADi's fatrop interface takes no compiled functions, IPOPT's derivatives were compiled; "
        "a build that grows with the trace; and it does not call the iteration callback, so no NLP progress "
        "lines).")

    @model_validator(mode="after")
    def _check(self):
        if not self.dmax_m > self.dmin_m + 2 * self.tracking_margin_gap_m:
            raise ValueError(f"dmax_m ({self.dmax_m}) must exceed dmin_m ({self.dmin_m}) plus twice the margin")
        if not self.dv_max_mps > self.tracking_margin_dv_mps:
            raise ValueError("dv_max_mps must exceed tracking_margin_dv_mps")
        return self


class OfflineOptimal:
    """Full-information optimum, tracked through the plant."""

    horizon_steps = 0

    def __init__(self, name: str, spec: OfflineOptimalSpec, preset: VehiclePreset, trace: TargetTrace,
                 ts_s: float, guess: Mapping[str, np.ndarray] | None = None,
                 end_state: tuple[float, float] | None = None, qss_params=None, envelope=None):
        from ..controller_model import build_controller_model

        self.name = name
        self.spec = spec
        self.p = preset.vehicle
        self.model = build_controller_model(preset, spec.power_model, ts_s, spec.dmin_m, spec.dmax_m,
                                            qss_params=qss_params)
        self.power = getattr(self.model, "power", None)
        self.end_state = end_state
        self.trace = trace
        self.ts = float(ts_s)
        self.plant = Plant(self.p, self.ts, envelope)   # the run's drive envelope (ecocacc.registry.run_envelope)
        self.guess = guess
        self.plan = None
        self.plan_pos_m: np.ndarray | None = None
        self._fallback = None
        self.gain = 2.0 * TRACK_A / self.ts
        # processes for the NLP's window chains (ecocacc.optimum.nlp, WINDOWS_NOTE); None: its default. The runner
        # sets it to the run's --jobs, so that --jobs 1 (and a sweep's worker) keeps to one process
        self.window_workers: int | None = None

    def reset(self) -> None:
        self.plan = None
        self.plan_pos_m = None
        self._fallback = None

    # ------------------------------------------------------------------
    def _solve(self, obs: Observation) -> None:
        from .nlp import solve_full_info

        offset = obs.target_pos_m - float(self.trace.pos_m[obs.k])
        target_pos = self.trace.pos_m + offset
        s = self.spec
        guess = None
        if self.guess is not None and obs.k == 0:
            guess = self.guess
        from ..cli.progress import active

        bar = active()
        n = len(target_pos) - 1 - obs.k
        on_iteration = None
        if bar is not None:
            bar.status(f"solving the whole-trace NLP ({n} intervals, {s.solver})", force=True, name=self.name)

            def on_iteration(it: int, infeasibility: float, phase: str) -> None:
                bar.status(f"NLP {phase}: iteration {it}, infeasibility {infeasibility:.1e}", name=self.name)

        self.plan = solve_full_info(
            self.model, target_pos[obs.k:], self.trace.speed_mps[obs.k:],
            max(obs.ego_speed_mps, 0.0), obs.gap_m, s.dv_max_mps,
            s.tracking_margin_gap_m, s.tracking_margin_dv_mps, s.gap_penalty_J_per_m, s.dv_penalty_J_per_mps,
            s.max_iter, s.tolerance, s.linear_solver, guess=guess,
            end_state=self.end_state if s.end_state == "baseline" else None, solver=s.solver,
            on_iteration=on_iteration, window_workers=self.window_workers)
        if bar is not None:
            bar.status(f"NLP {self.plan.status}, {self.plan.iterations} iterations, "
                       f"{self.plan.solve_time_s:.0f} s", force=True, name=self.name)
        self._k0 = obs.k
        self._target_pos = target_pos
        if self.plan.success:
            self.plan_pos_m = target_pos[obs.k:] - self.plan.gap_m
        else:
            from ..acc.fixed_gap import FixedGapACC, FixedGapSpec

            self._fallback = FixedGapACC(f"{self.name}-fallback", FixedGapSpec(gap_m=0.5 * (s.dmin_m + s.dmax_m)),
                                         self.p, self.ts)

    def summary_extra(self) -> dict:
        """The plan's solver figures and its end-state prices for summary.json.

        ``optimum_end_gap_price_J_per_m`` / ``optimum_end_speed_price_J_per_mps``: the multipliers
        of the end-state equalities, i.e. d(optimal model energy)/d(final gap) and /d(final speed):
        the first-order energy of the optimum ending elsewhere (used to compare it with a
        controller that ends in another state, tests/test_offline_optimal.py)."""
        if self.plan is None:
            return {}
        x = self.plan.extra
        out = {"optimum_plan_status": self.plan.status, "optimum_plan_iterations": int(self.plan.iterations),
               "optimum_plan_solve_time_s": float(self.plan.solve_time_s),
               "optimum_plan_energy_kWh": float(self.plan.cost_J) / J_PER_KWH}
        for key in ("windows", "window_iterations", "coarse_iterations"):
            if key in x:
                out[f"optimum_plan_{key}"] = int(x[key])
        for key in ("end_gap_price_J_per_m", "end_speed_price_J_per_mps"):
            if key in x and self.plan.success:
                out[f"optimum_{key}"] = float(x[key])
        return out

    def _split(self, delta_N: float, torque0: float, brake0: float, drive: float, regen: float) -> tuple[float, float]:
        """Planned (torque0, brake0) with a wheel-force correction delta: brake first while braking; the torque
        within [−regen, drive] (the plant's limits at the step's speed)."""
        scale = self.p.gear_ratio / self.p.wheel_radius_m
        if brake0 > 0.0:
            brake = brake0 - delta_N
            if brake < 0.0:
                torque = torque0 - brake / scale
                brake = 0.0
            elif brake > self.p.brake_force_max_N:
                torque = torque0 - (brake - self.p.brake_force_max_N) / scale
                brake = self.p.brake_force_max_N
            else:
                torque = torque0
        else:
            torque, brake = torque0 + delta_N / scale, 0.0
        if torque > drive:
            torque = drive
        elif torque < -regen:
            brake = min(brake + (-regen - torque) * scale, self.p.brake_force_max_N)
            torque = -regen
        return torque, brake

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        first = self.plan is None
        if first:
            self._solve(obs)
        plan = self.plan
        extra = {"plan_status": plan.status, "plan_iterations": plan.iterations,
                 "plan_solve_time_s": plan.solve_time_s, "plan_max_slack": plan.max_slack} if first else {}
        if self._fallback is not None:
            from ..forecast import PerfectForecast

            fc = PerfectForecast(self.trace)(obs.k, 1)
            offset = obs.target_pos_m - float(self.trace.pos_m[obs.k])
            obs1 = Observation(obs.k, obs.ego_pos_m, obs.ego_speed_mps, obs.target_pos_m, obs.target_speed_mps,
                               type(fc)(fc.pos_m + offset, fc.speed_mps))
            cmd = self._fallback.step(t, obs1)
            cmd.status = f"fallback-safe; plan {plan.status}" if first else "fallback-safe"
            cmd.fallback, cmd.infeasible = True, True
            cmd.extra.update(extra, plan_status=plan.status)
            cmd.iterations = plan.iterations if first else 0
            cmd.solve_time_s = time.perf_counter() - t0
            return cmd
        j = obs.k - self._k0
        n = len(plan.torque_Nm)
        if j >= n:  # past the plan's end (only if the run is longer than the trace)
            return Command(0.0, 0.0, status="end-of-plan", solve_time_s=time.perf_counter() - t0)
        T0, F0 = float(plan.torque_Nm[j]), float(plan.brake_N[j])
        err = float(self.plan_pos_m[j] - obs.ego_pos_m)
        v_des = max(float(plan.speed_mps[j + 1]) + self.gain * err, 0.0)
        v0 = obs.ego_speed_mps
        lim = self.plant.torque_limits_Nm(v0)   # (drive, regenerative): the run's envelope
        vt1 = float(self.trace.speed_mps[min(obs.k + 1, self.trace.steps)])
        motion = TargetMotion(obs.target_pos_m, obs.target_speed_mps, vt1)
        status = "ok"
        if v_des <= 1e-9 and obs.ego_speed_mps <= 0.0 and T0 * self.p.gear_ratio / self.p.wheel_radius_m <= F0 + 1e-9:
            torque, brake = self._split(0.0, T0, F0, *lim)
        else:
            v_aim = max(v_des, 1e-7)

            def residual(delta):
                tq, br = self._split(delta, T0, F0, *lim)
                return self.plant.step(obs.ego_pos_m, obs.ego_speed_mps, tq, br, motion).speed_mps - v_aim

            big = 2.0 * (max(lim) * self.p.gear_ratio / self.p.wheel_radius_m + self.p.brake_force_max_N)
            delta, status = force_root(residual, self.p.mass_kg, self.ts, -big, big)
            torque, brake = self._split(delta, T0, F0, *lim)
        # the command is what the plant applies (its total braking may be below the actuators' sum)
        torque, brake = self.plant.saturate(v0, torque, brake)
        slack = plan.max_slack > self.spec.slack_tol
        if slack and status == "ok":
            status = "slack"
        if first:  # the one NLP solve: its IPOPT status goes into the timeseries' solver_status
            status = f"{status}; plan {plan.status}"
        cmd = Command(torque, brake, status=status,
                      iterations=plan.iterations if first else 0, infeasible=bool(slack), extra=extra)
        if first:
            cmd.plan = {"t_s": t + self.ts * np.arange(n + 1), "ego_speed_mps": plan.speed_mps,
                        "gap_m": plan.gap_m, "motor_torque_Nm": np.append(plan.torque_Nm, np.nan),
                        "brake_force_N": np.append(plan.brake_N, np.nan)}
        cmd.solve_time_s = time.perf_counter() - t0
        return cmd


def baseline_run(scenario, name: str):
    """The scenario baseline's closed-loop run, as (initial guess, (final speed, final gap)).

    The optimum starts IPOPT from it (feasible, and close to the optimum's speed profile)
    and by default ends in its final state. (None, None) when the baseline is itself an
    ``offline-optimal`` or is this controller.
    """
    from ..closedloop import simulate
    from ..forecast import make_forecast, unimpaired
    from ..registry import CONTROLLER_TYPES, run_envelope

    base = getattr(scenario, "baseline", None)
    if base is None or base == name or scenario.controllers[base].type == "offline-optimal":
        return None, None
    spec = scenario.controllers[base]
    ctrl = CONTROLLER_TYPES[spec.type][1](base, spec, scenario.preset, scenario.trace, scenario)
    # the baseline's own run as the runner does it (the same unimpaired forecast), so that the runner can
    # take this trajectory (recorded_baseline) instead of simulating the baseline a second time
    traj = simulate(ctrl, scenario.trace, scenario.preset, make_forecast(unimpaired(scenario.spec.forecast),
                                                                         scenario.trace),
                    scenario.spec.target.initial_gap_m, scenario.spec.ego.initial_speed_mps,
                    envelope=run_envelope(scenario.preset, scenario))
    _RECORDED.clear()  # one record at most: nothing is kept for scenarios the runner never runs
    _RECORDED[id(scenario)] = (scenario, base, traj)
    c = traj.columns
    return guess_from(traj), (float(c["ego_speed_mps"][-1]), float(c["gap_m"][-1]))


def guess_from(traj) -> dict:
    """A closed-loop trajectory as the optimum's initial guess (speeds, gaps and the applied commands)."""
    c = traj.columns
    return {"speed_mps": c["ego_speed_mps"], "gap_m": c["gap_m"],
            "torque_Nm": c["motor_torque_Nm"][:-1], "brake_N": c["brake_force_N"][:-1]}


_RECORDED: dict = {}


def recorded_baseline(scenario, name: str):
    """The trajectory :func:`baseline_run` simulated for ``scenario``'s baseline ``name`` (once), or None.

    The runner builds every controller before running any; building an optimum has already run the
    baseline closed loop, identically (same controller, trace and unimpaired forecast), so the runner
    reuses it (measured: highway1 0.45 s, udds 21 s of CPU). The record is handed out once and then dropped.
    """
    rec = _RECORDED.pop(id(scenario), None)
    if rec is None or rec[0] is not scenario or rec[1] != name:
        return None
    return rec[2]
