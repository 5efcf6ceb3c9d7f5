"""The Vehicle of api.md: an inline object (units in every key) or a preset id."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Discriminator, Field, Tag

from app.schemas.common import StrictModel, key_tag


class QuadraticLossSpec(StrictModel):
    """Per-motor loss ``k0 + k1 omega + k2 omega^2 + kT T^2`` (W; omega in rad/s, T in N m)."""

    type: Literal["quadratic"]
    k0_w: float = Field(0.0, description="Constant loss (W).")
    k1_w_per_radps: float = Field(0.0, description="Loss per rad/s (W s/rad).")
    k2_w_per_radps2: float = Field(0.0, description="Loss per (rad/s)^2.")
    kt_w_per_nm2: float = Field(0.0, description="Copper loss per (N m)^2.")


class PolynomialLossSpec(StrictModel):
    """Per-motor loss ``sum p[n][m] omega^n T^m`` (W), n <= 5, m <= 2 (Rocha et al., eq. 3)."""

    type: Literal["polynomial"]
    p: list[list[float]] = Field(description="Coefficients p[n][m] (W / (rad/s)^n / (N m)^m).")


class MapLossSpec(StrictModel):
    """A measured per-motor table over (speed, torque), bilinear: ``loss_w`` or ``efficiency``."""

    type: Literal["map"]
    speed_radps: list[float] = Field(description="Speed grid (rad/s), increasing.")
    torque_nm: list[float] = Field(description="Torque grid (N m), increasing; negative = generating.")
    loss_w: list[list[float]] | None = Field(None, description="Loss (W) [speed][torque].")
    efficiency: list[list[float]] | None = Field(None, description="Efficiency in (0, 1] [speed][torque].")


LossSpec = Annotated[QuadraticLossSpec | PolynomialLossSpec | MapLossSpec, Field(discriminator="type")]


class PhysicalRoadLoadSpec(StrictModel):
    """Road load from physical coefficients: ``f0 = c_r m g``, ``f2 = rho c_d A / 2``."""

    rolling_resistance: float = Field(description="Rolling-resistance coefficient c_r (-).")
    drag_coefficient: float = Field(description="Aerodynamic drag coefficient c_d (-).")
    frontal_area_m2: float = Field(description="Frontal area (m^2).")
    air_density_kg_m3: float = Field(1.2, description="Air density (kg/m^3).")


class CoastDownRoadLoadSpec(StrictModel):
    """Road load from coast-down coefficients ``f0 + f1 v + f2 v^2`` (N; v in m/s)."""

    f0_n: float = Field(description="Constant term (N).")
    f1_n_per_mps: float = Field(0.0, description="Linear term (N s/m).")
    f2_n_per_mps2: float = Field(description="Quadratic term (N s^2/m^2).")


class DrivelineSpec(StrictModel):
    """Single-gear driveline."""

    wheel_radius_m: float = Field(description="Dynamic wheel radius (m).")
    gear_ratio: float = Field(description="Motor-to-wheel ratio (-).")
    efficiency: float = Field(description="Driveline efficiency in (0, 1].")


class MotorSpec(StrictModel):
    """Per-motor envelope and loss; with ``count`` motors the totals are ``count`` times these."""

    count: int = Field(1, description="Number of identical motors sharing torque equally (1..16).")
    max_torque_nm: float = Field(description="Peak motoring torque per motor (N m).")
    max_power_kw: float = Field(description="Peak motoring power per motor (kW).")
    max_regen_torque_nm: float | None = Field(
        None, description="Peak regen torque per motor (N m); default max_torque_nm."
    )
    max_regen_power_kw: float | None = Field(None, description="Peak regen power per motor (kW); default max_power_kw.")
    loss: LossSpec


class BatterySpec(StrictModel):
    """Battery and auxiliary load."""

    capacity_kwh: float = Field(description="Usable capacity (kWh).")
    initial_soc: float = Field(0.9, description="State of charge at the start, in [0, 1].")
    auxiliary_power_w: float = Field(0.0, description="Constant auxiliary power (W).")


class ChassisSpec(StrictModel):
    """Lateral dynamics (path following only)."""

    cg_to_front_axle_m: float
    cg_to_rear_axle_m: float
    yaw_inertia_kgm2: float
    cornering_stiffness_per_load: float = Field(description="Cornering stiffness per axle load (1/rad).")


class VehicleSpec(StrictModel):
    """A vehicle, every dimensional field with its unit in the name (``GET /v1/vehicles/{id}`` shows presets)."""

    id: str | None = Field(None, max_length=200, description="Preset id (kept for reference).")
    name: str | None = Field(None, max_length=200)
    source: str | None = Field(None, max_length=10_000, description="Where the numbers come from.")
    assumed: list[str] | None = Field(None, description="Fields that are assumptions, not published data.")
    notes: str | None = Field(None, max_length=10_000)
    mass_kg: float = Field(description="Test mass (kg).")
    rotating_mass_kg: float = Field(0.0, description="Rotating inertia as equivalent mass (kg).")
    road_load: Annotated[
        Annotated[PhysicalRoadLoadSpec, Tag("physical")] | Annotated[CoastDownRoadLoadSpec, Tag("coast_down")],
        Discriminator(key_tag("f0_n", "coast_down", "physical")),
    ]
    driveline: DrivelineSpec
    motor: MotorSpec
    battery: BatterySpec
    chassis: ChassisSpec | None = None


def _vehicle_tag(value: object) -> str:
    return "preset" if isinstance(value, str) else "inline"


VehicleRef = Annotated[
    Annotated[str, Tag("preset")] | Annotated[VehicleSpec, Tag("inline")],
    Discriminator(_vehicle_tag),
    Field(description="A preset id (`GET /v1/vehicles`) or an inline Vehicle.", examples=["compact-ev"]),
]
