"""The Vehicle of api.md: an inline object (units in every key) or a preset id."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, ValidationInfo, field_validator

from app.schemas.common import StrictModel, key_tag

# Physical ranges (the schema states them; solvers checks them again with the cross-field rules:
# rotating mass at most half the mass, a loss map with non-negative losses inside the envelope, ...).
MAX_TORQUE_NM = 100_000.0
MAX_POWER_KW = 10_000.0
MAX_SPEED_RADPS = 100_000.0
MAX_COEFFICIENT = 1e12  # a polynomial loss coefficient, W / (rad/s)^n / (N m)^m
Coefficient = Annotated[float, Field(ge=-MAX_COEFFICIENT, le=MAX_COEFFICIENT)]


class QuadraticLossSpec(StrictModel):
    """Per-motor loss ``k0 + k1 omega + k2 omega^2 + kT T^2`` (W; omega in rad/s, T in N m)."""

    type: Literal["quadratic"]
    k0_w: float = Field(0.0, ge=0, le=1e7, description="Constant loss (W).")
    k1_w_per_radps: float = Field(0.0, ge=0, le=1e5, description="Loss per rad/s (W s/rad).")
    k2_w_per_radps2: float = Field(0.0, ge=0, le=1e3, description="Loss per (rad/s)^2.")
    kt_w_per_nm2: float = Field(0.0, ge=0, le=1e3, description="Copper loss per (N m)^2.")


class PolynomialLossSpec(StrictModel):
    """Per-motor loss ``sum p[n][m] omega^n T^m`` (W), n <= 5, m <= 2 (Rocha et al., eq. 3)."""

    type: Literal["polynomial"]
    p: list[Annotated[list[Coefficient], Field(min_length=1, max_length=3)]] = Field(
        min_length=1, max_length=6, description="Coefficients p[n][m] (W / (rad/s)^n / (N m)^m): 1 to 6 rows "
        "(omega^0..omega^5) of 1 to 3 numbers (T^0..T^2).")


class MapLossSpec(StrictModel):
    """A measured per-motor table over (speed, torque), bilinear: ``loss_w`` or ``efficiency``."""

    type: Literal["map"]
    speed_radps: list[Annotated[float, Field(ge=0, le=MAX_SPEED_RADPS)]] = Field(
        min_length=2, description="Speed grid (rad/s), increasing from >= 0.")
    torque_nm: list[Annotated[float, Field(ge=-MAX_TORQUE_NM, le=MAX_TORQUE_NM)]] = Field(
        min_length=2, description="Torque grid (N m), increasing; negative = generating.")
    loss_w: list[list[Annotated[float, Field(ge=0, le=1e8)]]] | None = Field(
        None, description="Loss (W) [speed][torque], >= 0; one row per speed, one value per torque.")
    efficiency: list[list[Annotated[float, Field(gt=0, le=1)]]] | None = Field(
        None, description="Efficiency in (0, 1] [speed][torque]; one row per speed, one value per torque.")

    @field_validator("loss_w", "efficiency")
    @classmethod
    def _one_value_per_grid_point(cls, table: list[list[float]] | None,
                                  info: ValidationInfo) -> list[list[float]] | None:
        # A ragged table is not a map (and numpy refuses to make an array of it).
        speeds, torques = info.data.get("speed_radps"), info.data.get("torque_nm")
        if table is None or speeds is None or torques is None:
            return table
        if len(table) != len(speeds):
            raise ValueError(f"needs one row per speed_radps value ({len(speeds)}); got {len(table)} rows")
        for i, row in enumerate(table):
            if len(row) != len(torques):
                raise ValueError(f"row {i} needs one value per torque_nm value ({len(torques)}); got {len(row)}")
        return table


LossSpec = Annotated[QuadraticLossSpec | PolynomialLossSpec | MapLossSpec, Field(discriminator="type")]


class PhysicalRoadLoadSpec(StrictModel):
    """Road load from physical coefficients: ``f0 = c_r m g``, ``f2 = rho c_d A / 2``."""

    rolling_resistance: float = Field(ge=0, lt=0.1, description="Rolling-resistance coefficient c_r (-), [0, 0.1).")
    drag_coefficient: float = Field(ge=0, lt=3, description="Aerodynamic drag coefficient c_d (-), [0, 3).")
    frontal_area_m2: float = Field(ge=0.01, le=50, description="Frontal area (m^2).")
    air_density_kg_m3: float = Field(1.2, gt=0, le=5, description="Air density (kg/m^3).")


class CoastDownRoadLoadSpec(StrictModel):
    """Road load from coast-down coefficients ``f0 + f1 v + f2 v^2`` (N; v in m/s)."""

    f0_n: float = Field(ge=0, le=1e6, description="Constant term (N).")
    f1_n_per_mps: float = Field(0.0, ge=0, le=1e5, description="Linear term (N s/m).")
    f2_n_per_mps2: float = Field(ge=0, le=1e3, description="Quadratic term (N s^2/m^2).")


class DrivelineSpec(StrictModel):
    """Single-gear driveline."""

    wheel_radius_m: float = Field(ge=0.05, le=5, description="Dynamic wheel radius (m).")
    gear_ratio: float = Field(ge=0.05, le=1000, description="Motor-to-wheel ratio (-).")
    efficiency: float = Field(ge=0.3, le=1, description="Driveline efficiency in [0.3, 1].")


class MotorSpec(StrictModel):
    """Per-motor envelope and loss; with ``count`` motors the totals are ``count`` times these."""

    count: int = Field(1, ge=1, le=16, description="Number of identical motors sharing torque equally (1..16).")
    max_torque_nm: float = Field(ge=0.1, le=MAX_TORQUE_NM, description="Peak motoring torque per motor (N m).")
    max_power_kw: float = Field(ge=0.01, le=MAX_POWER_KW, description="Peak motoring power per motor (kW).")
    max_regen_torque_nm: float | None = Field(
        None, ge=0, le=MAX_TORQUE_NM, description="Peak regen torque per motor (N m); default max_torque_nm."
    )
    max_regen_power_kw: float | None = Field(None, ge=0, le=MAX_POWER_KW,
                                             description="Peak regen power per motor (kW); default max_power_kw.")
    loss: LossSpec


class BatterySpec(StrictModel):
    """Battery and auxiliary load."""

    capacity_kwh: float = Field(ge=0.01, le=100_000, description="Usable capacity (kWh).")
    initial_soc: float = Field(0.9, gt=0, le=1, description="State of charge at the start, in (0, 1].")
    auxiliary_power_w: float = Field(0.0, ge=0, le=1e6, description="Constant auxiliary power (W).")


class ChassisSpec(StrictModel):
    """Lateral dynamics (path following only)."""

    cg_to_front_axle_m: float = Field(gt=0, le=20, description="Centre of gravity to front axle (m).")
    cg_to_rear_axle_m: float = Field(gt=0, le=20, description="Centre of gravity to rear axle (m).")
    yaw_inertia_kgm2: float = Field(gt=0, le=1e8, description="Yaw moment of inertia (kg m^2).")
    cornering_stiffness_per_load: float = Field(gt=0, le=1000,
                                                description="Cornering stiffness per axle load (1/rad).")


class _VehicleBody(StrictModel):
    """What every vehicle has, whatever drives it: its description and its body on the road."""

    id: str | None = Field(None, max_length=200, description="Preset id (kept for reference).")
    name: str | None = Field(None, max_length=200)
    source: str | None = Field(None, max_length=10_000, description="Where the numbers come from.")
    assumed: list[Annotated[str, Field(max_length=200)]] | None = Field(
        None, max_length=100, description="Fields that are assumptions, not published data.")
    notes: str | None = Field(None, max_length=10_000)
    mass_kg: float = Field(ge=50, le=100_000, description="Test mass (kg), 50 to 100000.")
    rotating_mass_kg: float = Field(0.0, ge=0, le=50_000,
                                    description="Rotating inertia as equivalent mass (kg), at most half the mass.")
    road_load: Annotated[
        Annotated[PhysicalRoadLoadSpec, Tag("physical")] | Annotated[CoastDownRoadLoadSpec, Tag("coast_down")],
        Discriminator(key_tag("f0_n", "coast_down", "physical")),
    ]


class VehicleSpec(_VehicleBody):
    """A vehicle, every dimensional field with its unit in the name (``GET /v1/vehicles/{id}`` shows presets)."""

    powertrain: Literal["electric"] = Field("electric", description="`electric` (default) or `conventional`.")
    driveline: DrivelineSpec
    motor: MotorSpec
    battery: BatterySpec
    chassis: ChassisSpec | None = None


# --- conventional powertrain (api.md, Additions: conventional vehicles) -----------------------

MAX_MAP_POINTS = 5000  # fuel-map points: the triangulation of 5000 points takes ~50 ms
MAX_CURVE_POINTS = 2000
Rpm = Annotated[float, Field(ge=0, le=30_000)]
Torque = Annotated[float, Field(ge=-MAX_TORQUE_NM, le=MAX_TORQUE_NM)]


class TransmissionSpec(StrictModel):
    """Multi-gear transmission: gears ``G_1 > ... > G_n`` and a final drive."""

    wheel_radius_m: float = Field(ge=0.05, le=5, description="Dynamic wheel radius (m).")
    final_drive_ratio: float = Field(1.0, ge=0.05, le=100, description="Final drive (axle) ratio (-).")
    gear_ratios: list[Annotated[float, Field(ge=0.05, le=100)]] = Field(
        min_length=1, max_length=32, description="Gear ratios, first gear first, strictly decreasing (-).")
    efficiency: float = Field(ge=0.3, le=1, description="Driveline efficiency in [0.3, 1].")


class FullLoadSpec(StrictModel):
    """Full-load and motoring (drag) torque at increasing engine speeds, linear between them."""

    speed_rpm: list[Rpm] = Field(min_length=2, max_length=MAX_CURVE_POINTS, description="Engine speed (rpm).")
    max_torque_nm: list[Annotated[float, Field(ge=0, le=MAX_TORQUE_NM)]] = Field(
        min_length=2, max_length=MAX_CURVE_POINTS, description="Full-load torque (N m), >= 0.")
    motoring_torque_nm: list[Annotated[float, Field(ge=-MAX_TORQUE_NM, le=0)]] = Field(
        min_length=2, max_length=MAX_CURVE_POINTS, description="Motoring torque (N m), <= 0.")


class FuelMapSpec(StrictModel):
    """Scattered points (speed, torque, fuel rate), interpolated linearly on their Delaunay
    triangulation (as VECTO does), never extrapolated: they must cover zero to full load from idle
    to maximum speed."""

    speed_rpm: list[Rpm] = Field(min_length=3, max_length=MAX_MAP_POINTS, description="Engine speed (rpm).")
    torque_nm: list[Torque] = Field(min_length=3, max_length=MAX_MAP_POINTS, description="Engine torque (N m).")
    fuel_g_per_h: list[Annotated[float, Field(ge=0, le=1e8)]] = Field(
        min_length=3, max_length=MAX_MAP_POINTS, description="Fuel rate (g/h), >= 0.")


class FuelSpec(StrictModel):
    """Fuel properties (defaults: EN 590 diesel)."""

    name: str = Field("diesel", max_length=100)
    lower_heating_value_mj_per_kg: float = Field(42.7, ge=1, le=200, description="Lower heating value (MJ/kg).")
    density_kg_per_l: float = Field(0.836, ge=0.01, le=2, description="Density (kg/l).")
    co2_kg_per_kg: float = Field(3.13, ge=0, le=10, description="CO2 per kg of fuel burnt (kg/kg).")


class EngineSpec(StrictModel):
    """A combustion engine."""

    idle_speed_rpm: float = Field(gt=0, le=30_000, description="Idle speed (rpm).")
    max_speed_rpm: float = Field(gt=0, le=30_000, description="Highest usable speed (rpm).")
    full_load: FullLoadSpec
    fuel_map: FuelMapSpec
    fuel: FuelSpec = Field(default_factory=lambda: FuelSpec.model_validate({}))
    auxiliary_power_w: float = Field(0.0, ge=0, le=1e6, description="Engine-driven auxiliaries (W).")
    stop_start: bool = Field(False, description="The engine stops while the vehicle stands (no idling fuel).")


class RetarderSpec(StrictModel):
    """A driveline retarder after the gearbox (braking only, heat)."""

    max_torque_nm: float = Field(ge=0, le=MAX_TORQUE_NM, description="Peak braking torque (N m).")
    max_power_kw: float = Field(ge=0, le=MAX_POWER_KW, description="Peak braking power (kW).")


class ConventionalVehicleSpec(_VehicleBody):
    """A vehicle with a combustion engine and a multi-gear transmission (``powertrain: conventional``)."""

    powertrain: Literal["conventional"]
    transmission: TransmissionSpec
    engine: EngineSpec
    retarder: RetarderSpec | None = None
    chassis: ChassisSpec | None = None


Override = dict[str, Any]


class VehiclePresetSpec(StrictModel):
    """A preset with overrides: ``{"preset": "diesel-truck-40t", "mass_kg": 32000}``. Each field given
    replaces the preset's; objects merge key by key (``{"engine": {"stop_start": true}}``), lists are
    replaced. The result is checked as an inline vehicle."""

    preset: str = Field(max_length=200, description="Preset id (`GET /v1/vehicles`).")
    name: str | None = Field(None, max_length=200)
    mass_kg: float | None = Field(None, ge=50, le=100_000, description="Test mass (kg).")
    rotating_mass_kg: float | None = Field(None, ge=0, le=50_000, description="Rotating mass (kg).")
    road_load: Override | None = None
    driveline: Override | None = None
    motor: Override | None = None
    battery: Override | None = None
    transmission: Override | None = None
    engine: Override | None = None
    retarder: Override | None = None
    chassis: Override | None = None


def _vehicle_tag(value: object) -> str:
    if isinstance(value, str):
        return "preset"
    if isinstance(value, dict):
        if "preset" in value:
            return "override"
        return "conventional" if value.get("powertrain") == "conventional" else "inline"
    if isinstance(value, VehiclePresetSpec):
        return "override"
    return "conventional" if isinstance(value, ConventionalVehicleSpec) else "inline"


VehicleRef = Annotated[
    Annotated[str, Tag("preset")] | Annotated[VehicleSpec, Tag("inline")]
    | Annotated[ConventionalVehicleSpec, Tag("conventional")] | Annotated[VehiclePresetSpec, Tag("override")],
    Discriminator(_vehicle_tag),
    Field(description="A preset id (`GET /v1/vehicles`), an inline Vehicle (electric, or `powertrain: "
                      "conventional`), or a preset with overrides (`{\"preset\": ..., \"mass_kg\": ...}`).",
          examples=["compact-ev"]),
]
