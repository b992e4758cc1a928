"""Scenario files: YAML schema, defaults and validation with clear messages.

Every error raised here is an :class:`~ecocacc.errors.InputError` that names
the file, the dotted key path, the bad value and what would be accepted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError, Problem, from_validation, short
from .params import Frozen, ParameterError, VehiclePreset, vehicle_from_spec
from .registry import CONTROLLER_TYPES
from .plausibility import check_speeds, check_vehicle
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
    ts_s: float = Field(0.1, ge=0.01, le=1.0, description="Sample time. Thesis Table II (0.1 s). At least 0.01 s (our choice: a 10 s MPC horizon then has 1000 steps; finer steps only make the NLPs huge).")
    forecast: ForecastSpec = ForecastSpec()
    baseline: str
    controllers: dict[str, dict[str, Any]] = Field(min_length=1)
    evaluator: dict[str, Any] = Field(
        default_factory=dict,
        description="Overrides of the backward evaluator's parameters, {block: {field: value}} "
        "(ecocacc.qss.params.QSSParams; blocks vehicle, transmission, motor, auxiliary, battery, climate), "
        "ambient_C (default 23 °C) and preset (an evaluator preset file from `ecocacc calibrate`, relative "
        "to the scenario file, applied before the other keys).",
    )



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
    problem = getattr(exc, "problem", None) or (str(exc).splitlines() or ["invalid YAML"])[0]
    return InputError(path, where, Problem(short(problem, 120, quote=False)), "valid YAML (check indentation, colons and quotes)")


def _from_validation(path: str, exc: ValidationError, prefix: str = "") -> InputError:
    return from_validation(exc, path, prefix)


MAX_YAML_BYTES = 1_000_000
"""Our choice: a scenario is a few kB; anything above 1 MB is not one."""
MAX_YAML_ALIASES = 20
"""Our choice: a few anchors/aliases are handy, more is an alias bomb (billions of nodes from 1 kB)."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and more than MAX_YAML_ALIASES aliases."""

    def __init__(self, stream, file_name: str):
        super().__init__(stream)
        self.file_name = file_name
        self.alias_count = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self.alias_count += 1
            if self.alias_count > MAX_YAML_ALIASES:
                mark = self.peek_event().start_mark
                raise InputError(self.file_name, f"line {mark.line + 1}", Problem(f"more than {MAX_YAML_ALIASES} YAML aliases (*name)"),
                                 f"at most {MAX_YAML_ALIASES} aliases; write the values out")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                raise InputError(self.file_name, f"line {key_node.start_mark.line + 1}", Problem("a mapping key that is a list or mapping"),
                                 "plain keys (names)") from None
            if key in seen:
                raise InputError(self.file_name, f"line {key_node.start_mark.line + 1}", Problem(f"duplicate key {short(key, 60)} "
                                 f"(first on line {seen[key] + 1})"), "each key once per mapping (YAML would silently keep the last)")
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


def _strict_yaml(text: str, name: str):
    loader = _StrictLoader(text, name)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "the path of an existing scenario YAML file")
    if not path.is_file():
        raise InputError(name, None, Problem("not a regular file"), "the path of a scenario YAML file")
    size = path.stat().st_size
    if size > MAX_YAML_BYTES:
        raise InputError(name, None, Problem(f"is {size / 1e6:.1f} MB"), f"a scenario file up to {MAX_YAML_BYTES / 1e6:g} MB")
    try:
        data = _strict_yaml(path.read_text(), name)
    except yaml.YAMLError as exc:
        raise _yaml_error(name, exc) from None
    except UnicodeDecodeError:
        raise InputError(name, None, Problem("binary file"), "a UTF-8 YAML text file") from None
    except RecursionError:
        raise InputError(name, None, Problem("nested too deeply"), "a scenario YAML file as the README describes") from None
    if data is None:
        raise InputError(name, None, Problem("empty file"), "a YAML mapping with name, target, baseline and controllers")
    if not isinstance(data, dict):
        raise InputError(name, "(top level)", Problem(f"is a {type(data).__name__}"), "a YAML mapping with name, target, baseline and controllers")
    return data


def parse_controller(path: str, name: str, raw: Any):
    key = f"controllers.{name}"
    if not isinstance(raw, dict):
        raise InputError(path, key, raw, "a mapping with a 'type' key")
    typ = raw.get("type")
    if "type" not in raw:
        raise InputError(path, f"{key}.type", Problem("missing key"), f"one of: {', '.join(sorted(CONTROLLER_TYPES))}")
    if not isinstance(typ, str) or typ not in CONTROLLER_TYPES:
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
    if spec.baseline not in spec.controllers:
        raise InputError(name, "baseline", spec.baseline,
                         f"one of the scenario's controllers: {short(', '.join(map(str, spec.controllers)), 200, quote=False)}")
    try:
        preset = vehicle_from_spec(spec.vehicle)
    except ParameterError as exc:
        raise InputError(name, exc.key, exc.value, exc.accepted) from None
    from .qss.params import qss_params_for
    from .qss.presets import apply_preset_file, split_preset

    preset_file, evaluator_over = split_preset(spec.evaluator, path.parent, name)
    qss_params = qss_params_for(preset)
    if preset_file is not None:
        qss_params = apply_preset_file(qss_params, preset_file)
    try:
        qss_params = qss_params.with_overrides(evaluator_over, "evaluator")
    except ParameterError as exc:
        raise InputError(name, exc.key, exc.value, exc.accepted) from None
    controllers = {cname: parse_controller(name, cname, craw) for cname, craw in spec.controllers.items()}
    trace_path = (path.parent / spec.target.trace)
    if not trace_path.exists():
        raise InputError(name, "target.trace", spec.target.trace, f"an existing trace file (looked for {trace_path})")
    trace = load_trace(trace_path, spec.ts_s, spec.target.window_s, scenario_file=name)
    check_vehicle(preset.vehicle, name)
    check_speeds(preset.vehicle, float(trace.speed_mps.max()), spec.ego.initial_speed_mps, name,
                 trace_name=str(trace_path))
    return Scenario(spec, path, preset, controllers, trace, raw, qss_params)
