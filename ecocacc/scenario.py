"""Scenario files: YAML schema, defaults and validation with clear messages.

Every error raised here is an :class:`~ecocacc.errors.InputError` that names
the file, the dotted key path, the bad value and what would be accepted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError, Problem
from .params import Frozen, ParameterError, VehiclePreset, vehicle_from_spec
from .registry import CONTROLLER_TYPES
from .traces import TargetTrace, load_trace


class TargetSpec(Frozen):
    trace: str = Field(description="Trace file (CSV/Parquet, t_s & speed_mps), relative to the YAML file.")
    window_s: tuple[float, float] | None = Field(None, description="Keep [t0, t1] s of the trace; time re-zeroed.")
    initial_gap_m: float = Field(12.0, gt=0, description="Gap at t = 0. Thesis Table II (12 m).")

    @field_validator("window_s")
    @classmethod
    def _window_order(cls, w):
        if w is not None and not (w[0] >= 0 and w[1] > w[0]):
            raise ValueError("needs 0 ≤ t0 < t1")
        return w


class EgoSpec(Frozen):
    initial_speed_mps: float | None = Field(None, ge=0, description="Ego speed at t = 0; null: the target's.")


class ForecastSpec(Frozen):
    """What the V2V link tells the controllers about the target (ecocacc/forecast.py has the models)."""

    type: Literal["perfect", "constant-speed", "constant-acceleration", "sinusoid"] = Field(
        "perfect", description="Forecast model: the target's own plan (perfect), or an extrapolation of its "
        "messages at constant speed, constant acceleration, or as a fitted sinusoid (thesis §7.3.3).")
    delay_s: float = Field(0.0, ge=0, le=10.0, description="V2V latency, a multiple of ts_s. Our choice: 0 (none).")
    dropout_prob: float = Field(0.0, ge=0, lt=1.0, description="Probability that a message (or a burst) is lost; "
                                "the last received one is held and extrapolated. Our choice: 0 (none).")
    dropout_burst_s: float | None = Field(None, gt=0, description="Losses come in bursts of this length (a "
                                          "multiple of ts_s); null: each message independently.")
    noise_std_mps: float = Field(0.0, ge=0, le=10.0, description="Std of Gaussian noise on each transmitted "
                                 "speed (one draw per message). Our choice: 0 (none).")
    horizon_s: float | None = Field(None, gt=0, description="Length of the transmitted forecast from the "
                                    "message time; beyond it the last forecast speed is held. null: unlimited.")
    fit_window_s: float | None = Field(None, gt=0, description="Past messages fitted by constant-acceleration "
                                       "(default 1 s) and sinusoid (default 30 s); our choice, forecast.py.")
    seed: int = Field(0, ge=0, description="Seed of the noise and dropout draws (reproducible runs).")


class ScenarioSpec(BaseModel):
    """The validated content of a scenario file (controllers still raw)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    description: str = ""
    target: TargetSpec
    ego: EgoSpec = EgoSpec()
    vehicle: str | dict[str, Any] = "thesis"
    ts_s: float = Field(0.1, gt=0, le=1.0, description="Sample time. Thesis Table II (0.1 s).")
    forecast: ForecastSpec = ForecastSpec()
    baseline: str
    controllers: dict[str, dict[str, Any]] = Field(min_length=1)
    evaluator: dict[str, Any] = Field(
        default_factory=dict,
        description="Overrides of the backward evaluator's parameters, {block: {field: value}} "
        "(ecocacc.qss.params.QSSParams; blocks vehicle, transmission, motor, auxiliary, battery).",
    )

    @model_validator(mode="after")
    def _baseline_known(self):
        if self.baseline not in self.controllers:
            raise ValueError(f"baseline {self.baseline!r} is not one of the controllers ({', '.join(self.controllers)})")
        return self


class Scenario:
    """A loaded scenario: validated spec, vehicle, controller specs and the target trace."""

    def __init__(self, spec: ScenarioSpec, path: Path, preset: VehiclePreset,
                 controllers: dict[str, Any], trace: TargetTrace, raw: dict[str, Any],
                 qss_params: Any = None):
        self.qss_params = qss_params
        """The evaluator's parameters (ecocacc.qss.params.QSSParams) for this scenario."""
        self.spec = spec
        self.path = path
        self.preset = preset
        self.controllers = controllers
        self.trace = trace
        self.raw = raw

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def ts_s(self) -> float:
        return self.spec.ts_s

    @property
    def baseline(self) -> str:
        return self.spec.baseline


def _yaml_error(path: str, exc: yaml.YAMLError) -> InputError:
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "YAML"
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return InputError(path, where, problem, "valid YAML (check indentation, colons and quotes)")


def _from_validation(path: str, exc: ValidationError, prefix: str = "") -> InputError:
    err = exc.errors()[0]
    loc = [str(p) for p in err.get("loc", ())]
    # pydantic adds the union member name for `str | dict` fields; drop it.
    loc = [p for p in loc if p not in ("str", "dict[str,any]", "function-after[_window_order(), nullable[tuple[float, float]]]")]
    key = ".".join(([prefix] if prefix else []) + loc) or "(top level)"
    value = err.get("input")
    typ = err.get("type", "")
    msg = err.get("msg", "invalid")
    if typ == "extra_forbidden":
        value = Problem("unknown key")
        msg = "only the keys this section defines (check the spelling; see README or --help)"
    elif typ == "missing":
        value = Problem("missing key")
        msg = "a value for this required key"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    return InputError(path, key, value, msg)


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "the path of an existing scenario YAML file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise _yaml_error(name, exc) from None
    except UnicodeDecodeError:
        raise InputError(name, None, Problem("binary file"), "a UTF-8 YAML text file") from None
    if data is None:
        raise InputError(name, None, Problem("empty file"), "a YAML mapping with name, target, baseline and controllers")
    if not isinstance(data, dict):
        raise InputError(name, "(top level)", type(data).__name__, "a YAML mapping with name, target, baseline and controllers")
    return data


def parse_controller(path: str, name: str, raw: Any):
    key = f"controllers.{name}"
    if not isinstance(raw, dict):
        raise InputError(path, key, raw, "a mapping with a 'type' key")
    typ = raw.get("type")
    if typ not in CONTROLLER_TYPES:
        raise InputError(path, f"{key}.type", typ, f"one of: {', '.join(sorted(CONTROLLER_TYPES))}")
    spec_cls, _ = CONTROLLER_TYPES[typ]
    try:
        return spec_cls.model_validate(raw)
    except ValidationError as exc:
        raise _from_validation(path, exc, key) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and resolve a scenario file; InputError on any problem."""
    path = Path(path)
    name = str(path)
    raw = read_yaml(path)
    if "problem" in raw and "controllers" not in raw:
        raise InputError(name, "problem", Problem("an offline benchmark config"),
                         f"a closed-loop scenario (with target and controllers); run this one with `ecocacc offline {name}`")
    try:
        spec = ScenarioSpec.model_validate(raw)
    except ValidationError as exc:
        raise _from_validation(name, exc) from None
    try:
        preset = vehicle_from_spec(spec.vehicle)
    except ParameterError as exc:
        raise InputError(name, exc.key, exc.value, exc.accepted) from None
    from .qss.params import qss_params_for

    try:
        qss_params = qss_params_for(preset).with_overrides(spec.evaluator, "evaluator")
    except ParameterError as exc:
        raise InputError(name, exc.key, exc.value, exc.accepted) from None
    controllers = {cname: parse_controller(name, cname, craw) for cname, craw in spec.controllers.items()}
    trace_path = (path.parent / spec.target.trace)
    if not trace_path.exists():
        raise InputError(name, "target.trace", spec.target.trace, f"an existing trace file (looked for {trace_path})")
    trace = load_trace(trace_path, spec.ts_s, spec.target.window_s)
    return Scenario(spec, path, preset, controllers, trace, raw, qss_params)
