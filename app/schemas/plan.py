"""Plan, simulate and compare: requests and the Plan response of api.md."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.catalogue import PlannerOptions
from app.schemas.common import StrictModel
from app.schemas.route import MAX_SPEED_KMH, ROUTE_EXAMPLES, Distance, RouteSpec, SpeedKmh
from app.schemas.vehicle import VehicleRef

MIN_OUTPUT_STEP_M = 0.01
OUTPUT_STEP_DOC = ("Step of the returned profile (m). The profile's points (route length / step) are bounded by "
                   "the server (`ECOPLAN_MAX_OUTPUT_NODES`).")


MAX_TRIP_TIME_S = 1_000_000.0  # ~11.6 days: longer than any drive; a bound keeps the planners' arithmetic finite


class PreferencesSpec(StrictModel):
    """The driver's wishes. At most one of ``time_weight_w``, ``target_trip_time_s``, ``max_trip_time_s``,
    ``extra_time_pct``; with none, the plan matches the baseline's trip time."""

    time_weight_w: float | None = Field(None, ge=0, le=1e7,
                                        description="beta: J of energy worth one second of trip time (W).")
    target_trip_time_s: float | None = Field(None, gt=0, le=MAX_TRIP_TIME_S,
                                             description="Tune beta to meet this trip time within 0.2 % (s).")
    max_trip_time_s: float | None = Field(None, gt=0, le=MAX_TRIP_TIME_S, description="Trip time at most this (s).")
    extra_time_pct: float | None = Field(
        None, ge=0, le=1000,
        description="Plan for the baseline's trip time plus this share (%), met within 0.2 %: `3` answers "
        "\"how much do we save with 3 % more time?\". Excludes the other trip-time preferences.")
    speed_reduction: float = Field(0.0, ge=0, lt=1, description="tau: cruise at (1 - tau) times the limit, in [0, 1).")
    max_accel_mps2: float = Field(1.5, ge=0.01, le=10, description="Comfort acceleration limit (m/s^2).")
    max_decel_mps2: float = Field(2.5, ge=0.01, le=10, description="Comfort deceleration limit (m/s^2), positive.")
    max_jerk_mps3: float | None = Field(None, ge=0.01, le=100, description="Jerk limit (m/s^3).")
    jerk_weight: float = Field(0.0, ge=0, le=1e9, description="Weight of the squared jerk in the cost (J s^5/m^2).")
    energy_price_per_kwh: float = Field(0.18, ge=0, le=10_000, description="Price of 1 kWh in the report's currency.")
    signal_margin_s: float = Field(1.0, ge=0, le=60, description="A plan crosses a traffic signal only inside a "
                                   "green window shrunk by this at both ends (s).")
    fuel_price_per_l: float = Field(1.51, ge=0, le=10_000, description="Price of 1 l of fuel in the report's currency "
                                    "(a conventional vehicle; default Hamednia et al.'s 1.51 EUR/l).")


_PLAN_EXAMPLE: dict[str, Any] = {
    "vehicle": "compact-ev",
    "route": ROUTE_EXAMPLES[1],
    "preferences": {"time_weight_w": 2000.0},
    "planner": "analytical",
    "output_step_m": 10,
}


class PlanRequest(StrictModel):
    """What to plan: vehicle, route, boundary speeds, preferences, planner and its options."""

    model_config = ConfigDict(json_schema_extra={"examples": [_PLAN_EXAMPLE]})

    vehicle: VehicleRef
    route: RouteSpec
    initial_speed_kmh: float | None = Field(None, ge=0, le=MAX_SPEED_KMH,
                                            description="Speed at the start (km/h); default the route's.")
    final_speed_kmh: float | None = Field(None, ge=0, le=MAX_SPEED_KMH,
                                          description="Speed at the end (km/h); default the route's.")
    preferences: PreferencesSpec = Field(default_factory=lambda: PreferencesSpec.model_validate({}))
    planner: str = Field(description="`analytical`, `dp` or `mpc` (`GET /v1/planners` lists the built ones).",
                         max_length=100, examples=["analytical"])
    options: PlannerOptions = Field(default_factory=dict, description="Planner options (`GET /v1/planners`).")
    output_step_m: float = Field(10.0, ge=MIN_OUTPUT_STEP_M, le=100_000, description=OUTPUT_STEP_DOC)


class ProfileSpec(StrictModel):
    """A distance profile to drive: speed (km/h) at positions (m) from 0 to the route's end."""

    s_m: list[Distance] = Field(min_length=2, description="Positions (m), increasing from 0 to the route's end.")
    speed_kmh: list[SpeedKmh] = Field(min_length=2, description="Speed at each position (km/h).")


class SimulateRequest(StrictModel):
    """Drive a profile on a route with the evaluation model; no optimisation."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}}]}
    )

    vehicle: VehicleRef
    route: RouteSpec
    profile: ProfileSpec | None = Field(
        None, description="Default: a cycle or trace is driven as recorded; segments get the heuristic driver."
    )
    initial_speed_kmh: float | None = Field(None, ge=0, le=MAX_SPEED_KMH, description="Speed at the start (km/h).")
    final_speed_kmh: float | None = Field(None, ge=0, le=MAX_SPEED_KMH, description="Speed at the end (km/h).")
    preferences: PreferencesSpec = Field(default_factory=lambda: PreferencesSpec.model_validate({}))
    output_step_m: float = Field(10.0, ge=MIN_OUTPUT_STEP_M, le=100_000, description=OUTPUT_STEP_DOC)


class CompareRequest(PlanRequest):
    """One problem, several planners: ``planners`` replaces ``planner``."""

    model_config = ConfigDict(json_schema_extra={"examples": [{**_PLAN_EXAMPLE, "planner": None,
                                                               "planners": ["analytical"]}]})

    planner: str | None = Field(None, description="Ignored; use `planners`.", max_length=100)  # type: ignore[assignment]
    planners: list[Annotated[str, Field(max_length=100)]] = Field(min_length=1, max_length=10,
                                                               description="Planner names, each run once.")
    options_by_planner: dict[str, PlannerOptions] = Field(
        default_factory=dict, description="Options per planner name (`options` is used for any planner not listed)."
    )


class BaselineResponse(BaseModel):
    """The baseline the plan is measured against (the cycle, or the heuristic driver)."""

    energy_kwh: float
    trip_time_s: float
    savings_pct: float = Field(description="(baseline energy - plan energy) / baseline energy, in %.")


class SignalPassageResponse(BaseModel):
    """How the profile passes one traffic signal (times in s after departure)."""

    s_m: float = Field(description="Position of the stop line (m).")
    arrival_s: float = Field(description="Arrival at the stop line (s).")
    departure_s: float = Field(description="Crossing of the stop line (s); equal to arrival_s when driving through.")
    stopped: bool = Field(description="The vehicle stood still at the line.")
    wait_s: float = Field(description="Time standing at the line (s).")


class SummaryResponse(BaseModel):
    """Totals from the evaluation model."""

    model_config = ConfigDict(extra="allow")

    energy_kwh: float = Field(description="Energy taken from the battery (kWh), net of regeneration; for a "
                              "conventional vehicle the fuel's energy (fuel mass x lower heating value).")
    energy_wh_per_km: float
    trip_time_s: float
    distance_m: float
    mean_speed_kmh: float
    regen_kwh: float = Field(description="Electrical energy regenerated into the battery (kWh).")
    friction_brake_kwh: float = Field(description="Energy dissipated by the friction brakes (kWh).")
    max_accel_mps2: float
    max_decel_mps2: float
    rms_jerk_mps3: float
    energy_cost: float = Field(description="energy_kwh x energy_price_per_kwh; for a conventional vehicle the "
                               "fuel cost, fuel_l x fuel_price_per_l.")
    drivability_cost: float = Field(
        description="The time and jerk terms of the cost (time_weight_w x trip time + jerk_weight x integral of "
        "jerk^2), converted from J at energy_price_per_kwh (a conventional vehicle: at the price of the fuel's "
        "energy, fuel_price_per_l per l of fuel)."
    )
    final_soc: float | None = Field(description="State of charge at the end; null without a battery.")
    min_soc: float | None
    fuel_l: float | None = Field(None, description="Conventional vehicle: fuel burnt (l).")
    fuel_l_per_100km: float | None = Field(None, description="Conventional vehicle: fuel per 100 km (l).")
    fuel_kg: float | None = Field(None, description="Conventional vehicle: fuel burnt (kg).")
    co2_kg: float | None = Field(None, description="Conventional vehicle: CO2 from the fuel burnt (kg).")
    fuel_cost: float | None = Field(None, description="Conventional vehicle: fuel_l x fuel_price_per_l.")
    baseline: BaselineResponse | None = None
    signals: list[SignalPassageResponse] | None = Field(
        None, description="Routes with traffic signals: each signal's arrival, departure, stop and wait, in route "
        "order."
    )
    mad_lateral_offset_m: float | None = Field(
        None, description="Path following: mean absolute lateral offset from the centre line (m)."
    )
    energy_by_source_kwh: dict[str, float] | None = Field(
        None,
        description="Path following: dissipated energy by source (inertial, longitudinal_slip, lateral_slip, "
        "rolling, drag) (kWh).",
    )


class ProfileResponse(BaseModel):
    """The profile on a grid of ``output_step_m`` (a stop appears twice: arrival and departure).
    Interval quantities (accel, forces, torque, power) hold from a point to the next."""

    model_config = ConfigDict(extra="allow")

    s_m: list[float]
    t_s: list[float]
    speed_kmh: list[float]
    speed_limit_kmh: list[float]
    accel_mps2: list[float]
    grade_pct: list[float]
    traction_force_n: list[float] = Field(description="Force the motors put on the wheels (N); < 0 regenerating.")
    brake_force_n: list[float] = Field(description="Friction-brake force (N), >= 0.")
    motor_torque_nm: list[float | None] = Field(description="Total motor torque (N m); null for an engine.")
    motor_speed_rpm: list[float | None]
    battery_power_kw: list[float | None] = Field(description="Battery power (kW); for an engine the fuel power.")
    energy_kwh: list[float] = Field(description="Cumulative battery energy (kWh); for an engine the fuel energy.")
    soc: list[float | None]
    gear: list[int | None] | None = Field(None, description="Conventional vehicle: gear (1 = first, 0 = standing).")
    engine_speed_rpm: list[float | None] | None = Field(None, description="Conventional vehicle: engine speed (rpm).")
    engine_torque_nm: list[float | None] | None = Field(None, description="Conventional vehicle: engine torque (N m).")
    fuel_rate_g_per_s: list[float | None] | None = Field(None, description="Conventional vehicle: fuel rate (g/s).")
    fuel_l: list[float | None] | None = Field(None, description="Conventional vehicle: cumulative fuel (l).")
    signal_state: list[Literal["green", "red"] | None] | None = Field(
        None, description="Routes with traffic signals: at a signal's stop line the light's state at that row's time "
        "(red at the arrival of a vehicle that waits, green when it leaves or drives through); null elsewhere.")
    lead_speed_kmh: list[float] | None = Field(None, description="Car following: the lead vehicle's speed (km/h).")
    gap_m: list[float] | None = Field(None, description="Car following: bumper-to-bumper gap to the lead (m).")
    tiv_s: list[float | None] | None = Field(None, description="Car following: time gap (TIV), gap / ego speed (s).")
    ttc_s: list[float | None] | None = Field(
        None, description="Car following: time to collision (s); null when not closing in."
    )
    lateral_offset_m: list[float] | None = Field(None, description="Path following: offset d from the centre line (m).")
    heading_error_rad: list[float] | None = Field(None, description="Path following: heading error (rad).")
    steering_rad: list[float] | None = Field(None, description="Path following: front-wheel steering angle (rad).")
    lateral_accel_mps2: list[float] | None = Field(None, description="Path following: lateral acceleration (m/s^2).")


class ViolationResponse(BaseModel):
    """A run of points breaking one constraint (a trace miss is ``torque_envelope``); ``value`` (the
    worst) and ``limit`` in ``unit`` (speeds in km/h)."""

    constraint: str
    start_s_m: float
    end_s_m: float
    start_t_s: float | None
    count: int
    value: float
    limit: float
    unit: str
    message: str


class SolverResponse(BaseModel):
    """Solver statistics; planner extras (``grid``, ``fit_rmse_kw``, ``updates``, ...) are merged in.
    ``iterations``: how many times the planner solved its optimisation problem."""

    model_config = ConfigDict(extra="allow")

    name: str
    solve_time_ms: float
    iterations: int


class TraceProfileResponse(BaseModel):
    """A second profile on the same grid for comparison (the baseline's speeds)."""

    s_m: list[float]
    t_s: list[float]
    speed_kmh: list[float]


class PlanResponse(BaseModel):
    """A plan: its status, totals, profile and solver statistics."""

    model_config = ConfigDict(extra="allow")

    planner: str
    status: str = Field(description="`optimal` or `feasible`.")
    message: str = ""
    summary: SummaryResponse
    profile: ProfileResponse
    solver: SolverResponse
    warnings: list[str] = Field(default_factory=list)
    baseline_profile: TraceProfileResponse | None = None


class SimulateResponse(BaseModel):
    """The evaluation of one profile, with its trace misses and other violations."""

    summary: SummaryResponse
    profile: ProfileResponse
    trace_miss: bool = Field(description="True when the powertrain cannot follow the profile somewhere.")
    trace_misses: list[ViolationResponse]
    violations: list[ViolationResponse]
    warnings: list[str] = Field(default_factory=list)


class CompareRow(BaseModel):
    """One planner's line of the table: its summary, or the problem it ended with."""

    planner: str
    status: str
    summary: SummaryResponse | None = None
    solver: SolverResponse | None = None
    error: dict[str, Any] | None = None


class CompareResponse(BaseModel):
    """Summaries side by side, each against the same baseline."""

    baseline: BaselineResponse
    rows: list[CompareRow]
