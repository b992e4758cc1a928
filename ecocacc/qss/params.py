"""Parameter objects of the backward evaluator, one per block, and presets.

Every object is a frozen, validated :class:`ecocacc.params.Frozen`; every
default states its source. The vehicle body itself (mass, drag, rolling
resistance, gear ratio, motor envelope) is the preset's
:class:`ecocacc.params.VehicleParams`: the evaluator does not duplicate it.

``qss_params_for(preset)`` gives the evaluator parameters belonging to a
vehicle preset (its ``evaluator`` key from the preset registry,
:data:`ecocacc.params.PRESETS`, else its name: ``thesis`` or ``bmw-i3``; any
other name is an error, never a silent fall-back to the thesis values).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import Field, model_validator

from ..params import Frozen, VehiclePreset, build

MAPS_DIR = Path(__file__).resolve().parents[2] / "configs" / "maps"
DEFAULT_MAP = "pmsm_12kW.csv"


class VehicleBlockParams(Frozen):
    """Vehicle block: what the plant does not model."""

    wheel_inertia_kgm2: float = Field(
        0.0, ge=0,
        description="Moment of inertia of all rotating wheels (sum). Thesis: none (Table I's mass is "
        "taken as the effective mass, as in the plant); bmw-i3: 4 × 0.7 kg·m², our estimate for "
        "19-inch narrow wheels with tyres.",
    )
    linear_road_load_N_per_mps: float = Field(
        0.0, ge=0,
        description="Linear road-load term B·v of a coast-down law F = A + B·v + C·v² (counted with "
        "rolling resistance). 0 for the physical presets; set by the dynamometer fit of "
        "validate-measured.",
    )


class TransmissionParams(Frozen):
    """Fixed-ratio transmission (the ratio is VehicleParams.gear_ratio)."""

    efficiency: float | None = Field(
        None, gt=0, le=1,
        description="Efficiency η; motoring: shaft torque = wheel torque/(gr·η); generating: "
        "shaft torque = wheel torque·η/gr. None: VehicleParams.transmission_efficiency "
        "(thesis §4.2: 0.9; bmw-i3: gearbox 0.985 × final drive 0.93 per the data README).",
    )
    idle_loss_W: float = Field(
        0.0, ge=0,
        description="Idle (spin) loss drawn from the motor whenever the wheels turn, as in the QSS "
        "Toolbox gearbox block. Neither the thesis nor the i3 data give a value: 0 by default.",
    )
    cold_drag_torque_Nm: float = Field(
        0.0, ge=0,
        description="Extra drag torque at the motor shaft after a cold start (viscous gear oil), "
        "decaying as exp(−t/τ) with τ = auxiliary.warmup_time_constant_s and t the trace's time since "
        "key-on. 0 by default; calibrated for the i3 cold-start test.",
    )


class MotorParams(Frozen):
    """Motor + inverter: efficiency map, scaling, inertia, regeneration."""

    map_file: str = Field(
        DEFAULT_MAP,
        description="Reference loss/efficiency map; a name in configs/maps/ or a path. Default: the "
        "12 kW PMSM made by scripts/make_motor_map.py (thesis §4.2 uses a 12 kW map).",
    )
    generating_model: Literal["mirrored-loss", "mirrored-efficiency"] = Field(
        "mirrored-loss",
        description="Generating quadrant: 'mirrored-loss' (loss of the mirrored motoring point, our "
        "default: iron and standby losses persist in light regeneration) or 'mirrored-efficiency' "
        "(P = T·ω·η, thesis eq. 4.16).",
    )
    constant_efficiency: float | None = Field(
        None, gt=0, le=1,
        description="Replace the map by this constant efficiency in both directions (checks, "
        "comparisons). None: the map.",
    )
    copper_loss_scale: float = Field(1.0, ge=0, description="Factor on the map's copper-loss group (calibration knob).")
    speed_loss_scale: float = Field(1.0, ge=0, description="Factor on the iron + friction groups (calibration knob).")
    inverter_loss_scale: float = Field(1.0, ge=0, description="Factor on the inverter group (calibration knob).")
    rotor_inertia_kgm2: float = Field(
        0.0, ge=0,
        description="Rotor inertia at the motor shaft. Thesis: not given; preset value is a "
        "wheel-equivalent estimate. bmw-i3: 0.035 kg·m², our estimate for a 125 kW PMSM rotor.",
    )
    regen_torque_max_Nm: float | None = Field(
        None, gt=0,
        description="Largest regenerative shaft torque the drive allows (brake blending), below the "
        "envelope. None: the envelope. bmw-i3: calibrated on the dynamometer data (qss.measured).",
    )
    regen_fade_zero_mps: float = Field(
        1.0, ge=0,
        description="Vehicle speed below which regeneration is zero (the friction brake takes all). "
        "Our choice, typical of production BEVs (no data in the thesis).",
    )
    regen_fade_full_mps: float = Field(
        3.0, ge=0,
        description="Vehicle speed above which the full regenerative torque is available; linear "
        "fade in between. Our choice (as regen_fade_zero_mps).",
    )

    @model_validator(mode="after")
    def _fade_order(self):
        if self.regen_fade_full_mps < self.regen_fade_zero_mps:
            raise ValueError("regen_fade_full_mps must be ≥ regen_fade_zero_mps")
        return self

    def map_path(self) -> Path:
        p = Path(self.map_file)
        if p.is_absolute() or p.parent != Path("."):
            return p
        return MAPS_DIR / p


class AuxiliaryParams(Frozen):
    """Auxiliary electrical load (12 V network, pumps, controllers), with an optional warm-up excess."""

    power_W: float = Field(
        250.0, ge=0,
        description="Constant auxiliary load at the battery terminals. Default 250 W: the i3 data "
        "README's 'auxiliary load about 250 W'; the thesis gives none.",
    )
    warmup_extra_W: float = Field(
        0.0, ge=0,
        description="Extra load after a cold start (thermal management), decaying as exp(−t/τ) with "
        "t the trace's time since key-on (t_s). 0 by default; calibrated for the i3 cold-start test.",
    )
    warmup_time_constant_s: float = Field(
        600.0, gt=0, description="τ of the warm-up decay (aux and transmission cold drag). Our default 600 s.",
    )


class BatteryParams(Frozen):
    """Battery pack: cells in series/parallel, OCV and resistance vs SOC."""

    cells_series: int = Field(96, ge=1, description="Cells in series. Thesis: not given; 96 (Nissan Leaf 24 kWh, "
                              "a BEV of the thesis's size). bmw-i3: 96 (8 modules × 12).")
    cells_parallel: int = Field(2, ge=1, description="Parallel strings. Thesis: 2 (Leaf 96s2p). bmw-i3: 1.")
    cell_capacity_Ah: float = Field(33.0, gt=0, description="Cell capacity. Thesis: 33 Ah (Leaf). bmw-i3: 94 Ah (README).")
    soc_breakpoints: tuple[float, ...] = Field(
        (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0),
        description="SOC grid of the OCV/resistance tables.",
    )
    cell_ocv_V: tuple[float, ...] = Field(
        (3.30, 3.50, 3.58, 3.62, 3.66, 3.71, 3.78, 3.87, 3.95, 4.05, 4.15),
        description="Cell open-circuit voltage at soc_breakpoints: a generic NMC/graphite curve "
        "(our choice; gives 355 V at 50 % for 96s, the i3's 353 V nominal).",
    )
    cell_resistance_discharge_ohm: tuple[float, ...] = Field(
        (0.0030, 0.0024, 0.0021, 0.0020, 0.0019, 0.0019, 0.0019, 0.0019, 0.0019, 0.0020, 0.0021),
        description="Cell internal resistance when discharging, at soc_breakpoints: a 33 Ah pouch "
        "cell around 2 mΩ, rising at low SOC (our estimate). bmw-i3: scaled by 33/94.",
    )
    cell_resistance_charge_ohm: tuple[float, ...] = Field(
        (0.0032, 0.0026, 0.0022, 0.0021, 0.0020, 0.0020, 0.0020, 0.0020, 0.0021, 0.0022, 0.0024),
        description="Cell internal resistance when charging (regeneration), slightly higher (our estimate).",
    )
    initial_soc: float = Field(0.8, ge=0, le=1, description="SOC at t = 0. Our choice (0.8).")
    cell_current_max_discharge_A: float = Field(
        330.0, gt=0, description="Cell discharge current limit (10 C for the 33 Ah cell; bmw-i3: ≈ 4 C ≈ 400 A pack). Checked, not clipped.")
    cell_current_max_charge_A: float = Field(
        100.0, gt=0, description="Cell charge current limit (3 C; bmw-i3 ≈ 1.6 C). Checked, not clipped.")
    charge_power_max_W: float = Field(
        60_000.0, gt=0,
        description="Largest charging power at the terminals: limits regeneration (the rest goes to "
        "the friction brakes). Thesis: = motor power 60 kW (our choice); bmw-i3: 50 kW (its DC fast-charge "
        "rating, our proxy).",
    )

    @model_validator(mode="after")
    def _tables(self):
        n = len(self.soc_breakpoints)
        if n < 2:
            raise ValueError("soc_breakpoints needs at least 2 values")
        if any(b <= a for a, b in zip(self.soc_breakpoints, self.soc_breakpoints[1:])):
            raise ValueError("soc_breakpoints must be strictly increasing")
        for name in ("cell_ocv_V", "cell_resistance_discharge_ohm", "cell_resistance_charge_ohm"):
            vals = getattr(self, name)
            if len(vals) != n:
                raise ValueError(f"{name} needs {n} values (one per soc_breakpoint), got {len(vals)}")
            if name == "cell_ocv_V" and any(v <= 0 for v in vals):
                raise ValueError(f"{name} values must be > 0")
            if any(v < 0 for v in vals):
                raise ValueError(f"{name} values must be ≥ 0")
        return self

    @property
    def capacity_Ah(self) -> float:
        return self.cells_parallel * self.cell_capacity_Ah


class QSSParams(Frozen):
    """All evaluator blocks."""

    vehicle: VehicleBlockParams = VehicleBlockParams()
    transmission: TransmissionParams = TransmissionParams()
    motor: MotorParams = MotorParams()
    auxiliary: AuxiliaryParams = AuxiliaryParams()
    battery: BatteryParams = BatteryParams()
    source: str = Field("defaults", description="Where this parameter set came from.")

    def with_overrides(self, overrides: Mapping[str, Any] | None, prefix: str = "evaluator") -> "QSSParams":
        """A validated copy with nested overrides ``{block: {field: value}}`` (ParameterError on bad keys)."""
        if not overrides:
            return self
        data = self.model_dump()
        for key, val in dict(overrides).items():
            if isinstance(val, Mapping) and isinstance(data.get(key), dict):
                data[key] = {**data[key], **val}
            else:
                data[key] = val
        return build(QSSParams, data, prefix)


def _thesis() -> QSSParams:
    return QSSParams(
        motor=MotorParams(
            # 0.035 kg·m² rotor behind a notional 9:1 reduction, seen at the wheel-equivalent shaft.
            rotor_inertia_kgm2=0.035 * 9.0**2,
        ),
        source="thesis preset: transmission η 0.9 (thesis §4.2); 12 kW map scaled to 60 kW/700 Nm; "
        "battery, inertia and regeneration values are documented estimates",
    )


def _bmw_i3() -> QSSParams:
    r = 33.0 / 94.0
    base = BatteryParams()
    return QSSParams(
        vehicle=VehicleBlockParams(wheel_inertia_kgm2=4 * 0.7),
        # Calibrated (ecocacc validate-measured, phases 1, 3, 6 of Argonne D3 test 61505019; see
        # ecocacc.qss.measured): loss-group factors, regenerative torque cap and the warm auxiliary
        # load (measured at standstill; the README says "about 250 W"). The cold-start drag of that
        # test is left out of the preset.
        motor=MotorParams(rotor_inertia_kgm2=0.035, regen_fade_zero_mps=0.5, regen_fade_full_mps=2.5,
                          copper_loss_scale=0.919, speed_loss_scale=0.583, inverter_loss_scale=0.170,
                          regen_torque_max_Nm=83.5),
        auxiliary=AuxiliaryParams(power_W=256.0),
        battery=BatteryParams(
            cells_series=96, cells_parallel=1, cell_capacity_Ah=94.0,
            cell_resistance_discharge_ohm=tuple(x * r for x in base.cell_resistance_discharge_ohm),
            cell_resistance_charge_ohm=tuple(x * r for x in base.cell_resistance_charge_ohm),
            cell_current_max_discharge_A=400.0, cell_current_max_charge_A=150.0,
            charge_power_max_W=50_000.0,
        ),
        source="bmw-i3 preset: datasheet facts of shared/data/argonne-bmw-i3/README.md; motor loss "
        "factors, regenerative cap and auxiliary load calibrated on Argonne D3 test 61505019 phases 1, 3, 6; "
        "inertia, resistance and regeneration fade are documented estimates",
    )


QSS_PRESETS = {"thesis": _thesis, "bmw-i3": _bmw_i3}


def qss_params_for(preset: VehiclePreset | str) -> QSSParams:
    """Evaluator parameters for a vehicle preset (or a preset name); ParameterError if it has none."""
    from ..params import ParameterError

    if isinstance(preset, str):
        name = preset
    else:
        name = preset.evaluator or preset.vehicle.name
    if name not in QSS_PRESETS:
        raise ParameterError("vehicle", name, "a vehicle preset with evaluator parameters ("
                             f"{', '.join(sorted(QSS_PRESETS))}); a custom vehicle names its base with preset:")
    return QSS_PRESETS[name]()
