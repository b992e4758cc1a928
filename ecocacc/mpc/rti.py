"""Real-time iteration (RTI) Eco-CACC: one SQP step per sample on a stage-structured QP (HPIPM).

The OCP is the one of :mod:`ecocacc.mpc.ocp` (same controller model, same cost, same
constraints, same exact L1 penalties), laid out so that a Riccati-based QP solver can use
its stage structure:

- variables, stage by stage, scaled by the model's typical magnitudes:
  ``[x0 u0 σ0 | x1 u1 σ1 | ... | xN]`` with ``x = [v, s]``, ``u`` the model's inputs and
  ``σ_k = [σg, σv] ≥ 0`` the L1 slacks of the gap and speed-difference constraints of
  sample ``k+1``. The slacks are extra inputs of stage ``k``, so the terminal stage has
  states only (HPIPM's layout);
- rows of stage k < N: the dynamics ``F(x_k, u_k)/x_scale − x_{k+1} = 0`` (the ``−I``
  block HPIPM expects), the model's path rows ``h(x_k, u_k)`` (power envelope, scaled
  to ±1), and the gap / Δv rows of sample ``k+1`` written on the prediction
  ``F(x_k, u_k)``, which equals ``x_{k+1}`` at every feasible point::

      dmin − σg ≤ g_{k+1} − F_s ≤ dmax + σg,   −δ − σv ≤ vt_{k+1} − F_v ≤ δ + σv

  so every constraint of sample k+1 is local to stage k and the softening survives the
  stage structure;
- the initial state by equal bounds on ``x0`` (HPIPM takes them as they are).

One RTI step linearises at the shifted previous solution, solves the QP for the full
primal step and the new multipliers, and takes the full step, or, where the step is long
(``|Δw|∞ > LINESEARCH_MIN_STEP``), the first of 1, ½, ¼, ⅛ of it that decreases an exact-penalty
merit enough (:meth:`RtiOcp.globalise`, ``LINESEARCH_NOTE``); a step so shortened (or not a descent direction of
the merit) gets one more SQP iteration on the same data, globalised the same way (``REITERATE_NOTE``). For one-input models the QP's
stage blocks are first made positive definite by the curvature shift (``SHIFT_NOTE``: the same
solution, HPIPM's "speed" mode); the unshifted QP in "robust" mode is the retry. Hessian (``STAGE_HESSIAN``):

- ``"exact"`` (default): the exact Hessian of the Lagrangian, stage by stage, terminal
  stage included (the concave kinetic price −½·bk·m·v_N²). A Riccati recursion needs the
  reduced Hessians R_k + B_kᵀ·P_{k+1}·B_k positive definite, not every stage block; on
  these OCPs that holds only with the active inequality rows (``RICCATI_NOTE``: on 10 of
  the first 300 highway1 steps without them), so the Riccati IPM (an option) hands such QPs
  to HPIPM in the same call. Should a step not be solvable, it fails the KKT check below and IPOPT
  solves (counted).
- ``"ldl"``: every stage block made positive definite by a modified LDLᵀ factorisation
  with the inputs first, pivots clipped from below (Gill-Murray bound): a convex QP by
  construction. It over-states the curvature in speed where the price is bilinear in
  force and speed: with the evaluator power model (one input, the wheel force) one step
  from the shifted optimum of highway1's step 1 moved the first input to 248.99 N·m
  where IPOPT's optimum is 254.17 (exact Hessian: 254.172), and clipping the terminal
  block as well left a stationarity residual of 0.05 and a 0.09 % energy gap to IPOPT on
  highway1 with the thesis power model. Kept for models whose reduced Hessian is not
  positive definite.

All of a step (stage functions mapped over the horizon, the QP, the KKT residual of the
new iterate) is one CasADi expression graph, and the stage functions are compiled once
(:mod:`.codecache`), so a step is one call into C. By default (``QP_INTERFACE = "direct"``) the
same step runs as one call of ``hpipm_shim.c`` (:mod:`.hpipm_direct`): the compiled stage
functions called stage by stage, the shift recursion, HPIPM called directly with its workspace
created once per controller (the same QP as CasADi's plugin gives it; the L1 slacks as HPIPM's own
soft constraints, ``HPIPM_SOFT``, are an option), by default with the shifted QP solved first by the
active-set method of ``active_set_qp.c`` warm-started from the step's start (``QP_SOLVER``,
``ACTIVE_NOTE``; HPIPM in the same call where it fails; the Riccati IPM of ``riccati_ipm.c`` is an
option), the multiplier correction and the KKT check; the CasADi graph (``conic('hpipm')``) is the fallback when the shim cannot be built or
fails its self-test, and the reference of ``tests/test_rti_direct.py``.

After the step the KKT residual of the new iterate is computed in the same call:
the largest violation of the rows and bounds (scaled units) and of the stationarity
condition ∇f + Jᵀλ + λx = 0 (scaled cost). The caller treats a step above the
tolerances, a failed QP or a non-finite result as a failed step (fall back to IPOPT).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .codecache import code_function, compiled, generated_from


def DMfix(a):
    """A DM of a numpy vector with ±inf kept."""
    return ca.DM(np.asarray(a, dtype=float))

COST_SCALE = 1.0e4  # J per unit of the scaled objective (as ocp.py)
PIVOT_MIN = 1e-6    # smallest pivot of the regularised stage Hessians (scaled units)
SLACK_REG = 1e-8    # curvature given to the (linear-cost) slacks
STAGE_HESSIAN = "exact"   # "exact": stage blocks as they are (see module docstring); "ldl": modified LDL

HPIPM_OPTIONS = {"mode": "robust", "iter_max": 15, "warm_start": 0, "itref_corr_max": 2}   # see HPIPM_NOTE
HPIPM_INF = 1e8     # what HPIPM gets for an infinite bound (scaled units)
# The curvature shift (SHIFT_NOTE): with it the QP goes to HPIPM's cheaper "speed" mode with these options;
# the unshifted QP in "robust" mode (HPIPM_OPTIONS) is the retry of a shifted step that fails the KKT check.
CURVATURE_SHIFT = True   # only for one-input models (see _build)
# "direct": each step is one C call (hpipm_shim.c: the compiled stage functions, the shift, HPIPM with its
# workspace created once, the KKT check); "conic": the CasADi graph with conic('hpipm') (also the fallback)
QP_INTERFACE = "direct"
# DIRECT_NOTE (N = 100; mpc/README.md "The step in C"): the C step solves CasADi's QP as the plugin gives it to
# HPIPM (HPIPM_BOX_ALL) and agrees with the graph to 2e-10 (step); highway1 step 150 1.7 ms against 1.8-2.7 ms
# through the graph; of it HPIPM 1.2-1.3 ms (12 iterations, the casadi wheel's BLASFEO is its GENERIC target),
# stage functions + shift 0.30, correction + KKT 0.09. HPIPM_SOFT: 30 % less per HPIPM iteration, the same
# highway1, but +0.84 % energy on the first 3000 UDDS steps (HPIPM_BOX_ALL = False: +0.057 %): both off.
# With the Riccati IPM (QP_SOLVER, RICCATI_NOTE) for the shifted QP: see benchmarks/README.md "Results at the end of session 6".
# Partial condensing (an option: "part_cond": N2 blocks and "part_cond_ric_alg": 0 in HPIPM_OPTIONS_SHIFTED,
# bench_solvers rti:cond=N2; hpipm_shim.c hpipm_run): HPIPM condenses the 100 stages into N2 blocks, solves that QP
# and expands its solution. Its primal iterates are the stage-wise QP's (new iterate within 1e-13, the rows' and
# bounds' multipliers within 1e-11, tests/test_rti_direct.py); the dynamics multipliers pi are recovered by the
# expansion from the states' stationarity instead of being iterated, so they differ by HPIPM's own inaccuracy
# (~2e-4 scaled, against 0.16 from a tight solution for both). The condensing must use the classical Riccati
# algorithm: HPIPM's default square-root one needs positive definite blocks, and with it the new iterate's
# stationarity was 0.1-0.4 instead of 1e-4. Per HPIPM iteration with the casadi wheel's BLASFEO (GENERIC) 144-148 us
# at 34-50 blocks against 167-175 stage-wise, 166-171 at 25, 193 at 20, 346 at 10, 809 at 5 (the dense blocks' flops
# take over): the QP 0.83-0.86x, the whole C step 0.86-0.88x (bench_rti_parts.py, highway1 steps 150 and 1000). The
# closed loop: whole highway1 0.497821 kWh with 25, 34 and the default (identical to 6 digits), but the first 3000
# udds steps moved by +0.011 % (34 blocks), -0.017 % (25) and +0.28 % (50) against the default's 0.385316 kWh (one
# run each, load 3-10; fallback steps 0 / 0 / 0 against 1): the udds closed loop follows a 2e-4 change of pi as it
# follows any change of the QP's details, so this is not "the same closed loop" and stays an option. Condensing the
# unshifted robust retry: 0.90-0.97x its QP, step 5e-6 away from the stage-wise one: not used. A BLASFEO built for
# this CPU (HASWELL target: acados' HPIPM from the comma-deps-acados wheel, measured outside the project, since that
# wheel vendors casadi 3.7) gave 162 us per stage-wise iteration (the same: HPIPM's per-stage overhead, not flops,
# dominates at nx = 2) and 111 us at 25 blocks.
# "riccati": the C step's shifted QP is solved by riccati_ipm.c (RICCATI_NOTE), HPIPM (HPIPM_OPTIONS_SHIFTED) in the
# same call when that IPM fails; "hpipm": HPIPM solves it. The unshifted retry and the convex step always use HPIPM.
# "hpipm" was the default until the active-set solver (ACTIVE_NOTE): the IPM's highway2 closed loop uses 1.6-1.8 % more
# energy than HPIPM's at every initial gap tried (RICCATI_NOTE, last paragraph); "riccati" is bench_solvers' rti:riccati.
QP_SOLVER = "active"
# "active" (default): the active-set solver of active_set_qp.c (ACTIVE_NOTE), HPIPM in the same call where it fails
ACTIVE_OPTIONS = {"iter_max": 30, "tol_viol": 1e-9, "tol_lam": 1e-10, "guess_lam": 1e-6, "guess_box": 1e-6,
                  "accept_stat": 1e-2, "accept_viol": 1e-6, "tail": 4, "defer": 2,
                  "guess_row": 3e-5, "enter": 1}
# ACTIVE_NOTE: the shifted QP by a primal-dual active-set method (active_set_qp.c; issue 9's <= 1 ms step). The QP is
# convex only through its active rows on most steps (RICCATI_NOTE), which an IPM's barrier Hessians cannot use before
# it has found those rows; an active-set method solves each working set's equality-constrained QP by one Riccati
# recursion whose reduced Hessians (on the null space of each stage's active rows) it checks, and in MPC the working
# set changes little from one sample to the next. Bounds of x_{k+1} are rows of stage k (through the dynamics), so
# every stage's active rows fix part of its 3 inputs. Guess: a general row whose shifted start multiplier has the
# side's sign with |lam| > guess_lam and whose bound is within guess_row of the start's row value, a bound within
# guess_box of the start's variable, and on the last `tail` stages the last solve's own active set (the horizon's end
# does not move with the shift). Updates: rows with a negative multiplier leave, violated rows enter, with two order
# rules for the gap rows (a distance, moved little by the same stage's force: the multipliers along an arc of them
# follow from its end backwards and alternate in sign where that end is wrong): an arc's rows leave at its end first
# ("defer": the arc's inner ones only when nothing else changes, those of the arc latest in the horizon), and of a
# run of violated rows at consecutive stages only the first enters ("enter": 1). What it cannot do goes to HPIPM in
# the same call (speed mode, 12 iterations, as before): no convergence within iter_max updates, more than 3 active
# rows at a stage or dependent ones after the first update (a pure state row implied, e.g. v_{k+1} >= 0 with the
# gap row at dmin at standstill: pushing it to the stage before is not done), a non-positive reduced pivot; and, as
# for the IPM, a step whose new iterate's stationarity is above accept_stat (1e-2; with 1 instead, 174 more udds QPs
# kept, first 3000 udds steps +0.075 % energy against 1e-2). Its step is a KKT point of the QP to rounding (the
# active rows hold as equalities; tests/test_active_set_qp.py: complementarity and violation on the unshifted QP
# <= 1e-9, where HPIPM's speed mode leaves products up to ~1e-4) and HPIPM's objective within HPIPM's duality gap.
# Choices, closed loop over the C step's counters (scratch script, first 1100 highway1 steps, load 7-8; mean updates
# per QP, QPs handed to HPIPM of 1098): plain PDAS with tail 2: 169 QPs at 40 updates; guess_row inf / 1e-3 / 1e-4 /
# 3e-5 / 1e-5 / 1e-6 / 1e-8: 169 / 133 / 21 / 16 / 18 / 45 / 140 at the limit (1e-8: 338 more with a rank problem);
# then enter 0 -> 1: 7.0 -> 6.0 updates, none at the limit; tail 0 / 2 / 4 / 8 / 12 / 25 / 40: 21.5 / 5.26 / 5.28 /
# 5.39 / 5.61 / 5.97 / 9.6 updates; defer 1 (the last negative of each arc; first 400 steps, tail 25): 73 of 398 at
# the limit (defer 0: 2).
# With the defaults: highway1 1092 of 1098 QPs by it, 1 update on 219, median 4, mean 5.3 (at ~25-40 us each, loaded
# machine); udds 3000 steps 2251 of 3008 (1 update on 1327; handed over: 327 at the limit, 215 rank, 197 rejected
# by accept_stat, 18 not positive definite). A dependent row kept out and the update failed only if the point then
# violates it (instead of failing when it would enter): 2248 instead of 2251 solved, not kept. Whole-cycle figures (bench_solvers.py rti against rti:hpipm, same
# process, load 13-15): highway1 thread-CPU median 0.79 against 3.11 ms, 0.497826 kWh both (to the digit);
# highway2 at 11.9 / 12.0 / 12.1 m 0.200764 / 0.201271 / 0.201203 kWh against HPIPM's 0.200936 / 0.200975 /
# 0.201267 (means 0.201079 and 0.201059, IPOPT 0.200722 at 12 m), one RTI step to IPOPT at 12.1 m; first 3000 udds
# steps 0.385293 against 0.385142 kWh (+0.039 %, inside the closed loop's spread), one RTI step to IPOPT; whole udds
# (load 11-17) at 11.999 / 12.000 / 12.001 m 1.001531 / 1.002433 / 1.002140 against HPIPM's 1.001703 / 1.001143 /
# 1.001122 kWh: means 1.002035 and 1.001323 (+0.196 % and +0.125 % vs IPOPT's 1.000074; +0.071 % between them, about
# one run's spread over 2 mm of gap; neither meets issue 9's 0.05 % on udds), RTI steps to IPOPT 11 / 10 / 10 against
# 12 / 8 / 10 of 13690. The lead may prefer QP_SOLVER = "hpipm" on that account: one line. Exact QP
# steps put an active gap row's plan exactly on dmin (2.000 m, where HPIPM's interior iterate stays a hair inside),
# and the emergency monitor (safety.py: a step that would shorten a gap already below its margin plus reserve)
# blends in micro-braking on 4 highway1 steps (0.18 %, counted as fallbacks; 0 with HPIPM; energy the same).
RICCATI_OPTIONS = {"iter_max": 30, "tol_stat": 1e-8, "tol_eq": 1e-10, "tol_ineq": 1e-10, "tol_comp": 1e-8, "mu0": 100.0,
                   "accept_stat": 1e-2, "accept_viol": 1e-6}
# RICCATI_NOTE: a primal-dual interior-point method (Mehrotra predictor-corrector) for the shifted QP, written for
# its size (nx = 2, 3 stage inputs incl. the slacks; riccati_ipm.c): bounds at ±HPIPM_INF dropped (per stage about
# 12 one-sided rows instead of HPIPM's 2 x 11), x_0 eliminated, each Newton system by a classical Riccati recursion
# (3x3 Cholesky per stage), no BLAS, no allocation per step; multipliers in HPIPM's convention, so the correction and
# the KKT check are unchanged. ~40 us per iteration against HPIPM's 100-160 (highway1, loaded machine), median 19
# iterations from mu0 = 100 (30: the path led to other KKT points, 1000: 148 of 400 steps rejected, 10: 341 of 400
# not converged). The shifted QP is NOT convex on most steps: its blocks stay indefinite where |E| is clipped (all
# 2199 highway1 steps have a stage block with eigenvalues down to -39), and the reduced Hessian of the
# equality-constrained QP is positive definite on 10 of highway1's first 300 steps only; the QP is convex through
# its active rows. So: a non-positive Riccati pivot (the barrier Hessians, monotone in the active rows) ends the IPM
# and HPIPM solves the QP in the same call (whole highway1: 533 of 2199 QPs, at iterations 7-14); a converged IPM
# step is taken only if the new iterate's stationarity is <= accept_stat (1e-2), else HPIPM's (20 of 2199: from
# other starts the IPM stopped at a KKT point whose step had stationarity 0.9-1.7). Leaving a non-positive pivot's
# direction out (as BLASFEO's Cholesky inside HPIPM does; an option, removed) did not converge either (144 instead
# of 150 of 400 to HPIPM). tol_stat = tol_comp = 1e-6 instead of 1e-8 moved highway1-400's energy by -0.04 %: kept
# at 1e-8. Sending the next k QPs to HPIPM after one the IPM could not solve (an option, removed): whole highway1
# k = 4: 120 instead of 533 failed IPM runs but the same mean controller step (1.95 vs 1.94 ms) and a higher median (1.56 vs 1.41): off.
# Earlier (session 5) it was not the default: where the QP is convex only through its active rows the IPM and HPIPM
# stop at different KKT points, and whole udds (bench_solvers.py configs/udds.yaml, load 0.6-0.9; IPOPT's closed
# loop 1.000488 kWh by the model) gave HPIPM 1.001319 kWh (+0.083 %), the IPM +0.14..+0.30 % (accept_stat 1e-4..1e-2).
# That difference is inside the closed loop's own spread: HPIPM's 11 and 13 iterations instead of 12 gave 1.002912 and
# 1.003183 kWh against 1.001618 for 12 (same run, load 6-7; +0.24 / +0.27 / +0.11 % vs IPOPT), and the initial gap
# moved by 0.1 m (11.9 / 12 / 12.1 m) gave HPIPM 1.003495 / 1.001618 / 1.002734 kWh and the IPM 1.001594 / 1.003490 /
# 1.002500: means 1.002616 and 1.002528; the default below (largest complementarity) 1.003012 / 1.001813 / 1.004299,
# mean 1.003041 (one run's standard deviation 0.0009-0.0012 kWh: no difference three runs resolve). The RTI's excess over IPOPT (~0.2 %) comes from the stops (benchmarks/
# README.md), not from the QP solver. So the IPM was made the default (and is not, see the last paragraph): tol_comp is on the LARGEST complementarity product
# (riccati_ipm.c tq_residuals; before: the mean, whose largest product reached 7.4e-7), with which the IPM's steps
# are within 2e-8 of complementarity on the unshifted QP (tests/test_riccati_ipm.py); tol_stat = tol_comp = 1e-6
# instead: the same highway1 CPU (2.10 against 2.03 ms, load 6-7) and cost 3e-5 relative away from HPIPM's step in
# tests/test_rti_direct.py: not used. Whole highway1 and udds figures: benchmarks/README.md "Results at the end of session 6".
# Tried this session to make the IPM's QPs convex or its iterations robust (bench/scratch, highway1 first 400 steps,
# 154 of 398 QPs to HPIPM as the baseline; none kept, the code is in the branch history at 14f88eb):
# - active-row convexification: ½ρ(dᵀz − e)² added for every row whose multiplier at the last iterate was > 1e-6 (exact
#   where the row is active at the solution: its value and gradient vanish there, so the multipliers are the QP's once
#   the penalty gradient ρ(dᵀz − e) is folded into them), re-solved without the rows whose folded multiplier is
#   negative. It removes the non-positive pivots (154 -> 1 for ρ = 10..1000) but the rows at the ends of the active gap
#   arc leave from one step to the next (the arc's ends move; each re-solve frees the next stages: 227 of 398 QPs
#   still had such rows after 3 solves, ρ = 100), and as a rescue only after a non-positive pivot (ρ = 10, 2 solves)
#   whole highway1 went from 528 to 507 QPs to HPIPM with a higher p99 (29 against 21 ms, load 7);
# - a warm-started barrier (t = max(slack, 1e-2), λ = max(last multiplier, μ/t), μ 1e-4..1): 381 of 398 at iter_max;
# - inertia control (δI added to every stage block when a pivot is <= 0, raised 8x until it factorises, IPOPT-style):
#   74 at iter_max, and 48 converged to KKT points whose new iterate had a stationarity of ~0.9 (HPIPM's ~1e-4).
# Why HPIPM is the default again: with the IPM as the default the README's savings table lost 1.5 points on highway2
# (Eco-CACC 13.1 % instead of 14.6 %, 82 % of the optimum's savings captured, below issue 8's 85 %). Whole highway2,
# N = 100, bench_solvers.py --solvers rti,rti:hpipm, one process per initial gap (load ~1): controller-model energy
# IPM / HPIPM 0.205960 / 0.202395 kWh at 12 m (+1.76 %), 0.205934 / 0.202445 at 11.9 m, 0.204990 / 0.201763 at 12.1 m;
# largest |Δv| 2.04 / 1.68 m/s; of the IPM's 907 shifted QPs 356 failed (to HPIPM) and 401 had a step above
# accept_stat. Not within a spread: the same in all three. So the IPM's steps are not HPIPM's where highway2's QPs are
# convex only through their active rows, and it stays an option until they are.
# LINESEARCH_NOTE: the globalised step. The full SQP step chatters at the evaluator model's coasting kink (the battery
# power's slope in wheel force changes from 1/eta to eta over +-60 N): udds 292.5-297 s, main applied 616, -445, 74,
# -458, 233, 347 N·m in successive steps where IPOPT goes smoothly from -1 to -46 N·m; over the cycle 1.6x IPOPT's
# torque variation and 13-18 sign-alternating jumps > 200 N·m (IPOPT none). Each accepted step whose |dw|inf (scaled)
# is above LINESEARCH_MIN_STEP is shortened by backtracking (Armijo, eta = LINESEARCH_ARMIJO) on the L1 merit
#     phi(w) = f(w) + sum_i nu_i·viol_i(w),   nu_i = 1.1·|lambda_i| + 1e-3   (lambda: the QP's new multipliers)
# over the stage rows (dynamics as equalities, power envelope, gap/dv rows with their slacks; the bounds hold at every
# trial point, a convex combination of two points within them). The trial points keep the measured initial state of
# the QP's step (w0 = the shifted start with x0 replaced); the slope is grad f(w0)·d - pen(w0) (Nocedal & Wright
# 18.2: the QP's linearised rows hold at w0 + d). Primal and multipliers both move by alpha, so the stored iterate
# the next step shifts is a consistent primal-dual point between the start and the QP's. Where the step is not a
# descent direction of phi (the exact Hessian is indefinite) it is taken in full, as without the search
# (LINESEARCH_NONDESCENT_DECREASE = True, a search for any decrease instead, every step searched: 1.001621 kWh at
# 11.998 m, against 1.001396 with non-descent steps in full); where no step size decreases phi enough, the shortest (1/8). The merit is one compiled call
# (ecocacc_rti_merit) of two step sizes at a time (~0.2 ms for both on the loaded machine, 100 stages), so it is paid
# only where the step is long. Whole udds (N = 100, model energy, IPOPT 1.000074 kWh; bench_solvers.py configs/udds.yaml
# --solvers rti --horizons 10 --initial-gap G, load 2-18):
#   initial gap                  11.998    11.999    12.000    12.001    12.002    mean
#   full step (main 17ea8a8)   1.001879  1.002096  1.001618  1.002110  1.003832  1.002307 (+0.223 %)
#   searched everywhere (0)    1.001396  1.001173  1.001320  1.001149      -     1.001260 (4 runs)
#   |dw|inf > 0.05 (default)   1.001125  1.000957  1.000958  1.001141  1.000850  1.001006 (+0.093 %)
# (evaluator: main 1.003964, this 1.002658 on the means, IPOPT 1.001470; RTI steps to IPOPT 22-26 -> 7-9 of 13680).
# The gate at 0.2 (668-687 steps searched): 1.000907 / 1.001484 at 11.998 / 11.999 m, not better; nu = 2·|lambda|:
# 1.003306 at 11.998 m (21 chatter jumps); step sizes down to 1/32: 1.001831 at 11.998 m (one run each).
# The search everywhere cost ~0.25 ms of median thread CPU and shortened steps as short as 4e-4, where the unit step is
# right; with the gate 1360-1451 of 13680 steps are searched, ~300 shortened (alpha 1/2 mostly), 30-58 not descent
# directions. Armijo eta = 0.1 instead of 1e-4 (gated): 1.001187 at 11.998 m (not better). Highway2 (IPOPT 0.200722 at
# 12 m): 0.200936 / 0.200975 / 0.201267 kWh at 11.9 / 12 / 12.1 m against main's 0.202445 / 0.202395 / 0.201763.
# Highway1 (bench_solvers --solvers ipopt,rti,rti:fullstep): 3 steps shortened (in 150-step runs those at 0.9-1.1 s), +0.0116 % against +0.0106 %
# in full (5e-6 kWh). Per-step thread CPU in one process: highway1 median 2.89 / 3.07 ms, first 3000 udds steps
# 3.13 / 3.19 ms with / without the search (benchmarks/README.md, bench_solvers "Latest results").
LINESEARCH = True
LINESEARCH_ALPHAS = (1.0, 0.5, 0.25, 0.125)   # step sizes tried, largest first
LINESEARCH_ARMIJO = 1e-4                      # sufficient decrease: merit(α) ≤ merit(0) + η·α·(its slope)
LINESEARCH_NU_FACTOR = 1.1                    # penalty weight of each row: factor·|its QP multiplier| + min
LINESEARCH_NU_MIN = 1e-3
LINESEARCH_MIN_STEP = 0.05                    # only steps with a larger |Δw|∞ (scaled) are searched
LINESEARCH_NONDESCENT_DECREASE = False        # not a descent direction: search for a simple decrease (else full step)
LINESEARCH_NONE_SHORTEST = True               # no α gives sufficient decrease: the shortest (else the full step)
# REITERATE_NOTE: one more SQP iteration on the same data after a globalised step that needed it (default,
# REITERATE_MAX = 1; controller.py _rti_reiterate; bench_solvers rti:reit=0 is the step before, rti:reit=K,
# rti:reitlong=K options). A step the line search shortened (or found no sufficient decrease for, or that was not a
# descent direction of the merit) is followed by another SQP iteration from its new iterate, globalised by the same
# merit, up to REITERATE_MAX times while that keeps happening; an iteration that fails the KKT check (shifted QP, then
# unshifted) is dropped and the iterate before it kept. REITERATE_WHEN = "long": after every searched step
# (|dw|inf > LINESEARCH_MIN_STEP). Measured at 421d7b0 (bench_solvers.py <scenario> --solvers rti,rti:reit=1,...
# --horizons 10 --initial-gap G, one process per gap, model energy kWh, load 5-18; benchmarks/README.md "Latest results"):
#   scenario (IPOPT)      gaps (m)                    one iteration (reit=0)        reit=1 (default)
#   udds (1.000074)       11.998 .. 12.002 (5)        mean 1.001424 (+0.135 %)      1.001294 (+0.122 %), lower at 4 of 5
#   urban (0.212869)      12.000/11.998/12.001/12.002 mean 0.213078 (+0.098 %)      0.212767 (-0.048 %), lower at 3 of 4
#   highway2 (0.200722)   11.9 / 12.0 / 12.1          mean 0.201059 (+0.168 %)      0.200792 (+0.035 %), lower at each
#   highway1 (0.497768)   12 (deterministic)          0.497826 (+0.0116 %)          0.497821 (+0.0106 %)
# The udds difference (paired by gap -0.000038, -0.000239, -0.000076, +0.000577, -0.000878 kWh) is inside one run's
# spread (0.0004-0.0009 kWh): udds is not shown better, only not worse; urban and highway2 are. The iteration is paid on
# ~300 of udds' 13 680 steps (2.2 %), 77-94 of urban's 2900, 70-86 of highway2's 1650; the commanded torque's total
# variation drops 9-13 % on udds, 17-18 % on urban, 25-53 % on highway2 (per gap). K = 2 (two runs each): udds 1.000721 / 1.001673
# at 11.998 / 12.001 m, urban 0.212914 / 0.212895 / 0.212964 at 11.998 / 12.000 / 12.001 m, not better than K = 1;
# after every searched step (reitlong=1, ~900 more C steps on udds): udds 1.001267 / 1.001205, urban 0.213557 /
# 0.212835 / 0.213261: worse on urban and 1 ms more mean CPU per step.
# Why urban lost with the line search (urban at 12 m, bench_solvers --save, runs compared per 10 s window): of the
# 1720 J the default used above the full step, 1353 J are one stop at 90-97 s: creeping at ~1 m/s towards the stopped
# target, the full-step RTI jumped at 93.7 s to a plan that brakes to a stop at once (gap 7.3 m), the line-searched
# one, after shortening a step at 91.3 s (alpha 1/2) and taking a non-descent step at 91.4 s, stayed on a plan that
# coasts on to a 4.9 m gap for 2.5 s more at the moving power (576 W at 0.5 m/s against 253 W standing). The extra
# iteration after such steps brings the plan nearer the converged one, and urban's mean to IPOPT's.
# WATCHDOG (an option, bench_solvers rti:watchdog; controller.py _rti_watchdog): a step the search shortened is
# replaced by its full step and one more iteration from it (globalised), kept when the first search's merit at the
# end is below its start by Armijo's margin on the full step's slope (a non-monotone watchdog against the Maratos
# effect of the nonlinear dynamics at low speed), else the shortened step: urban at 12 m 0.213084 kWh (70 kept, 15
# rejected; with reit=1 as well 0.212954), against 0.213235 with one iteration and 0.212892 with reit=1: not pursued.
REITERATE_MAX = 1              # at most this many more iterations per sample (0: none); 1: see REITERATE_NOTE
WATCHDOG = False               # a shortened step: the full step and one more iteration, kept if the merit decreased
REITERATE_WHEN = "shortened"   # "shortened": after a step the search shortened or found no descent; "long": searched
HPIPM_BOX_ALL = True # direct: every variable boxed (±HPIPM_INF where unbounded), exactly CasADi's QP; see DIRECT_NOTE
HPIPM_SOFT = False   # direct: the L1 slacks as HPIPM's soft constraints (hpipm_shim.c ecocacc_rti_create); see DIRECT_NOTE
HPIPM_OPTIONS_SHIFTED = {"mode": "speed", "iter_max": 12, "warm_start": 0}
HPIPM_INF_SHIFTED = 1e8
# STAGE_NOTE: the stage, KKT, terminal and shift functions are built with CasADi's common-subexpression elimination:
# the stage function (Hessian, gradient and Jacobian of one stage) has 1643 instead of 2401 SX instructions (of them,
# measured alone with CSE: the stage energy with its gradient and exact Hessian 1187, the dynamics with its Jacobian
# 361 and its Lagrangian Hessian 657), the KKT function 541 instead of 677; it merges
# repeated identical operations only, so every output is bit for bit the same (tests/test_rti.py).
# The functions are built plain and compiled from their CSE'd twin (codecache.generated_from, GENERATED_NOTE): the
# elimination (0.55 s per set of stage functions) runs only when a library is built, not at every controller build.
STAGE_FUNCTION_OPTIONS = {"cse": True}


def _stage_fun(name: str, ins: list, outs: list, names_in: list, names_out: list) -> ca.Function:
    """An SX function of the RTI (STAGE_NOTE): plain, its code generated with STAGE_FUNCTION_OPTIONS."""
    fun = ca.Function(name, ins, outs, names_in, names_out)
    opts = dict(STAGE_FUNCTION_OPTIONS)
    if not any(opts.values()):
        return fun
    return generated_from(fun, f"options {sorted(opts.items())}",
                          lambda: ca.Function(name, ins, outs, names_in, names_out, opts))
SHIFT_MU = 1.0           # Schur complement (curvature in the states) left in each shifted block, scaled units
SHIFT_UU_MIN = 1e-3      # the input block of M is clipped from below before it is inverted (scaled units)
SHIFT_E_MAX = 1e3        # |entries| of E clipped to this (any E is exact; see SHIFT_NOTE)
SHIFT_TOL_DU = np.inf    # a shifted step above this stationarity residual is retried unshifted (scaled)
# SHIFT_NOTE: every stage block of the exact Hessian is indefinite (smallest eigenvalue about −16 in
# scaled units on highway1: the battery power is nearly bilinear in speed and force, and the Lagrangian
# is concave in the distance through the slipstream drag), which HPIPM's "speed" mode (Cholesky-based
# Riccati recursion) does not solve accurately. The QP's solution is kept and its blocks made positive
# definite by moving curvature along the linearised dynamics Δx_{k+1} = A_kΔx_k + B_kΔu_k + c_k (an
# equality of the QP): stage k gets +½(A_kΔx_k + B_kΔu_k + c_k)ᵀE_{k+1}(...) and stage k+1 gets
# −½Δx_{k+1}ᵀE_{k+1}Δx_{k+1}, the same function on the feasible set for any symmetric E. E comes from a
# backward recursion inside the compiled step (the Riccati recursion of the equality-constrained QP, each
# E_k lowered by SHIFT_MU·I): E_N = Q_N − μI, E_k = Schur complement on the input of
# M_k = H_k + [A B]ᵀE_{k+1}[A B], minus μI; block k becomes M_k − diag(E_k, 0), positive definite with
# Schur complement μI whenever M_k's input block is positive definite (the reduced Hessian of the
# equality-constrained QP positive definite). The QP's multipliers are those of the shifted problem:
# the dynamics rows of stage k get + E_{k+1}Δx_{k+1} and the bounds of x_0 − E_0Δx_0 (the shift's gradient
# at the solution), and the KKT check below is computed on the unshifted problem. Where the reduced
# Hessian is not positive definite (the QP is convex only through its active inequality rows) the
# recursion grows without bound: |E| is clipped, the blocks there stay indefinite, and if the step then
# fails the check it is taken again unshifted in robust mode (``rti_unshifted_steps``).
# HPIPM_NOTE: HPIPM's "robust" mode, not "speed". With the evaluator power model (one input, the
# wheel force; the battery power nearly linear in it) the QP is nearly an LP in some directions
# (where in [dmin, dmax] the plan ends). In "speed" mode HPIPM's iterate after its 15 (or even 100)
# iterations was inaccurate enough that repeated RTI steps on one fixed problem, started at IPOPT's
# optimum, jumped between plans ending at dmin and at dmax (stationarity 0.1-8, no convergence);
# in closed loop 1525 of 2199 highway1 steps failed the KKT check with the exact Hessian and were
# retaken with the modified-LDL Hessian, whose over-stated curvature gives very short steps: the RTI
# lagged IPOPT while the ego closes the gap (gap 10.5 m vs 9.4 m after 5 s of highway1) and the
# whole cycle differed by +0.65 % in energy (controller model and evaluator; now +0.011 %). In "robust" mode the same fixed-problem iterations stay at
# IPOPT's optimum (stationarity 2e-6, step 3e-6 -> 1e-14) and over highway1's first 300 steps no
# step needed the LDL retry or IPOPT (stationarity median 2e-6, p95 7e-4; before: 0.034 and 0.64),
# at about 1.3x the CPU of a "speed" step (benchmarks/README.md). 15 iterations: 30 gave the same
# closed loop within 0.002 % in energy. With the thesis power model (curvature b2·T² in the input)
# "speed" mode had been accurate enough.
# itref_corr_max 2 (robust mode's default: up to 4 iterative-refinement solves per IPM iteration).
# HPIPM alone on highway1's step-150 QP, calls interleaved, thread CPU relative to 4 refinements:
# 2: 0.85x, 1: 0.72x, 0: 0.48x (benchmarks/bench_rti_parts.py). Closed-loop energy (controller model)
# vs IPOPT: whole highway1 4: +0.0113 %, 2: +0.0125 %, 1: +0.0139 %, 0: +0.0175 %; first 3000 UDDS
# steps 4: -0.049 %, 2: -0.013 %, 1: +0.050 % (evaluator +0.056 %); urban vs 4: 2: -0.04 %, 1: +0.008 %,
# 0: +0.31 %. One refinement is at the 0.05 % acceptance edge on UDDS, none is off on urban: 2.


def _modified_ldl(H: ca.SX, n_first: int | None = None) -> ca.SX:
    """A positive definite matrix close to the symmetric ``H``: modified LDLᵀ, pivots clipped.

    d_j ← max(d_j, PIVOT_MIN, θ_j²/β²) with θ_j the largest |entry| below the pivot and β²
    the largest |diagonal or off-diagonal| entry of H (Gill & Murray), so that
    |L_ij|·√d_j ≤ β: the factor stays bounded when a pivot is clipped. Where H is
    positive definite with pivots above those bounds, the result is H itself.
    """
    n = H.shape[0]
    beta2 = ca.fmax(ca.mmax(ca.fabs(H)), 1e-3)
    L = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    d = [ca.SX(0) for _ in range(n)]
    for j in range(n):
        dj = H[j, j] - sum((L[j][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))
        c = [H[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0)) for i in range(j + 1, n)]
        theta2 = ca.SX(0)
        for ci in c:
            theta2 = ca.fmax(theta2, ci * ci)
        dj = ca.fmax(ca.fmax(dj, PIVOT_MIN), theta2 / beta2)
        d[j] = dj
        L[j][j] = ca.SX(1)
        for i, ci in zip(range(j + 1, n), c):
            L[i][j] = ci / dj
    Lm = ca.SX(n, n)
    for i in range(n):
        for j in range(i + 1):
            Lm[i, j] = L[i][j]
    return ca.mtimes([Lm, ca.diag(ca.vertcat(*d)), Lm.T])


class RtiOcp:
    """The stage-structured OCP and its one-call RTI step, built once per controller.

    ``model`` follows the controller-model API (/work/notes/interface.md): nx = 2,
    any nu and nh. ``spec`` is the :class:`~ecocacc.mpc.spec.EcoCACCSpec`.
    """

    def __init__(self, model, spec, ts_s: float, N: int, compile_code: bool = True):
        self.model, self.spec, self.ts, self.N = model, spec, float(ts_s), int(N)
        self.nx, self.nu = int(model.nx), int(model.nu)
        if self.nx != 2:
            raise ValueError(f"RTI expects states [v, s], got nx = {self.nx}")
        self.nh = len(np.atleast_1d(model.lbh))
        self.nus = self.nu + 2                 # inputs + the two slacks
        self.nst = self.nx + self.nus          # variables of stage k < N
        self.ngs = self.nx + self.nh + 4       # rows of stage k < N
        self.nz = self.N * self.nst + self.nx
        self.ng = self.N * self.ngs
        t0 = time.perf_counter()
        self._build(compile_code)
        self.build_time_s = time.perf_counter() - t0
        self._index_arrays()
        self.w = np.zeros(self.nz)
        self.lam = np.zeros(self.ng)
        self.initialised = False

    # ------------------------------------------------------------------ build
    def _stage_functions(self, hessian: str, sfx: str = ""):
        """SX functions of one stage and of the terminal stage (independent of N: compiled once)."""
        m, spec, nx, nu, nh = self.model, self.spec, self.nx, self.nu, self.nh
        SX = ca.SX
        xs, us, hs = self.xs, self.us, self.h_scale
        w_g = spec.gap_penalty_J_per_m / COST_SCALE
        w_v = spec.dv_penalty_J_per_mps / COST_SCALE
        x = SX.sym("x", nx)
        u = SX.sym("u", self.nus)
        x1 = SX.sym("x1", nx)
        p = SX.sym("p", 3)          # g_k, vt_k, vt_{k+1}
        gn = SX.sym("gn", 1)        # g_{k+1}
        lam = SX.sym("lam", self.ngs)
        X, U = x * xs, u[:nu] * us
        sg, sv = u[nu], u[nu + 1]
        X1 = m.step(X, U, p)
        hk = ca.vertcat(m.path(X, U, p)) / hs if nh else SX(0, 1)
        ck = m.stage_energy(X, U, p) / COST_SCALE
        cost = ck + w_g * sg + w_v * sv
        rows = ca.vertcat(X1 / xs - x1, hk, -X1[1] + sg, -X1[1] - sg, X1[0] + sv, X1[0] - sv)
        inf = np.inf
        lb = ca.vertcat(SX.zeros(nx), SX(self.lbh / hs) if nh else SX(0, 1),
                        spec.dmin_m - gn, -inf, p[2] - spec.dv_max_mps, -inf)
        ub = ca.vertcat(SX.zeros(nx), SX(self.ubh / hs) if nh else SX(0, 1),
                        inf, spec.dmax_m - gn, inf, p[2] + spec.dv_max_mps)
        z = ca.vertcat(x, u)
        lag = cost + ca.dot(lam, rows)
        # Hessian: inputs first (see _modified_ldl), slacks and x_{k+1} enter linearly
        y = ca.vertcat(u[:nu], x)
        Hy = ca.hessian(lag, y)[0]
        if hessian == "ldl":
            Hy = _modified_ldl(Hy)
        perm = list(range(nu, nu + nx)) + list(range(nu))
        Hz = ca.diagcat(Hy[perm, perm], SLACK_REG * SX.eye(2))
        hsp = ca.diagcat(ca.DM.ones(nx + nu, nx + nu), ca.DM.eye(2)).sparsity()
        Hz = ca.project(ca.densify(Hz), hsp)
        J = ca.jacobian(rows, ca.vertcat(z))       # stage rows wrt (x_k, u_k): C, D and A, B blocks
        gradz = ca.gradient(cost, z)
        viol = ca.mmax(ca.vertcat(ca.fmax(lb - rows, 0), ca.fmax(rows - ub, 0)))
        gl = ca.gradient(lag, ca.vertcat(z, x1))
        self._hsp_stage, self._jsp_stage = Hz.sparsity(), J.sparsity()
        # H and J as their nonzeros (column-major), so that mapped outputs concatenate stage by stage
        qp = _stage_fun("ecocacc_rti_stage" + sfx, [x, u, x1, p, gn, lam],
                        [ca.vertcat(*Hz.nonzeros()), gradz, ca.vertcat(*J.nonzeros()), lb - rows, ub - rows],
                        ["x", "u", "x1", "p", "gn", "lam"], ["h", "grad", "jac", "lba", "uba"])
        ev = _stage_fun("ecocacc_rti_stage_kkt", [x, u, x1, p, gn, lam],
                        [viol, gl, cost], ["x", "u", "x1", "p", "gn", "lam"], ["viol", "gradL", "cost"])
        # the exact-penalty merit of the globalised step (LINESEARCH_NOTE): the stage's cost, its rows' violations
        # weighted per row by nu (the dynamics rows are equalities, lb = ub = 0) and the cost's slope along dz
        nu_w = SX.sym("nu", self.ngs)
        dz = SX.sym("dz", self.nst)
        merit = _stage_fun("ecocacc_rti_stage_merit", [x, u, x1, p, gn, nu_w, dz],
                           [cost, ca.dot(nu_w, ca.fmax(lb - rows, 0) + ca.fmax(rows - ub, 0)), ca.dot(gradz, dz)],
                           ["x", "u", "x1", "p", "gn", "nu", "dz"], ["cost", "pen", "slope"])
        xN = SX.sym("xN", nx)
        pN = SX.sym("pN", 3)
        cN = m.terminal_cost(xN * xs, pN, spec) / COST_SCALE
        cN = cN if isinstance(cN, SX) else SX(cN)
        HN = ca.hessian(cN, xN)[0]
        HN = ca.vec(ca.densify(_modified_ldl(HN) if hessian == "ldl" else HN))
        term = _stage_fun("ecocacc_rti_term" + sfx, [xN, pN], [HN, ca.gradient(cN, xN), cN], ["x", "p"],
                          ["h", "grad", "cost"])
        return qp, ev, term, merit

    def _shift_function(self) -> ca.Function:
        """One backward step of the curvature shift (SHIFT_NOTE), stage k from E_{k+1}.

        In: E_{k+1} (vec), the stage's Hessian nonzeros, Jacobian nonzeros and lower row bounds (whose
        dynamics part is −c_k, c_k the dynamics residual: Δx_{k+1} = A Δx_k + B Δu_k + c_k in the QP).
        Out: E_k = the Schur complement of M = H_k + [A B]ᵀE_{k+1}[A B] on its inputs, minus SHIFT_MU·I;
        the shifted block M − diag(E_k, 0) (whose Schur complement is then SHIFT_MU·I: positive definite
        whenever M's input block is); the gradient added to stage k, [A B]ᵀE_{k+1}c_k.
        """
        nx, nu, nst = self.nx, self.nu, self.nst
        SX = ca.SX
        e1 = SX.sym("E1", nx * nx)
        h = SX.sym("h", self._hsp_stage.nnz())
        jac = SX.sym("jac", self._jsp_stage.nnz())
        lba = SX.sym("lba", self.ngs)
        E1 = ca.reshape(e1, nx, nx)
        E1 = 0.5 * (E1 + E1.T)
        Jd = SX(self._jsp_stage, jac)[:nx, :]
        M = SX(self._hsp_stage, h) + ca.mtimes([Jd.T, E1, Jd])
        r = nx + nu
        Mr = ca.densify(M[:r, :r])
        Mxu, Muu = Mr[:nx, nx:], Mr[nx:, nx:]
        E0 = Mr[:nx, :nx] - ca.mtimes(Mxu, Mxu.T) / ca.fmax(Muu, SHIFT_UU_MIN) - SHIFT_MU * SX.eye(nx)   # nu = 1
        E0 = ca.fmin(ca.fmax(0.5 * (E0 + E0.T), -SHIFT_E_MAX), SHIFT_E_MAX)   # any E is exact; bounded: no overflow
        Mn = ca.project(M - ca.diagcat(E0, SX(nst - nx, nst - nx)), self._hsp_stage)
        # dense: the C step (hpipm_shim.c) reads nst entries; sparse, the slacks' structural zeros were never written
        # and it added whatever was on its stack to their gradients
        dg = ca.densify(ca.mtimes(Jd.T, ca.mtimes(E1, -lba[:nx])))
        return _stage_fun("ecocacc_rti_shift", [e1, h, jac, lba], [ca.vec(E0), ca.vertcat(*Mn.nonzeros()), dg],
                          ["E1", "h", "jac", "lba"], ["E0", "h_shifted", "dgrad"])

    def _merit_function(self, merit_stage: ca.Function, term: ca.Function, compile_code: bool):
        """The merit of the globalised step (LINESEARCH_NOTE) along a step, one compiled call with zero-copy
        buffers: in (w0, dw, nu, p, α pair), out the cost and the weighted violation at w0 + α·dw for both α, and
        the cost's slope ∇f(w0 + α₁·dw)·dw. Returns (buffer's evaluator, alphas, cost, pen, slope arrays)."""
        N, nx, nst, ngs = self.N, self.nx, self.nst, self.ngs
        MX = ca.MX
        W0, D, NU, PAR = MX.sym("w0", self.nz), MX.sym("dw", self.nz), MX.sym("nu", self.ng), MX.sym("p", 2 * N + 2)
        A = MX.sym("alpha", 2)
        G, VT = PAR[:N + 1], PAR[N + 1:]
        P = ca.vertcat(G[:N].T, VT[:N].T, VT[1:].T)
        pN = ca.vertcat(G[N], VT[N], VT[N])
        NUs = ca.reshape(NU, ngs, N)
        Dz = ca.reshape(D[:N * nst], nst, N)

        def build(merit_stage: ca.Function, term: ca.Function) -> ca.Function:
            smap = merit_stage.map(N, "serial")
            costs, pens, slope = [], [], None
            for i in range(2):
                w = W0 + A[i] * D
                Z = ca.reshape(w[:N * nst], nst, N)
                X1 = ca.horzcat(Z[:nx, 1:], w[N * nst:])
                c, pen, sl = smap(Z[:nx, :], Z[nx:, :], X1, P, G[1:].T, NUs, Dz)
                _, gN, cN = term(w[N * nst:], pN)
                costs.append(ca.sum2(c) + cN)
                pens.append(ca.sum2(pen))
                if slope is None:
                    slope = ca.sum2(sl) + ca.dot(gN, D[N * nst:])
            return ca.Function("ecocacc_rti_merit", [W0, D, NU, PAR, A], [ca.vertcat(*costs), ca.vertcat(*pens), slope],
                               ["w0", "dw", "nu", "p", "alpha"], ["cost", "pen", "slope"])

        # the code is generated from the graph of the stage functions' CSE'd twins (GENERATED_NOTE)
        twins = [getattr(f, "_ecocacc_codegen", ("itself",))[0] for f in (merit_stage, term)]
        fun = generated_from(build(merit_stage, term), f"stage and terminal functions generated from {twins}",
                             lambda: build(code_function(merit_stage), code_function(term)))
        fun = compiled(fun, "the Eco-CACC RTI stage functions") if compile_code else code_function(fun)
        buf, ev = fun.buffer()
        self._ls_w0, self._ls_d, self._ls_nu = np.zeros(self.nz), np.zeros(self.nz), np.zeros(self.ng)
        out = (np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(1))   # alphas, cost, pen, slope
        for i, a in enumerate((self._ls_w0, self._ls_d, self._ls_nu, self._p, out[0])):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(out[1:]):
            buf.set_res(i, memoryview(a))
        self._ls_buf = buf   # keeps the buffer (and so the arrays' views) alive
        return (ev,) + out

    def _build(self, compile_code: bool) -> None:
        m, N, nx, nst, ngs = self.model, self.N, self.nx, self.nst, self.ngs
        self.xs = np.asarray(m.x_scale, dtype=float)
        self.us = np.asarray(m.u_scale, dtype=float)
        self.lbh = np.atleast_1d(np.asarray(m.lbh, dtype=float))
        self.ubh = np.atleast_1d(np.asarray(m.ubh, dtype=float))
        hs = np.ones(self.nh)
        for i in range(self.nh):
            fin = [abs(b) for b in (self.lbh[i], self.ubh[i]) if np.isfinite(b) and b != 0.0]
            hs[i] = max(fin) if fin else 1.0
        # the model's own row scale when it has one (then the multipliers match the IPOPT OCP's)
        self.h_scale = np.atleast_1d(np.asarray(getattr(m, "h_scale", hs), dtype=float)) if self.nh else hs
        stage, stage_kkt, term, merit_stage = self._stage_functions(STAGE_HESSIAN)
        stage_c, _, term_c, _ = self._stage_functions("ldl", "_ldl")
        # the shift needs the input block of M positive definite; with one input (the evaluator power
        # model's wheel force, curvature from the battery power) it is; the two-input models have a
        # friction brake with no curvature at all, and HPIPM's robust mode on the exact blocks serves them
        self.shifted = CURVATURE_SHIFT and self.nu == 1 and STAGE_HESSIAN == "exact"
        shift = self._shift_function() if self.shifted else None
        self.shift_tol_du = SHIFT_TOL_DU
        raw = {"stage": stage, "kkt": stage_kkt, "term": term, "stage_c": stage_c, "term_c": term_c, "shift": shift}
        if compile_code:
            label = "the Eco-CACC RTI stage functions"
            stage, stage_kkt, term = (compiled(f, label) for f in (stage, stage_kkt, term))
            stage_c, term_c = (compiled(f, label) for f in (stage_c, term_c))
            shift = compiled(shift, label) if shift is not None else None
        else:   # the functions themselves, as the code is generated from them (GENERATED_NOTE)
            stage, stage_kkt, term, stage_c, term_c = (code_function(f) for f in (stage, stage_kkt, term, stage_c,
                                                                                  term_c))
            shift = code_function(shift) if shift is not None else None
        self.stage_fun, self.stage_kkt_fun, self.term_fun = stage, stage_kkt, term

        # ---- global sparsity of H and A, and where each stage nonzero goes
        hr, hc = (np.array(a) for a in self._hsp_stage.get_triplet())
        hrN, hcN = (np.array(a) for a in ca.Sparsity.dense(nx, nx).get_triplet())
        rows = np.concatenate([hr + k * nst for k in range(N)] + [hrN + N * nst])
        cols = np.concatenate([hc + k * nst for k in range(N)] + [hcN + N * nst])
        Hsp = ca.Sparsity.triplet(self.nz, self.nz, rows.tolist(), cols.tolist())
        h_perm = np.lexsort((rows, cols))
        jr, jc = (np.array(a) for a in self._jsp_stage.get_triplet())
        # stage rows wrt its own variables, then the −I of the dynamics rows on x_{k+1}
        arows = [jr + k * ngs for k in range(N)] + [np.arange(nx) + k * ngs for k in range(N)]
        acols = [jc + k * nst for k in range(N)] + [np.arange(nx) + (k + 1) * nst for k in range(N)]
        arows, acols = np.concatenate(arows), np.concatenate(acols)
        Asp = ca.Sparsity.triplet(self.ng, self.nz, arows.tolist(), acols.tolist())
        a_perm = np.lexsort((arows, acols))
        assert Hsp.nnz() == len(rows) and Asp.nnz() == len(arows)

        # ---- bounds (scaled); x0 fixed to the measurement at each step
        lbw = np.zeros(self.nz)
        ubw = np.zeros(self.nz)
        xlb, xub = np.asarray(m.lbx, float) / self.xs, np.asarray(m.ubx, float) / self.xs
        ulb, uub = np.asarray(m.lbu, float) / self.us, np.asarray(m.ubu, float) / self.us
        for k in range(N):
            o = k * nst
            lbw[o:o + nx], ubw[o:o + nx] = xlb, xub
            lbw[o + nx:o + nx + self.nu], ubw[o + nx:o + nx + self.nu] = ulb, uub
            lbw[o + nx + self.nu:o + nst], ubw[o + nx + self.nu:o + nst] = 0.0, np.inf
        lbw[N * nst:], ubw[N * nst:] = xlb, xub
        self._lbw_const, self._ubw_const = lbw, ubw

        # ---- the step: one MX graph, stage functions mapped over the horizon
        MX = ca.MX
        W, LAM, PAR, V0 = MX.sym("w", self.nz), MX.sym("lam", self.ng), MX.sym("p", 2 * N + 2), MX.sym("v0")
        G, VT = PAR[:N + 1], PAR[N + 1:]

        def stage_args(w, lam):
            Z = ca.reshape(w[:N * nst], nst, N)
            Xk, Uk = Z[:nx, :], Z[nx:, :]
            X1 = ca.horzcat(Xk[:, 1:], w[N * nst:])
            P = ca.vertcat(G[:N].T, VT[:N].T, VT[1:].T)
            return Xk, Uk, X1, P, G[1:].T, ca.reshape(lam, ngs, N)

        def make_step(stage, term, kkt_map, name, shift=None):
            stage_map = stage.map(N, "serial")
            wN_of = lambda w: w[N * nst:]  # noqa: E731
            pN = ca.vertcat(G[N], VT[N], VT[N])
            Hk, gk, Jk, lbak, ubak = stage_map(*stage_args(W, LAM))
            HN, gN, _ = term(wN_of(W), pN)
            if shift is not None:   # curvature shift (SHIFT_NOTE): backward over the stages, E_N first
                rev = list(range(N - 1, -1, -1))
                mu_eye = DMfix(SHIFT_MU * np.eye(nx).ravel())
                EN = HN - mu_eye
                Erev, Hrev, dgrev = shift.mapaccum("ecocacc_rti_shift_acc", N)(EN, Hk[:, rev], Jk[:, rev],
                                                                               lbak[:, rev])
                Efwd = Erev[:, rev]                        # E_0 .. E_{N-1}
                E_next = ca.horzcat(Efwd[:, 1:], EN)       # E_1 .. E_N
                Hk, gk, HN = Hrev[:, rev], gk + dgrev[:, rev], MX(mu_eye)
            h_nz = ca.vertcat(ca.vec(Hk), ca.vec(HN))[h_perm.tolist()]
            a_nz = ca.vertcat(ca.vec(Jk), -MX.ones(N * nx))[a_perm.tolist()]
            H = MX(Hsp, h_nz)
            A = MX(Asp, a_nz)
            grad = ca.vertcat(ca.vec(gk), gN)
            lbw_c, ubw_c = lbw.copy(), ubw.copy()
            lbw_c[:nx] = ubw_c[:nx] = 0.0          # x0 = [v0, 0], set below
            v0c = ca.fmin(ca.fmax(V0, float(m.lbx[0])), float(m.ubx[0])) / self.xs[0]
            sel = np.zeros(self.nz)
            sel[0] = 1.0
            lbw_m = MX(DMfix(lbw_c)) + DMfix(sel) * v0c
            ubw_m = MX(DMfix(ubw_c)) + DMfix(sel) * v0c
            nx_qp = {"N": N, "nx": [nx] * (N + 1), "nu": [self.nus] * N + [0], "ng": [self.nh + 4] * N + [0],
                     "hpipm": {k: v for k, v in (HPIPM_OPTIONS_SHIFTED if shift is not None else HPIPM_OPTIONS).items()
                               if k not in ("ric_alg", "part_cond", "part_cond_ric_alg")},   # the C step's only
                                                                                                # (hpipm_direct._options)
                     "error_on_fail": False, "inf": HPIPM_INF_SHIFTED if shift is not None else HPIPM_INF}
            qpsol = ca.conic(name + "_qp", "hpipm", {"h": Hsp, "a": Asp}, nx_qp)
            qp_args = dict(h=H, g=grad, a=A, lba=ca.vec(lbak), uba=ca.vec(ubak), lbx=lbw_m - W, ubx=ubw_m - W)
            # diagnostics (benchmarks/bench_rti_parts.py): the QP data of a step and the QP solver
            self._qp_parts = getattr(self, "_qp_parts", {})
            self._qp_parts[name] = (ca.Function(name + "_qp_data", [W, LAM, PAR, V0], list(qp_args.values()),
                                          ["w", "lam", "p", "v0"], list(qp_args)), qpsol, nx_qp)
            sol = qpsol(**qp_args)
            dW = sol["x"]
            Wn, LAMn, LXn = W + dW, sol["lam_a"], sol["lam_x"]
            if shift is not None:
                # multipliers of the unshifted QP: dynamics rows of stage k + E_{k+1}·Δx_{k+1}, the bounds
                # of x_0 − E_0·Δx_0 (the shift's gradient at the QP's solution, SHIFT_NOTE)
                Zd = ca.reshape(dW[:N * nst], nst, N)
                Dx1 = ca.horzcat(Zd[:nx, 1:], dW[N * nst:])
                corr = ca.vertcat(*[sum(E_next[i + j * nx, :] * Dx1[j, :] for j in range(nx)) for i in range(nx)])
                LAMn = ca.vec(ca.reshape(LAMn, ngs, N) + ca.vertcat(corr, MX(ngs - nx, N)))
                E0 = ca.reshape(Efwd[:, 0], nx, nx)
                LXn = LXn - ca.vertcat(ca.mtimes(E0, dW[:nx]), MX(self.nz - nx, 1))
            # KKT residual of the new iterate
            viol_k, gl_k, cost_k = kkt_map(*stage_args(Wn, LAMn))
            _, gNn, cNn = term(wN_of(Wn), pN)
            gz = gl_k[:nst, :]
            gx1 = gl_k[nst:, :]
            gz = gz + ca.vertcat(ca.horzcat(MX.zeros(nx, 1), gx1[:, :N - 1]), MX.zeros(self.nus, N))
            gradL = ca.vertcat(ca.vec(gz), gNn + gx1[:, N - 1]) + LXn
            viol = ca.fmax(ca.mmax(viol_k), ca.mmax(ca.fmax(ca.fmax(lbw_m - Wn, Wn - ubw_m), 0)))
            info = ca.vertcat(viol, ca.norm_inf(gradL), ca.norm_inf(dW), ca.sum2(cost_k) + cNn)
            return ca.Function(name, [W, LAM, PAR, V0], [Wn, LAMn, info, gradL],
                               ["w", "lam", "p", "v0"], ["w_next", "lam_next", "info", "gradL"])

        def graphs():   # built on first use (_graph_steps): with the C step only tests and benchmarks need them
            kkt_map = stage_kkt.map(N, "serial")
            main = make_step(stage, term, kkt_map, "ecocacc_rti_step", shift)
            convex = make_step(stage_c, term_c, kkt_map, "ecocacc_rti_step_ldl")
            # with the shift, the same step unshifted in HPIPM's robust mode is the first retry
            plain = make_step(stage, term, kkt_map, "ecocacc_rti_step_plain") if shift is not None else None
            return main, convex, plain

        self._make_graphs, self._graphs = graphs, None
        self._buf = self._buf_c = self._buf_p = self._eval = self._eval_c = self._eval_p = None
        self._p = np.zeros(2 * N + 2)
        self._v0 = np.zeros(1)
        self._w_in = np.zeros(self.nz)
        self._lam_in = np.zeros(self.ng)
        self.w_out = np.zeros(self.nz)
        self.lam_out = np.zeros(self.ng)
        self.info = np.zeros(4)
        self.grad_lagrangian = np.zeros(self.nz)   # stationarity residual per variable (diagnostics)
        self.direct = False
        self.step_extra = np.zeros(2)   # C step: [new iterate finite (1/0), its largest slack]
        self._accepted_slack = None
        self._merit = self._merit_function(merit_stage, raw["term"], compile_code)
        self.linesearch = LINESEARCH
        self.last_search = 0
        self.reiterate_max, self.reiterate_when = REITERATE_MAX, REITERATE_WHEN
        self.watchdog = WATCHDOG
        self._wd_w, self._wd_lam, self._wd_nu = np.zeros(self.nz), np.zeros(self.ng), np.zeros(self.ng)
        self._wd_slack = self.wd_phi0 = self.wd_dphi = 0.0
        self.ls_stats = np.zeros(4, dtype=np.int64)   # globalised steps: shortened, not a descent direction, none found, searched
        if compile_code and QP_INTERFACE == "direct":
            lbw_c, ubw_c = lbw.copy(), ubw.copy()
            lbw_c[:nx] = ubw_c[:nx] = 0.0          # x0 = [v0, 0]: set in the C step
            self._build_direct(raw, lbw_c, ubw_c)
        if not self.direct:   # the CasADi graphs are the steps
            self._graph_steps()

    def _graph_steps(self) -> tuple:
        """The CasADi graphs of the steps (main, convex, plain: None without the shift), built on first use
        (0.15 s that a run with the C step does not need), with zero-copy buffers on the step's arrays; they
        become the steps (``_eval``...) when the C step is not in use."""
        if self._graphs is None:
            main, convex, plain = self._graphs = self._make_graphs()
            # zero-copy evaluation: preallocated arguments and results
            self._buf_p, eval_p = plain.buffer() if plain is not None else (None, None)
            self._buf, eval_main = main.buffer()
            self._buf_c, eval_c = convex.buffer()
            for buf in (b for b in (self._buf, self._buf_c, self._buf_p) if b is not None):
                for i, a in enumerate((self._w_in, self._lam_in, self._p, self._v0)):
                    buf.set_arg(i, memoryview(a))
                for i, a in enumerate((self.w_out, self.lam_out, self.info, self.grad_lagrangian)):
                    buf.set_res(i, memoryview(a))
            if not self.direct:
                self._eval, self._eval_c, self._eval_p = eval_main, eval_c, eval_p
        return self._graphs

    step_fun = property(lambda self: self._graph_steps()[0], doc="The RTI step as a CasADi graph.")
    step_fun_convex = property(lambda self: self._graph_steps()[1], doc="The step with convexified stage blocks.")
    step_fun_plain = property(lambda self: self._graph_steps()[2], doc="The step without the shift (None: no shift).")

    def _build_direct(self, raw: dict, lbw_c: np.ndarray, ubw_c: np.ndarray) -> None:
        """The step functions as one C call each (:mod:`.hpipm_direct`), the same computation as the CasADi
        graphs above; on any failure (no compiler or HPIPM headers, uncompiled stage functions, a failed
        self-test) a one-line warning and the CasADi graphs stay in use."""
        import warnings

        from . import hpipm_direct as hd

        lib = hd.load()
        if lib is None:
            return
        m = self.model
        common = dict(N=self.N, nx=self.nx, nu=self.nus, ng=self.nh + 4, hsp=self._hsp_stage, jsp=self._jsp_stage,
                      lbw=lbw_c, ubw=ubw_c, v0_lo=float(m.lbx[0]), v0_hi=float(m.ubx[0]), v0_scale=float(self.xs[0]),
                      mu=SHIFT_MU, soft=HPIPM_SOFT, box_all=HPIPM_BOX_ALL)
        try:
            if self.shifted:
                main = hd.RtiStepC(lib, **common, inf=HPIPM_INF_SHIFTED, shifted=True,
                                   funs=[raw["stage"], raw["kkt"], raw["term"], raw["shift"]],
                                   options=HPIPM_OPTIONS_SHIFTED)
                plain = hd.RtiStepC(lib, **common, inf=HPIPM_INF, shifted=False,
                                    funs=[raw["stage"], raw["kkt"], raw["term"]], options=HPIPM_OPTIONS)
                if QP_SOLVER == "riccati":
                    main.use_ipm(**RICCATI_OPTIONS)   # False (HPIPM stays) where it does not apply
                elif QP_SOLVER == "active":
                    main.use_active(**ACTIVE_OPTIONS)
            else:
                main = hd.RtiStepC(lib, **common, inf=HPIPM_INF, shifted=False,
                                   funs=[raw["stage"], raw["kkt"], raw["term"]], options=HPIPM_OPTIONS)
                plain = None
            convex = hd.RtiStepC(lib, **common, inf=HPIPM_INF, shifted=False,
                                 funs=[raw["stage_c"], raw["kkt"], raw["term_c"]], options=HPIPM_OPTIONS)
        except Exception as exc:  # noqa: BLE001 - any failure: the CasADi graphs
            warnings.warn(f"ecocacc: direct HPIPM step unavailable ({str(exc).strip().splitlines()[-1][:160]}); "
                          "using CasADi's hpipm plugin", RuntimeWarning, stacklevel=3)
            return
        bufs = (self._w_in, self._lam_in, self._p, self._v0, self.w_out, self.lam_out, self.info,
                self.grad_lagrangian, self.step_extra)
        if plain is not None and HPIPM_SOFT:
            # HPIPM's speed mode stops at its minimum step on some soft-constrained shifted QPs that it solves with the
            # slacks as inputs (10 of highway1's first 150 steps): that QP is the first retry, then the unshifted one
            hard = hd.RtiStepC(lib, **dict(common, soft=False), inf=HPIPM_INF_SHIFTED, shifted=True,
                               funs=[raw["stage"], raw["kkt"], raw["term"], raw["shift"]],
                               options=HPIPM_OPTIONS_SHIFTED)
        else:
            hard = None
        self._c_steps = (main, plain, convex, hard)
        if self.shifted:   # the main step with other QP-solver settings (tests, benchmarks/bench_rti_parts.py)
            def variant(hpipm_options, riccati_options=None, shifted=True, active_options=None):
                funs = [raw["stage"], raw["kkt"], raw["term"]] + ([raw["shift"]] if shifted else [])
                step = hd.RtiStepC(lib, **common, inf=HPIPM_INF_SHIFTED if shifted else HPIPM_INF, shifted=shifted,
                                   funs=funs, options=hpipm_options)
                if riccati_options is not None and not step.use_ipm(**riccati_options):
                    raise ValueError("the Riccati IPM does not apply to this QP")
                if active_options is not None and not step.use_active(**active_options):
                    raise ValueError("the active-set solver does not apply to this QP")
                return step

            self.c_step_variant = variant
        self._eval = main.bind(*bufs)
        self._eval_c = convex.bind(*bufs)
        if plain is not None:
            self._eval_p = plain.bind(*bufs)
        if hard is not None:
            hard_step, plain_step, info, spec = hard.bind(*bufs), self._eval_p, self.info, self.spec

            def retry():   # the shifted QP with the slacks as inputs; if its step fails the check, the unshifted QP
                status = hard_step()
                if info[0] <= spec.rti_tol_pr and info[1] <= spec.rti_tol_du and np.isfinite(info).all():
                    return status
                return plain_step()

            self._eval_p = retry
        self.direct = True

    def _index_arrays(self) -> None:
        """Index arrays of the layout and of the shift by 1..N stages (computed once)."""
        N, nst, nx, nu = self.N, self.nst, self.nx, self.nu
        base = np.arange(N)[:, None] * nst
        self.iv = np.arange(N + 1) * nst
        self.is_ = self.iv + 1
        self.iu = (base + nx + np.arange(nu)).reshape(N, nu)
        self.isg = (np.arange(N) * nst + nx + nu)
        self.isv = self.isg + 1
        self.x_scale = np.asarray(self.model.x_scale, float)
        self.u_scale = np.asarray(self.model.u_scale, float)
        self._v_to_s = self.x_scale[0] * self.ts / self.x_scale[1]   # scaled distance per scaled speed and step
        self._shifted = False
        self._shift_w, self._shift_lam, self._tail = {}, {}, {}
        self._iv_last = int(self.iv[-1])           # the terminal speed's index (shift)
        self._tail_buf = np.zeros(N + 1)

    def _shift_index(self, by: int):
        """Gather indices of the shift by ``by`` stages: state k <- old state min(k+by, N), inputs and
        slacks of stage k <- old stage min(k+by, N-1), rows likewise; ``tail`` counts the samples
        past the old end (their position is extrapolated at the old terminal speed)."""
        if by not in self._shift_w:
            N, nst, ngs, nx = self.N, self.nst, self.ngs, self.nx
            k = np.arange(N)
            xsrc = np.minimum(k + by, N) * nst
            usrc = np.minimum(k + by, N - 1) * nst + nx
            iw = np.concatenate([xsrc[:, None] + np.arange(nx), usrc[:, None] + np.arange(self.nus)], axis=1)
            iw = np.concatenate([iw.ravel(), N * nst + np.arange(nx)])
            il = (np.minimum(k + by, N - 1)[:, None] * ngs + np.arange(ngs)).ravel()
            tail = np.maximum(np.arange(N + 1) + by - N, 0).astype(float)
            self._shift_w[by], self._shift_lam[by], self._tail[by] = iw, il, tail
        return self._shift_w[by], self._shift_lam[by], self._tail[by]

    # ------------------------------------------------------------------ data in/out
    def set_solution(self, v: np.ndarray, s: np.ndarray, u: np.ndarray, sigma_g: np.ndarray,
                     sigma_v: np.ndarray, lam_dyn: np.ndarray | None = None) -> None:
        """Load a full solution (physical units: v, s of N+1 samples, u (N, nu), slacks of samples 1..N)."""
        w = self.w = np.zeros(self.nz)   # a new array: plans may hold the previous one
        self._accepted_slack = None
        w[self.iv] = np.asarray(v, float) / self.x_scale[0]
        w[self.is_] = (np.asarray(s, float) - float(s[0])) / self.x_scale[1]
        w[self.iu] = np.asarray(u, float).reshape(self.N, self.nu) / self.u_scale
        w[self.isg] = np.maximum(sigma_g, 0.0)
        w[self.isv] = np.maximum(sigma_v, 0.0)
        self.lam[:] = 0.0
        if lam_dyn is not None:
            rows = (np.arange(self.N) * self.ngs)[:, None] + np.arange(self.nx)
            self.lam[rows.ravel()] = np.asarray(lam_dyn, float).ravel()
        self.initialised = True

    def shift(self, by: int = 1) -> None:
        """Shift the stored iterate by ``by`` samples into the step's input buffers (last stage repeated,
        positions re-referenced to the ego now and extrapolated at the old terminal speed)."""
        by = int(min(max(by, 1), self.N))
        iw, il, tail = self._shift_index(by)
        w_in, w = self._w_in, self.w
        # ndarray.take with mode "clip" (the indices are in range): numpy's buffered copy for "raise" and its
        # function dispatch are most of the cost of this per-step shift; the same values are gathered
        w.take(iw, out=w_in, mode="clip")
        self.lam.take(il, out=self._lam_in, mode="clip")
        s = w_in[1::self.nst]                        # a view: s_0 .. s_N (scaled)
        s += np.multiply(tail, w[self._iv_last] * self._v_to_s, out=self._tail_buf)
        s -= s[0]
        self._shifted = True

    def shifted_primal(self) -> np.ndarray:
        """A copy of the iterate :meth:`shift` last put into the step's input buffer (scaled layout)."""
        return self._w_in.copy()

    def shifted_duals(self) -> np.ndarray:
        """A copy of the multipliers :meth:`shift` last put into the step's input buffer."""
        return self._lam_in.copy()

    # ------------------------------------------------------------------ step
    def step(self, v0: float, g: np.ndarray, vt: np.ndarray) -> np.ndarray:
        """One RTI step; returns info = [violation, stationarity, |step|∞, cost/1e4 J] of the new iterate.

        It starts from the iterate :meth:`shift` put into the input buffers (or, without a shift, from
        the stored one). The new iterate is in ``w_out``/``lam_out``; :meth:`accept` makes it the stored one.
        """
        n1 = self.N + 1
        self._p[:n1] = g
        self._p[n1:] = vt
        self._v0[0] = v0
        if not self._shifted:
            self._w_in[:] = self.w
            self._lam_in[:] = self.lam
        self._shifted = False
        self._eval()
        return self.info

    def iterate_again(self) -> np.ndarray:
        """A second SQP iteration: the last step's new iterate (``w_out``/``lam_out``, any of the step
        functions) becomes the starting point of another step on the same data (the shifted step first
        when there is one; the caller retries it unshifted with :meth:`retry_plain`)."""
        self._w_in[:] = self.w_out
        self._lam_in[:] = self.lam_out
        self._eval()
        return self.info

    def retry_plain(self) -> np.ndarray:
        """The same step again (same starting point and data) without the curvature shift, HPIPM in its
        robust mode on the exact stage blocks (the RTI's step before the shift). With the C step and HPIPM's
        soft constraints (``HPIPM_SOFT``), first the shifted QP with the slacks as inputs, then that."""
        self._eval_p()
        return self.info

    def retry_convex(self) -> np.ndarray:
        """The same step again (same starting point and data) with every stage Hessian made positive
        definite (modified LDL): a convex QP whatever the exact Hessian was, a shorter step."""
        self._eval_c()
        return self.info

    def globalise(self) -> float:
        """Shorten the last step (``w_out``/``lam_out`` from ``_w_in``/``_lam_in``) by a backtracking line search
        on the exact-penalty merit (LINESEARCH_NOTE); returns the step size taken (1: the full step)."""
        self.last_search = 0               # 0: not searched, 1: full step accepted, 2: shortened, 3: not descent
        if not self.linesearch or not self.info[2] > LINESEARCH_MIN_STEP:
            return 1.0
        self.last_search = 1
        ev, alphas, cost, pen, slope = self._merit
        nx = self.nx
        w0, d, nu = self._ls_w0, self._ls_d, self._ls_nu
        np.copyto(w0, self._w_in)
        w0[:nx] = self.w_out[:nx]          # the initial state is the measurement's in every trial point
        np.subtract(self.w_out, w0, out=d)
        np.abs(self.lam_out, out=nu)
        nu *= LINESEARCH_NU_FACTOR
        nu += LINESEARCH_NU_MIN
        alphas[0], alphas[1] = 0.0, LINESEARCH_ALPHAS[0]
        ev()
        phi0 = cost[0] + pen[0]
        dphi = slope[0] - pen[0]           # directional derivative of the merit along the QP's step
        self.ls_stats[3] += 1
        if not dphi < 0.0:                 # not a descent direction (indefinite QP)
            self.ls_stats[1] += 1
            self.last_search = 3
            if not LINESEARCH_NONDESCENT_DECREASE:
                return 1.0                 # the full step, as without the search
            dphi = 0.0                     # the first step size that decreases the merit at all
        trials = list(LINESEARCH_ALPHAS)
        alpha, phi = trials.pop(0), [cost[1] + pen[1]]
        while phi[0] > phi0 + LINESEARCH_ARMIJO * alpha * dphi:
            phi.pop(0)
            if not trials:
                alpha = None
                break
            if not phi:                    # the next two step sizes in one call
                alphas[0] = trials[0]
                alphas[1] = trials[1] if len(trials) > 1 else trials[0]
                ev()
                phi = [cost[0] + pen[0], cost[1] + pen[1]]
            alpha = trials.pop(0)
        if alpha is None:
            self.ls_stats[2] += 1
            alpha = LINESEARCH_ALPHAS[-1] if LINESEARCH_NONE_SHORTEST else 1.0
        if alpha < 1.0:
            self.ls_stats[0] += 1
            self.last_search = 2
            w_out, lam_out = self.w_out, self.lam_out
            if self.watchdog:              # the full step, for the watchdog (REITERATE_NOTE)
                np.copyto(self._wd_w, w_out)
                np.copyto(self._wd_lam, lam_out)
                np.copyto(self._wd_nu, nu)
                self._wd_slack, self.wd_phi0, self.wd_dphi = float(self.step_extra[1]), phi0, dphi
            w_out[nx:] = w0[nx:] + alpha * d[nx:]
            lam_out -= self._lam_in
            lam_out *= alpha
            lam_out += self._lam_in
            self.step_extra[1] = float(self._stages(w_out)[:, self.nx + self.nu:].max())
        return alpha

    def restore_full_step(self) -> None:
        """The last shortened step's full step (its new iterate and multipliers) back into ``w_out``/``lam_out``."""
        np.copyto(self.w_out, self._wd_w)
        np.copyto(self.lam_out, self._wd_lam)
        self.step_extra[1] = self._wd_slack

    def watchdog_merit(self, w: np.ndarray) -> float:
        """The merit of the last shortened step's search (its penalty weights) at the point ``w``."""
        ev, alphas, cost, pen, _ = self._merit
        np.copyto(self._ls_w0, w)
        self._ls_d[:] = 0.0
        np.copyto(self._ls_nu, self._wd_nu)
        alphas[0] = alphas[1] = 0.0
        ev()
        return float(cost[0] + pen[0])

    def wants_another_iteration(self) -> bool:
        """Whether the last (globalised) step asks for another SQP iteration on the same data (REITERATE_NOTE)."""
        if self.reiterate_when == "long":
            return self.last_search > 0
        return self.last_search >= 2

    def accept(self) -> None:
        """The last step's iterate becomes the stored one (a new array: plans keep references to it)."""
        self.w = self.w_out.copy()
        if self.direct:   # the C steps write into fixed arrays
            np.copyto(self.lam, self.lam_out)
            self._accepted_slack = float(self.step_extra[1])
            return
        self.lam, self.lam_out = self.lam_out, self.lam
        self._buf.set_res(1, memoryview(self.lam_out))
        self._buf_c.set_res(1, memoryview(self.lam_out))
        if self._buf_p is not None:
            self._buf_p.set_res(1, memoryview(self.lam_out))

    # ------------------------------------------------------------------ views (physical units)
    def _stages(self, w):
        return (self.w if w is None else w)[:self.N * self.nst].reshape(self.N, self.nst)

    def speeds(self, w=None) -> np.ndarray:
        return (self.w if w is None else w)[0::self.nst] * self.x_scale[0]

    def dists(self, w=None) -> np.ndarray:
        return (self.w if w is None else w)[1::self.nst] * self.x_scale[1]

    def inputs(self, w=None) -> np.ndarray:
        return self._stages(w)[:, self.nx:self.nx + self.nu] * self.u_scale

    def slacks(self, w=None) -> tuple[np.ndarray, np.ndarray]:
        z = self._stages(w)
        return z[:, self.nx + self.nu], z[:, self.nx + self.nu + 1]

    def max_slack(self, w=None) -> float:
        if w is None and self._accepted_slack is not None:   # the C step computed it for the accepted iterate
            return self._accepted_slack
        return float(self._stages(w)[:, self.nx + self.nu:].max())

    def out_finite(self) -> bool:
        """Every entry of the last step's new iterate and multipliers finite."""
        if self.direct:
            return self.step_extra[0] == 1.0
        return bool(np.isfinite(self.w_out.sum() + self.lam_out.sum()))

    def state(self, k: int, w=None) -> np.ndarray:
        w = self.w if w is None else w
        o = k * self.nst
        return w[o:o + self.nx] * self.x_scale

    def first_input(self, w=None) -> np.ndarray:
        w = self.w if w is None else w
        return w[self.nx:self.nx + self.nu] * self.u_scale
