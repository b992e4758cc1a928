"""The full-information optimum: one NLP over a whole target trace (CasADi + IPOPT).

The same controller model as the Eco-CACC (:mod:`ecocacc.controller_model`:
dynamics, stage energy, envelope rows; by default ``power_model: evaluator``,
the evaluator's own battery energy per step) and the Eco-CACC's constraints,
but with the whole future of the target known and no terminal costs (the
problem sees the end). By default it ends in a given end state (the
baseline's final speed and gap), so that its raw savings are savings at equal
end state and its evaluator energy is a bound for every controller that ends
there too.

* constraints: dmin ≤ gap ≤ dmax and |Δv| ≤ δ as L1 exact-penalty soft
  constraints (the MPC's slack handling; a converged solution with zero
  slack satisfies them hard), tightened by a tracking margin so that the
  closed loop, which tracks this plan through the plant, keeps them; the
  model's input bounds and envelope rows; 0 ≤ v ≤ vmax; optionally
  v_N = v_end and gap_N = gap_end.

Decision variables, stage-ordered (stage k: speed, gap | the model's inputs, two
slacks), so that the same NLP suits IPOPT (banded KKT system, MUMPS) and fatrop
(``solver: fatrop``, stage-wise structure given explicitly). The model's step,
stage energy and envelope rows are one CasADi function (common subexpressions
merged: the stage energy repeats the step's RK4) mapped over all intervals, so
the NLP is built in about a second.

Initial guess: a given trajectory (the runner passes the baseline's closed-loop
trajectory, feasible and close to the optimum's speed profile), else the
target-following trajectory; its inputs are re-solved so that the model's step
reproduces its speeds (the plant's inputs put the model off, and at standstill a
held brake would drive the model backwards).

Long traces (:func:`solve_full_info`): one solve of the whole UDDS from the
baseline's trajectory took IPOPT hundreds of iterations more the longer the trace
(udds, measured: 200 s 129 iterations, 765 s 675; the whole cycle hit the 1000
limit in CI), because the model is not convex (the slipstream term v²·cd(gap)) and
IPOPT's inertia correction and line search act on the whole trace at once. So a
trace longer than 300 s is first solved in overlapping windows of 100 s (each starting where the
previous plan was 75 s in), and the whole-trace NLP then starts from the stitched plan and the
windows' multipliers with a small barrier parameter (μ = 1e-7, bound pushes 1e-6, from
``WHOLE_TRACE_LARGE_MIN`` intervals): 12-15 iterations on udds 765 s and 1369 s, hwfet and
stopgo (with μ = 1e-5 and pushes 1e-5, as before and still on the coarse grid's shorter whole
trace: 21-31, the first ~10 of them pulling the pushed-up penalty slacks back to zero), the same plan.
The windows themselves start from the same NLP solved first on a grid ``COARSE_FACTOR``
times coarser (1 s: the model's step of 1 s, every tenth target sample; its own windows
of 100 s are 100 intervals): each window's guess is the coarse plan interpolated and each
window ends in the coarse plan's state at its end. From the baseline's run (12 m behind,
and each window pinned back onto it at its end) the windows needed 40-230 iterations each;
from the coarse plan 28-170 and they land in a lower local optimum (whole udds:
1504 window iterations instead of 2465, plan 0.968161 kWh instead of 0.968740; the coarse
solve is ~7 % of the work). ``benchmarks/bench_optimum.py`` measures it (variant
``ipopt-no-coarse``: the windows from the baseline's run).
Robustness: a window that IPOPT does not solve in ``WINDOW_MAX_ITER`` iterations from the previous
plan's overlap is retried from the baseline's run (a start on the plan's gap at its lower bound
stalled IPOPT for 1000 iterations on udds 225-325 s; before, one failed window sent the whole trace
back to one solve from the baseline, 717 iterations and 500 s on udds). The whole-trace solve
starts from the windows' primal-dual solution (``warm_start_init_point``) and is capped at
``POLISH_MAX_ITER``; if it does not converge, the stitched plan is tracked (feasible but at the second window
chain's first stride, where it jumps, WINDOWS_NOTE; within a few 1e-5 of the whole-trace optimum) with the last
window's end-state prices.

IPOPT's oracle (objective and constraints) and its derivative functions (gradient, constraint
Jacobian, Hessian of the Lagrangian) are compiled through the project's code cache
(:mod:`ecocacc.mpc.codecache`) for a single solve of at least 1000 intervals and for every solve of
a windowed trace (its windows, its coarse grid, its whole-trace solve); the trace's data enter the
NLP as parameters, so one build serves every trace and window of a length. A small index file in
the cache, named by a hash of the one-interval stage function, the NLP's shape and this file's
source, lists the four libraries, so a new process loads them without making and serialising the
whole-trace functions for the code cache's own key (1.5 s on highway1 at load 7, ~10 s wall on the
whole udds). The whole-trace solve of at least ``WHOLE_TRACE_LARGE_MIN`` intervals orders MUMPS's
factorisation by AMD (its automatic choice cost 25-35 % more there). The windows run in two chains, side by
side in two processes where there are two cores (WINDOWS_NOTE below).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

D_SCALE = 10.0
COST_SCALE = 1.0e4
SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
# below this many intervals compiling the NLP's functions costs more than it saves (a cold build) in a single
# solve; the windowed solve of a long trace compiles its windows, its coarse grid and its whole-trace solve from
# WINDOW_COMPILE_MIN_INTERVALS (the windows of a length share one build; benchmarks/README.md, bench_optimum:
# the coarse grid's 100-interval windows 65-80 us per interval-iteration uncompiled, 35-40 compiled; a cold build
# of a length's four libraries is 10-20 s of gcc, once per machine)
COMPILE_MIN_INTERVALS = 1000
WINDOW_COMPILE_MIN_INTERVALS = 1
# the oracle (objective and constraints) compiled with the derivative functions (_compiled_derivatives):
# the same iterations and plan, 6-10 % less CPU on the 1000-interval windows (benchmarks/README.md, bench_optimum)
COMPILE_ORACLE = True
# windows of 100 s every 75 s, for traces longer than 300 s (benchmarks/bench_optimum.py, udds:
# 200 s windows every 150 s took ~200 iterations each, 2720-2910 interval-iterations per trace
# second at 765-1369 s; 100 s windows every 75 s 2180-2230; shorter windows left a worse stitched plan
# (50 s every 40 s: 152 whole-trace iterations at 765 s). A trace up to 300 s is one solve.
WINDOW_S = 100.0
STRIDE_S = 75.0
# WINDOWS_NOTE: a window starts in the state the previous window's plan reached at its stride, so that the stitched
# plan is continuous; that makes the windows a chain, solved one after the other (udds --jobs 2, quiet: the
# optimum's lane 53.8 s, ~40 s of it windows on one core, while the other lane's Eco-CACC loop ended after 38 s).
# They are cut into WINDOW_CHAINS chains of consecutive windows instead: a chain's first window starts in the
# coarse plan's state FRONT_S before its stride (the coarse plan is near the fine one, and 25 s of window let the
# plan forget where it was pinned; the part before the stride is dropped), every other window as before. The
# chains then do not depend on one another, and _map_windows solves them in up to WINDOW_WORKERS processes (this
# one and a forked child; sequentially, without fork or with --jobs 1: the same windows to the bit). The first
# chain is the single chain's first windows, to the bit; the stitched plan is continuous except at each later
# chain's first stride, where the whole-trace solve joins it (in every measured run: 14-16 iterations on udds,
# hwfet, stopgo; main's 12-15). Measured (benchmarks/README.md, bench_optimum, variants ipopt-chained, ipopt,
# ipopt-independent, ipopt-w125; load 13-18): plans against the single chain's -2.1e-5 kWh (stopgo) to +4.0e-5
# (udds 765 s; whole udds +5e-6, hwfet equal), wall 0.60-0.85x. Two chains, not every window independent:
# each junction on the coarse plan moves the plan into another, on average higher, local optimum (whole udds,
# every window from the coarse plan 25 s before its stride: +8.6e-5 kWh, +0.009 %; with 25 s behind the stride
# as well, 125 s windows: -2.9e-5 kWh but +28 % work).
WINDOW_CHAINS = 2
FRONT_S = 25.0
WINDOW_WORKERS = 2
DIRECT_UP_TO_S = 300.0
# a windowed trace's windows start from the NLP on a grid this many times coarser (1 s on the 0.1 s traces):
# benchmarks/bench_optimum.py, udds 765 s: windows 756 + 23 whole-trace iterations, plan 0.612903 kWh,
# 35 s of CPU with the coarse solve (3.8 s), against 1357 + 26, 0.613724 kWh, 58 s from the baseline's run
COARSE_FACTOR = 10
# a window's first attempt (from the previous plan's overlap) gets this many iterations, then it is retried
# from the guess (the baseline's run) with the full max_iter (benchmarks/bench_optimum.py: windows that
# converge take 40-200 iterations)
WINDOW_MAX_ITER = 250
# the whole-trace solve from the stitched windows: it starts near the optimum
WARM_OPTIONS = {"ipopt": {"mu_init": 1e-5, "bound_push": 1e-6, "bound_frac": 1e-6},
                "fatrop": {"mu_init": 1e-5}}
# MUMPS's fill-reducing ordering for a whole-trace solve of at least WHOLE_TRACE_LARGE_MIN intervals: AMD (0)
# instead of its automatic choice (7). benchmarks/README.md, bench_optimum: the whole-trace solves from their
# stitched windows, the same iterations and plan, udds 765 s (7650 intervals) 4.3 s of CPU against 6.6-8.8 s,
# whole udds (13690) 14.9 s against 18.8 s; highway1's one solve (2200) costs the same with either; on the
# coarse grid's whole udds (1369) AMD changes the plan in its last digits and with it every window after
# (the windows are chaotic: ±30 % iterations, ±1e-4 of a window's energy), so it keeps the default
WHOLE_TRACE_MUMPS = {"mumps_pivot_order": 0}
WHOLE_TRACE_LARGE_MIN = 5000
# the whole-trace solve starts from the windows' multipliers too (IPOPT: udds 765 s 22 iterations instead of
# 30 from the primal plan alone) and gets at most this many iterations; if it does not converge in them, the
# stitched plan is tracked (within 0.004 % of the whole-trace optimum on udds 765 s). Before, an unlucky
# start could take 700 iterations (udds, 518 s).
POLISH_MAX_ITER = 100
# pushes of 1e-6 and μ = 1e-7 (benchmarks/README.md, bench_optimum: from the windows started on the coarse grid's
# plan, the whole udds 14 iterations instead of 31 with pushes of 1e-5 and μ = 1e-5, udds 765 s 12 instead of 23,
# the same plans: the 1e-5 pushes lift the zero penalty slacks to 1e-5, +7 % of the objective at the start, and
# the first ~10 iterations pull them back with short steps; pushes 1e-8, μ 1e-8 also 14 / 12. Before the coarse
# start, from windows started on the ACC's run, smaller pushes were slower: 1e-9 at μ = 1e-6 75 iterations
# against 50 with 1e-5, the first 60 with steps cut by the fraction-to-boundary rule)
# That start is for whole-trace solves of at least WHOLE_TRACE_LARGE_MIN intervals; smaller ones (the coarse grid's
# whole trace, 589-1369 intervals) keep pushes of 1e-5 at μ = 1e-5 (WARM_DUAL_OPTIONS_SMALL): on the coarse whole
# udds the small start took 33 iterations against 27, to a plan different in its last digits, which moves every
# fine window after it (the windows are chaotic, see WHOLE_TRACE_MUMPS)
def _warm_dual_options(mu: float, push: float) -> dict:
    """IPOPT's primal-dual warm start at barrier parameter ``mu``, every warm-start push and fraction ``push``."""
    keys = ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac", "mult_bound_push")
    return {"warm_start_init_point": "yes", "mu_init": mu, **{f"warm_start_{k}": push for k in keys}}


WARM_DUAL_OPTIONS = _warm_dual_options(1e-7, 1e-6)
WARM_DUAL_OPTIONS_SMALL = _warm_dual_options(1e-5, 1e-5)


@dataclass
class FullInfoPlan:
    success: bool
    status: str
    iterations: int
    solve_time_s: float
    cost_J: float
    """Model energy of the plan (stage costs only, no penalties)."""
    speed_mps: np.ndarray
    gap_m: np.ndarray
    torque_Nm: np.ndarray
    brake_N: np.ndarray
    max_slack: float
    message: str = ""
    extra: dict = field(default_factory=dict)
    inputs: np.ndarray | None = None
    primal_dual: dict | None = None
    """The solver's x, lam_x, lam_g (stage-ordered, as :func:`solve_once` lays them out), for a warm start."""


def _guess_arrays(model, VT, v0_mps, gap0_m, guess):
    """Initial guess (speed N+1, gap N+1, inputs N × nu) from a recorded trajectory or target following."""
    p = model.vehicle
    h = float(model.ts_s)
    N = len(VT) - 1
    nu = model.nu
    if guess is None:
        vg = VT.copy()
        vg[0] = v0_mps
        dg = np.full(N + 1, gap0_m)
        acc = np.diff(vg) / h
        cruise = model.cruise_input(vg[:-1], np.clip(dg[:-1], model.dmin_m, model.dmax_m)).reshape(N, nu)
        f_cruise = model.input_force_N(cruise.T) if nu > 1 else cruise[:, 0]
        f_req = p.mass_kg * acc + np.asarray(f_cruise, float).ravel()
        k = p.gear_ratio / p.wheel_radius_m
        tq = np.clip(f_req / k, -p.motor_torque_max_Nm, p.motor_torque_max_Nm)
        br = np.clip(tq * k - f_req, 0.0, p.brake_force_max_N)
        ug = model.input_from_command(tq, br).reshape(N, nu)
    elif "inputs" in guess:
        vg, dg = (np.asarray(guess[k], dtype=float).copy() for k in ("speed_mps", "gap_m"))
        ug = np.asarray(guess["inputs"], float).reshape(N, nu).copy()
    else:
        vg, dg = (np.asarray(guess[k], dtype=float).copy() for k in ("speed_mps", "gap_m"))
        ug = model.input_from_command(np.asarray(guess["torque_Nm"], float),
                                      np.asarray(guess["brake_N"], float)).reshape(N, nu)
    return vg, dg, ug


def _blend_to_end_state(P, vg, dg, end_state, min_length_m: float = 200.0):
    """The guess moved onto ``end_state``'s gap over its last stretch of road (in place; speeds kept ≥ 0).

    A guess that ends elsewhere than the pinned end state (the Eco-CACC's run ends a few metres behind
    the target, the baseline's 12 m) leaves the last dynamics row violated by the whole gap difference,
    and IPOPT then spends its first iterations dragging every stage with short steps (udds 200 s:
    infeasibility 0.99 for 18 iterations). The gap difference Δ is spread over the ego's last L metres
    (cosine step s(x) of the ego's position x, L ≥ 4|Δ|, so |Δ·s'| ≤ π/8): gap + Δ·s(x) and speed
    v·(1 − Δ·s'(x)), the same motion at a slowly shifted place, so the guess still satisfies the dynamics.
    """
    if end_state is None:
        return
    delta = float(end_state[1]) - float(dg[-1])
    if abs(delta) < 1e-6:
        return
    xe = P - dg                                    # the ego's position (the target's minus the gap)
    length = max(min_length_m, 4.0 * abs(delta))
    travel = float(xe[-1] - xe[0])
    if travel < length:                            # a trace too short to move: the gap alone is moved
        u = np.linspace(0.0, 1.0, len(dg))
        dg += delta * 0.5 * (1.0 - np.cos(np.pi * u))
        return
    u = np.clip((xe - (xe[-1] - length)) / length, 0.0, 1.0)
    s = 0.5 * (1.0 - np.cos(np.pi * u))
    ds_dx = 0.5 * np.pi / length * np.sin(np.pi * u)
    vg *= np.maximum(1.0 - delta * ds_dx, 0.0)
    dg += delta * s


def _consistent_inputs(model, vg, dg, VT, ug, iterations: int = 4):
    """Inputs with which the controller model's step reproduces the guess's speeds (Newton, all steps at once).

    A recorded closed-loop trajectory comes from the plant (continuous integration, friction brake
    that never pushes backwards); its inputs put the model a little off, and at standstill a held
    brake would drive the model backwards. Re-solving the inputs for the recorded speeds makes the
    guess satisfy the speed dynamics, so the solver starts close to feasible.
    """
    import casadi as ca

    nu = model.nu
    v, d, vt0, vt1 = (ca.SX.sym(n) for n in ("v", "d", "vt0", "vt1"))
    u = ca.SX.sym("u", nu)
    v1 = model.step(ca.vertcat(v, 0.0), u, ca.vertcat(d, vt0, vt1))[0]
    # the direction in input space along which the force at the wheel changes (motor first)
    dirn = np.zeros(nu)
    dirn[0] = 1.0
    a = ca.SX.sym("a")
    r = ca.substitute(v1, u, u + a * ca.DM(dirn))
    fn = ca.Function("v1", [v, d, u, vt0, vt1, a], [r, ca.jacobian(r, a)]).map(len(ug))
    alpha = np.zeros(len(ug))
    args = (vg[:-1], np.maximum(dg[:-1], 0.0), ug.T, VT[:-1], VT[1:])
    for _ in range(iterations):
        r, j = (np.asarray(o).ravel() for o in fn(*args, alpha))
        alpha -= (r - vg[1:]) / np.where(np.abs(j) > 1e-12, j, 1e-12)
    out = ug + alpha[:, None] * dirn[None, :]
    return np.clip(out, model.lbu, model.ubu)


def solver_setup(solver: str, max_iter: int, tol: float, linear_solver: str, layout: dict,
                 options: dict | None = None) -> tuple[str, dict]:
    """(CasADi plugin, options) of the whole-trace NLP for ``solver`` ("ipopt" or "fatrop").

    IPOPT: monotone barrier from mu_init = 1e-3 (the baseline guess is feasible and
    close; the adaptive rule spent most iterations raising and lowering mu again, see
    benchmarks/bench_optimum.py). fatrop: the stage structure given explicitly.
    """
    common = {"print_time": False, "error_on_fail": False}
    if solver == "ipopt":
        ip = {"print_level": 0, "sb": "yes", "linear_solver": linear_solver, "max_iter": max_iter, "tol": tol,
              "acceptable_tol": 1e-6, "mu_strategy": "monotone", "mu_init": 1e-3, **(options or {})}
        return "ipopt", {**common, "ipopt": ip}
    if solver == "fatrop":
        fo = {"print_level": 0, "max_iter": max_iter, "tol": tol, "mu_init": 1e-3, **(options or {})}
        return "fatrop", {**common, "structure_detection": "manual", "N": layout["N"], "nx": layout["nx"],
                          "nu": layout["nu"], "ng": layout["ng"], "fatrop": fo}
    raise ValueError(f"unknown solver {solver!r} (ipopt or fatrop)")


def solve_full_info(model, target_pos_m: np.ndarray, target_speed_mps: np.ndarray, v0_mps: float, gap0_m: float,
                    dv_max_mps: float, margin_gap_m: float, margin_dv_mps: float,
                    gap_penalty: float, dv_penalty: float, max_iter: int = 1000, tol: float = 1e-8,
                    linear_solver: str = "mumps", guess: dict | None = None,
                    end_state: tuple[float, float] | None = None, solver: str = "ipopt",
                    solver_options: dict | None = None, on_iteration=None,
                    window_s: float | None = WINDOW_S, stride_s: float = STRIDE_S,
                    direct_up_to_s: float = DIRECT_UP_TO_S, window_max_iter: int | None = WINDOW_MAX_ITER,
                    warm_duals: bool = True, polish_max_iter: int | None = POLISH_MAX_ITER,
                    window_guess: str = "plan", coarse_factor: int | None = COARSE_FACTOR,
                    window_options: dict | None = None, window_chains: int = WINDOW_CHAINS,
                    front_s: float = FRONT_S, window_workers: int | None = None) -> FullInfoPlan:
    """The whole-trace NLP, started from a guess stitched from overlapping windows when the trace is long.

    Arguments as :func:`solve_once`. With ``window_s`` (default) and a trace longer than
    1.5 windows and than ``direct_up_to_s``, the trace is first solved window by window: window i covers ``window_s``
    from its start, begins in the state the previous window's plan reached at its stride
    ``stride_s`` (a chain's first window: see ``window_chains``) and ends in the guess's state at its end
    (the last window in
    ``end_state``); the first ``stride_s`` of each plan is kept. That plan is feasible (but where a later
    chain starts) and close to the optimum; the whole-trace NLP then starts from it (small barrier parameter)
    and only has to settle the junctions, so its iterations do not grow with the trace.
    ``window_max_iter``: a window's first attempt gets this many iterations, then it is retried from
    ``guess`` (None: no retry). ``window_guess``: "plan" (default) starts a window from the previous
    plan on its overlap, "baseline" from ``guess`` everywhere. ``warm_duals``: the whole-trace IPOPT
    solve also starts from the windows' multipliers; ``polish_max_iter`` caps its iterations.
    ``coarse_factor`` (default ``COARSE_FACTOR``; None: off): before the windows, the same NLP is solved on
    a grid that many times coarser (:func:`_coarse_start`) and its plan replaces ``guess`` as the windows'
    guess and end states (the window retry still starts from ``guess``). ``window_options``: solver
    options for the windows only (on top of ``solver_options``). ``window_chains`` (default ``WINDOW_CHAINS``;
    one chain without the coarse plan): the windows in that many chains, a chain's first window starting in the
    coarse plan's state ``front_s`` before its stride, solved in up to ``window_workers`` processes (default
    ``WINDOW_WORKERS``; WINDOWS_NOTE).
    If a window fails, the whole-trace NLP starts from ``guess`` instead; if the whole-trace NLP
    fails after all windows converged, the stitched plan is returned (status
    ``Stitched_Windows (whole trace: ...)``, counted a success: it is feasible but at the later chains'
    first strides, and not optimal).
    """
    h = float(model.ts_s)
    P = np.asarray(target_pos_m, dtype=float)
    VT = np.asarray(target_speed_mps, dtype=float)
    N = len(P) - 1
    W = int(round(window_s / h)) if window_s else 0
    S = int(round(stride_s / h)) if window_s else 0
    args = (dv_max_mps, margin_gap_m, margin_dv_mps, gap_penalty, dv_penalty, max_iter, tol, linear_solver)
    if guess is not None and end_state is not None:
        vg, dg, ug = _guess_arrays(model, VT, v0_mps, gap0_m, guess)
        _blend_to_end_state(P, vg, dg, end_state)
        guess = {"speed_mps": vg, "gap_m": dg, "inputs": ug}
    if not W or not 0 < S < W or N <= 1.5 * W or N * h <= direct_up_to_s:
        return solve_once(model, P, VT, v0_mps, gap0_m, *args, guess=guess, end_state=end_state, solver=solver,
                          solver_options=solver_options, on_iteration=_phase(on_iteration, "whole trace"))
    t0 = time.perf_counter()
    vg, dg, ug = _guess_arrays(model, VT, v0_mps, gap0_m, guess)   # fresh arrays: the windows write into them
    vb, db, ub = vg.copy(), dg.copy(), ug.copy()                      # the guess itself, for a window's retry
    coarse = {}
    if coarse_factor and coarse_factor > 1 and N // coarse_factor >= 2:
        # the windows start from (and end in the states of) the same NLP solved on a grid coarse_factor times
        # coarser: near the optimum everywhere, not the baseline's 12 m gap
        vg, dg, ug, coarse = _coarse_start(model, P, VT, v0_mps, gap0_m, args, (vg, dg, ug), end_state,
                                           on_iteration, coarse_factor,
                                           dict(solver=solver, solver_options=solver_options, window_s=window_s,
                                                stride_s=stride_s, direct_up_to_s=direct_up_to_s,
                                                window_max_iter=window_max_iter, warm_duals=warm_duals,
                                                polish_max_iter=polish_max_iter))
    args_win = args[:5] + (min(max_iter, window_max_iter or max_iter),) + args[6:]
    starts = list(range(0, N, S))
    starts = [a for a in starts if a == 0 or a + (W - S) < N]   # the last window reaches the end
    # the windows in chains (WINDOWS_NOTE): a chain's first window starts in the coarse plan's state front_s before
    # its stride, the others where the previous window's plan was at its stride; without the coarse plan, one chain
    chains = max(1, min(int(window_chains), len(starts))) if coarse.get("coarse_ok") else 1
    firsts = [int(round(c * len(starts) / chains)) for c in range(chains)] + [len(starts)]
    F = min(int(round(front_s / h)), W - S)
    vc, dc, uc = vg.copy(), dg.copy(), ug.copy()                      # the windows' guess (coarse plan), kept
    spans = []
    for i, a in enumerate(starts):
        last = i == len(starts) - 1
        s0 = max(a - F, 0) if i in firsts else a
        spans.append((a, s0, N if last else min(s0 + W, N), last))
    win_opts = {**(solver_options or {}), **(window_options or {})}

    def solve_window(i, src, va, ga, solver_args, label, report):
        a, s0, b, last = spans[i]
        end = end_state if last else (float(vc[b]), float(dc[b]))
        sub = {"speed_mps": src[0][s0:b + 1], "gap_m": src[1][s0:b + 1], "inputs": src[2][s0:b]}
        return solve_once(model, P[s0:b + 1], VT[s0:b + 1], va, ga, *solver_args, guess=sub, end_state=end,
                          solver=solver, solver_options=win_opts,
                          on_iteration=_phase(on_iteration if report else None,
                                              f"window {i + 1}/{len(starts)}{label}"),
                          compile_min_intervals=WINDOW_COMPILE_MIN_INTERVALS)

    def chain(c, report):
        """The windows of chain c, one after the other: [(plan, iterations, work, seconds, retried), ...]."""
        v, d, u = vc.copy(), dc.copy(), uc.copy()   # the guess, its overlaps overwritten by the previous plans
        s_first = spans[firsts[c]][1]
        va, ga = (float(v0_mps), float(gap0_m)) if s_first == 0 else (float(vc[s_first]), float(dc[s_first]))
        out = []
        for i in range(firsts[c], firsts[c + 1]):
            a, s0, b, last = spans[i]
            src = (v, d, u) if window_guess == "plan" else (vb, db, ub)
            plan = solve_window(i, src, va, ga, args_win, "", report)
            its, work, secs, retried = plan.iterations, plan.iterations * (b - s0), plan.solve_time_s, False
            if not plan.success and window_max_iter and window_max_iter < max_iter:
                # a start on the previous plan's overlap can stall IPOPT (udds 225-325 s: 1000 iterations from
                # the plan's 2.005 m gap, 95 from the baseline's trajectory): retry from the guess itself
                retried = True
                plan = solve_window(i, (vb, db, ub), va, ga, args, ", retry", report)
                its, work, secs = its + plan.iterations, work + plan.iterations * (b - s0), secs + plan.solve_time_s
            out.append((plan, its, work, secs, retried))
            if not plan.success:
                break
            # the plan is kept from a (its stage a - s0) up to the stride; its rest (ending in the pinned state
            # at b) is the next window's guess for its overlap with this one
            off, keep = a - s0, (b - a) if last else S
            v[a:b + 1], d[a:b + 1], u[a:b] = plan.speed_mps[off:], plan.gap_m[off:], plan.inputs[off:]
            va, ga = float(plan.speed_mps[off + keep]), float(plan.gap_m[off + keep])
        return out

    results = _map_windows(chain, chains, window_workers)
    retries, each = 0, []
    win_iters, win_work, win_time, ok_all, max_slack_windows = 0, 0, 0.0, True, 0.0
    last_prices = {}
    warm = None   # the windows' primal-dual solutions, stitched in the whole trace's layout
    solved = {firsts[c] + j: r for c in range(chains) for j, r in enumerate(results[c])}
    for i, (a, s0, b, last) in enumerate(spans):
        if i not in solved:   # an earlier window of its chain failed, and the chain stopped there
            ok_all = False
            break
        plan, its, work, secs, retried = solved[i]
        win_iters, win_work, win_time, retries = win_iters + its, win_work + work, win_time + secs, retries + retried
        each.append(int(its))
        if not plan.success:
            ok_all = False
            break
        max_slack_windows = max(max_slack_windows, plan.max_slack)
        off, keep = a - s0, (b - a) if last else S
        vg[a:b + 1], dg[a:b + 1], ug[a:b] = plan.speed_mps[off:], plan.gap_m[off:], plan.inputs[off:]
        warm = _stitch_primal_dual(warm, plan.primal_dual, a, b - s0, keep, N, last, off)
        if last:
            last_prices = {k: v for k, v in plan.extra.items() if k.startswith("end_")}
    windows = {"windows": len(starts), "window_iterations": int(win_iters), "window_time_s": float(win_time),
               "window_interval_iterations": int(win_work), "window_retries": retries,
               "windows_ok": bool(ok_all), "window_iterations_each": each, "window_chains": chains,
               "window_child_cpu_s": float(results.get("cpu_s", 0.0)), **coarse}
    if ok_all:
        start = {"speed_mps": vg, "gap_m": dg, "inputs": ug}
        use_duals = warm_duals and solver == "ipopt" and warm is not None
        big = N >= WHOLE_TRACE_LARGE_MIN
        opts = {**({"max_iter": min(max_iter, polish_max_iter)} if polish_max_iter else {}),
                **(WHOLE_TRACE_MUMPS if solver == "ipopt" and linear_solver == "mumps" and big else {}),
                **WARM_OPTIONS.get(solver, {}),
                **((WARM_DUAL_OPTIONS if big else WARM_DUAL_OPTIONS_SMALL) if use_duals else {}), **(solver_options or {})}
        if not use_duals:
            warm = None
    else:
        start, opts, warm = guess, solver_options, None
    plan = solve_once(model, P, VT, v0_mps, gap0_m, *args, guess=start, end_state=end_state, solver=solver,
                      solver_options=opts, on_iteration=_phase(on_iteration, "whole trace"),
                      warm=None if warm is None else {k: warm[k] for k in ("x", "lam_x", "lam_g")},
                      compile_min_intervals=WINDOW_COMPILE_MIN_INTERVALS)
    if ok_all and not plan.success:
        # the stitched plan is feasible (each piece a converged window, joined where the next one started; a
        # later chain's first window started on the coarse plan, so its plan jumps there: on the 60 s test trace's
        # 15 s windows, 5 s before the stride, 0.38 m and 0.32 m/s; the closed loop tracks it through the plant)
        # and near the optimum: better to track it than to drive the fallback law
        torque, brake = model.commands(vg, ug)
        cost = float(np.sum(model.trajectory_energy_J({"ego_speed_mps": vg, "gap_m": dg,
                                                        "motor_torque_Nm": np.append(torque, np.nan)})))
        failed = plan
        plan = FullInfoPlan(True, f"Stitched_Windows (whole trace: {failed.status})", failed.iterations,
                            failed.solve_time_s, cost, vg, dg, torque, brake, max_slack_windows,
                            failed.message, inputs=ug,
                            extra={**{k: v for k, v in failed.extra.items() if not k.startswith("end_")},
                                   # the end-state prices of the last window: the stitched plan's
                                   # last piece is that window's plan
                                   **last_prices})
    plan.extra.update(windows)
    plan.solve_time_s = time.perf_counter() - t0
    plan.message += (f"; started from {len(starts)} windows of {window_s:g} s ({win_iters} iterations, "
                     f"{win_time:.1f} s)" if ok_all else f"; a window failed ({windows}), started from the guess")
    return plan


def _coarse_start(model, P, VT, v0_mps, gap0_m, args, arrays, end_state, on_iteration, factor, options: dict):
    """The windows' guess (speed, gap, inputs on the trace's grid) from the NLP on a grid ``factor`` times coarser.

    ``options``: the caller's keyword arguments of :func:`solve_full_info` that the coarse solve takes too
    (solver and its options, the windows' lengths, limits and warm starts).
    The same NLP (:func:`solve_full_info`, its windows and whole-trace solve) with the controller model's
    step ``factor``·Ts, on every ``factor``-th sample of the target, from the guess's samples there, ending
    in the end state (or, when N is not a multiple of ``factor``, in the guess's state at the last coarse
    sample; the guess is kept after it). Its plan is interpolated (speeds and gaps linearly, each input held
    over its ``factor`` steps; :func:`solve_once` re-solves the inputs for the speeds). If the coarse NLP
    fails, the guess itself is returned. Also returns its figures for ``extra``.
    """
    import copy

    vg, dg, ug = arrays
    h = float(model.ts_s)
    N = len(P) - 1
    Nc = N // factor
    idx = np.arange(Nc + 1) * factor
    coarse_model = copy.copy(model)   # every term reads ts_s when it is built: the same model on a longer step
    coarse_model.ts_s = h * factor
    end = end_state if idx[-1] == N else (float(vg[idx[-1]]), float(dg[idx[-1]]))
    report = None if on_iteration is None else (lambda it, inf, phase: on_iteration(it, inf, f"coarse grid, {phase}"))
    t0 = time.perf_counter()
    plan = solve_full_info(coarse_model, P[idx], VT[idx], v0_mps, gap0_m, *args,
                           guess={"speed_mps": vg[idx], "gap_m": dg[idx], "inputs": ug[idx[:-1]]}, end_state=end,
                           on_iteration=report, coarse_factor=None, **options)
    iters = plan.iterations + plan.extra.get("window_iterations", 0)
    info = {"coarse_iterations": int(iters), "coarse_time_s": time.perf_counter() - t0,
            "coarse_interval_iterations": int(plan.iterations * Nc + plan.extra.get("window_interval_iterations", 0)),
            "coarse_ok": bool(plan.success)}
    if not plan.success:
        return vg, dg, ug, info
    t = np.arange(N + 1)
    v, d, u = vg.copy(), dg.copy(), ug.copy()
    v[:idx[-1] + 1] = np.interp(t[:idx[-1] + 1], idx, plan.speed_mps)
    d[:idx[-1] + 1] = np.interp(t[:idx[-1] + 1], idx, plan.gap_m)
    u[:idx[-1]] = np.repeat(plan.inputs, factor, axis=0)
    return v, d, u, info


def _row0(k: int, nr: int) -> int:
    """First constraint row of stage k in :func:`solve_once`'s layout (stage 0 has two initial-state rows more)."""
    return 0 if k == 0 else nr + 2 + (k - 1) * nr


def _stitch_primal_dual(warm: dict | None, pd: dict | None, a: int, n: int, keep: int, N: int,
                        last: bool, off: int = 0) -> dict | None:
    """Copy stages [off, off + keep) of a window's primal-dual solution (window of n intervals) into stages
    [a, a + keep) of the whole trace's vectors (``warm``, made on the first call); the last window also gives
    the terminal stage and the end rows. None when a window has no primal-dual record."""
    if pd is None:
        return None
    nw, nr = pd["nw"], pd["nr"]
    if warm is None:
        if a != 0:
            return None
        ng = _row0(N, nr) + 4 + (2 if pd["end_rows"] else 0)
        warm = {"x": np.zeros(nw * N + 4), "lam_x": np.zeros(nw * N + 4), "lam_g": np.zeros(ng)}
    x, lx, lg = pd["x"], pd["lam_x"], pd["lam_g"]
    warm["x"][a * nw:(a + keep) * nw] = x[off * nw:(off + keep) * nw]
    warm["lam_x"][a * nw:(a + keep) * nw] = lx[off * nw:(off + keep) * nw]
    r, rw = _row0(a, nr), _row0(off, nr)
    warm["lam_g"][r:r + nr] = lg[rw:rw + nr]
    if a == 0:
        warm["lam_g"][nr:nr + 2] = lg[nr:nr + 2]
    if keep > 1:
        warm["lam_g"][_row0(a + 1, nr):_row0(a + keep, nr)] = lg[_row0(off + 1, nr):_row0(off + keep, nr)]
    if last:
        warm["x"][nw * N:] = x[nw * n:]
        warm["lam_x"][nw * N:] = lx[nw * n:]
        t, tl = _row0(N, nr), _row0(n, nr)
        m = len(warm["lam_g"]) - t
        if len(lg) - tl != m:
            return None
        warm["lam_g"][t:] = lg[tl:]
    return warm


def _map_windows(fn, n: int, workers: int | None) -> dict:
    """{i: fn(i, report)} for i < n, in up to ``workers`` processes: this one and a forked child (WINDOWS_NOTE).

    Both take the next index from a queue (a pipe holding every index, read four bytes at a time: a pipe read
    is atomic), so the process that gets more of the machine (the other lane's closed loop finished) solves more
    windows. Only this process reports progress (``report`` True). The child sends its results back (pickled)
    with its CPU seconds (``"cpu_s"``); windows it did not return (it died) are solved here. Sequential without
    fork (other threads running, no ``os.fork``) or with ``workers`` < 2: the same results (each window depends
    on its index only)."""
    import pickle
    import signal
    import struct

    from ..jobs import available_cores, can_fork

    workers = WINDOW_WORKERS if workers is None else int(workers)
    if min(workers, available_cores(), n) < 2 or not can_fork() or 4 * n > 65536:
        return {i: fn(i, True) for i in range(n)}
    qr, qw = os.pipe()
    os.write(qw, b"".join(struct.pack("!I", i) for i in range(n)))   # fits the pipe's buffer (64 KiB)
    os.close(qw)

    def take():
        while len(b := os.read(qr, 4)) == 4:
            yield struct.unpack("!I", b)[0]

    rr, rw = os.pipe()
    pid = os.fork()
    if pid == 0:   # the child: solve windows from the queue, send them back, leave without Python's clean-up
        code = 1
        try:
            os.close(rr)
            try:   # end with the parent (killed before it could stop us): Linux's parent-death signal
                import ctypes

                ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))
            except (OSError, AttributeError):
                pass
            c0 = time.process_time()
            out = {i: fn(i, False) for i in take()}
            with os.fdopen(rw, "wb") as fh:
                fh.write(pickle.dumps({"results": out, "cpu_s": time.process_time() - c0}))
            code = 0
        except BaseException:   # noqa: BLE001 - an interrupt or an error: the parent solves what is missing
            pass
        finally:
            os._exit(code)
    os.close(rw)
    try:
        out = {i: fn(i, True) for i in take()}
        chunks = []
        while chunk := os.read(rr, 1 << 20):
            chunks.append(chunk)
        os.waitpid(pid, 0)
        pid = 0
    finally:
        if pid:   # an interrupt or an error here: stop the child before passing it on
            try:
                os.kill(pid, signal.SIGTERM)
                os.waitpid(pid, 0)
            except OSError:
                pass
        os.close(qr)
        os.close(rr)
    child = {}
    try:
        child = pickle.loads(b"".join(chunks)) if chunks else {}
    except Exception:   # noqa: BLE001 - a cut message: solve its windows here
        child = {}
    out.update(child.get("results", {}))
    for i in range(n):
        if i not in out:
            out[i] = fn(i, True)
    out["cpu_s"] = float(child.get("cpu_s", 0.0))
    return out


_COMPILED: dict = {}
"""In-process memo of :func:`_compiled_derivatives` (loading costs a few milliseconds, building them seconds)."""


def _index_key(stage_fn, shape: tuple) -> str:
    """Name of the code cache's index entry for the NLP's derivative functions (:func:`_compiled_derivatives`).

    The NLP's graph is made by :func:`solve_once` (this file's source) from the one-interval stage
    function (every model constant is in it: the evaluator surface's B-spline, the vehicle, Ts) and
    ``shape`` (N, the end rows, the penalty weights, the scales); CasADi derives the derivative
    functions from it (its version) and the code cache compiles them (its source, the flags). A hash of
    these names the same functions as the code cache's hash of the derivative functions themselves,
    without serialising the whole-trace graphs (1.4 s on highway1's 2200 intervals, ~5 s on udds's 13690).
    """
    import hashlib
    from pathlib import Path

    import casadi as ca

    from ..mpc import codecache

    h = hashlib.sha256()
    h.update(ca.__version__.encode())
    h.update(" ".join(codecache.CFLAGS).encode())
    for f in (Path(__file__), Path(codecache.__file__)):
        h.update(f.read_bytes())
    h.update(stage_fn.serialize().encode())
    h.update(repr(shape).encode())
    return f"ecocacc_optimum_index_{h.hexdigest()[:20]}.txt"


_DERIVATIVES = ("grad_f", "jac_g", "hess_lag", "oracle")


def _compiled_derivatives(nlp_fn, index: str | None = None) -> dict:
    """IPOPT's derivative functions of ``nlp_fn`` compiled through the project's code cache.

    The gradient, the constraint Jacobian and the Hessian of the Lagrangian are about half of
    IPOPT's time when evaluated by CasADi's virtual machines; compiled (``ecocacc.mpc.codecache``:
    built once per machine for each number of intervals, then loaded) they cost a fraction of
    that. The oracle itself (objective and constraints, ``"oracle"``: the function to give
    :func:`casadi.nlpsol` instead of ``nlp_fn``) is compiled too: CasADi's IPOPT interface evaluates
    the objective and the constraints (``nlp_f``, ``nlp_g``) through it (uncompiled: 6-10 % more CPU on
    a window, benchmarks/README.md, bench_optimum). A failed build gives the uncompiled function back (the
    cache's rule; an uncompiled oracle is left out). The others are options for :func:`casadi.nlpsol`.

    ``index`` (:func:`_index_key`): a file in the cache folder that lists the four libraries once they
    are built; a later process loads them from it directly (milliseconds), without making the
    functions and hashing their serialisations (the code cache's key) first.
    """
    import casadi as ca

    from ..mpc.codecache import cache_dir, compiled, library_path

    folder = cache_dir()
    if folder is None:
        return {}
    names = {"grad_f": "ecocacc_optimum_grad_f", "jac_g": "ecocacc_optimum_jac_g", "hess_lag": "ecocacc_optimum_hess_l",
             "oracle": nlp_fn.name()}
    if index is not None:
        try:
            libs = (folder / index).read_text().split("\n")[:len(_DERIVATIVES)]
            if len(libs) == len(_DERIVATIVES) and all(os.path.isfile(f) for f in libs):
                return {k: ca.external(names[k], f) for k, f in zip(_DERIVATIVES, libs)}
        except (OSError, RuntimeError):   # no index yet, or a library that does not load: build as below
            pass
    fns = {
        "grad_f": nlp_fn.factory(names["grad_f"], ["x", "p"], ["f", "grad:f:x"]),
        "jac_g": nlp_fn.factory(names["jac_g"], ["x", "p"], ["g", "jac:g:x"]),
        "hess_lag": nlp_fn.factory(names["hess_lag"], ["x", "p", "lam:f", "lam:g"],
                                   ["triu:hess:gamma:x:x"], {"gamma": ["f", "g"]}),
        "oracle": nlp_fn,
    }
    out = {k: compiled(f, "the optimum's NLP functions") for k, f in fns.items()}
    if out["oracle"] is nlp_fn:   # not compiled: the caller keeps its own oracle
        del out["oracle"]
    if index is not None and all(out.get(k) is not fns[k] for k in _DERIVATIVES):   # all four compiled: list them
        try:
            import tempfile

            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".txt")
            with os.fdopen(fd, "w") as fh:
                fh.write("\n".join(str(library_path(fns[k])) for k in _DERIVATIVES))
            os.replace(tmp, folder / index)   # atomic: a concurrent process reads the whole list or none
        except OSError:   # a read-only cache folder: the next process hashes again
            pass
    return out


# the iteration callback measures the infeasibility it reports at the first iteration and then at most this
# often (the progress display redraws every 0.2 s); converting the constraint values cost 1-3 ms per iteration,
# ~5 % of a 1000-interval window's iteration (replayed udds window, opt8)
INFEASIBILITY_EVERY_S = 0.1


def _phase(report, phase: str):
    if report is None:
        return None
    return lambda it, inf: report(it, inf, phase)


def solve_once(model, target_pos_m: np.ndarray, target_speed_mps: np.ndarray, v0_mps: float, gap0_m: float,
               dv_max_mps: float, margin_gap_m: float, margin_dv_mps: float,
               gap_penalty: float, dv_penalty: float, max_iter: int = 1000, tol: float = 1e-8,
               linear_solver: str = "mumps", guess: dict | None = None,
               end_state: tuple[float, float] | None = None, solver: str = "ipopt",
               solver_options: dict | None = None, on_iteration=None,
               compile_functions: bool = True, warm: dict | None = None,
               compile_min_intervals: int | None = None) -> FullInfoPlan:
    """Solve the whole-trace NLP with ``model`` (a ControllerModel); never raises on solver failure.

    ``end_state``: (final speed m/s, final gap m) imposed as equalities, or None (free end).
    ``guess``: {speed_mps, gap_m, torque_Nm, brake_N} arrays (N+1, N+1, N, N), or the model's
    inputs directly as ``inputs`` (N × nu) instead of torque and brake.
    ``solver``: "ipopt" or "fatrop" (same NLP, stage-ordered); ``solver_options`` override
    the plugin's options. ``on_iteration(iteration, infeasibility)`` (optional; in
    :func:`solve_full_info` ``(iteration, infeasibility, phase)``) is called
    after every solver iteration (infeasibility: the largest constraint violation, in the
    rows' scaled units, measured at most every ``INFEASIBILITY_EVERY_S``, else the last measured); an
    interrupt (:mod:`ecocacc.interrupt`) stops the solve at the next iteration and is raised here, never returned as a result.
    ``compile_functions``: with IPOPT and at least ``compile_min_intervals`` intervals (default
    ``COMPILE_MIN_INTERVALS``), use the compiled oracle and derivative functions
    (:func:`_compiled_derivatives`; off when the cache is off).
    ``warm``: a primal-dual start {x, lam_x, lam_g} in this NLP's layout (:func:`solve_full_info`
    stitches it from the windows); x then replaces the guess (its slacks included) and the
    multipliers are passed to the solver (IPOPT uses them with ``warm_start_init_point``).
    """
    import casadi as ca

    from .. import interrupt

    t0 = time.perf_counter()
    P = np.asarray(target_pos_m, dtype=float)
    VT = np.asarray(target_speed_mps, dtype=float)
    N = len(P) - 1
    nu = model.nu
    dmin_m, dmax_m = model.dmin_m, model.dmax_m
    vs_, us_ = float(model.x_scale[0]), np.asarray(model.u_scale, float)

    v, d, vt0, vt1 = (ca.SX.sym(n) for n in ("v", "d", "vt0", "vt1"))
    u = ca.SX.sym("u", nu)
    x = ca.vertcat(v, 0.0)
    pk = ca.vertcat(d, vt0, vt1)
    # the controller model's step from s = 0: x1 = [v_next, distance travelled in the step]
    x1 = model.step(x, u, pk)
    e = model.stage_energy(x, u, pk)
    nh = len(model.lbh)
    hrow = model.path(x, u, pk) if nh else ca.SX(0, 1)
    # cse: the stage energy repeats the step's RK4; merged, the Hessian has half the instructions
    stage1 = ca.Function("stage", [v, d, u, vt0, vt1], [x1[0], x1[1], e, hrow], {"cse": True})
    stage = stage1.map(N, "serial")

    # Stage-ordered variables (fatrop's layout; IPOPT sees the same banded NLP):
    # stage k < N: [v_k, d_k | u_k, σg_k, σv_k]; stage N: [v_N, d_N | σg_N, σv_N]
    nw = 2 + nu + 2
    W = ca.MX.sym("W", nw, N)
    XN = ca.MX.sym("XN", 4)
    z = ca.vertcat(ca.vec(W), XN)
    # the trace's data are parameters, not constants: the NLP's functions then depend on the trace
    # only through N, so compiled functions are shared by every trace (and window) of that length
    par = ca.MX.sym("par", 2 * N + 1)
    VTp = par[:N + 1].T
    dPp = par[N + 1:].T
    p_val = np.concatenate([VT, np.diff(P)])
    Vh = ca.horzcat(W[0, :], XN[0])
    Dh = ca.horzcat(W[1, :], XN[1])
    Uh = W[2:2 + nu, :]
    SG = ca.horzcat(W[2 + nu, :], XN[2])
    SV = ca.horzcat(W[3 + nu, :], XN[3])
    Vv, Dv = Vh * vs_, Dh * D_SCALE
    Uv = Uh * ca.DM(us_)
    vn, dsn, en, hn = stage(Vv[:, :-1], Dv[:, :-1], Uv, VTp[:, :-1], VTp[:, 1:])
    dyn_v = Vh[:, 1:] - vn / vs_
    dyn_d = Dh[:, 1:] - (Dv[:, :-1] + dPp - dsn) / D_SCALE
    dvv = VTp - Vv
    dlo, dhi = dmin_m + margin_gap_m, dmax_m - margin_gap_m
    dvm = dv_max_mps - margin_dv_mps
    inf = np.inf
    # rows of stage k: dynamics (2), envelope (nh), gap ≥ dlo, gap ≤ dhi, Δv ≥ −δ, Δv ≤ δ (soft by σ)
    soft = ca.vertcat(Dv + SG, Dv - SG, dvv + SV, dvv - SV)
    parts = [dyn_v, dyn_d]
    lb_st, ub_st = [0.0, 0.0], [0.0, 0.0]
    if nh:
        hs = np.asarray(model.h_scale, float)
        parts.append(hn / ca.DM(hs))
        lb_st += list(model.lbh / hs)
        ub_st += list(model.ubh / hs)
    parts.append(soft[:, :-1])
    lb_st += [dlo, -inf, -dvm, -inf]
    ub_st += [inf, dhi, inf, dvm]
    G = ca.vertcat(*parts)
    nr = G.shape[0]
    lbG = np.tile(np.array(lb_st)[:, None], (1, N))
    ubG = np.tile(np.array(ub_st)[:, None], (1, N))
    # stage 0 also fixes the initial state (as rows: fatrop keeps no zero-width variable bounds)
    rows = [G[:, 0], Vh[0, 0], Dh[0, 0], ca.vec(G[:, 1:]), soft[:, -1]]
    lbg = [lbG[:, 0], [v0_mps / vs_, gap0_m / D_SCALE], lbG[:, 1:].ravel(order="F"), [dlo, -inf, -dvm, -inf]]
    ubg = [ubG[:, 0], [v0_mps / vs_, gap0_m / D_SCALE], ubG[:, 1:].ravel(order="F"), [inf, dhi, inf, dvm]]
    ng_last = 4
    v_end = gap_end = None
    if end_state is not None:
        v_end = min(max(float(end_state[0]), 0.0), model.ubx[0])
        gap_end = float(np.clip(end_state[1], dlo, dhi))
        rows += [Vh[0, N], Dh[0, N]]
        lbg.append([v_end / vs_, gap_end / D_SCALE])
        ubg.append([v_end / vs_, gap_end / D_SCALE])
        ng_last += 2
    g = ca.vertcat(*rows)
    lbg, ubg = np.concatenate([np.ravel(a) for a in lbg]), np.concatenate([np.ravel(a) for a in ubg])
    energy = ca.sum2(en)
    obj = (energy + gap_penalty * ca.sum2(SG) + dv_penalty * ca.sum2(SV)) / COST_SCALE
    layout = {"N": N, "nx": [2] * (N + 1), "nu": [nu + 2] * N + [2],
              "ng": [nr - 2 + 2] + [nr - 2] * (N - 1) + [ng_last]}

    # variable bounds, stage-ordered
    lbw = np.concatenate([[model.lbx[0] / vs_, -inf], model.lbu / us_, [0.0, 0.0]])
    ubw = np.concatenate([[model.ubx[0] / vs_, inf], model.ubu / us_, [inf, inf]])
    lbx = np.concatenate([np.tile(lbw, N), [lbw[0], -inf, 0.0, 0.0]])
    ubx = np.concatenate([np.tile(ubw, N), [ubw[0], inf, inf, inf]])

    # initial guess
    vg, dg, ug = _guess_arrays(model, VT, v0_mps, gap0_m, guess)
    vg[0], dg[0] = v0_mps, gap0_m
    if end_state is not None:
        vg[-1], dg[-1] = v_end, gap_end
    vg = np.clip(vg, model.lbx[0], model.ubx[0])
    ug = _consistent_inputs(model, vg, dg, VT, ug)
    Wg = np.zeros((nw, N))
    Wg[0], Wg[1] = vg[:-1] / vs_, dg[:-1] / D_SCALE
    Wg[2:2 + nu] = (ug / us_).T
    # the slacks start where they make the guess satisfy the soft rows (a guess a few mm inside the
    # tightened gap bounds or over δ would otherwise start infeasible there)
    dv_g = VT - vg
    sg0 = np.maximum(np.maximum(dlo - dg, dg - dhi), 0.0)
    sv0 = np.maximum(np.abs(dv_g) - dvm, 0.0)
    Wg[2 + nu], Wg[3 + nu] = sg0[:-1], sv0[:-1]
    x0 = np.concatenate([Wg.ravel(order="F"), [vg[-1] / vs_, dg[-1] / D_SCALE, sg0[-1], sv0[-1]]])
    if warm is not None:
        x0 = np.asarray(warm["x"], float).copy()
    x0 = np.clip(x0, lbx, ubx)

    plugin, opts = solver_setup(solver, max_iter, tol, linear_solver, layout, solver_options)
    nlp_fn = ca.Function("ecocacc_optimum_nlp", [z, par], [obj, g], ["x", "p"], ["f", "g"])
    monitor = None
    if on_iteration is not None or plugin == "ipopt":
        monitor = _IterationMonitor(len(x0), len(lbg), lbg, ubg, on_iteration)
        opts = {**opts, "iteration_callback": monitor}
    t_build0 = time.perf_counter()
    fail = None
    oracle = nlp_fn
    try:
        if plugin == "ipopt" and compile_functions and N >= (compile_min_intervals or COMPILE_MIN_INTERVALS):
            # the graph depends on the model, N, the end rows and the penalty weights (the trace's
            # data are parameters): windows of one length share one set of functions
            key = (id(model), N, end_state is not None, float(gap_penalty), float(dv_penalty))
            hit = _COMPILED.get(key)
            if hit is None or hit[0] is not model:
                if len(_COMPILED) >= 16:  # a sweep of many models: keep the memo small
                    _COMPILED.clear()
                shape = (N, end_state is not None, float(gap_penalty), float(dv_penalty), nu, nh, vs_,
                         tuple(us_), tuple(np.asarray(getattr(model, "h_scale", ()), float)), D_SCALE, COST_SCALE)
                hit = _COMPILED[key] = (model, _compiled_derivatives(nlp_fn, _index_key(stage1, shape)))
            fns = hit[1]
            if "oracle" in fns and COMPILE_ORACLE:
                # the compiled oracle: CasADi's IPOPT interface evaluates the objective and the constraints
                # with it (nlp_f, nlp_g); it cannot differentiate an external function, so it must not make
                # its own gradient of the Lagrangian (nlp_grad, only for lam_p, which nothing reads)
                oracle = fns["oracle"]
                opts = {**opts, "no_nlp_grad": True, "calc_lam_p": False}
            opts = {**opts, **{k: f for k, f in fns.items() if k != "oracle"}}
        solver_fn = ca.nlpsol("full_info", plugin, oracle, opts)
        t_build = time.perf_counter() - t_build0
        duals = {} if warm is None else {"lam_x0": warm["lam_x"], "lam_g0": warm["lam_g"]}
        res = solver_fn(x0=x0, p=p_val, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **duals)
    except RuntimeError as exc:  # a plugin that raises instead of reporting (error_on_fail is False)
        fail = str(exc)
        t_build = time.perf_counter() - t_build0
    interrupt.check()  # Ctrl-C stopped the solve: never return that as a result
    nanu = np.full(N, np.nan)
    if fail is not None:
        return FullInfoPlan(False, "exception", 0, time.perf_counter() - t0, float("nan"), vg, dg, nanu, nanu,
                            float("nan"), f"{plugin} raised: {fail[:300]}")
    stats = solver_fn.stats()
    status = str(stats.get("return_status", "unknown"))
    if plugin == "fatrop":  # fatrop reports a return flag; CasADi's unified status says what it means
        status = "Solve_Succeeded" if stats.get("success") else \
            f"{stats.get('unified_return_status', 'failed')} (fatrop flag {stats.get('return_status')})"
    xs = np.asarray(res["x"]).ravel()
    Ws = xs[:nw * N].reshape(N, nw).T
    xN = xs[nw * N:]
    # speeds ≥ 0: IPOPT may end a hair outside its bounds (−3e-38 m/s seen at a standstill start)
    vs = np.maximum(np.append(Ws[0], xN[0]) * vs_, 0.0)
    gs = np.append(Ws[1], xN[1]) * D_SCALE
    us = Ws[2:2 + nu].T * us_
    sg = np.append(Ws[2 + nu], xN[2])
    sv = np.append(Ws[3 + nu], xN[3])
    torque, brake = model.commands(vs, us)
    max_slack = float(max(sg.max(initial=0.0), sv.max(initial=0.0)))
    e_fn = ca.Function("energy", [z, par], [energy])
    cost = float(e_fn(xs, p_val))
    ok = status in SUCCESS and np.all(np.isfinite(xs))
    lam = np.asarray(res["lam_g"]).ravel()
    extra = {"build_time_s": t_build, "intervals": N, "variables": int(len(xs)), "solver": plugin,
             **{k: float(v) for k, v in stats.items() if k.startswith("t_wall_")}}
    if end_state is not None:
        # multipliers of v_N = v_end and gap_N = gap_end: the marginal model energy (J) of the end state
        extra["end_speed_price_J_per_mps"] = float(-lam[-2] * COST_SCALE / vs_)
        extra["end_gap_price_J_per_m"] = float(-lam[-1] * COST_SCALE / D_SCALE)
    iters = int(stats.get("iter_count", monitor.iterations if monitor else -1))
    elapsed = time.perf_counter() - t0
    return FullInfoPlan(ok, status, iters, elapsed, cost, vs, gs, torque, brake, max_slack,
                        f"{plugin} {status}, {iters} iterations, {elapsed:.1f} s "
                        f"(build {t_build:.1f} s), {N} intervals, {len(xs)} variables",
                        extra=extra, inputs=us,
                        primal_dual={"x": xs, "lam_x": np.asarray(res["lam_x"]).ravel(), "lam_g": lam,
                                     "nw": nw, "nr": nr, "end_rows": end_state is not None})


class _IterationMonitor:
    """CasADi iteration callback: counts iterations, reports the infeasibility, stops on an interrupt."""

    def __new__(cls, nx, ng, lbg, ubg, report):
        import casadi as ca

        class _CB(ca.Callback):
            def __init__(self):
                ca.Callback.__init__(self)
                self.iterations = 0
                self.infeasibility = float("nan")
                self._measured = 0.0
                self.construct("full_info_iterations", {})

            def get_n_in(self):
                return ca.nlpsol_n_out()

            def get_n_out(self):
                return 1

            def get_name_in(self, i):
                return ca.nlpsol_out(i)

            def get_name_out(self, i):
                return "ret"

            def get_sparsity_in(self, i):
                n = ca.nlpsol_out(i)
                if n in ("x", "lam_x"):
                    return ca.Sparsity.dense(nx)
                if n in ("g", "lam_g"):
                    return ca.Sparsity.dense(ng)
                if n == "f":
                    return ca.Sparsity.dense(1)
                return ca.Sparsity(0, 0)

            def eval(self, arg):
                from .. import interrupt

                try:
                    if report is not None:
                        now = time.perf_counter()
                        if self.iterations == 0 or now - self._measured >= INFEASIBILITY_EVERY_S:
                            # converting g costs ~1-3 ms on a 1000-interval window (~5 % of an iteration)
                            gv = np.asarray(arg[2]).ravel()
                            viol = np.maximum(np.maximum(lbg - gv, gv - ubg), 0.0)
                            self.infeasibility = float(viol.max(initial=0.0))
                            self._measured = now
                        report(self.iterations, self.infeasibility)
                    self.iterations += 1
                    return [1 if interrupt.requested() else 0]
                except BaseException:
                    # a Ctrl-C whose KeyboardInterrupt was raised in here (say while CasADi converts an
                    # argument): stop IPOPT quietly, the caller re-raises it (interrupt.check()); letting
                    # it out makes CasADi print a traceback as a warning
                    if interrupt.requested():
                        return [1]
                    raise

        return _CB()
