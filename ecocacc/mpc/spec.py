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
    measured on the whole HWFET cycle in closed loop (7650 solves, slack
    inactive, so they are the hard problem's): the largest was 4.6e4 J/m for
    a gap row (99th percentile 6.9e3) and 2.6e4 J/(m/s) for a Δv row
    (99th percentile 1.7e4; of the order of m·v: a 1 m/s speed change costs
    about m·v·b1 joules). 1e6 is 21× and 39× those; 1e5 would leave only a
    factor 2 on the gap rows. Much larger weights slow IPOPT down on the
    infeasible steps (e.g. a target braking harder than forecast).
"""

from __future__ import annotations

from typing import Literal, Union

from pydantic import Field, model_validator

from ..errors import InputError
from ..params import Frozen, PowerModelParams, VehiclePreset

TERMINAL_COSTS = ("kinetic", "distance")
SOLVERS = ("ipopt", "fatrop", "sqp-ipqp")


class PowerModelCoefficients(Frozen):
    """Eq. 4.18 coefficients given in the scenario (missing ones: 0, i.e. eq. 4.19 for b1p, b0, b0p)."""

    b1: float = Field(gt=0, description="Eq. 4.18 b1 (-).")
    b2: float = Field(ge=0, description="Eq. 4.18 b2, W/(N·m)².")
    b1p: float = Field(0.0, description="Eq. 4.18 b1', W/(N·m).")
    b0: float = Field(0.0, description="Eq. 4.18 b0, W·s/rad.")
    b0p: float = Field(0.0, description="Eq. 4.18 b0', W.")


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
    bk: float = Field(
        1.355, gt=1.0, le=3.0,
        description="bk of eq. 6.9 (> 1). Thesis: not given ('empiric'); 1.355, our choice: the marginal "
        "electric cost of kinetic energy at cruise, b1 + 2·b2·Tc/ω = 1.335, raised to the smallest value that "
        "makes the §6.5 cruise a closed-loop equilibrium (module docstring).",
    )
    terminal_costs: list[Literal["kinetic", "distance"]] = Field(
        default_factory=lambda: ["kinetic", "distance"],
        description="Terminal costs of §6.3-6.4: kinetic (p1, eq. 6.9), distance (p2, eq. 6.17). "
        "Thesis: both, in every simulation after §6.5.",
    )
    solver: Literal["ipopt", "fatrop", "sqp-ipqp"] = Field(
        "ipopt",
        description="NLP solver: ipopt (default, robust), fatrop (structure-exploiting interior point), "
        "sqp-ipqp (CasADi sqpmethod, exact Hessian, no convexification, QPs by ipqp with sparse QR). "
        "sqp with qrqp is not offered: it broke down on this two-input problem (README).",
    )
    power_model: Union[Literal["thesis", "fitted"], PowerModelCoefficients] = Field(
        "thesis",
        description="Controller power model: thesis (the vehicle preset's PowerModelParams), fitted "
        "(ecocacc.qss.fit.fitted_power_model), or a mapping {b1, b2, b1p, b0, b0p}.",
    )
    gap_penalty_J_per_m: float = Field(
        1.0e6, gt=0,
        description="L1 exact-penalty weight on gap-constraint slack, per sample. Our choice: 21× the largest "
        "gap multiplier measured on HWFET (module docstring).",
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
        100, ge=1, le=3000,
        description="Iteration limit per solve (our choice; converged solves need 3-30). A solve that hits it "
        "is a failed solve and falls back.",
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


def resolve_power_model(spec: EcoCACCSpec, preset: VehiclePreset, file: str | None = None,
                        key: str = "power_model") -> PowerModelParams:
    """The controller's power model named by ``spec.power_model``.

    ``fitted`` is a hook for the evaluator-fitted model: it is accepted only
    when ``ecocacc.qss.fit.fitted_power_model(preset)`` exists (it returns a
    :class:`PowerModelParams`); otherwise a clean InputError.
    """
    choice = spec.power_model
    if choice == "thesis":
        return preset.power_model
    if choice == "fitted":
        try:
            from ..qss.fit import fitted_power_model  # type: ignore[attr-defined]
        except ImportError:
            raise InputError(file, key, "fitted", "thesis or a mapping {b1, b2, b1p, b0, b0p}: the fitted "
                             "power model (ecocacc.qss.fit.fitted_power_model) is not available in this build") from None
        pm = fitted_power_model(preset)
        if not isinstance(pm, PowerModelParams):
            raise InputError(file, key, "fitted", "fitted_power_model must return PowerModelParams")
        return pm
    return PowerModelParams(**choice.model_dump(), source="scenario power_model coefficients")
