"""The request's route (cycle, trace, segments, points, centre line, GeoJSON, a shipped one) -> ``Route``.

km/h and % become m/s and rad here; every error is located under ``route``. Numbers that look
like a unit slip (every limit under 20 km/h, every grade under 0.1 %) are planned as given, with a
warning on the route that reaches every plan and simulation on it.
"""

from __future__ import annotations

import copy as _copy
import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from app.convert.geojson import geojson_route
from app.convert.limits import DEFAULT_LIMITS, Limits, too_large
from app.convert.units import KMH_PER_MPS, PCT_PER_FRACTION
from app.schemas.route import GeoJSONFeatureCollectionSpec, RouteSpec
from solvers import (
    DEFAULT_SPEED_LIMIT_STEPS_MPS,
    DriveCycle,
    ProblemError,
    Route,
    Segment,
    Stop,
    load_cycle,
    route_from_cycle,
)
from solvers.centerline import route_from_centreline
from solvers.signals import Signal
from solvers.tracks import named_track

_T = TypeVar("_T")

__all__ = ["SHIPPED_ROUTES", "SLIP_GRADE_PCT", "SLIP_SPEED_KMH", "ShippedRoute", "route_from_spec",
           "shipped_cycle_reference", "shipped_route", "unit_slip_warnings"]

FloatArray = npt.NDArray[np.float64]
SLIP_SPEED_KMH = 20.0  # every limit below this: m/s sent as km/h? (50 km/h is 13.9 m/s)
SLIP_GRADE_PCT = 0.1  # every grade below this (and some not 0): a fraction sent as percent? (2 % is 0.02)


def unit_slip_warnings(
    limits_kmh: Sequence[float] | FloatArray, grades_pct: Sequence[float] | FloatArray = ()
) -> list[str]:
    """Warnings for numbers that look like a unit slip: every speed limit under :data:`SLIP_SPEED_KMH`,
    every grade under :data:`SLIP_GRADE_PCT` (when some grade is not 0)."""
    out = []
    lim = np.asarray(limits_kmh, dtype=float)
    if lim.size and float(lim.max()) < SLIP_SPEED_KMH:
        out.append(f"every speed limit is under {SLIP_SPEED_KMH:g} km/h (the highest is {lim.max():.3g} km/h): limits "
                   "are in km/h; were they sent in m/s?")
    g = np.abs(np.asarray(grades_pct, dtype=float))
    if g.size and 0 < float(g.max()) < SLIP_GRADE_PCT:
        out.append(f"every grade is under {SLIP_GRADE_PCT:g} % (the steepest is {g.max():.3g} %): grades are in "
                   "percent (2 for a 2 % climb); were they sent as fractions?")
    return out


def _kmh_list(values: float | Sequence[float], n: int, loc: tuple[str | int, ...]) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ProblemError(f"needs one limit or one per piece ({n}); got {arr.size}", loc)
    return arr


def _cycle_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> tuple[Route, DriveCycle]:
    if stops:
        raise ProblemError("a cycle or trace route takes its stops from the standstills; give no stops", ("stops",))
    steps_kmh = spec.speed_limit_steps_kmh
    steps = DEFAULT_SPEED_LIMIT_STEPS_MPS if steps_kmh is None else tuple(x / KMH_PER_MPS for x in steps_kmh)
    if spec.cycle is not None:
        route, cycle = (_own_arrays(x) for x in _shipped_cycle_route(spec.cycle, tuple(steps)))
    else:
        tr = spec.trace
        assert tr is not None
        if len(tr.time_s) > limits.max_route_points:
            raise too_large("route.trace", len(tr.time_s), limits.max_route_points, ("route", "trace"))
        speed = np.asarray(tr.speed_kmh, dtype=float) / KMH_PER_MPS
        cycle = DriveCycle("trace", np.asarray(tr.time_s, dtype=float), speed)
        route = route_from_cycle(cycle, steps)
    slips = unit_slip_warnings([x for x in steps_kmh if x > 0]) if steps_kmh else []
    if slips:
        route = dataclasses.replace(route, warnings=(*route.warnings, *slips))
    return route, cycle


@functools.lru_cache(maxsize=64)
def _shipped_cycle_route(name: str, steps_mps: tuple[float, ...]) -> tuple[Route, DriveCycle]:
    """A shipped cycle and its route for these limit steps, built once per process (like the shipped
    routes): WLTC's costs about 2 ms, and a request converts its route twice (the server's check,
    then the worker). Requests get copies (:func:`_own_arrays`). An error is not cached."""
    cycle = load_cycle(name)
    route = route_from_cycle(cycle, steps_mps)
    route.subtrips()  # memoised on the route (immutable sub-trips): every copy shares them (0.1-0.4 ms a request)
    return route, cycle


@functools.lru_cache(maxsize=64)
def shipped_cycle_reference(name: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The shipped cycle ``name`` as the problem's reference tuples (times s, speeds m/s), made once
    per process: ``tolist`` and ``tuple`` of a WLTC's 1800 samples cost ~0.1 ms a request. Tuples
    are immutable: every request may share them. An error is not cached."""
    cycle = load_cycle(name)  # the cycle _shipped_cycle_route holds (whatever the limit steps)
    return tuple(cycle.time_s.tolist()), tuple(cycle.speed_mps.tolist())


def _own_arrays(obj: _T) -> _T:
    """A shallow copy of a slotted dataclass with its own copies of its NumPy arrays (microseconds),
    so that no request can change what the next one gets. Copies, not read-only views: a read-only
    array is another type to Numba, so every compiled kernel it reached would load a second
    specialisation on a worker's first such request (measured: 0.5-0.7 s on a warm worker)."""
    out = _copy.copy(obj)
    for slot in type(obj).__slots__:
        value = getattr(obj, slot, None)
        if isinstance(value, np.ndarray):
            object.__setattr__(out, slot, value.copy())
    return out


def _segments_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    segs = spec.segments or []
    if len(segs) > limits.max_route_points:
        raise too_large("route.segments", len(segs), limits.max_route_points, ("route", "segments"))
    for i, sg in enumerate(segs):
        if abs(sg.grade_pct) > 100:
            raise ProblemError(f"must be a percentage (|grade| <= 30 %); got {sg.grade_pct:g}",
                               ("segments", i, "grade_pct"))
    return Route.from_segments(
        [Segment(sg.length_m, sg.speed_limit_kmh / KMH_PER_MPS, math.atan(sg.grade_pct / PCT_PER_FRACTION),
                 sg.curvature_1pm, sg.half_width_m) for sg in segs],
        stops,
        max_lateral_accel_mps2=spec.max_lateral_accel_mps2,
        warnings=unit_slip_warnings([sg.speed_limit_kmh for sg in segs], [sg.grade_pct for sg in segs]),
    )


def _points_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    pts = spec.points
    assert pts is not None
    if len(pts.s_m) > limits.max_route_points:
        raise too_large("route.points", len(pts.s_m), limits.max_route_points, ("route", "points"))
    lim = _kmh_list(pts.speed_limit_kmh, max(len(pts.s_m) - 1, 0), ("points", "speed_limit_kmh"))
    return Route.from_elevation(pts.s_m, pts.elevation_m, lim / KMH_PER_MPS, stops, warnings=unit_slip_warnings(lim))


def _centerline_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    cl = spec.centerline
    assert cl is not None
    if len(cl.x_m) > limits.max_route_points:
        raise too_large("route.centerline", len(cl.x_m), limits.max_route_points, ("route", "centerline"))
    if stops:
        raise ProblemError("a centre-line route takes no stops", ("stops",))
    kwargs: dict[str, Any] = {}
    if cl.smoothing_length_m is not None:
        kwargs["smoothing_length_m"] = cl.smoothing_length_m
    try:
        route = route_from_centreline(
            cl.x_m, cl.y_m, speed_limit_mps=cl.speed_limit_kmh / KMH_PER_MPS, half_width_m=cl.half_width_m,
            step_m=cl.step_m, max_lateral_accel_mps2=spec.max_lateral_accel_mps2, **kwargs,
        )
    except ProblemError as err:
        raise err.prefixed("centerline") from None
    slips = unit_slip_warnings([cl.speed_limit_kmh])
    return dataclasses.replace(route, warnings=(*route.warnings, *slips)) if slips else route


def _track_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    if stops:
        raise ProblemError("a built-in track takes no stops (path following drives without stopping)", ("stops",))
    assert spec.track is not None
    return named_track(spec.track).route


def _geojson(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    geo = spec.geojson
    assert geo is not None
    feats = geo.features if isinstance(geo, GeoJSONFeatureCollectionSpec) else [geo]
    n_pos = sum(len(f.geometry.coordinates) for f in feats)
    if n_pos > limits.max_route_points:
        raise too_large("route.geojson", n_pos, limits.max_route_points, ("route", "geojson"))
    if not (math.isfinite(spec.resample_step_m) and 1 <= spec.resample_step_m <= 10_000):
        raise ProblemError(f"must be in [1, 10000] m; got {spec.resample_step_m:g}", ("resample_step_m",))
    dflt = spec.default_speed_limit_kmh
    if dflt is not None and not (math.isfinite(dflt) and 0 < dflt <= 300):
        raise ProblemError(f"must be in (0, 300] km/h; got {dflt:g}", ("default_speed_limit_kmh",))
    route = geojson_route(geo, stops, spec.resample_step_m, limits, dflt)
    slips = unit_slip_warnings(route.speed_limit_mps * KMH_PER_MPS)
    return dataclasses.replace(route, warnings=(*route.warnings, *slips)) if slips else route


@dataclasses.dataclass(frozen=True, slots=True)
class ShippedRoute:
    """A route the package ships: its id (``route.name`` of a request), a description and how to build it."""

    id: str
    title: str
    description: str
    build: Callable[[], Route]


def _track(name: str) -> Callable[[], Route]:
    return lambda: named_track(name).route


def _hilly() -> Route:
    from solvers.tracks import load_hilly_route

    return load_hilly_route()


SHIPPED_ROUTES: dict[str, ShippedRoute] = {r.id: r for r in (
    ShippedRoute("hilly_118km", "118 km hilly route",
                 "The long-horizon studies' hilly road (Hamednia et al. class): six sinusoids in elevation, the "
                 "steepest 100 m at 4.5 %, limit 90 km/h with a 70 km/h town at 52-56 km, 80 km/h at both ends.",
                 _hilly),
    ShippedRoute("rocha_open", "Path-following test track (open)",
                 "The path-following studies' open track (Rocha et al. class): straights, clothoids and arcs of "
                 "increasing curvature, 70 km/h, half width 3.5 m; starts and ends at the limit (also `route.track`).",
                 _track("rocha_open")),
    ShippedRoute("rocha_circuit", "Path-following test circuit",
                 "A 526 m closed circuit of five corners of radius 60 to 15 m, 7 m wide, 70 km/h limit, in and out "
                 "at 50 km/h (also `route.track`).", _track("rocha_circuit")),
)}
"""The routes ``GET /v1/routes`` lists and ``{"route": {"name": ...}}`` accepts."""


@functools.cache
def shipped_route(route_id: str) -> Route:
    """The shipped route ``route_id`` (built once per process)."""
    if route_id not in SHIPPED_ROUTES:
        raise ProblemError(f"no shipped route {route_id[:100]!r}; GET /v1/routes lists {sorted(SHIPPED_ROUTES)}",
                           ("name",))
    return SHIPPED_ROUTES[route_id].build()


def _named_route(spec: RouteSpec, stops: list[Stop], limits: Limits) -> Route:
    assert spec.name is not None
    route = shipped_route(spec.name)
    return dataclasses.replace(route, stops=tuple(stops)) if stops else route


def route_from_spec(spec: RouteSpec, limits: Limits = DEFAULT_LIMITS) -> tuple[Route, DriveCycle | None]:
    """The route, and the reference cycle when the route came from a cycle or trace."""
    stops = [Stop(st.s_m, st.dwell_s) for st in spec.stops]
    cycle = None
    try:
        if spec.kind in ("cycle", "trace"):
            route, cycle = _cycle_route(spec, stops, limits)
        else:
            route = {"segments": _segments_route, "points": _points_route, "centerline": _centerline_route,
                     "geojson": _geojson, "name": _named_route,
                     "track": _track_route}[spec.kind](spec, stops, limits)
        if spec.signals and spec.kind in ("cycle", "trace", "centerline", "track"):
            raise ProblemError(f"traffic signals need a segments, points, geojson or named route (a {spec.kind} "
                               "route's baseline and stops do not know them)", ("signals",))
        if spec.signals:
            route = dataclasses.replace(route, signals=_signals(spec))
    except ProblemError as err:
        raise _under_route(err) from None
    if route.length_m > limits.max_route_length_m:
        raise ProblemError(
            f"the route is {route.length_m:.0f} m long; the limit is {limits.max_route_length_m:.0f} m", ("route",)
        )
    return route, cycle


def _signals(spec: RouteSpec) -> tuple[Signal, ...]:
    """The route's signals in SI (already seconds and metres); the fixed-time fields and the windows
    are checked against each other by :class:`~solvers.route.Route`."""
    out = []
    for i, sg in enumerate(spec.signals):
        if sg.green_windows_s is not None and (sg.cycle_s, sg.green_s, sg.offset_s) != (None, None, None):
            raise ProblemError("give either cycle_s/green_s/offset_s (fixed time) or green_windows_s (a forecast), "
                               "not both", ("signals", i))
        if sg.green_windows_s is None and (sg.cycle_s is None or sg.green_s is None):
            missing = "cycle_s" if sg.cycle_s is None else "green_s"
            raise ProblemError("a fixed-time signal needs cycle_s and green_s; a forecast needs green_windows_s",
                               ("signals", i, missing))
        windows = None if sg.green_windows_s is None else tuple((float(a), float(b)) for a, b in sg.green_windows_s)
        out.append(Signal(sg.s_m, sg.cycle_s, sg.green_s, sg.offset_s or 0.0, windows))
    return tuple(out)


def _under_route(err: ProblemError) -> ProblemError:
    """The error located under ``route`` (core errors of cycles already are)."""
    if all(loc[:1] == ("route",) for loc, _ in err.errors):
        return err
    out = err.prefixed("route")
    out.errors = [(loc[1:] if loc[1:2] == ("route",) else loc, m) for loc, m in out.errors]
    out.loc = out.loc[1:] if out.loc[1:2] == ("route",) else out.loc
    return out
