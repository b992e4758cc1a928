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
solve did, a monitor checks from measurements (never the forecast) whether,
after this step's input, the ego can still stop dmin − 1 cm behind the target;
when it cannot with margin, it applies the least braking that can ("emergency").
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

RTI (``solver: rti``, :mod:`ecocacc.mpc.rti`): every step is one SQP iteration from the
shifted previous iterate; an accepted step that is long is shortened by a line search on an
exact-penalty merit (rti.py ``LINESEARCH_NOTE``; ``rti_shortened_steps``), and a step so shortened (or not a descent
direction of the merit) gets one more SQP iteration on the same data, globalised the same way (rti.py
``REITERATE_NOTE``; ``rti_reiterations``, and ``rti_reiterations_failed`` when that iteration failed its check and
was dropped). A step whose KKT residual check fails (QP failure,
non-finite result, constraint violation or stationarity residual above
``rti_tol_pr``/``rti_tol_du``) is taken again unshifted when its QP had the curvature
shift (rti.py ``SHIFT_NOTE``; ``rti_unshifted_steps``), then, with finite residuals, gets a
second SQP iteration from its new iterate (``rti_second_iterations``), then is taken again
with convexified stage Hessians when the
RTI uses exact ones (``rti_convex_steps``); if that fails too it is replaced by the full IPOPT solve of the same
OCP, started from the RTI's shifted iterate (then one cold retry; then the policy above),
and the RTI restarts from IPOPT's solution, or, when IPOPT failed too, from its own last
iterate at the next step; those steps are counted in
``rti_fallback_steps`` (summary). The first step is always an IPOPT solve (cold start).

``status`` is ``ok``, ``slack`` (converged, slack active), ``fallback-plan``,
``fallback-safe`` or ``emergency``; ``extra["solver_status"]`` is the solver's own return
status.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from ..acc.fixed_gap import FixedGapACC, FixedGapSpec
from ..control import Command, Observation
from ..params import PowerModelParams, VehicleParams
from .ocp import EcoOcp, Solution
from .safety import GAP_TOLERANCE_M, EmergencyMonitor
from .spec import EcoCACCSpec


RTI_SECOND_ITERATION = True   # a failed RTI step gets a second SQP iteration before the convex retry / IPOPT


class EcoCACC:
    """Nonlinear MPC follower (``type: eco-cacc``)."""

    def __init__(self, name: str, spec: EcoCACCSpec, vehicle: VehicleParams, power_model: PowerModelParams | None,
                 ts_s: float, model=None, envelope=None):
        """``envelope``: the closed loop's plant envelope (:class:`ecocacc.plant.PlantEnvelope`, the run's:
        :func:`ecocacc.registry.run_envelope`), which the safety law and the emergency monitor predict with;
        None: the motor envelope of eq. 4.5."""
        self.name = name
        self.spec = spec
        self.p = vehicle
        self.power_model = power_model
        self.ts = float(ts_s)
        self.use_rti = spec.solver == "rti"
        # RTI: IPOPT on the same OCP is its first step and its fallback
        ocp_spec = spec.replace(solver="ipopt") if self.use_rti else spec
        # model: an ecocacc.controller_model.ControllerModel; None = eq. 4.18/4.19 with power_model
        self.ocp = EcoOcp(ocp_spec, model) if model is not None else EcoOcp(ocp_spec, vehicle, power_model, self.ts)
        self.horizon_steps = self.ocp.N
        self.rti = None
        if self.use_rti:
            from .rti import RtiOcp

            self.rti = RtiOcp(self.ocp.model, spec, self.ts, self.ocp.N)
        self.safe = FixedGapACC(f"{name}-safety", FixedGapSpec(gap_m=0.5 * (spec.dmin_m + spec.dmax_m)),
                                vehicle, self.ts, envelope)
        self.monitor = EmergencyMonitor(vehicle, self.ts, margin_m=spec.dmin_m - GAP_TOLERANCE_M, envelope=envelope)
        self.reset()

    def reset(self) -> None:
        self._last: Solution | None = None   # last converged solution
        self._age = 0                         # steps since it was computed
        self._last_rti: np.ndarray | None = None   # iterate of the last accepted RTI step (if newer)
        self.rti_fallback_steps = 0
        self.rti_convex_steps = 0
        self.rti_plain_steps = 0
        self.rti_second_iterations = 0
        self.rti_reiterations = 0          # further iterations after a globalised step (rti.py REITERATE_NOTE)
        self.rti_reiterations_failed = 0
        self.rti_watchdog_steps = 0        # shortened steps replaced by the full step and one more iteration
        self.rti_watchdog_rejected = 0
        self.rti_steps = 0
        self._rti_failed_from = None
        if self.rti is not None:
            self.rti.initialised = False
            self.rti.ls_stats[:] = 0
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
        if self.rti is not None:
            cmd = self._rti_step(t, obs, g, vt, v0)
            if cmd is not None:
                return self._finish(cmd, obs, vt, t0, c0)
            # RTI failed: IPOPT warm-started from the RTI's shifted iterate (see _rti_guess); not started
            # (first step, or no plan left): IPOPT from a cold start
            guess = self._rti_guess(v0)
        else:
            guess = self.ocp.shifted_guess(self._last, v0, self._age + 1) if self._last is not None else None
        sol = self.ocp.solve(v0, g, vt, guess)
        if not sol.success and guess is not None:
            # one retry from a cold start before giving up on this step
            sol_cold = self.ocp.solve(v0, g, vt, None)
            sol_cold.iterations += sol.iterations
            sol = sol_cold
        holds = ((self._last is not None or self._last_rti is not None) and self._age + 1 < self.ocp.N
                 and self._inside(obs))
        if not sol.success and not holds and self.ocp.solver_cold_retry is not None:
            # no plan to hold (the first step, or the last plan ran out): the cold start once more from the same
            # guess with another barrier strategy (ocp.py COLD_RETRY_NOTE) before the safe controller
            sol_retry = self.ocp.solve(v0, g, vt, None, cold_retry=True)
            sol_retry.iterations += sol.iterations
            sol = sol_retry
        extra = {"solver_status": sol.status, "solver_time_s": sol.solve_time_s, "max_slack": sol.max_slack}
        if sol.success:
            self._last, self._age, self._last_rti = sol, 0, None
            if self.rti is not None:
                self._load_rti(sol)
            slack = sol.max_slack > self.spec.slack_tol
            cmd = Command(float(sol.torque_Nm[0]), float(max(sol.brake_N[0], 0.0)),
                          status="slack" if slack else "ok", iterations=sol.iterations,
                          fallback=False, infeasible=slack, plan=self._plan(t, sol, g, vt), extra=extra)
        else:
            if holds:
                self._age += 1
                torque, brake = self._plan_command(self._age)
                cmd = Command(torque, brake, status="fallback-plan",
                              iterations=sol.iterations, fallback=True, infeasible=True, extra=extra)
            else:
                self._last, self._age, self._last_rti = None, 0, None
                if self.rti is not None:
                    self.rti.initialised = False
                    self._rti_failed_from = None
                safe = self.safe.step(t, obs)
                cmd = Command(safe.torque_Nm, safe.brake_N, status="fallback-safe", iterations=sol.iterations,
                              fallback=True, infeasible=True, extra=extra)
        return self._finish(cmd, obs, vt, t0, c0)

    def _finish(self, cmd: Command, obs: Observation, vt: np.ndarray, t0: float, c0: float) -> Command:
        if self.monitor.update(obs.gap_m, obs.ego_speed_mps, obs.target_speed_mps, (cmd.torque_Nm, cmd.brake_N)):
            cmd.torque_Nm, cmd.brake_N = self.monitor.command(obs.ego_speed_mps)
            cmd.status, cmd.fallback = "emergency", True
        cmd.extra["emergency_ratio"] = self.monitor.last_ratio
        cmd.solve_time_s = time.perf_counter() - t0
        cmd.extra["cpu_time_s"] = time.thread_time() - c0
        return cmd

    # ------------------------------------------------------------------ RTI
    def _rti_step(self, t: float, obs: Observation, g: np.ndarray, vt: np.ndarray, v0: float) -> Command | None:
        """One RTI step; None when it is not started or fails its KKT check (then IPOPT solves)."""
        rti = self.rti
        if not rti.initialised:
            return None
        rti.shift(self._age + 1)
        t_solve = time.perf_counter()
        try:
            viol, stat, dstep, _ = rti.step(v0, g, vt)
        except RuntimeError:   # CasADi refused the data (e.g. NaN): a failed step, never a crash
            viol = stat = np.nan
        spec = self.spec
        self._rti_failed_from = None
        ok = self._rti_ok(viol, stat)
        if rti.shifted and not (ok and stat <= rti.shift_tol_du):
            # the shifted QP (rti.py SHIFT_NOTE) was not solved accurately: the same step unshifted, robust mode
            viol, stat = self._rti_try(rti.retry_plain)
            ok = self._rti_ok(viol, stat)
            self.rti_plain_steps += 1
        failed_from = None
        if not ok and RTI_SECOND_ITERATION and np.isfinite(viol) and np.isfinite(stat):
            # a second SQP iteration on the same data from the step's new iterate (e.g. a noisy forecast moved
            # the optimum further than one full step reaches), shifted QP first, then unshifted
            failed_from, failed_lam = rti.shifted_primal(), rti.shifted_duals()
            ok = self._rti_again()
            self.rti_second_iterations += 1
            if not ok:   # the convex retry below is of the first step again
                rti._w_in[:], rti._lam_in[:] = failed_from, failed_lam
        if not ok:
            # the same step with every stage Hessian made positive definite (a convex QP), then IPOPT
            viol, stat = self._rti_try(rti.retry_convex)
            ok = self._rti_ok(viol, stat)
            self.rti_convex_steps += 1
        if not ok:
            self.rti_fallback_steps += 1
            # the RTI stays initialised on its last accepted iterate: if IPOPT fails too, the next step's
            # RTI starts from it shifted by the steps since (IPOPT's solution replaces it when it converges)
            self._rti_failed_from = rti.shifted_primal() if failed_from is None else failed_from
            return None
        rti.globalise()
        if rti.watchdog and rti.last_search == 2:
            self._rti_watchdog()
        if rti.reiterate_max:
            self._rti_reiterate()
        dt = time.perf_counter() - t_solve
        rti.accept()
        self.rti_steps += 1
        self._last_rti, self._age = rti.w, 0
        max_slack = rti.max_slack()
        slack = max_slack > spec.slack_tol
        torque, brake = rti.model.command(rti.state(0), rti.first_input())
        return Command(float(torque), float(max(brake, 0.0)), status="slack" if slack else "ok", iterations=1,
                       fallback=False, infeasible=slack, plan=_RtiPlan(self, t, rti.w, g, vt),
                       extra={"solver_status": "rti", "solver_time_s": dt, "max_slack": max_slack})

    def _rti_again(self) -> bool:
        """Another SQP iteration on the same data from the last step's new iterate (shifted QP, then unshifted when
        that fails the check); whether it passed the KKT check."""
        rti = self.rti
        ok = self._rti_ok(*self._rti_try(rti.iterate_again))
        if not ok and rti.shifted:
            ok = self._rti_ok(*self._rti_try(rti.retry_plain))
        return ok

    def _rti_snapshot(self) -> tuple:
        """Copies of the last step's new iterate, multipliers, KKT figures and extras (restored by _rti_restore)."""
        rti = self.rti
        return rti.w_out.copy(), rti.lam_out.copy(), rti.info.copy(), rti.step_extra.copy()

    def _rti_restore(self, saved: tuple) -> None:
        rti = self.rti
        for dst, src in zip((rti.w_out, rti.lam_out, rti.info, rti.step_extra), saved):
            np.copyto(dst, src)

    def _rti_watchdog(self) -> None:
        """A step the line search shortened: the full step instead, and one more SQP iteration from it on the same
        data (globalised), kept if that ends with the merit of the first search decreased enough from its start
        (Armijo on the full step's slope; rti.py ``REITERATE_NOTE``); else the shortened step."""
        rti = self.rti
        short = self._rti_snapshot()
        phi0, dphi = rti.wd_phi0, rti.wd_dphi
        rti.restore_full_step()
        ok = self._rti_again()
        if ok:
            rti.globalise()
            from .rti import LINESEARCH_ARMIJO
            ok = rti.watchdog_merit(rti.w_out) <= phi0 + LINESEARCH_ARMIJO * dphi
        if ok:
            self.rti_watchdog_steps += 1
            return
        self._rti_restore(short)
        rti.last_search = 2
        self.rti_watchdog_rejected += 1

    def _rti_reiterate(self) -> None:
        """Further SQP iterations on this step's data from its globalised new iterate, each globalised by the same
        merit, while the last one was shortened by the line search or not a descent direction (rti.py
        ``REITERATE_NOTE``); an iteration that fails the KKT check (shifted, then unshifted) is dropped and the
        iterate before it kept."""
        rti, n = self.rti, 0
        while n < rti.reiterate_max and rti.wants_another_iteration():
            saved = self._rti_snapshot()
            if not self._rti_again():
                self._rti_restore(saved)
                self.rti_reiterations_failed += 1
                break
            rti.globalise()
            n += 1
        self.rti_reiterations += n

    @staticmethod
    def _rti_try(attempt) -> tuple[float, float]:
        """(violation, stationarity) of one of the RTI's step functions; NaN when CasADi refused the data."""
        try:
            info = attempt()
            return info[0], info[1]
        except RuntimeError:
            return np.nan, np.nan

    def _rti_ok(self, viol: float, stat: float) -> bool:
        """The KKT check of the RTI's new iterate (every entry finite: CasADi's max ignores NaN)."""
        rti = self.rti
        return viol <= self.spec.rti_tol_pr and stat <= self.spec.rti_tol_du and rti.out_finite()

    def _rti_guess(self, v0: float):
        """IPOPT's start after a failed RTI step: the RTI's shifted iterate (primal, and the dynamics
        multipliers) in the OCP's layout; None when the RTI has no iterate (cold start).

        Why: the failed steps sit near zero wheel force, at the evaluator model's motoring/generating
        switch (a kink smoothed over ~±60 N). From the cold guess (cruise input, constant speed) IPOPT
        needs 250+ iterations there (highway2 at 121.9 s: 255; max_iter is 100, so it failed 31 steps
        in a row); from the shifted plan, which is a few newtons off, 35.
        """
        w = getattr(self, "_rti_failed_from", None)
        if w is None:
            return None
        self._rti_failed_from = None
        rti, ocp = self.rti, self.ocp
        ii, xs, us = ocp.idx, ocp.model.x_scale, ocp.model.u_scale
        z = np.zeros(ocp.nz)
        z[ii["v"]] = rti.speeds(w) / xs[0]
        z[ii["v"][0]] = min(max(v0, 0.0), float(ocp.model.ubx[0])) / xs[0]
        z[ii["s"]] = rti.dists(w) / xs[1]
        u = rti.inputs(w)
        for j, key in enumerate(ocp.ukeys):
            z[ii[key]] = u[:, j] / us[j]
        sg, sv = rti.slacks(w)
        z[ii["sg"]], z[ii["sv"]] = sg, sv
        lam_g = np.zeros(ocp.ng)
        gi = ocp.gidx
        if "dyn_v" in gi and "dyn_s" in gi and len(gi["dyn_v"]) == rti.N:
            lam = rti.shifted_duals()
            rows = (np.arange(rti.N) * rti.ngs)[:, None] + np.arange(rti.nx)
            ld = lam[rows]
            lam_g[gi["dyn_v"]], lam_g[gi["dyn_s"]] = -ld[:, 0], -ld[:, 1]   # opposite sign (see _load_rti)
        return z, np.zeros(ocp.nz), lam_g

    def _load_rti(self, sol: Solution) -> None:
        lam_dyn = None
        gi = self.ocp.gidx
        if "dyn_v" in gi and "dyn_s" in gi:
            # ocp.py writes the dynamics as x_{k+1} − F, the RTI as F − x_{k+1}: opposite multipliers
            lam_dyn = -np.stack([sol.lam_g[gi["dyn_v"]], sol.lam_g[gi["dyn_s"]]], axis=1)
        u = sol.inputs if sol.inputs is not None else np.stack([sol.torque_Nm, sol.brake_N], axis=1)
        self.rti.set_solution(sol.speed_mps, sol.dist_m, u, sol.gap_slack_m, sol.dv_slack_mps, lam_dyn)

    def _plan_command(self, k: int) -> tuple[float, float]:
        """Input k of the last converged plan (RTI iterate or IPOPT solution), as (torque, brake)."""
        if self._last_rti is not None:
            rti = self.rti
            u = rti.inputs(self._last_rti)[k]
            torque, brake = rti.model.command(rti.state(k, self._last_rti), u)
            return float(torque), float(max(brake, 0.0))
        return float(self._last.torque_Nm[k]), float(max(self._last.brake_N[k], 0.0))

    def summary_extra(self) -> dict:
        """Counters for summary.json beyond the common ones."""
        if self.rti is None:
            return {}
        return {"rti_steps": int(self.rti_steps), "rti_fallback_steps": int(self.rti_fallback_steps),
                "rti_convex_steps": int(self.rti_convex_steps), "rti_unshifted_steps": int(self.rti_plain_steps),
                "rti_second_iterations": int(self.rti_second_iterations),
                "rti_shortened_steps": int(self.rti.ls_stats[0]),
                "rti_reiterations": int(self.rti_reiterations),
                "rti_reiterations_failed": int(self.rti_reiterations_failed),
                **({"rti_watchdog_steps": int(self.rti_watchdog_steps),
                    "rti_watchdog_rejected": int(self.rti_watchdog_rejected)} if self.rti.watchdog else {})}


class _RtiPlan(Mapping):
    """The open-loop plan of an RTI step, built only when read (plots keep a few plans)."""

    def __init__(self, ctrl: EcoCACC, t: float, w: np.ndarray, g: np.ndarray, vt: np.ndarray):
        self._args = (ctrl, t, w, g, vt)   # fresh arrays of this step: references, no copies
        self._d: dict | None = None

    def _data(self) -> dict:
        if self._d is None:
            ctrl, t, w, g, vt = self._args
            rti, n = ctrl.rti, ctrl.ocp.N
            v, s, u = rti.speeds(w), rti.dists(w), rti.inputs(w)
            cmds = np.array([rti.model.command(rti.state(k, w), u[k]) for k in range(n)], dtype=float)
            sg, sv = rti.slacks(w)
            pad = np.full(1, np.nan)
            self._d = {
                "t_s": t + ctrl.ts * np.arange(n + 1), "ego_speed_mps": v, "ego_dist_m": s, "gap_m": g - s,
                "target_speed_mps": vt, "motor_torque_Nm": np.concatenate([cmds[:, 0], pad]),
                "brake_force_N": np.concatenate([np.maximum(cmds[:, 1], 0.0), pad]),
                "gap_slack_m": np.concatenate([[0.0], sg]), "dv_slack_mps": np.concatenate([[0.0], sv]),
            }
        return self._d

    def __getitem__(self, key):
        return self._data()[key]

    def __iter__(self):
        return iter(self._data())

    def __len__(self):
        return len(self._data())
