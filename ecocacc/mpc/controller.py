"""The Eco-CACC controller: the chapter 6 NMPC in closed loop.

Every step it solves the OCP of :mod:`ecocacc.mpc.ocp` for the present ego
speed and the forecast of the target, warm-started from the previous
solution shifted by one sample, and applies the first input.

Failure policy (every solve's status is checked):

- converged solve: apply its first input. ``fallback = False``.
- failed or non-converged solve (status not success, iteration limit, NaN):
  apply the next input of the last converged plan ("fallback-plan") while
  that plan has inputs left and the measured state is still inside the
  constraints (dmin ≤ gap ≤ dmax, |Δv| ≤ δ); otherwise the safety law
  ("fallback-safe"): the fixed-gap law of :mod:`ecocacc.acc.fixed_gap`
  aimed at the middle of [dmin, dmax], which brakes (motor first, then
  friction brake, up to the limits) when the gap is short.

Emergency braking (:mod:`ecocacc.mpc.safety`): every step, whatever the
solve did, a monitor checks from the measured target motion whether the ego
can still stop behind the target; when it cannot with margin, the input is
full braking ("emergency") until the situation is comfortably safe again.
This covers a forecast that is wrong (a target braking hard while the
forecast says it keeps its speed), which no solver status reveals.

Counters recorded per step in the Command (and summed by metrics.py):

``fallback``
    The applied input did not come from this step's converged solve
    (previous plan, safety law, or emergency braking).
``infeasible``
    The hard-constrained problem could not be met this step: either the
    solve failed, or it converged with a slack above ``slack_tol`` (the L1
    penalty is exact, so a positive slack in a converged solution means no
    input sequence satisfies the hard constraints of eqs. 6.2-6.3 for this
    forecast, up to tolerances). A step can be both.

``status`` is ``ok``, ``slack`` (converged, slack active), ``fallback-plan``,
``fallback-safe`` or ``emergency``; ``extra["solver_status"]`` is the solver's own return
status.
"""

from __future__ import annotations

import time

import numpy as np

from ..acc.fixed_gap import FixedGapACC, FixedGapSpec
from ..control import Command, Observation
from ..params import PowerModelParams, VehicleParams
from .ocp import EcoOcp, Solution
from .safety import EmergencyMonitor
from .spec import EcoCACCSpec


class EcoCACC:
    """Nonlinear MPC follower (``type: eco-cacc``)."""

    def __init__(self, name: str, spec: EcoCACCSpec, vehicle: VehicleParams, power_model: PowerModelParams | None,
                 ts_s: float, model=None):
        self.name = name
        self.spec = spec
        self.p = vehicle
        self.power_model = power_model
        self.ts = float(ts_s)
        # model: an ecocacc.controller_model.ControllerModel; None = eq. 4.18/4.19 with power_model
        self.ocp = EcoOcp(spec, model) if model is not None else EcoOcp(spec, vehicle, power_model, self.ts)
        self.horizon_steps = self.ocp.N
        self.safe = FixedGapACC(f"{name}-safety", FixedGapSpec(gap_m=0.5 * (spec.dmin_m + spec.dmax_m)),
                                vehicle, self.ts)
        self.monitor = EmergencyMonitor(vehicle, self.ts, margin_m=0.5 * spec.dmin_m)
        self.reset()

    def reset(self) -> None:
        self._last: Solution | None = None   # last converged solution
        self._age = 0                         # steps since it was computed
        self.safe.reset()
        self.monitor.reset()

    # ------------------------------------------------------------------
    def _inside(self, obs: Observation) -> bool:
        s = self.spec
        dv = obs.target_speed_mps - obs.ego_speed_mps
        return s.dmin_m <= obs.gap_m <= s.dmax_m and abs(dv) <= s.dv_max_mps

    def _plan(self, t: float, sol: Solution, g: np.ndarray, vt: np.ndarray) -> dict[str, np.ndarray]:
        n = self.ocp.N
        pad = np.full(1, np.nan)
        return {
            "t_s": t + self.ts * np.arange(n + 1),
            "ego_speed_mps": sol.speed_mps.copy(),
            "ego_dist_m": sol.dist_m.copy(),
            "gap_m": g - sol.dist_m,
            "target_speed_mps": vt.copy(),
            "motor_torque_Nm": np.concatenate([sol.torque_Nm, pad]),
            "brake_force_N": np.concatenate([sol.brake_N, pad]),
            "gap_slack_m": np.concatenate([[0.0], sol.gap_slack_m]),
            "dv_slack_mps": np.concatenate([[0.0], sol.dv_slack_mps]),
        }

    def step(self, t: float, obs: Observation) -> Command:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        fc = obs.forecast
        if fc is None or len(fc.pos_m) != self.ocp.N + 1:
            raise ValueError(f"{self.name}: needs a forecast of {self.ocp.N + 1} samples")
        g = np.asarray(fc.pos_m, dtype=float) - obs.ego_pos_m
        vt = np.asarray(fc.speed_mps, dtype=float)
        v0 = max(float(obs.ego_speed_mps), 0.0)
        guess = self.ocp.shifted_guess(self._last, v0, self._age + 1) if self._last is not None else None
        sol = self.ocp.solve(v0, g, vt, guess)
        if not sol.success and guess is not None:
            # one retry from a cold start before giving up on this step
            sol_cold = self.ocp.solve(v0, g, vt, None)
            sol_cold.iterations += sol.iterations
            sol = sol_cold
        extra = {"solver_status": sol.status, "solver_time_s": sol.solve_time_s, "max_slack": sol.max_slack}
        if sol.success:
            self._last, self._age = sol, 0
            slack = sol.max_slack > self.spec.slack_tol
            cmd = Command(float(sol.torque_Nm[0]), float(max(sol.brake_N[0], 0.0)),
                          status="slack" if slack else "ok", iterations=sol.iterations,
                          fallback=False, infeasible=slack, plan=self._plan(t, sol, g, vt), extra=extra)
        else:
            last = self._last
            if last is not None and self._age + 1 < self.ocp.N and self._inside(obs):
                self._age += 1
                k = self._age
                cmd = Command(float(last.torque_Nm[k]), float(max(last.brake_N[k], 0.0)), status="fallback-plan",
                              iterations=sol.iterations, fallback=True, infeasible=True, extra=extra)
            else:
                self._last, self._age = None, 0
                safe = self.safe.step(t, obs)
                cmd = Command(safe.torque_Nm, safe.brake_N, status="fallback-safe", iterations=sol.iterations,
                              fallback=True, infeasible=True, extra=extra)
        if self.monitor.update(obs.gap_m, obs.ego_speed_mps, obs.target_speed_mps, vt):
            cmd.torque_Nm, cmd.brake_N = self.monitor.command(obs.ego_speed_mps)
            cmd.status, cmd.fallback = "emergency", True
        cmd.extra["emergency_ratio"] = self.monitor.last_ratio
        cmd.solve_time_s = time.perf_counter() - t0
        cmd.extra["cpu_time_s"] = time.thread_time() - c0
        return cmd
