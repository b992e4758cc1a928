"""Parameter objects and presets.

Every parameter object is a frozen pydantic model: it is validated where it is
built (a bad value raises :class:`ParameterError` naming the field path, the
value and the accepted range) and cannot be changed afterwards. Every default
states its source in the field description.

Presets:

``thesis``
    The vehicle of the source thesis (Table I) with its 60 kW / 700 Nm
    wheel-equivalent motor (gear ratio 1, see DESIGN §5).
``bmw-i3``
    A 2016 BMW i3 (94 Ah) from the published facts collected in
    ``shared/data/argonne-bmw-i3/README.md``.
"""

from __future__ import annotations

from typing import Any, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import InputError, from_validation


class ParameterError(InputError):
    """A parameter is out of range: an :class:`InputError` with no file yet. ``key`` is the dotted field path."""

    def __init__(self, key: str, value: Any, accepted: str):
        super().__init__(None, key, value, accepted)


class Frozen(BaseModel):
    """Base for parameter objects: frozen, no unknown fields."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def replace(self, **changes: Any):
        """A validated copy with ``changes`` applied."""
        return build(type(self), {**self.model_dump(), **changes})


def describe_pydantic_error(exc: ValidationError, prefix: str = "") -> ParameterError:
    """The first error of a pydantic ValidationError as a ParameterError (via :func:`ecocacc.errors.from_validation`)."""
    e = from_validation(exc, None, prefix)
    return ParameterError(e.key or "(root)", e.value, e.accepted)


def build(cls: type[Frozen], data: Mapping[str, Any], prefix: str = ""):
    """Build ``cls`` from ``data``; raise ParameterError naming the field."""
    try:
        return cls.model_validate(dict(data))
    except ValidationError as exc:
        raise describe_pydantic_error(exc, prefix) from None


class VehicleParams(Frozen):
    """Longitudinal vehicle, drag-reduction and motor-envelope parameters."""

    name: str = Field("thesis", description="Preset name, for reports.")
    mass_kg: float = Field(1200.0, gt=0, description="Total mass m. Thesis Table I.")
    frontal_area_m2: float = Field(2.0, gt=0, description="Frontal area Af. Thesis Table I.")
    wheel_radius_m: float = Field(0.3, gt=0, description="Wheel radius rw. Thesis Table I.")
    cd0: float = Field(0.22, gt=0, description="Nominal drag coefficient cd0. Thesis Table I.")
    cr: float = Field(0.008, ge=0, description="Rolling-resistance coefficient. Thesis Table I.")
    air_density_kgpm3: float = Field(1.22, gt=0, description="Air density rho. Thesis Table I.")
    gravity_mps2: float = Field(9.81, gt=0, description="Gravity g. Thesis Table I.")
    cd1_m: float = Field(
        4.144, ge=0,
        description="Drag reduction cd1 of eq. 4.8 (BEV platoon Eco-CACC study, 2019; DESIGN §5). "
        "0 switches the slipstream off.",
    )
    cd2_m: float = Field(7.538, gt=0, description="Drag reduction cd2 of eq. 4.8 (as cd1).")
    gear_ratio: float = Field(
        1.0, gt=0,
        description="Overall ratio motor/wheel. Thesis: never stated; gr = 1 (torque at the wheel) "
        "is the only reading consistent with its 700 Nm limit (DESIGN §5).",
    )
    motor_power_max_W: float = Field(60_000.0, gt=0, description="Motor peak power. Thesis §4.2 (60 kW).")
    motor_torque_max_Nm: float = Field(700.0, gt=0, description="Motor peak torque. Thesis ch. 5 (700 Nm).")
    motor_speed_max_radps: float = Field(
        150.0, gt=0,
        description="Motor speed limit. Thesis: not given; 150 rad/s = 45 m/s (162 km/h) at gr = 1, "
        "our choice, above any bundled trace.",
    )
    brake_force_max_N: float = Field(
        6000.0, gt=0,
        description="Friction brake force limit. Thesis: not given; 6000 N as in the chapter 5 "
        "benchmark (DESIGN §5).",
    )
    transmission_efficiency: float = Field(
        0.9, gt=0, le=1,
        description="Transmission efficiency eta. Thesis §4.2 (0.9); used where the model "
        "carries it explicitly (offline eq. 5.11, evaluator).",
    )

    @property
    def base_speed_radps(self) -> float:
        """Motor speed where the constant-torque region ends (P = T·ω)."""
        return self.motor_power_max_W / self.motor_torque_max_Nm

    @property
    def max_speed_mps(self) -> float:
        """Vehicle speed at the motor speed limit."""
        return self.motor_speed_max_radps * self.wheel_radius_m / self.gear_ratio


class PowerModelParams(Frozen):
    """Controller power model, eq. 4.18: Pm = b1·T·ω + b2·T² + b1p·T + b0·ω + b0p.

    With b1p = b0 = b0p = 0 it is eq. 4.19. Defaults: the thesis's fit (eqs.
    4.20-4.21), 95 % intervals b1 (0.981, 1.03), b2 (0.165, 0.21).
    """

    b1: float = Field(1.005, gt=0, description="Thesis eq. 4.20.")
    b2: float = Field(0.18, ge=0, description="Thesis eq. 4.21, W/(N·m)².")
    b1p: float = Field(0.0, description="Eq. 4.18 term b1'·T (W/(N·m)); 0 for eq. 4.19.")
    b0: float = Field(0.0, description="Eq. 4.18 term b0·ω (W·s/rad); 0 for eq. 4.19.")
    b0p: float = Field(0.0, description="Eq. 4.18 constant b0' (W); 0 for eq. 4.19.")
    source: str = Field("thesis eqs. 4.20-4.21", description="Where the coefficients came from.")


class VehiclePreset(Frozen):
    """A vehicle with its controller power model and the name of its evaluator parameters.

    The one preset registry is :data:`PRESETS` here: each entry gives the vehicle, its eq.
    4.18/4.19 power model and (``evaluator``) the key of its evaluator parameters in
    ``ecocacc.qss.params.QSS_PRESETS`` (battery, motor map, auxiliaries, regeneration), so the
    three always travel together. A custom vehicle names the preset it is based on and takes
    that preset's evaluator parameters explicitly; it never inherits another car's battery or
    map by falling through a name lookup.
    """

    vehicle: VehicleParams
    power_model: PowerModelParams
    evaluator: str | None = Field(
        None,
        description="Key of this vehicle's evaluator parameters in ecocacc.qss.params.QSS_PRESETS; set by "
        "the preset registry (a custom vehicle: its base preset's). None: the vehicle's name must be a preset.",
    )


def _thesis() -> VehiclePreset:
    return VehiclePreset(vehicle=VehicleParams(), power_model=PowerModelParams(), evaluator="thesis")


def _bmw_i3() -> VehiclePreset:
    # Facts from shared/data/argonne-bmw-i3/README.md (published data for a
    # 2016 BMW i3 94 Ah, test mass about 1443 kg incl. driver and equipment).
    vehicle = VehicleParams(
        name="bmw-i3",
        mass_kg=1443.0,
        frontal_area_m2=2.38,
        wheel_radius_m=0.3498,
        cd0=0.29,
        cr=0.0064,
        gear_ratio=9.665,
        motor_power_max_W=125_000.0,
        motor_torque_max_Nm=250.0,
        motor_speed_max_radps=11_400 * 2 * 3.141592653589793 / 60,
        # ~0.8 g on a 1443 kg car: a typical passenger-car service brake
        # (our estimate; the data sheet gives none).
        brake_force_max_N=11_300.0,
        # gearbox 0.985 x final drive 0.93 (README facts)
        transmission_efficiency=0.985 * 0.93,
    )
    # b1 folds in inverter (0.95) and transmission (0.985·0.93) efficiency;
    # b2 from an assumed 3 % copper loss at 250 Nm and base speed (3.75 kW /
    # 250² Nm²). An estimate, to be replaced by a fit to the evaluator's map
    # (`ecocacc fit-powertrain --vehicle bmw-i3`).
    power = PowerModelParams(
        b1=1.0 / (0.95 * 0.985 * 0.93),
        b2=0.06,
        source="estimate from datasheet efficiencies (inverter 0.95, gearbox 0.985, final drive 0.93)",
    )
    return VehiclePreset(vehicle=vehicle, power_model=power, evaluator="bmw-i3")


PRESETS = {"thesis": _thesis, "bmw-i3": _bmw_i3}


def preset(name: str) -> VehiclePreset:
    """The named preset; ParameterError listing the names if unknown."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ParameterError("vehicle", name, f"accepted presets: {', '.join(sorted(PRESETS))}") from None


def vehicle_from_spec(spec: str | Mapping[str, Any] | None, prefix: str = "vehicle") -> VehiclePreset:
    """A preset name, or a mapping ``{preset: NAME, <field>: value, power_model: {...}}``.

    Unknown fields raise ParameterError with the dotted key path. A mapping that renames
    the vehicle (``name:`` other than a preset's) must say which preset it is based on
    (``preset:``): it takes that preset's power model and evaluator parameters (battery,
    motor map), never silently the thesis car's.
    """
    if spec is None:
        return preset("thesis")
    if isinstance(spec, str):
        return preset(spec)
    spec = dict(spec)
    if "preset" not in spec and spec.get("name", "thesis") not in PRESETS:
        raise ParameterError(f"{prefix}.preset", None,
                             f"a custom vehicle ({prefix}.name: {spec.get('name')!r}) must name the preset whose "
                             f"power model, battery and motor map it takes: {', '.join(sorted(PRESETS))}")
    base = preset(spec.pop("preset", spec.get("name", "thesis")))
    pm_over = spec.pop("power_model", None) or {}
    if not isinstance(pm_over, Mapping):
        raise ParameterError(f"{prefix}.power_model", pm_over, "a mapping of power-model coefficients")
    vehicle = build(VehicleParams, {**base.vehicle.model_dump(), **spec}, prefix)
    power = build(PowerModelParams, {**base.power_model.model_dump(), **pm_over}, f"{prefix}.power_model")
    return VehiclePreset(vehicle=vehicle, power_model=power, evaluator=base.evaluator)

