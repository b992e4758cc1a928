"""The Eco-CACC optimal control problem (thesis eqs. 6.1-6.17), built once with CasADi.

The model (dynamics, stage energy, envelope rows, terminal costs) is
:mod:`ecocacc.controller_model`, shared with the RTI solver and the
full-information optimum; this module only assembles the NLP.

Decision variables, per sample k of the horizon (N = horizon / Ts):

- states  x_k = [v_k, s_k]: ego speed and distance travelled since the
  present (s_0 = 0, so every position is relative to the ego now);
- inputs  u_k for k < N: the model's inputs (``[Tm_k, Fb_k]`` motor torque and
  friction brake for the eq. 4.18/4.19 models);
- slacks  σg_k, σv_k ≥ 0 for k ≥ 1: exact-penalty (L1) slacks of the gap and
  speed-difference constraints.

All variables are scaled by the model's x_scale/u_scale (v/25 m/s, s/250 m, Tm/Tmax, Fb/Fbmax) and ordered
stage by stage ``[x0 u0 | x1 u1 σ1 | ... | xN σN]`` so that fatrop can use
the OCP structure. Per-step data enter only as parameters (the forecast of
the target, relative to the ego: gap-to-target-position g_k and speed vt_k)
and as row bounds (initial state, constraint bounds), so the solver is built
once and reused every step.

Model (the controller's model, thesis §4.1): eq. 4.11 with the linear fit
of cd(d) over [dmin, dmax] and the same physics functions as the plant
(:mod:`ecocacc.vehicle`), integrated by one RK4 step per sample with the
target moving with linearly changing speed inside the step (as the plant
assumes). Rolling resistance is multiplied by tanh(v / 0.1 m/s), the smooth
version of the plant's rule that at rest rolling resistance is a static
force that never pushes backwards; without it, standing still would need
a holding torque in the model.

Constraints (k = 1..N unless stated):

- dynamics x_{k+1} = F(x_k, u_k), multiple shooting, k = 0..N-1;
- dmin − σg_k ≤ g_k − s_k ≤ dmax + σg_k                        (6.2, soft)
- −δ − σv_k ≤ vt_k − v_k ≤ δ + σv_k                           (6.3, soft)
- |Tm_k| ≤ Tmax and 0 ≤ Fb_k ≤ Fbmax as variable bounds          (6.5)
- −Pmax ≤ Tm_k·ω_k ≤ Pmax, ω_k = v_k·gr/rw, k = 0..N-1: the speed-dependent
  torque limit T ≤ Pmax/ω written smoothly (the plant applies the envelope
  at the speed at the start of the step, as here);
- 0 ≤ v_k ≤ vmax (motor speed limit) as variable bounds           (6.6)

Cost (joules): stage k = Ts·Pm(Tm_k, ω̄_k), Pm of eq. 4.18/4.19 via
:func:`ecocacc.powertrain.motor_power_model_W`, ω̄_k the mean motor speed of
the step (v_{k+1} taken from the step's own RK4, so the stage cost depends
on stage k only), the same rule as ``metrics.model_energy_J``; plus the
terminal costs p1 (eq. 6.9) and p2 (eq. 6.17) when switched on; plus
W_g·Σσg + W_v·Σσv.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..controller_model import ROLL_SMOOTH_MPS, S_SCALE, V_SCALE  # noqa: F401  (re-exported)
from ..params import PowerModelParams
from .spec import EcoCACCSpec

COST_SCALE = 1.0e4  # J per unit of the scaled objective
# COLD_RETRY_NOTE: a cold start that fails is solved once more from the same guess with IPOPT's monotone barrier
# (mu_init 0.1) instead of the adaptive one. terminal_costs.yaml's eco_none (no terminal price, 22 m/s, 12 m): the
# adaptive barrier hit 300 iterations after a 2 % change of the drive envelope (it took 86 before), the monotone one
# takes 34 from the same guess (45 with mu_init 1e-2); the first step then has a plan. Built on first use.

# The model's stage (step, stage energy, path rows) built once as an SX function and called on every stage's
# symbols: the same expression graph as calling the model on each stage (tests/test_mpc.py compares the
# serialised NLPs), in 0.06 s instead of 0.9 s of Python-level SX arithmetic per build (N = 100).
STAGE_FUNCTION = True

SUCCESS_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "SUCCESS", "Success"}


@dataclass
class Solution:
    """One OCP solve, in physical units."""

    success: bool
    status: str
    iterations: int
    solve_time_s: float
    cost_J: float
    speed_mps: np.ndarray      # N+1
    dist_m: np.ndarray         # N+1, distance travelled since now
    torque_Nm: np.ndarray      # N
    brake_N: np.ndarray        # N
    gap_slack_m: np.ndarray    # N (samples 1..N)
    dv_slack_mps: np.ndarray   # N
    z: np.ndarray = field(repr=False)
    lam_x: np.ndarray = field(repr=False)
    lam_g: np.ndarray = field(repr=False)
    inputs: np.ndarray | None = field(default=None, repr=False)
    """The model's inputs (N × nu, physical units); torque/brake are their plant commands."""

    @property
    def max_slack(self) -> float:
        return float(max(np.max(self.gap_slack_m, initial=0.0), np.max(self.dv_slack_mps, initial=0.0)))


def solver_options(name: str, max_iter: int, warm: bool | str = True) -> tuple[str, dict]:
    """The CasADi plugin and options of a ``solver:`` choice.

    ``warm``: options for a solve started from the shifted primal-dual
    solution of the previous step; ``False`` for a cold start (no duals);
    ``"cold-retry"`` for the second cold start after a failed one (COLD_RETRY_NOTE).
    Only IPOPT distinguishes them.
    """
    common = {"error_on_fail": False}
    if name == "ipopt":
        if warm == "cold-retry":
            ip = {"mu_strategy": "monotone", "mu_init": 0.1}
        elif warm:
            # small initial barrier parameter, small pushes away from the bounds
            ip = {"mu_strategy": "monotone", "mu_init": 1e-3, "warm_start_init_point": "yes",
                  "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}
        else:
            ip = {"mu_strategy": "adaptive", "mu_init": 0.1}
        return "ipopt", {**common, "print_time": False,
                         "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": 1e-6,
                                   "acceptable_tol": 1e-4, "acceptable_iter": 5, **ip}}
    if name == "fatrop":
        return "fatrop", {**common, "print_time": False, "fatrop": {"print_level": 0, "max_iter": max_iter,
                                                                   "tol": 1e-6, "mu_init": 1e-2}}
    if name in ("sqp-ipqp", "sqp-qrqp"):
        qp = name.split("-")[1]
        qp_opts = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
        if qp == "ipqp":
            # the default LDL without pivoting breaks down on this indefinite KKT system
            # (exact Hessian, no convexification); the sparse QR factorisation does not
            qp_opts["linear_solver"] = "qr"
        return "sqpmethod", {**common, "print_time": False, "print_header": False, "print_iteration": False,
                             "print_status": False, "hessian_approximation": "exact",
                             "max_iter": max_iter, "tol_pr": 1e-6, "tol_du": 1e-6,
                             "qpsol": qp, "qpsol_options": qp_opts}
    raise ValueError(f"unknown solver {name!r}")


class EcoOcp:
    """The parametric NLP of one Eco-CACC and its solver, built once.

    The model (dynamics, stage energy, envelope rows, terminal costs) is a
    :class:`ecocacc.controller_model.ControllerModel`; ``EcoOcp(spec, model)``,
    or ``EcoOcp(spec, vehicle, power_model, ts_s)`` for the eq. 4.18/4.19 model
    of a :class:`~ecocacc.params.PowerModelParams`.

    :meth:`solve` takes the initial speed, the forecast relative to the ego
    and an optional warm start (a previous :class:`Solution` shifted with
    :meth:`shifted_guess`).
    """

    def __init__(self, spec: EcoCACCSpec, model, power_model: PowerModelParams | None = None,
                 ts_s: float | None = None):
        from ..controller_model import ControllerModel, TorqueBrakeModel

        if not isinstance(model, ControllerModel):
            if power_model is None or ts_s is None:
                raise TypeError("EcoOcp(spec, vehicle, power_model, ts_s) needs the power model and Ts")
            model = TorqueBrakeModel(model, power_model, ts_s, spec.dmin_m, spec.dmax_m, "coefficients")
        if spec.solver == "rti":   # the full NLP of an RTI controller (its first step and fallback) is IPOPT's
            spec = spec.replace(solver="ipopt")
        self.spec = spec
        self.model = model
        self.p = model.vehicle
        self.ts = float(model.ts_s)
        n = int(round(spec.horizon_s / self.ts))
        if n < 2 or abs(n * self.ts - spec.horizon_s) > 1e-6 * max(1.0, spec.horizon_s):
            raise ValueError(f"horizon_s {spec.horizon_s} must be a multiple (>= 2) of Ts {self.ts}")
        self.N = n
        self._build()

    # ------------------------------------------------------------------ NLP
    def _build(self) -> None:
        N, spec, model = self.N, self.spec, self.model
        SX = ca.SX
        g_par = SX.sym("g", N + 1)   # target position relative to ego now (= gap if ego did not move)
        vt_par = SX.sym("vt", N + 1)
        par = ca.vertcat(g_par, vt_par)
        nu = model.nu
        ukeys = [f"u{j}" for j in range(nu)]
        nh = len(model.lbh)

        z_parts, g_rows = [], []
        idx: dict[str, list[int]] = {k: [] for k in ("v", "s", *ukeys, "sg", "sv")}
        gidx: dict[str, list[int]] = {k: [] for k in ("dyn_v", "dyn_s", "pw", "v0", "s0", "glo", "ghi", "dlo", "dhi")}
        nz = 0
        ng = 0

        def new_var(name, key):
            nonlocal nz
            sym = SX.sym(name)
            z_parts.append(sym)
            idx[key].append(nz)
            nz += 1
            return sym

        def new_row(expr, key):
            nonlocal ng
            g_rows.append(expr)
            gidx[key].append(ng)
            ng += 1

        nx_list, nu_list, ng_list = [], [], []
        cost = 0.0
        w_g = spec.gap_penalty_J_per_m / COST_SCALE
        w_v = spec.dv_penalty_J_per_mps / COST_SCALE
        xs, us = model.x_scale, model.u_scale

        stage_of = self._stage_function(model, nh) if STAGE_FUNCTION else None

        vh = new_var("v0", "v")
        sh = new_var("s0", "s")
        for k in range(N + 1):
            x = ca.vertcat(vh * xs[0], sh * xs[1])
            n_u = 0
            if k >= 1:
                sg = new_var(f"sg{k}", "sg")
                sv = new_var(f"sv{k}", "sv")
                n_u += 2
                cost = cost + w_g * sg + w_v * sv
            if k < N:
                u = ca.vertcat(*[new_var(f"u{j}_{k}", ukeys[j]) * us[j] for j in range(nu)])
                n_u += nu
                pk = ca.vertcat(g_par[k], vt_par[k], vt_par[k + 1])
                if stage_of is not None:
                    x1, e_k, *h_k = stage_of(x, u, pk)
                else:
                    x1, e_k = model.step(x, u, pk), model.stage_energy(x, u, pk)
                cost = cost + e_k / COST_SCALE
                vh_next = new_var(f"v{k + 1}", "v")
                sh_next = new_var(f"s{k + 1}", "s")
                # gap-closing constraints first (fatrop stage layout), then path rows of stage k
                new_row(vh_next - x1[0] / xs[0], "dyn_v")
                new_row(sh_next - x1[1] / xs[1], "dyn_s")
            n_path = 0
            if k < N and nh:
                h = h_k[0] if stage_of is not None else model.path(x, u, pk)
                for j in range(nh):
                    new_row(h[j] / model.h_scale[j], "pw")
                n_path += nh
            if k == 0:
                # initial state as equality rows, not as lbx == ubx: interior-point QP
                # solvers (ipqp) cannot handle zero-width variable bounds
                new_row(vh, "v0")
                new_row(sh, "s0")
                n_path += 2
            if k >= 1:
                s = x[1]
                v = x[0]
                new_row(-s + sg, "glo")   # ≥ dmin − g_k
                new_row(-s - sg, "ghi")   # ≤ dmax − g_k
                new_row(v + sv, "dlo")    # ≥ vt_k − δ
                new_row(v - sv, "dhi")    # ≤ vt_k + δ
                n_path += 4
            nx_list.append(2)
            nu_list.append(n_u)
            ng_list.append(n_path)
            if k < N:
                vh, sh = vh_next, sh_next

        # terminal costs, state N
        xN = ca.vertcat(vh * xs[0], sh * xs[1])
        pN = ca.vertcat(g_par[N], vt_par[N], vt_par[N])
        if spec.terminal_costs:
            cost = cost + model.terminal_cost(xN, pN, spec) / COST_SCALE

        self.ukeys = ukeys
        self.idx = {k: np.array(v, dtype=int) for k, v in idx.items()}
        self.gidx = {k: np.array(v, dtype=int) for k, v in gidx.items()}
        self.nz, self.ng = nz, ng
        z = ca.vertcat(*z_parts)
        g = ca.vertcat(*g_rows)
        nlp = {"x": z, "p": par, "f": cost, "g": g}
        base = "ecocacc_" + spec.solver.replace("-", "_")
        # the warm-start solver is built on first use (an RTI controller only ever cold-starts IPOPT)
        self._warm_args, self._solver = (base, nlp, True, nx_list, nu_list, ng_list), None
        if spec.solver == "ipopt":
            self.solver_cold = self._nlpsol(base + "_cold", nlp, False, nx_list, nu_list, ng_list)
            self._retry_args, self._solver_retry = (base + "_cold_retry", nlp, "cold-retry", nx_list, nu_list,
                                                    ng_list), None
        else:
            self.solver_cold = self.solver
            self._retry_args, self._solver_retry = None, None

        # constant bounds
        lbx = np.full(nz, -np.inf)
        ubx = np.full(nz, np.inf)
        lbx[self.idx["v"]] = model.lbx[0] / xs[0]
        ubx[self.idx["v"]] = model.ubx[0] / xs[0]
        for j, key in enumerate(ukeys):
            lbx[self.idx[key]] = model.lbu[j] / us[j]
            ubx[self.idx[key]] = model.ubu[j] / us[j]
        lbx[self.idx["sg"]] = 0.0
        lbx[self.idx["sv"]] = 0.0
        self._lbx, self._ubx = lbx, ubx
        lbg = np.zeros(ng)
        ubg = np.zeros(ng)
        if nh:
            lbg[self.gidx["pw"]] = np.tile(model.lbh / model.h_scale, N)
            ubg[self.gidx["pw"]] = np.tile(model.ubh / model.h_scale, N)
        ubg[self.gidx["glo"]] = np.inf
        lbg[self.gidx["ghi"]] = -np.inf
        ubg[self.gidx["dlo"]] = np.inf
        lbg[self.gidx["dhi"]] = -np.inf
        self._lbg, self._ubg = lbg, ubg

    @staticmethod
    def _stage_function(model, nh: int) -> ca.Function:
        """SX function (x, u, p) -> (x_{k+1}, stage energy[, path rows]) of the model (STAGE_FUNCTION)."""
        x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", model.nu), ca.SX.sym("p", 3)
        outs = [model.step(x, u, p), model.stage_energy(x, u, p)]
        if nh:
            outs.append(ca.vertcat(model.path(x, u, p)))
        return ca.Function("ecocacc_ocp_stage", [x, u, p], outs)

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """The plan's inputs (N × nu, physical units) from a decision vector."""
        return np.stack([z[self.idx[k]] * self.model.u_scale[j] for j, k in enumerate(self.ukeys)], axis=-1)

    @property
    def solver(self):
        if self._solver is None:
            self._solver = self._nlpsol(*self._warm_args)
        return self._solver

    @property
    def solver_cold_retry(self):
        """The second cold start (COLD_RETRY_NOTE); None where the solver has no other strategy."""
        if self._solver_retry is None and self._retry_args is not None:
            self._solver_retry = self._nlpsol(*self._retry_args)
        return self._solver_retry

    def _nlpsol(self, name, nlp, warm, nx_list, nu_list, ng_list):
        spec = self.spec
        plugin, opts = solver_options(spec.solver, spec.max_iter, warm)
        if spec.jit:
            opts = {**opts, "jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}
        if plugin == "fatrop":
            opts = {**opts, "structure_detection": "manual", "N": self.N,
                    "nx": nx_list, "nu": nu_list, "ng": ng_list}
        self.plugin = plugin
        return ca.nlpsol(name, plugin, nlp, opts)

    # ------------------------------------------------------------------ guesses
    def initial_guess(self, v0: float, g: np.ndarray, vt: np.ndarray) -> np.ndarray:
        """Cold start: hold the present speed with the cruise input."""
        N, model = self.N, self.model
        z = np.zeros(self.nz)
        v = np.full(N + 1, v0)
        s = v0 * self.ts * np.arange(N + 1)
        u = model.cruise_input(np.full(N, v0), np.clip(g - s, self.spec.dmin_m, self.spec.dmax_m)[:-1])
        z[self.idx["v"]] = v / model.x_scale[0]
        z[self.idx["s"]] = s / model.x_scale[1]
        for j, key in enumerate(self.ukeys):
            z[self.idx[key]] = np.clip(u[:, j], model.lbu[j], model.ubu[j]) / model.u_scale[j]
        return z

    def shifted_guess(self, sol: Solution, v0: float, by: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A previous solution shifted by ``by`` samples (last sample repeated), re-referenced to now.

        Primal and dual values are shifted alike; positions are re-referenced so
        that the ego is at 0 now and continue at the last speed past the end.
        """
        by = int(min(max(by, 1), self.N))
        z = sol.z.copy()
        lx = sol.lam_x.copy()
        lg = sol.lam_g.copy()

        def shift(arr, ii):
            vals = arr[ii]
            arr[ii] = np.concatenate([vals[by:], np.repeat(vals[-1:], by)])

        for ii in self.idx.values():
            shift(z, ii)
            shift(lx, ii)
        for ii in self.gidx.values():
            if len(ii) > 1:
                shift(lg, ii)
        si, vi = self.idx["s"], self.idx["v"]
        xs = self.model.x_scale
        s_old = sol.z[si] * xs[1]
        v_last = sol.z[vi][-1] * xs[0]
        s_new = np.concatenate([s_old[by:], s_old[-1] + v_last * self.ts * np.arange(1, by + 1)])
        z[si] = (s_new - s_new[0]) / xs[1]
        z[vi[0]] = v0 / xs[0]
        return z, lx, lg

    # ------------------------------------------------------------------ solve
    def bounds(self, v0: float, g: np.ndarray, vt: np.ndarray):
        lbx, ubx = self._lbx, self._ubx
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        i0 = self.gidx["v0"][0]
        lbg[i0] = ubg[i0] = min(max(v0, 0.0), self.p.max_speed_mps) / self.model.x_scale[0]
        spec = self.spec
        lbg[self.gidx["glo"]] = spec.dmin_m - g[1:]
        ubg[self.gidx["ghi"]] = spec.dmax_m - g[1:]
        lbg[self.gidx["dlo"]] = vt[1:] - spec.dv_max_mps
        ubg[self.gidx["dhi"]] = vt[1:] + spec.dv_max_mps
        return lbx, ubx, lbg, ubg

    def _consistent_slacks(self, z: np.ndarray, g: np.ndarray, vt: np.ndarray) -> np.ndarray:
        """Start every slack at (a little above) the constraint violation of the guess.

        The guess then satisfies the softened constraints, which spares interior-point
        solvers a long feasibility phase when the forecast changed (e.g. the target brakes).
        """
        spec, ii = self.spec, self.idx
        xs = self.model.x_scale
        gap = g[1:] - z[ii["s"][1:]] * xs[1]
        dv = vt[1:] - z[ii["v"][1:]] * xs[0]
        need_g = np.maximum(spec.dmin_m - gap, gap - spec.dmax_m)
        need_v = np.abs(dv) - spec.dv_max_mps
        z = z.copy()
        z[ii["sg"]] = np.where(need_g > 0, need_g + 1e-3, np.maximum(z[ii["sg"]], 0.0))
        z[ii["sv"]] = np.where(need_v > 0, need_v + 1e-3, np.maximum(z[ii["sv"]], 0.0))
        return z

    def solve(self, v0: float, g: np.ndarray, vt: np.ndarray,
              guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, cold_retry: bool = False) -> Solution:
        """Solve for the present speed ``v0``, target positions ``g`` (relative to the ego) and speeds ``vt``;
        ``cold_retry``: a cold start with the retry's options (COLD_RETRY_NOTE, :attr:`solver_cold_retry`)."""
        g = np.asarray(g, dtype=float)
        vt = np.asarray(vt, dtype=float)
        if g.shape != (self.N + 1,) or vt.shape != (self.N + 1,):
            raise ValueError(f"forecast must have {self.N + 1} samples, got {g.shape} and {vt.shape}")
        lbx, ubx, lbg, ubg = self.bounds(v0, g, vt)
        if guess is None:
            z0, lx0, lg0 = self.initial_guess(v0, g, vt), np.zeros(self.nz), np.zeros(self.ng)
        else:
            z0, lx0, lg0 = guess
        z0 = self._consistent_slacks(np.clip(z0, lbx, ubx), g, vt)
        solver = self.solver if guess is not None else self.solver_cold_retry if cold_retry else self.solver_cold
        t0 = time.perf_counter()
        try:
            res = solver(x0=z0, p=np.concatenate([g, vt]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                         lam_x0=lx0, lam_g0=lg0)
        except RuntimeError as exc:  # CasADi refuses the call (e.g. NaN data): a failed solve, never a crash
            return self._failed(f"error: {str(exc).strip().splitlines()[-1][:120]}", time.perf_counter() - t0, z0)
        dt = time.perf_counter() - t0
        stats = solver.stats()
        z = np.asarray(res["x"]).ravel()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) and bool(np.all(np.isfinite(z)))
        if self.plugin == "ipopt" and status == "Solved_To_Acceptable_Level":
            success = bool(np.all(np.isfinite(z)))
        iters = int(stats.get("iter_count", 0))
        ii, xs = self.idx, self.model.x_scale
        speed = z[ii["v"]] * xs[0]
        u = self.inputs(z)
        torque, brake = self.model.commands(speed, u)
        return Solution(
            success=success, status=status, iterations=iters, solve_time_s=dt,
            cost_J=float(res["f"]) * COST_SCALE,
            speed_mps=speed, dist_m=z[ii["s"]] * xs[1],
            torque_Nm=torque, brake_N=brake, inputs=u,
            gap_slack_m=z[ii["sg"]], dv_slack_mps=z[ii["sv"]],
            z=z, lam_x=np.asarray(res["lam_x"]).ravel(), lam_g=np.asarray(res["lam_g"]).ravel(),
        )

    def _failed(self, status: str, dt: float, z: np.ndarray) -> Solution:
        ii, n, xs = self.idx, self.N, self.model.x_scale
        nan = np.full(n, np.nan)
        return Solution(False, status, 0, dt, np.nan, z[ii["v"]] * xs[0], z[ii["s"]] * xs[1],
                        nan.copy(), nan.copy(), np.zeros(n), np.zeros(n), z, np.zeros(self.nz), np.zeros(self.ng),
                        inputs=np.full((n, self.model.nu), np.nan))

    def multipliers_J(self, sol: Solution) -> dict[str, np.ndarray]:
        """Constraint multipliers in physical units (J/m for gap rows, J/(m/s) for Δv rows)."""
        lg = sol.lam_g * COST_SCALE
        return {"gap": np.abs(np.concatenate([lg[self.gidx["glo"]], lg[self.gidx["ghi"]]])),
                "dv": np.abs(np.concatenate([lg[self.gidx["dlo"]], lg[self.gidx["dhi"]]]))}
