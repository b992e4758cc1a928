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

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import Field, model_validator

from ..params import Frozen, VehiclePreset, build

def _data_dir(name: str) -> Path:
    """A folder of bundled package data (``ecocacc/data/NAME``), found through importlib.resources.

    Wheels install the package unpacked, so the resource is a real folder.
    """
    from importlib.resources import files

    return Path(str(files("ecocacc") / "data" / name))


MAPS_DIR = _data_dir("maps")
"""Folder of the bundled maps (package data, also in a regular, non-editable install)."""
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
        "key-on. 0 by default (the i3 preset models its cold start with warm_rise_K and temperature_drag_N).",
    )
    temperature_drag_N: float = Field(
        0.0, ge=0,
        description="Scale F_T of the temperature-dependent parasitic force at the wheels (tyres, gear oil, "
        "bearing grease): F = F_T·(exp(−b·(θ − T_ref)) − 1) with θ the driveline temperature minus its warm "
        "rise (= ambient once warm). An exponential in temperature approximates the Andrade/Vogel "
        "viscosity law of gear oil and the tyres' rolling-resistance temperature correction (ISO 28580 "
        "uses 0.008/K) over −10 to 40 °C. 0 by default (no temperature effect); bmw-i3: fitted "
        "(ecocacc calibrate, ecocacc/data/presets/bmw-i3.yaml). Applied as a shaft drag torque F·rw/gr while "
        "the wheels turn; negative above T_ref (less loss than at the calibration temperature).",
    )
    temperature_drag_per_K: float = Field(
        0.025, ge=0,
        description="b of temperature_drag_N (1/K). Default 0.025/K, our round value for the viscosity of "
        "a 75W gear oil, whose viscosity about halves per 25-30 K; bmw-i3: fitted.",
    )
    temperature_reference_C: float = Field(
        23.0,
        description="T_ref of temperature_drag_N: the (warm) temperature at which the calibrated loss "
        "factors hold. 23 °C, the evaluator's default ambient, so the default result is unchanged.",
    )
    warm_rise_K: float = Field(
        0.0, ge=0,
        description="ΔT_w: after a cold start (climate.cold_start) the driveline is colder than when warm "
        "by ΔT_w·exp(−t/τ_w): θ = ambient − ΔT_w·exp(−t/τ_w). 0 by default; bmw-i3: fitted (the cold-start "
        "excess of UDDS bag 1 in all three Argonne tests).",
    )
    warm_time_constant_s: float = Field(
        600.0, gt=0,
        description="τ_w of warm_rise_K (first-order lumped warm-up, also the cool-down while parked). "
        "Default 600 s, our choice; bmw-i3: fitted.",
    )


class MotorParams(Frozen):
    """Motor + inverter: efficiency map, scaling, inertia, regeneration."""

    map_file: str = Field(
        DEFAULT_MAP,
        description="Reference loss/efficiency map; a name of a bundled map (ecocacc/data/maps/) or a path. Default: the "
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
        "t the trace's time since key-on (t_s). 0 by default (the i3 preset models its warm-up with the climate block).",
    )
    warmup_time_constant_s: float = Field(
        600.0, gt=0, description="τ of the warm-up decay (aux and transmission cold drag). Our default 600 s.",
    )


class ClimateParams(Frozen):
    """Cabin climate load: a lumped (one-node) cabin thermal model with heating and cooling set points.

    C·dT_cab/dt = Q_hvac − UA·(T_cab − T_amb) (the one-node cabin of FASTSim's LumpedCabin and of
    Kambly & Bradley, J. Power Sources 259 (2014), without solar load: the dynamometer cell has none).
    The HVAC delivers what brings the cabin to the heating set point (below it) or the cooling set point
    (above it) within one step, capped at heater_max_W / cooling_max_W; between the set points it only
    ventilates (the blower is in the auxiliary load). Electric power at the battery: Q/η_heater when
    heating (resistive PTC heater), |Q|/COP when cooling (vapour-compression A/C). A warm start
    (cold_start false) begins at the set point; a cold start (the car soaked at ambient) begins at
    ambient and shows the warm-up (pull-down) transient at full capacity.
    """

    enabled: bool = Field(True, description="False: no climate load (the auxiliary load alone).")
    heating_set_point_C: float = Field(
        22.0, description="Cabin heating set point. 22 °C ≈ the 72 °F automatic setting of the EPA/SAE "
        "cold and hot climate tests (SAE J1634, EPA 5-cycle).",
    )
    cooling_set_point_C: float = Field(
        23.0, description="Cabin cooling set point. 23 °C, our choice: a 1 K comfort band above the heating "
        "set point in which the climate only ventilates (the 22.7 °C Argonne test shows the auxiliary "
        "load alone at standstill), so the default ambient 23 °C has no climate load.",
    )
    cabin_conductance_W_per_K: float = Field(
        60.0, gt=0, description="UA, cabin to ambient including ventilation air. Default 60 W/K, the order "
        "of lumped cabin models of compact cars (Kambly & Bradley 2014); bmw-i3: fitted.",
    )
    cabin_capacity_J_per_K: float = Field(
        1.0e5, gt=0, description="C, cabin air, seats and trim. Default 1e5 J/K, our order-of-magnitude "
        "estimate (≈ 100 kg of interior at ~1 kJ/(kg·K)); bmw-i3: fitted.",
    )
    heater_max_W: float = Field(
        5500.0, gt=0, description="Largest heating power (thermal). Default 5.5 kW, the i3's high-voltage "
        "PTC heater rating; bmw-i3: fitted (includes the battery heater at a cold start).",
    )
    heater_efficiency: float = Field(
        1.0, gt=0, le=5,
        description="Heat delivered per electric power: 1 for a resistive PTC heater (all electric power "
        "becomes heat; the 2016 i3 without heat-pump option), a COP of 2-3 for a heat pump.",
    )
    cooling_cop: float = Field(
        2.0, gt=0, description="Coefficient of performance of the A/C (heat removed per electric power, "
        "compressor and fans). Default 2, typical of automotive A/C at 35 °C; bmw-i3: fitted.",
    )
    cooling_max_W: float = Field(
        4000.0, gt=0, description="Largest cooling power (thermal). Default 4 kW, our estimate for a compact "
        "car's A/C; bmw-i3: fitted.",
    )
    cold_start: bool = Field(
        False, description="True: the car was soaked at ambient (cabin at ambient, driveline cold) at t = 0, "
        "as in the Argonne tests. False (default): a warmed-up car, cabin at the set point, driveline "
        "warm (a scenario window taken from the middle of a trip).",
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
    resistance_activation_energy_J_per_mol: float = Field(
        0.0, ge=0,
        description="Arrhenius temperature dependence of the internal resistance, "
        "R(T) = R(T_ref)·exp(Ea/R_gas·(1/T − 1/T_ref)) (Waag, Käbitz & Sauer, Applied Energy 102 (2013): "
        "Li-ion impedance vs temperature), with the battery at the ambient temperature (soaked; self-heating "
        "not modelled). 0: no temperature dependence. bmw-i3: fitted to the 1-s voltage response to "
        "current steps of the three Argonne tests (ecocacc calibrate).",
    )
    resistance_reference_C: float = Field(
        23.0, description="T_ref at which the resistance tables hold. 23 °C (our choice: the default ambient).",
    )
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
    climate: ClimateParams = ClimateParams()
    ambient_C: float = Field(
        23.0, ge=-40, le=50,
        description="Ambient (and soaked battery) temperature. Default 23 °C: the middle of the "
        "FTP test-cell range 20-30 °C; drives the climate load, the battery resistance and the "
        "temperature-dependent drag.",
    )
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


PRESETS_DIR = _data_dir("presets")
"""Folder of the bundled evaluator preset files (package data, also in a non-editable install)."""
BMW_I3_PRESET_FILE = PRESETS_DIR / "bmw-i3.yaml"
"""The one place of the bmw-i3's calibrated values, written by the command in its ``source`` key."""


def _i3_calibrated() -> dict:
    """The evaluator overrides of ecocacc/data/presets/bmw-i3.yaml (package data; never silently absent)."""
    import copy

    return copy.deepcopy(_read_i3_calibrated())


@lru_cache(maxsize=1)
def _read_i3_calibrated() -> dict:
    import yaml

    if not BMW_I3_PRESET_FILE.exists():  # a broken install, not a user error: never fall back to other values
        raise FileNotFoundError(f"bundled preset file missing: {BMW_I3_PRESET_FILE} (reinstall ecocacc)")
    return dict((yaml.safe_load(BMW_I3_PRESET_FILE.read_text()) or {}).get("evaluator") or {})


def _thesis() -> QSSParams:
    q = QSSParams(
        motor=MotorParams(
            # 0.035 kg·m² rotor behind a notional 9:1 reduction, seen at the wheel-equivalent shaft.
            rotor_inertia_kgm2=0.035 * 9.0**2,
        ),
        source="thesis preset: transmission η 0.9 (thesis §4.2); 12 kW map scaled to 60 kW/700 Nm; "
        "battery, inertia and regeneration values are documented estimates; climate, battery activation "
        "energy and temperature drag from the bmw-i3 calibration (a car of the same class)",
    )
    # The thesis car has no measured climate: it borrows the i3's cabin model, the battery's activation
    # energy and the driveline's temperature law (the parasitic force scaled by mass, like rolling resistance).
    cal = _i3_calibrated()
    tr = {k: v for k, v in (cal.get("transmission") or {}).items() if k.startswith(("temperature_", "warm_"))}
    if "temperature_drag_N" in tr:
        tr["temperature_drag_N"] = tr["temperature_drag_N"] * 1200.0 / 1443.0
    bat = {k: v for k, v in (cal.get("battery") or {}).items() if k.startswith("resistance_")}
    return q.with_overrides({"climate": cal.get("climate") or {}, "transmission": tr, "battery": bat})


def _bmw_i3() -> QSSParams:
    r = 33.0 / 94.0
    base = BatteryParams()
    return QSSParams(
        vehicle=VehicleBlockParams(wheel_inertia_kgm2=4 * 0.7),
        # Loss-group factors, auxiliary load, climate, temperature drag and the battery's activation
        # energy: ecocacc/data/presets/bmw-i3.yaml (ecocacc calibrate on the three Argonne tests), applied
        # below. The regenerative torque cap 83.5 Nm is the earlier fit on test 61505019 (phases 1, 3, 6,
        # bounded search), kept fixed by the three-test calibration.
        motor=MotorParams(rotor_inertia_kgm2=0.035, regen_fade_zero_mps=0.5, regen_fade_full_mps=2.5,
                          regen_torque_max_Nm=83.5),
        battery=BatteryParams(
            cells_series=96, cells_parallel=1, cell_capacity_Ah=94.0,
            cell_resistance_discharge_ohm=tuple(x * r for x in base.cell_resistance_discharge_ohm),
            cell_resistance_charge_ohm=tuple(x * r for x in base.cell_resistance_charge_ohm),
            cell_current_max_discharge_A=400.0, cell_current_max_charge_A=150.0,
            charge_power_max_W=50_000.0,
        ),
        source="bmw-i3 preset: datasheet facts of shared/data/argonne-bmw-i3/README.md; motor loss "
        "factors, auxiliary load, climate, temperature drag and battery activation energy from "
        "ecocacc/data/presets/bmw-i3.yaml (ecocacc calibrate on Argonne D3 tests 61505019, 61505024, 61505039); "
        "inertia, resistance and regeneration fade are documented estimates",
    ).with_overrides(_i3_calibrated())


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
