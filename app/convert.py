"""API shapes <-> ``solvers`` objects: the only place km/h, kWh and % are converted.

Requests become a :class:`~solvers.problem.PlanningProblem` (every ``ProblemError`` location is
given the request's field path); an :class:`~solvers.evaluate.Evaluation` or
:class:`~solvers.plan.Plan` becomes the ``summary``/``profile`` shapes of api.md. No numerics
beyond unit conversion, resampling for output and the geodesy of GeoJSON routes live here.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from app.problems import ApiProblem, _clean, status_problem
from app.schemas.plan import PlanRequest, PreferencesSpec, SimulateRequest
from app.schemas.route import GeoJSONFeatureSpec, RouteSpec
from app.schemas.vehicle import VehicleSpec
from solvers import (
    DEFAULT_SPEED_LIMIT_STEPS_MPS,
    DriveCycle,
    Evaluation,
    Plan,
    PlanningProblem,
    Preferences,
    ProblemError,
    Route,
    Segment,
    Stop,
    Vehicle,
    evaluate,
    evaluate_trace,
    heuristic_baseline,
    load_cycle,
    load_preset,
    route_from_cycle,
    vehicle_from_spec,
)
from solvers.centerline import route_from_centreline

__all__ = [
    "Limits",
    "evaluation_profile",
    "evaluation_summary",
    "plan_response",
    "problem_from_request",
    "route_from_spec",
    "simulate_response",
    "vehicle_from_ref",
]

FloatArray = npt.NDArray[np.float64]
KMH_PER_MPS = 3.6
J_PER_KWH = 3.6e6
EARTH_RADIUS_M = 6_371_008.8  # mean Earth radius (IUGG), for the haversine distance
RPM_PER_RADPS = 60 / (2 * math.pi)


@dataclass(frozen=True, slots=True)
class Limits:
    """Size limits a request must respect (from the settings)."""

    max_route_points: int = 100_000
    max_route_length_m: float = 2_000_000.0


def _too_large(what: str, n: int, limit: int, loc: Sequence[str | int]) -> ApiProblem:
    return ApiProblem.of(
        "too-large", f"{what} has {n} points; the limit is {limit}",
        errors=[(("body", *loc), f"at most {limit} points")], limit=limit, given=n,
    )


@functools.lru_cache(maxsize=64)
def _preset(preset_id: str) -> Vehicle:
    # Presets are immutable (frozen dataclasses) and building one from its spec costs ~1 ms a plan.
    return load_preset(preset_id)


def vehicle_from_ref(ref: str | VehicleSpec) -> Vehicle:
    """A preset id or an inline vehicle to a :class:`Vehicle` (errors located under ``vehicle``)."""
    if isinstance(ref, str):
        return _preset(ref)
    try:
        return vehicle_from_spec(ref.model_dump(exclude_none=True))
    except ProblemError as err:
        raise err.prefixed("vehicle") from None


def _kmh_list(values: float | Sequence[float], n: int, loc: tuple[str | int, ...]) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr) / KMH_PER_MPS)
    if arr.shape != (n,):
        raise ProblemError(f"needs one limit or one per piece ({n}); got {arr.size}", loc)
    return arr / KMH_PER_MPS


def _geojson_route(feat: GeoJSONFeatureSpec, stops: list[Stop], step_m: float, limits: Limits) -> Route:
    """A GeoJSON LineString ``[lon, lat, elevation_m]`` resampled to ``step_m`` along the road."""
    loc: tuple[str | int, ...] = ("geojson", "geometry", "coordinates")
    coords = feat.geometry.coordinates
    if len(coords) < 2:
        raise ProblemError("needs at least 2 positions", loc)
    for i, c in enumerate(coords):
        if len(c) != 3:
            raise ProblemError(f"each position is [longitude_deg, latitude_deg, elevation_m]; position {i} has "
                               f"{len(c)} numbers", (*loc, i))
        lon, lat = c[0], c[1]
        if not -90 <= lat <= 90:
            hint = " (it looks like [lat, lon]: GeoJSON order is [lon, lat])" if -90 <= lon <= 90 else ""
            raise ProblemError(f"latitude {lat:g} is outside [-90, 90]{hint}", (*loc, i, 1))
        if not -180 <= lon <= 180:
            raise ProblemError(f"longitude {lon:g} is outside [-180, 180]", (*loc, i, 0))
    a = np.asarray(coords, dtype=float)
    lon, lat, z = np.radians(a[:, 0]), np.radians(a[:, 1]), a[:, 2]
    dlat, dlon = np.diff(lat), np.diff(lon)
    h = np.sin(dlat / 2) ** 2 + np.cos(lat[:-1]) * np.cos(lat[1:]) * np.sin(dlon / 2) ** 2
    horiz = 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0, 1)))
    along = np.hypot(horiz, np.diff(z))  # distance along the road includes the climb
    lim = _kmh_list(feat.properties.speed_limit_kmh, len(coords) - 1, ("geojson", "properties", "speed_limit_kmh"))
    keep = along > 1e-3  # repeated GPS fixes add no distance
    if not keep.any():
        raise ProblemError("all positions are the same point; a route needs a distance > 0", loc)
    s_pts = np.concatenate([[0.0], np.cumsum(along[keep])])
    z_pts = np.concatenate([[z[0]], z[1:][keep]])
    lim_pts = lim[keep]
    length = float(s_pts[-1])
    if length > limits.max_route_length_m:
        raise ProblemError(f"the route is {length:.0f} m; the limit is {limits.max_route_length_m:.0f} m", loc)
    n = max(1, math.ceil(length / step_m))
    if n + 1 > limits.max_route_points:
        raise _too_large("the resampled route", n + 1, limits.max_route_points, ("route", "resample_step_m"))
    s_new = np.linspace(0.0, length, n + 1)
    z_new = np.interp(s_new, s_pts, z_pts)
    # Each new piece takes the lowest limit of the original pieces it overlaps (never faster than allowed).
    idx_a = np.searchsorted(s_pts, s_new[:-1], side="right") - 1
    idx_b = np.searchsorted(s_pts, s_new[1:], side="left") - 1
    lim_new = np.array([lim_pts[i : max(i, j) + 1].min() for i, j in zip(idx_a, idx_b, strict=True)])
    try:
        return Route.from_elevation(s_new, z_new, lim_new, stops, name=feat.properties.name or "geojson")
    except ProblemError as err:
        # Point indices refer to the resampled grid; say so.
        raise ProblemError(f"{err} (on the route resampled to {step_m:g} m)", loc) from None


def route_from_spec(spec: RouteSpec, limits: Limits = Limits()) -> tuple[Route, DriveCycle | None]:
    """The route, and the reference cycle when the route came from a cycle or trace."""
    kind = spec.kind
    steps = (
        DEFAULT_SPEED_LIMIT_STEPS_MPS if spec.speed_limit_steps_kmh is None
        else tuple(x / KMH_PER_MPS for x in spec.speed_limit_steps_kmh)
    )
    stops = [Stop(st.s_m, st.dwell_s) for st in spec.stops]
    try:
        if kind in ("cycle", "trace"):
            if stops:
                raise ProblemError("a cycle or trace route takes its stops from the standstills; give no stops",
                                   ("stops",))
            if kind == "cycle":
                cycle = load_cycle(str(spec.cycle))
            else:
                tr = spec.trace
                assert tr is not None
                if len(tr.time_s) > limits.max_route_points:
                    raise _too_large("route.trace", len(tr.time_s), limits.max_route_points, ("route", "trace"))
                cycle = DriveCycle("trace", np.asarray(tr.time_s, dtype=float),
                                   np.asarray(tr.speed_kmh, dtype=float) / KMH_PER_MPS)
            route = route_from_cycle(cycle, steps)
        elif kind == "segments":
            segs = spec.segments or []
            if len(segs) > limits.max_route_points:
                raise _too_large("route.segments", len(segs), limits.max_route_points, ("route", "segments"))
            for i, sg in enumerate(segs):
                if abs(sg.grade_pct) > 100:
                    raise ProblemError(f"must be a percentage (|grade| <= 30 %); got {sg.grade_pct:g}",
                                       ("segments", i, "grade_pct"))
            route = Route.from_segments(
                [Segment(sg.length_m, sg.speed_limit_kmh / KMH_PER_MPS, math.atan(sg.grade_pct / 100),
                         sg.curvature_1pm, sg.half_width_m) for sg in segs],
                stops,
                max_lateral_accel_mps2=spec.max_lateral_accel_mps2,
            )
            cycle = None
        elif kind == "points":
            pts = spec.points
            assert pts is not None
            if len(pts.s_m) > limits.max_route_points:
                raise _too_large("route.points", len(pts.s_m), limits.max_route_points, ("route", "points"))
            n = max(len(pts.s_m) - 1, 0)
            lim = _kmh_list(pts.speed_limit_kmh, n, ("points", "speed_limit_kmh"))
            route = Route.from_elevation(pts.s_m, pts.elevation_m, lim, stops)
            cycle = None
        elif kind == "centerline":
            cl = spec.centerline
            assert cl is not None
            if len(cl.x_m) > limits.max_route_points:
                raise _too_large("route.centerline", len(cl.x_m), limits.max_route_points, ("route", "centerline"))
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
            cycle = None
        else:
            feat = spec.geojson
            assert feat is not None
            if len(feat.geometry.coordinates) > limits.max_route_points:
                raise _too_large("route.geojson", len(feat.geometry.coordinates), limits.max_route_points,
                                 ("route", "geojson", "geometry", "coordinates"))
            if not (math.isfinite(spec.resample_step_m) and 1 <= spec.resample_step_m <= 10_000):
                raise ProblemError(f"must be in [1, 10000] m; got {spec.resample_step_m:g}", ("resample_step_m",))
            route = _geojson_route(feat, stops, spec.resample_step_m, limits)
            cycle = None
    except ProblemError as err:
        raise _under_route(err) from None
    if route.length_m > limits.max_route_length_m:
        raise ProblemError(
            f"the route is {route.length_m:.0f} m long; the limit is {limits.max_route_length_m:.0f} m", ("route",)
        )
    return route, cycle


def _under_route(err: ProblemError) -> ProblemError:
    """The error located under ``route`` (core errors of cycles already are)."""
    if all(loc[:1] == ("route",) for loc, _ in err.errors):
        return err
    out = err.prefixed("route")
    out.errors = [(loc[1:] if loc[1:2] == ("route",) else loc, m) for loc, m in out.errors]
    out.loc = out.loc[1:] if out.loc[1:2] == ("route",) else out.loc
    return out


def _preferences(p: PreferencesSpec) -> Preferences:
    return Preferences(**p.model_dump())


def problem_from_request(req: PlanRequest | SimulateRequest, limits: Limits = Limits()) -> PlanningProblem:
    """The planning problem a request describes (SI units)."""
    vehicle = vehicle_from_ref(req.vehicle)
    route, cycle = route_from_spec(req.route, limits)
    v0 = None if req.initial_speed_kmh is None else req.initial_speed_kmh / KMH_PER_MPS
    vf = None if req.final_speed_kmh is None else req.final_speed_kmh / KMH_PER_MPS
    return PlanningProblem(
        vehicle,
        route,
        _preferences(req.preferences),
        initial_speed_mps=v0,
        final_speed_mps=vf,
        reference_time_s=None if cycle is None else tuple(cycle.time_s.tolist()),
        reference_speed_mps=None if cycle is None else tuple(cycle.speed_mps.tolist()),
    )


# --- evaluation -> response shapes -------------------------------------------------------------


def _jerk_integral(ev: Evaluation) -> float:
    """Integral of jerk^2 over time (m^2/s^5), with the evaluation's jerk and midpoint spacing."""
    dt = ev.intervals.dt_s
    if dt.size < 2:
        return 0.0
    dt_mid = 0.5 * (dt[1:] + dt[:-1])
    return float(np.sum(ev.jerk_mps3**2 * dt_mid))


def evaluation_summary(ev: Evaluation, prefs: Preferences, baseline: Evaluation | None = None) -> dict[str, Any]:
    """The ``summary`` shape of api.md (kWh, km/h) for one evaluation, with the baseline when given."""
    s = ev.summary
    price = prefs.energy_price_per_kwh
    energy_kwh = s.energy_j / J_PER_KWH
    drivability_j = (prefs.time_weight_w or 0.0) * s.trip_time_s + prefs.jerk_weight * _jerk_integral(ev)
    out: dict[str, Any] = {
        "energy_kwh": energy_kwh,
        "energy_wh_per_km": s.energy_wh_per_km,
        "trip_time_s": s.trip_time_s,
        "distance_m": s.distance_m,
        "mean_speed_kmh": s.mean_speed_mps * KMH_PER_MPS,
        "regen_kwh": s.regen_j / J_PER_KWH,
        "friction_brake_kwh": s.friction_brake_j / J_PER_KWH,
        "max_accel_mps2": s.max_accel_mps2,
        "max_decel_mps2": s.max_decel_mps2,
        "rms_jerk_mps3": s.rms_jerk_mps3,
        "energy_cost": energy_kwh * price,
        "drivability_cost": drivability_j / J_PER_KWH * price,
        "final_soc": s.final_soc,
        "min_soc": s.min_soc,
        "baseline": None,
    }
    if baseline is not None:
        b = baseline.summary
        out["baseline"] = {
            "energy_kwh": b.energy_j / J_PER_KWH,
            "trip_time_s": b.trip_time_s,
            "savings_pct": 100 * (b.energy_j - s.energy_j) / b.energy_j if b.energy_j != 0 else 0.0,
        }
    return _clean(out)  # type: ignore[no-any-return]


def output_grid(ev: Evaluation, step_m: float) -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Output positions every ``step_m`` (plus the end), with both copies of each standing node.

    Returns the positions, the interval each lies in (for held interval values; the departure
    interval at a stop) and, for the standing nodes taken as they are, their node index (else -1).
    """
    s = ev.s_m
    length = float(s[-1])
    n_out = max(1, math.ceil(length / step_m - 1e-9))
    grid = np.minimum(np.arange(n_out + 1) * step_m, length)
    grid[-1] = length
    standing = np.flatnonzero(np.diff(s) <= 0)
    dup_nodes = np.unique(np.concatenate([standing, standing + 1])).astype(np.int64)
    dup_s = s[dup_nodes]
    if dup_s.size:
        near = np.abs(grid[:, None] - dup_s[None, :]).min(axis=1) <= 1e-9
        grid = grid[~near]
    pos = np.concatenate([grid, dup_s])
    node = np.concatenate([np.full(grid.size, -1, dtype=np.int64), dup_nodes])
    order = np.lexsort((node, pos))
    pos, node = pos[order], node[order]
    # Interval index: the last node at or before the position; an exact node starts its own interval.
    k = np.searchsorted(s, pos, side="right") - 1
    k = np.where(node >= 0, node, k)
    return pos, np.clip(k, 0, s.size - 2).astype(np.int64), node


def _profile_core(ev: Evaluation, step_m: float) -> dict[str, FloatArray]:
    s, v, t = ev.s_m, ev.speed_mps, ev.t_s
    pos, k, node = output_grid(ev, step_m)
    s_k, s_k1 = s[k], s[k + 1]
    ds = np.where(s_k1 > s_k, s_k1 - s_k, 1.0)
    frac = np.clip((pos - s_k) / ds, 0.0, 1.0)
    # Constant acceleration in the interval: v^2 is linear in s; time from the mean speed.
    v2 = v[k] ** 2 + (v[k + 1] ** 2 - v[k] ** 2) * frac
    v_x = np.sqrt(np.maximum(v2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_x = np.where(v[k] + v_x > 0, 2 * (pos - s_k) / (v[k] + v_x), 0.0)
    t_x = t[k] + dt_x
    dt_int = ev.intervals.dt_s[k]
    tf = np.where(dt_int > 0, np.clip((t_x - t[k]) / np.where(dt_int > 0, dt_int, 1.0), 0, 1), 0.0)
    e_x = ev.energy_j[k] + (ev.energy_j[k + 1] - ev.energy_j[k]) * tf
    soc_x = ev.soc[k] + (ev.soc[k + 1] - ev.soc[k]) * tf
    exact = node >= 0
    j = node[exact]
    v_x[exact], t_x[exact], e_x[exact], soc_x[exact] = v[j], t[j], ev.energy_j[j], ev.soc[j]
    return {"pos": pos, "k": k.astype(float), "v": v_x, "t": t_x, "e": e_x, "soc": soc_x}


def evaluation_profile(ev: Evaluation, step_m: float, route: Route | None = None) -> dict[str, Any]:
    """The ``profile`` shape of api.md on a grid of ``step_m`` (see :func:`output_grid`)."""
    core = _profile_core(ev, step_m)
    pos, k = core["pos"], core["k"].astype(np.int64)
    r = ev.intervals
    if route is not None:
        clipped = np.minimum(pos, route.length_m)
        limit = route.effective_speed_limit_mps[route.segment_at(clipped)]
        grade = 100 * np.tan(route.grade_rad[route.segment_at(clipped)])
    else:
        limit = ev.speed_limit_mps[k]
        grade = ev.grade_pct[k]
    motor_force = r.wheel_force_n + r.brake_force_n  # the motors' share; the brakes take the rest
    out = {
        "s_m": pos,
        "t_s": core["t"],
        "speed_kmh": core["v"] * KMH_PER_MPS,
        "speed_limit_kmh": np.where(np.isfinite(limit), limit * KMH_PER_MPS, np.nan),
        "accel_mps2": r.accel_mps2[k],
        "grade_pct": grade,
        "traction_force_n": motor_force[k],
        "brake_force_n": r.brake_force_n[k],
        "motor_torque_nm": r.torque_nm[k],
        "motor_speed_rpm": r.omega_radps[k] * RPM_PER_RADPS,
        "battery_power_kw": r.battery_power_w[k] / 1e3,
        "energy_kwh": core["e"] / J_PER_KWH,
        "soc": core["soc"],
    }
    return {key: _finite_list(val) for key, val in out.items()}


def _finite_list(values: Any) -> list[float | None]:
    """A float array as a JSON-safe list: NaN and inf become None (vectorised; ``_clean`` walks
    element by element, which cost ~0.5 ms a plan)."""
    a = np.asarray(values, dtype=float)
    finite = np.isfinite(a)
    if finite.all():
        return a.tolist()  # type: ignore[no-any-return]
    return np.where(finite, a, None).tolist()  # type: ignore[no-any-return]


def _violations(ev: Evaluation) -> list[dict[str, Any]]:
    return [
        _clean({
            "constraint": v.constraint, "start_s_m": v.start_s_m, "end_s_m": v.end_s_m, "start_t_s": v.start_t_s,
            "count": v.count, "value": v.value, "limit": v.limit, "unit": v.unit, "message": v.describe(),
        })
        for v in ev.violations
    ]


def _extras(extras: Mapping[str, Any]) -> dict[str, Any]:
    def conv(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return conv(x.tolist())
        if isinstance(x, Mapping):
            return {str(k): conv(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [conv(v) for v in x]
        if isinstance(x, np.generic):
            return x.item()
        return x

    return _clean(conv(dict(extras)))  # type: ignore[no-any-return]


# Planner extras that api.md puts in the profile: (source block or None for top level, source key,
# public key, factor). They sit on the planner's own nodes (its ``s_m``), held to the output grid.
_PROFILE_EXTRAS: tuple[tuple[str | None, str, str, float], ...] = (
    ("following", "lead_speed_mps", "lead_speed_kmh", KMH_PER_MPS),
    ("following", "gap_m", "gap_m", 1.0),
    ("following", "tiv_s", "tiv_s", 1.0),
    ("following", "ttc_s", "ttc_s", 1.0),
    (None, "lateral_offset_m", "lateral_offset_m", 1.0),
    (None, "heading_error_rad", "heading_error_rad", 1.0),
    (None, "steering_rad", "steering_rad", 1.0),
    (None, "lateral_accel_mps2", "lateral_accel_mps2", 1.0),
)
_SUMMARY_EXTRAS = ("mad_lateral_offset_m", "energy_by_source_kwh")


def _mode_profile(extras: Mapping[str, Any], pos: list[float]) -> dict[str, list[float | None]]:
    """The car-following and path-following profile columns of api.md on the output positions."""
    out: dict[str, list[float | None]] = {}
    at = np.asarray(pos, dtype=float)
    for block, key, public, factor in _PROFILE_EXTRAS:
        src = extras.get(block) if block else extras
        if not isinstance(src, Mapping) or key not in src or "s_m" not in src:
            continue
        s_src = np.asarray(src["s_m"], dtype=float)
        values = list(src[key])
        if s_src.size == 0 or len(values) != s_src.size:
            continue
        idx = np.clip(np.searchsorted(s_src, at + 1e-9, side="right") - 1, 0, s_src.size - 1)
        out[public] = [None if values[i] is None else float(values[i]) * factor for i in idx.tolist()]
    return out


def plan_response(plan: Plan, problem: PlanningProblem, step_m: float) -> dict[str, Any]:
    """The ``Plan`` shape of api.md, or an :class:`ApiProblem` for a run without a usable plan."""
    ev = plan.evaluation
    if not plan.success or ev is None:
        raise ApiProblem(status_problem(plan.status, plan.planner, plan.detail,
                                        solver={"name": plan.solver.name, "solve_time_ms": plan.solver.solve_time_ms,
                                                "iterations": plan.solver.iterations}))
    if not ev.feasible:
        # A success status with violations breaks the planner contract: refuse rather than serve it.
        first = ev.violations[0].describe()
        raise ApiProblem(status_problem(plan.status, plan.planner, f"but its profile violates a constraint: {first}"))
    out: dict[str, Any] = {
        "planner": plan.planner,
        "status": plan.status.value,
        "message": plan.message,
        "summary": evaluation_summary(ev, problem.preferences, plan.baseline),
        "profile": evaluation_profile(ev, step_m, problem.route),
        "solver": {
            **_extras(plan.solver.extras),
            "name": plan.solver.name,
            "solve_time_ms": plan.solver.solve_time_ms,
            "iterations": plan.solver.iterations,
        },
        "warnings": list(dict.fromkeys([*plan.warnings, *ev.warnings])),
        "baseline_profile": None,
    }
    out["profile"].update(_clean(_mode_profile(plan.solver.extras, out["profile"]["s_m"])))
    for key in _SUMMARY_EXTRAS:
        if key in plan.solver.extras:
            out["summary"][key] = _clean(_extras({key: plan.solver.extras[key]}))[key]
    if plan.baseline is not None:
        b = _profile_core(plan.baseline, step_m)
        out["baseline_profile"] = _clean(
            {"s_m": b["pos"].tolist(), "t_s": b["t"].tolist(), "speed_kmh": (b["v"] * KMH_PER_MPS).tolist()}
        )
    return out


def simulate_evaluation(req: SimulateRequest, limits: Limits = Limits()) -> tuple[Evaluation, PlanningProblem]:
    """Drive what the request says: its profile, else the cycle/trace as recorded, else the heuristic."""
    problem = problem_from_request(req, limits)
    pref = problem.preferences
    comfort: dict[str, Any] = {"max_accel_mps2": pref.max_accel_mps2, "max_decel_mps2": pref.max_decel_mps2,
                               "max_jerk_mps3": pref.max_jerk_mps3}
    if req.profile is not None:
        p = req.profile
        if len(p.s_m) > limits.max_route_points:
            raise _too_large("profile", len(p.s_m), limits.max_route_points, ("profile", "s_m"))
        if len(p.speed_kmh) != len(p.s_m):
            raise ProblemError(f"needs one speed per position ({len(p.s_m)}); got {len(p.speed_kmh)}",
                               ("profile", "speed_kmh"))
        ev = evaluate(problem.vehicle, problem.route, p.s_m, np.asarray(p.speed_kmh, dtype=float) / KMH_PER_MPS,
                      initial_speed_mps=problem.v0, final_speed_mps=problem.vf, **comfort)
    elif problem.reference_time_s is not None and problem.reference_speed_mps is not None:
        ev = evaluate_trace(problem.vehicle, problem.reference_time_s, problem.reference_speed_mps,
                            route=problem.route, **comfort)
    else:
        ev = heuristic_baseline(problem)
    return ev, problem


def simulate_response(req: SimulateRequest, limits: Limits = Limits()) -> dict[str, Any]:
    """The ``SimulateResponse`` shape: summary, profile and trace-miss flags."""
    ev, problem = simulate_evaluation(req, limits)
    viol = _violations(ev)
    misses = [v for v in viol if v["constraint"] == "torque_envelope"]
    return {
        "summary": evaluation_summary(ev, problem.preferences),
        "profile": evaluation_profile(ev, req.output_step_m, problem.route),
        "trace_miss": bool(misses),
        "trace_misses": misses,
        "violations": viol,
        "warnings": list(ev.warnings),
    }
