"""Scenario entry of the Eco-CACC (``type: eco-cacc``) and its power-model choice.

No CasADi here: the registry imports this module at start-up.

Defaults the thesis does not give, and why (see also ``ecocacc/mpc/README.md``):

``dv_max_mps`` (δ of eq. 6.3) = 4 m/s
    Table II's own rationale for dmax = 20 m is that the ego must be able to
    pass from dmax to dmin (18 m) within the 10 s horizon. The gentlest
    relative-speed profile that does this (accelerate, then decelerate back
    to the target's speed) peaks at 2·18 m / 10 s = 3.6 m/s; δ must allow
    that, so 4 m/s (rounded up). A smaller δ would make dmax ↔ dmin
    transfers span more than one horizon.
``bk`` (eq. 6.9) = 1.355
    p1 prices the kinetic energy missing at the end of the horizon at what it
    costs to put back. By eq. 4.19 the marginal electric energy per joule of
    kinetic energy added on top of the cruise torque Tc at motor speed ω is
    b1 + 2·b2·Tc/ω; for the thesis car (no slipstream) that is 1.335 at
    22 m/s and within 0.01 of it from 15 to 25 m/s (Tc/ω has its minimum
    near 19 m/s). With exactly that value and both terminal costs the plan
    of §6.5 (22 m/s, 12 m) still slows slightly at its start, because
    eq. 6.17 prices a metre at 3AS² + B = 520 J/m while the model's own
    marginal cost of distance at 22 m/s is dP/dv = 572 J/m (6.17 leaves out
    the power model's b1 and b2); the closed loop then drifts back towards
    dmax. bk = 1.355 is the smallest value (found by bisection on the OCP) for
    which cruising at 22 m/s 12 m behind is an equilibrium of the closed
    loop, as the thesis reports; the thesis calls bk empirical. It must stay
    close to that: a surplus of speed at the end is credited at bk too, so a
    much larger bk makes plans speed up at the end of the horizon (bk = 1.6
    ends the §6.5 plan at 23.5 m/s and 4.8 m).
Exact-penalty weights
    1e6 J per metre of gap violation and 1e6 J per m/s of speed-difference
    violation, per sample. An L1 penalty is exact (its minimiser is the hard
    problem's whenever that is feasible) when its weight exceeds the largest
    Lagrange multiplier of the hard constraint. The multipliers were
    measured in closed loop over the whole HWFET and UDDS cycles (7650 and
    13690 solves, slack inactive, so they are the hard problem's): the
    largest were 4.5e4 J/m (HWFET) and 8.1e4 J/m (UDDS) for a gap row, and
    2.6e4 and 4.2e4 J/(m/s) for a Δv row (of the order of m·v: a 1 m/s
    speed change costs about m·v·b1 joules). 1e6 is 12× and 24× the largest;
    1e5 would not be exact on UDDS. Much larger weights slow IPOPT down on
    the infeasible steps (e.g. a target braking harder than forecast).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..params import Frozen
from ..power_models import POWER_MODEL_DESCRIPTION, PowerModelChoice

TERMINAL_COSTS = ("kinetic", "distance")
SOLVERS = ("rti", "ipopt", "fatrop", "sqp-ipqp")


class EcoCACCSpec(Frozen):
    """Scenario entry ``{type: eco-cacc, horizon_s: 10, terminal_costs: [kinetic, distance], ...}``."""

    type: Literal["eco-cacc"] = "eco-cacc"
    horizon_s: float = Field(10.0, gt=0, le=30.0, description="Prediction horizon N·Ts. Thesis Table II (10 s).")
    dmin_m: float = Field(2.0, gt=0, description="Minimum gap dmin, eq. 6.2. Thesis Table II (2 m).")
    dmax_m: float = Field(20.0, gt=0, description="Maximum gap dmax, eq. 6.2. Thesis Table II (20 m).")
    dv_max_mps: float = Field(
        4.0, gt=0,
        description="δ of eq. 6.3, bound on |target − ego speed|. Thesis: not given; 4 m/s, our choice "
        "(dmax→dmin in one horizon needs 3.6 m/s; module docstring).",
    )
    bk: float | None = Field(
        None, gt=1.0, le=3.0,
        description="bk of eq. 6.9 (> 1). Thesis: not given ('empiric'). None (default): derived from the "
        "controller's power model, the marginal battery energy per joule of kinetic energy added at a cruise "
        "at the target's terminal speed (ecocacc.controller_model.ControllerModel.kinetic_price); a number "
        "overrides it (the thesis-model runs of earlier versions used 1.355, module docstring).",
    )
    distance_price: Literal["model", "road-load"] = Field(
        "model",
        description="Price per metre of p2 (eq. 6.17 form c·(S − ΔsN)): model (default) = d/dv of the power "
        "model's cruise battery power at S/T, the same rule that gives the thesis's 3AS² + B from the road-load "
        "power; road-load = the thesis's 3AS² + B itself.",
    )
    terminal_costs: list[Literal["kinetic", "distance"]] = Field(
        default_factory=lambda: ["kinetic", "distance"],
        description="Terminal costs of §6.3-6.4: kinetic (p1, eq. 6.9), distance (p2, eq. 6.17). "
        "Thesis: both, in every simulation after §6.5.",
    )
    solver: Literal["rti", "ipopt", "fatrop", "sqp-ipqp"] = Field(
        "rti",
        description="NLP solver: rti (default: real-time iteration, one SQP step per sample on a stage-structured "
        "QP solved by HPIPM, IPOPT for the first step and as the fallback; "
        "ecocacc/mpc/rti.py), ipopt (full "
        "solve every step, robust), fatrop (structure-exploiting interior point), "
        "sqp-ipqp (CasADi sqpmethod, exact Hessian, no convexification, QPs by ipqp with sparse QR). "
        "sqp with qrqp is not offered: it broke down on this two-input problem (README).",
    )
    power_model: PowerModelChoice = Field("evaluator", description=POWER_MODEL_DESCRIPTION)
    gap_penalty_J_per_m: float = Field(
        1.0e6, gt=0,
        description="L1 exact-penalty weight on gap-constraint slack, per sample. Our choice: 12× the largest "
        "gap multiplier measured on HWFET/UDDS (module docstring).",
    )
    dv_penalty_J_per_mps: float = Field(
        1.0e6, gt=0,
        description="L1 exact-penalty weight on speed-difference slack, per sample (as gap_penalty_J_per_m).",
    )
    jit: bool = Field(
        False,
        description="Compile the NLP's functions to C with the system compiler (CasADi JIT, gcc -O1) when the "
        "controller is built: adds seconds of build time, cuts function-evaluation time per iteration.",
    )
    max_iter: int = Field(
        300, ge=1, le=3000,
        description="Iteration limit per solve (our choice; warm solves need 3-30, but the IPOPT solves that "
        "replace a rejected RTI step sit at the coasting kink of the evaluator power model and needed up to 96 "
        "from the shifted RTI plan and 255 from a cold start (highway3 69.3 s, highway2 121.9 s); with 100, 9 "
        "highway3 steps fell back). A solve that hits it is a failed solve and falls back.",
    )
    rti_tol_pr: float = Field(
        1e-3, gt=0,
        description="RTI KKT check: largest constraint violation (scaled rows: speed/25 m/s, distance/250 m, "
        "power/Pmax, gap in m, Δv in m/s) after the step above which the step is rejected and IPOPT solves. "
        "Our choice: accepted RTI steps on highway1/udds stay below 1e-6; a failed QP gives NaN or O(1).",
    )
    rti_tol_du: float = Field(
        1.0, gt=0,
        description="RTI KKT check: largest stationarity residual |∇f + Jᵀλ + λx| (cost in units of 10 kJ per "
        "scaled variable) after the step above which IPOPT solves instead. Our choice (see rti_tol_pr).",
    )
    slack_tol: float = Field(
        1e-3, gt=0,
        description="Slack (m or m/s) above which a converged step counts as infeasible-handled (our choice, "
        "an order above the solver's constraint tolerance).",
    )

    @model_validator(mode="after")
    def _check(self):
        if not self.dmax_m > self.dmin_m:
            raise ValueError(f"dmax_m ({self.dmax_m}) must be greater than dmin_m ({self.dmin_m})")
        if len(set(self.terminal_costs)) != len(self.terminal_costs):
            raise ValueError(f"terminal_costs lists a cost twice: {self.terminal_costs}")
        return self
