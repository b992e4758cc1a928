"""The offline benchmark problem (thesis chapter 5) and its YAML schema.

One problem, three solvers (:mod:`.pmp`, :mod:`.dp`, :mod:`.nlp`). The
problem: drive the ego car alone (no target, no slipstream) from
``(s, v) = (0, v0)`` to ``(distance, vf)`` in exactly ``duration`` seconds
with least motor electric energy::

    m dv/dt = Tm·gr·η^sign(Tm)/rw − cr·m·g − Fb [− ½ρ·Af·cd0·v²]      (5.11)
    ds/dt   = v
    J = ∫ (b1·Tm·ω + b2·Tm² [+ b1'·Tm + b0·ω + b0']) dt,  ω = v·gr/rw   (4.18/4.19)
    |Tm| ≤ Tmax,  0 ≤ Fb ≤ Fb,max,  v ≥ 0

The thesis puts the transmission efficiency η in the dynamics here (eq.
5.11) and uses the same b1, b2. The air-drag term (bracketed) is off in the
benchmark because the analytical (Pontryagin) solution needs that; the NLP
also solves the problem with it switched on. The motor's power limit is not
part of the chapter 5 problem (its speeds stay far below the 25.7 m/s base
speed of the thesis motor); the solvers report the largest T·ω so that a
config which would violate it is visible.

Every number is a key of the YAML file; the schema is strict (unknown keys
and bad values raise :class:`~ecocacc.errors.InputError` naming the file,
the key, the value and what is accepted).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import InputError
from ..params import Frozen, ParameterError, PowerModelParams, VehicleParams, vehicle_from_spec
from ..scenario import _from_validation, read_yaml
from ..vehicle import rolling_resistance_N, traction_force_N


class ProblemSpec(Frozen):
    """Boundary conditions and model switches of the benchmark."""

    distance_m: float = Field(200.0, gt=0, description="Final position sf. Thesis ch. 5 (200 m).")
    duration_s: float = Field(24.0, gt=0, description="Final time tf. Thesis ch. 5 (24 s).")
    initial_speed_mps: float = Field(0.0, ge=0, description="v(0). Thesis ch. 5 (rest).")
    final_speed_mps: float = Field(0.0, ge=0, description="v(tf). Thesis ch. 5 (rest).")
    rolling_resistance: bool = Field(True, description="Include cr·m·g. Thesis eq. 5.13 (h0 = cr·g).")
    air_drag: bool = Field(
        False, description="Include ½ρ·Af·cd0·v². Thesis ch. 5: neglected (the analytical solution needs that)."
    )


class PmpSpec(Frozen):
    tolerance: float = Field(1e-10, gt=0, lt=1e-3, description="Root-finding tolerance on the scaled costates (our choice).")
    max_phases: int = Field(40, ge=6, le=1000, description="Guard against a run-away phase sequence (our choice).")


class DpGrid(Frozen):
    speed_points: int = Field(ge=5, le=5000, description="Speed grid points on [0, speed_max_mps].")
    position_points: int = Field(ge=5, le=20000, description="Position grid points on [0, distance_m].")
    accel_points: int = Field(ge=3, le=2000, description="Control (acceleration) grid points.")
    time_step_s: float = Field(gt=0, le=5.0, description="DP stage length.")


class DpSpec(Frozen):
    speed_max_mps: float = Field(
        16.0, gt=0, description="Top of the speed grid (our choice: above the ~12.5 m/s peak of the benchmark)."
    )
    grid: DpGrid = Field(
        DpGrid(speed_points=121, position_points=401, accel_points=61, time_step_s=0.25),
        description="Default grid: within 1 % of the Pontryagin cost in well under a minute on 2 cores "
        "(measured, see benchmarks/bench_offline.py).",
    )
    compare_grids: tuple[DpGrid, ...] = Field(
        (), description="Extra grids to solve and report (time and cost), e.g. a coarse one."
    )
    terminal_penalty_per_m: float = Field(
        1e5, gt=0, description="J/m (and J per m/s) on the terminal-state error (our choice: far above the ~1e3 J/m "
        "marginal cost of distance, so the DP lands on the target within its grid).",
    )


class NlpSpec(Frozen):
    intervals: int = Field(480, ge=10, le=200_000, description="Time intervals (piecewise-constant inputs). Our choice: 0.05 s.")
    drag_variant: bool = Field(True, description="Also solve with air drag switched on (what Pontryagin cannot).")
    linear_solver: str = Field("mumps", description="IPOPT linear solver (mumps is always available; ma27 needs HSL).")
    max_iter: int = Field(3000, ge=10, description="IPOPT iteration limit.")
    tolerance: float = Field(1e-9, gt=0, lt=1e-2, description="IPOPT tol.")


class OfflineSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    description: str = ""
    vehicle: str | dict[str, Any] = "thesis"
    problem: ProblemSpec = ProblemSpec()
    pmp: PmpSpec = PmpSpec()
    dp: DpSpec = DpSpec()
    nlp: NlpSpec = NlpSpec()
    methods: tuple[Literal["pmp", "dp", "nlp"], ...] = Field(("pmp", "dp", "nlp"), description="Which solvers to run.")


@dataclass(frozen=True)
class OfflineProblem:
    """The resolved problem: vehicle, power model, boundary conditions."""

    vehicle: VehicleParams
    power: PowerModelParams
    spec: ProblemSpec
    air_drag: bool

    @property
    def eta(self) -> float:
        return self.vehicle.transmission_efficiency

    @property
    def torque_max_Nm(self) -> float:
        return self.vehicle.motor_torque_max_Nm

    @property
    def torque_min_Nm(self) -> float:
        return -self.vehicle.motor_torque_max_Nm

    @property
    def k_radpm(self) -> float:
        """ω/v = gr/rw (rad per metre)."""
        return self.vehicle.gear_ratio / self.vehicle.wheel_radius_m

    @property
    def h1(self) -> float:
        """Acceleration per newton-metre of torque without losses, gr/(rw·m) (eq. 5.12)."""
        return float(traction_force_N(1.0, self.vehicle)) / self.vehicle.mass_kg

    @property
    def h0(self) -> float:
        """Rolling-resistance deceleration cr·g (eq. 5.13), 0 when switched off."""
        return float(rolling_resistance_N(self.vehicle)) / self.vehicle.mass_kg if self.spec.rolling_resistance else 0.0

    @property
    def w_max(self) -> float:
        """Largest brake deceleration Fb,max/m (eq. 5.20)."""
        return self.vehicle.brake_force_max_N / self.vehicle.mass_kg

    def with_air_drag(self, on: bool = True) -> "OfflineProblem":
        return OfflineProblem(self.vehicle, self.power, self.spec, on)


@dataclass(frozen=True)
class OfflineConfig:
    spec: OfflineSpec
    problem: OfflineProblem
    path: Path | None = None


def config_from_dict(raw: dict[str, Any], name: str = "<config>") -> OfflineConfig:
    try:
        spec = OfflineSpec.model_validate(raw)
    except ValidationError as exc:
        raise _from_validation(name, exc) from None
    try:
        preset = vehicle_from_spec(spec.vehicle)
    except ParameterError as exc:
        raise InputError(name, exc.key, exc.value, exc.accepted) from None
    if preset.power_model.b2 <= 0:
        raise InputError(name, "vehicle.power_model.b2", preset.power_model.b2,
                         "b2 > 0 (the Pontryagin law divides by it)")
    return OfflineConfig(spec, OfflineProblem(preset.vehicle, preset.power_model, spec.problem, spec.problem.air_drag))


def load_config(path: str | Path) -> OfflineConfig:
    """Read and validate an offline-benchmark YAML file; InputError on any problem."""
    path = Path(path)
    raw = read_yaml(path)
    cfg = config_from_dict(raw, str(path))
    return OfflineConfig(cfg.spec, cfg.problem, path)
