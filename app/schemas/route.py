"""The route of api.md: a reference cycle, a recorded trace, segments, an elevation profile or GeoJSON."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Discriminator, Field, Tag, model_validator

from app.schemas.common import StrictModel

# Physical ranges of the route's numbers (the schema states them; solvers checks them again, with
# the cross-field rules: stops on the route, strictly increasing times, ...).
MAX_SPEED_KMH = 300.0  # solvers.route.MAX_SPEED_LIMIT_MPS
MAX_GRADE_PCT = 30.0  # solvers.route.MAX_GRADE_PCT
# The schema admits grades to 100 % (45 degrees): between 30 and 100 % solvers refuses with a hint
# (a grade in degrees, or a fraction multiplied twice by 100, looks like that).
SCHEMA_MAX_GRADE_PCT = 100.0
MAX_DISTANCE_M = 10_000_000.0  # any position or length; the operator's route limit is lower
MAX_DURATION_S = 10_000_000.0  # any time in a trace or a dwell (~4 months)
MAX_ELEVATION_M = 10_000.0
SpeedKmh = Annotated[float, Field(ge=0, le=MAX_SPEED_KMH)]
LimitKmh = Annotated[float, Field(gt=0, le=MAX_SPEED_KMH)]
Distance = Annotated[float, Field(ge=0, le=MAX_DISTANCE_M)]
Coordinate = Annotated[float, Field(ge=-MAX_DISTANCE_M, le=MAX_DISTANCE_M)]
Elevation = Annotated[float, Field(ge=-MAX_ELEVATION_M, le=MAX_ELEVATION_M)]
TraceTime = Annotated[float, Field(ge=-MAX_DURATION_S, le=MAX_DURATION_S)]
# A GeoJSON position: [longitude_deg, latitude_deg, elevation_m]; each number is bounded by the
# widest of the three (a swapped pair gets its own hint in the conversion).
GeoNumber = Annotated[float, Field(ge=-MAX_ELEVATION_M, le=MAX_ELEVATION_M)]


class SegmentSpec(StrictModel):
    """A stretch of road with constant attributes."""

    length_m: float = Field(gt=0, le=MAX_DISTANCE_M, description="Length (m), > 0.", examples=[800.0])
    speed_limit_kmh: float = Field(gt=0, le=MAX_SPEED_KMH, description="Speed limit (km/h).", examples=[50.0])
    grade_pct: float = Field(0.0, ge=-SCHEMA_MAX_GRADE_PCT, le=SCHEMA_MAX_GRADE_PCT,
                             description="Grade (%, 100 tan(angle)); uphill positive; |grade| <= 30 %.")
    curvature_1pm: float = Field(0.0, ge=-1, le=1, description="Curvature (1/m), signed; |curvature| <= 1 "
                                 "(a radius of at least 1 m).")
    half_width_m: float | None = Field(None, gt=0, le=100, description="Track half-width (m), path following only.")


class StopSpec(StrictModel):
    """A point where the vehicle stands still (stop sign, red light, station)."""

    s_m: float = Field(ge=0, le=MAX_DISTANCE_M, description="Position from the start (m).", examples=[1200.0])
    dwell_s: float = Field(0.0, ge=0, le=MAX_DURATION_S, description="Standing time (s).", examples=[20.0])


MAX_SIGNALS = 1000  # solvers.signals.MAX_SIGNALS
MAX_WINDOWS = 10_000  # solvers.signals.MAX_WINDOWS
SignalTime = Annotated[float, Field(ge=-MAX_DURATION_S, le=MAX_DURATION_S)]


class SignalSpec(StrictModel):
    """A traffic signal: a fixed-time plan (``cycle_s``, ``green_s``, ``offset_s``: green while
    ``(t - offset_s) mod cycle_s < green_s``, ``t`` in s after departure) or a signal phase and timing
    forecast (``green_windows_s``: ``[start, end]`` pairs in s after departure, in time order,
    disjoint; red outside them)."""

    s_m: float = Field(ge=0, le=MAX_DISTANCE_M, description="Position of the stop line from the start (m), inside "
                       "the route.", examples=[850.0])
    cycle_s: float | None = Field(None, ge=10, le=86_400, description="Fixed time: cycle length (s), at least 10.",
                                  examples=[90.0])
    green_s: float | None = Field(None, gt=0, le=86_400, description="Fixed time: green per cycle (s), shorter than "
                                  "the cycle.", examples=[40.0])
    offset_s: float | None = Field(None, ge=-86_400, le=86_400, description="Fixed time: start of a green (s after "
                                   "departure); default 0.", examples=[12.0])
    green_windows_s: list[tuple[SignalTime, SignalTime]] | None = Field(
        None, min_length=1, max_length=MAX_WINDOWS,
        description="Forecast: green windows [start, end] (s after departure), in time order and disjoint.",
        examples=[[[0, 20], [75, 120]]],
    )


class TraceSpec(StrictModel):
    """A recorded trip or custom cycle: speed against time."""

    time_s: list[TraceTime] = Field(min_length=2, description="Sample times (s), strictly increasing.")
    speed_kmh: list[SpeedKmh] = Field(min_length=2, description="Speed at each sample (km/h), >= 0.")


class ElevationProfileSpec(StrictModel):
    """Points along the road with elevation; the grade is derived between points."""

    s_m: list[Distance] = Field(min_length=2, description="Distance along the road (m), strictly increasing.")
    elevation_m: list[Elevation] = Field(min_length=2, description="Elevation (m) at each point.")
    speed_limit_kmh: LimitKmh | list[LimitKmh] = Field(
        description="One limit (km/h), or one per piece between points.")


class CenterlineSpec(StrictModel):
    """A track as centre-line points in a plane (m); curvature comes from a smoothing spline."""

    x_m: list[Coordinate] = Field(description="East coordinate of each centre-line point (m), at least 4 points.")
    y_m: list[Coordinate] = Field(description="North coordinate of each centre-line point (m).")
    speed_limit_kmh: float = Field(gt=0, le=MAX_SPEED_KMH, description="The speed limit along the track (km/h).")
    half_width_m: float | None = Field(None, gt=0, le=100, description="Half the usable track width (m); none: no "
                                       "edge.")
    smoothing_length_m: float | None = Field(
        None, gt=0, le=100_000, description="Length scale of the curvature smoothing (m); default: the library's "
        "(see docs)."
    )
    step_m: float = Field(2.0, ge=0.1, le=100, description="Length of the route pieces the curvature is averaged "
                          "on (m).")


class GeoJSONLineString(StrictModel):
    """GeoJSON geometry; positions are ``[longitude_deg, latitude_deg]`` or ``[longitude_deg,
    latitude_deg, elevation_m]`` (RFC 7946 order). Without elevation the road is taken as flat."""

    type: Literal["LineString"]
    coordinates: list[list[GeoNumber]] = Field(
        description="[lon, lat] or [lon, lat, elevation_m] positions (all of one kind), at least 2."
    )


class GeoJSONProperties(StrictModel):
    """The speed limit of a GeoJSON feature: ``speed_limit_kmh``, or OSM's ``maxspeed`` tag.

    Other members (OSM tags such as ``highway`` or ``oneway``) are allowed and ignored."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    speed_limit_kmh: LimitKmh | list[LimitKmh] | None = Field(
        None, description="One limit (km/h), or one per piece between consecutive coordinates; wins over maxspeed."
    )
    maxspeed: Annotated[str, Field(max_length=200)] | LimitKmh | None = Field(
        None,
        description="OpenStreetMap's maxspeed: a number in km/h (`50`), with a unit (`30 mph`, `10 knots`), "
        "several values (`50;30`: the lowest is taken), or `none`, `signals`, `variable`, `walk` or a zone "
        "code (`DE:urban`), which take `route.default_speed_limit_kmh`.",
        examples=["50", "30 mph"],
    )
    name: str | None = Field(None, max_length=200)


class GeoJSONFeatureSpec(StrictModel):
    """A GeoJSON Feature with a LineString geometry; resampled on the server to ``resample_step_m``."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)  # GeoJSON allows foreign members (id, bbox)
    type: Literal["Feature"]
    geometry: GeoJSONLineString
    properties: GeoJSONProperties


class GeoJSONFeatureCollectionSpec(StrictModel):
    """LineString features in driving order (OSM ways, say), joined into one road: each feature
    starts where the one before ends (a feature drawn the other way round is reversed)."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    type: Literal["FeatureCollection"]
    features: list[GeoJSONFeatureSpec] = Field(min_length=1)


def _geojson_tag(value: object) -> str:
    # Tags from UNION_TAGS ("one", "batch"), so that error locations name only the client's fields.
    kind = value.get("type") if isinstance(value, dict) else getattr(value, "type", None)
    return "batch" if kind == "FeatureCollection" else "one"


GeoJSONSpec = Annotated[
    Annotated[GeoJSONFeatureSpec, Tag("one")] | Annotated[GeoJSONFeatureCollectionSpec, Tag("batch")],
    Discriminator(_geojson_tag),
]


_ROUTE_KINDS = ("cycle", "trace", "segments", "points", "geojson", "centerline", "name", "track")
# The built-in path-following test tracks (solvers.tracks.TRACK_NAMES; a test keeps them equal).
TRACK_IDS = ("rocha_open", "rocha_circuit")


class RouteSpec(StrictModel):
    """Exactly one of ``cycle``, ``trace``, ``segments``, ``points``, ``geojson``, ``centerline``, ``name``
    or ``track``."""

    cycle: str | None = Field(None, max_length=100, description="A built-in reference cycle id (`GET /v1/cycles`).",
                              examples=["wltc_class3b"])
    trace: TraceSpec | None = None
    segments: list[SegmentSpec] | None = None
    points: ElevationProfileSpec | None = None
    geojson: GeoJSONSpec | None = None
    centerline: CenterlineSpec | None = None
    name: str | None = Field(None, max_length=100, description="A route the package ships (`GET /v1/routes`).",
                             examples=["hilly_118km"])
    track: Literal["rocha_open", "rocha_circuit"] | None = Field(
        None, description="A built-in path-following test track (docs/path_following.md): `rocha_open`, the "
        "1.5 km open path of five corners, or `rocha_circuit`, the 526 m closed circuit of five corners of "
        "radius 60 to 15 m (7 m wide, 70 km/h limit, in and out at 50 km/h).", examples=["rocha_circuit"])
    stops: list[StopSpec] = Field(default_factory=list,
                                  description="Stops (segments, points, geojson and named routes).")
    signals: list[SignalSpec] = Field(
        default_factory=list, max_length=MAX_SIGNALS,
        description="Traffic signals in route order (increasing s_m): a plan crosses each only on green "
        "(preferences.signal_margin_s inside each window's edges) and may stop at its line and wait.",
    )
    speed_limit_steps_kmh: list[SpeedKmh] | None = Field(
        None, max_length=100,
        description="Cycle or trace -> limits mapping (km/h); default [0, 35, 50, 70, 100, 130].",
    )
    max_lateral_accel_mps2: float | None = Field(None, gt=0, le=20,
                                                 description="Caps limits at sqrt(a_y/|curvature|) (m/s^2).")
    resample_step_m: float = Field(25.0, ge=1, le=10_000, description="GeoJSON resampling step (m).")
    default_speed_limit_kmh: LimitKmh | None = Field(
        None,
        description="GeoJSON: the limit (km/h) of features whose maxspeed gives no number (`none`, `signals`, "
        "a zone code, ...) or that have none; without it such features are refused.",
    )

    @model_validator(mode="after")
    def _one_kind(self) -> RouteSpec:
        given = [k for k in _ROUTE_KINDS if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of {', '.join(_ROUTE_KINDS)}; got {given or 'none'}")
        return self

    @property
    def kind(self) -> str:
        """Which description the route uses."""
        return next(k for k in _ROUTE_KINDS if getattr(self, k) is not None)


ROUTE_EXAMPLES: list[dict[str, Any]] = [
    {"cycle": "wltc_class3b"},
    {
        "segments": [
            {"length_m": 800, "speed_limit_kmh": 50, "grade_pct": 0.0},
            {"length_m": 1000, "speed_limit_kmh": 70, "grade_pct": 2.0},
        ],
        "stops": [{"s_m": 1200.0, "dwell_s": 20.0}],
    },
]
