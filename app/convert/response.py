"""A :class:`~solvers.plan.Plan` or :class:`~solvers.evaluate.Evaluation` -> the typed response of api.md.

The responses are built as the response models of ``app/schemas/plan.py`` with
``model_construct`` (no validation: ~0.05 ms instead of ~0.6 ms for a WLTC profile; the tests
validate real responses against the committed OpenAPI document) and encoded by
``app.pool.tasks.encode`` (orjson; NaN becomes null); the profile's float columns stay NumPy
arrays, which orjson writes as the lists they would be. SI becomes the API's units here (kWh, km/h,
%, rpm), the profile is resampled to ``output_step_m``, and the planners' extras renamed to SI
are given back their api.md names by one table, :data:`EXTRAS_TO_API`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import orjson
from pydantic import BaseModel

from app.convert.limits import DEFAULT_LIMITS, Limits
from app.convert.problem import Prices, prices_from_request, simulate_evaluation
from app.convert.units import (
    J_PER_KWH,
    KMH_PER_MPS,
    MB_PER_BYTE,
    PCT_PER_FRACTION,
    RPM_PER_RADPS,
    W_PER_KW,
    WH_PER_KM_PER_J_PER_M,
)
from app.problems import ApiProblem, status_problem
from app.schemas.plan import (
    BaselineResponse,
    CompareResponse,
    CompareRow,
    PlanResponse,
    ProfileResponse,
    SignalPassageResponse,
    SimulateRequest,
    SimulateResponse,
    SolverResponse,
    SummaryResponse,
    TraceProfileResponse,
    ViolationResponse,
)
from solvers import Evaluation, Plan, PlanningProblem, Preferences, Route, Signal, Violation
from solvers.evaluate import MISS_CONSTRAINTS

__all__ = [
    "EXTRAS_TO_API",
    "PROFILE_FROM_EXTRAS",
    "SUMMARY_FROM_EXTRAS",
    "api_extras",
    "compare_response",
    "compare_row",
    "evaluation_profile",
    "evaluation_response",
    "evaluation_summary",
    "failed_row",
    "json_default",
    "jsonable",
    "output_grid",
    "plan_response",
    "simulate_response",
    "solver_block",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS

# The planners' extras in SI -> their api.md name, with the factor from SI to the API's unit. The
# one place these names meet (top-level keys of ``Plan.solver.extras``; a value may be a number,
# an array or a mapping of those).
EXTRAS_TO_API: dict[str, tuple[str, float]] = {
    "fit_rmse_w": ("fit_rmse_kw", 1 / W_PER_KW),  # analytical, mpc long horizon
    "peak_memory_bytes": ("peak_memory_mb", MB_PER_BYTE),  # dp
    "energy_j_per_m": ("energy_wh_per_km", WH_PER_KM_PER_J_PER_M),  # mpc car following
    "lead_energy_j_per_m": ("lead_energy_wh_per_km", WH_PER_KM_PER_J_PER_M),
    "savings_vs_lead": ("savings_vs_lead_pct", PCT_PER_FRACTION),
    "mean_speed_mps": ("mean_speed_kmh", KMH_PER_MPS),  # mpc path following
    "mad_speed_error_mps": ("mad_speed_error_kmh", KMH_PER_MPS),
    "energy_by_source_j": ("energy_by_source_kwh", 1 / J_PER_KWH),
    "energy_by_source_cumulative_j": ("energy_by_source_cumulative_kwh", 1 / J_PER_KWH),
    "mechanical_energy_j": ("mechanical_energy_kwh", 1 / J_PER_KWH),
    "electric_loss_j": ("electric_loss_kwh", 1 / J_PER_KWH),
    "auxiliary_energy_j": ("auxiliary_energy_kwh", 1 / J_PER_KWH),
    "model_battery_energy_j": ("model_battery_energy_kwh", 1 / J_PER_KWH),
}
# Extras (API names) that api.md puts in the summary too.
SUMMARY_FROM_EXTRAS = ("mad_lateral_offset_m", "energy_by_source_kwh")
# Extras that api.md puts in the profile: (source block or None for top level, SI key, API column,
# factor). They sit on the planner's own nodes (its ``s_m``), held to the output grid.
PROFILE_FROM_EXTRAS: tuple[tuple[str | None, str, str, float], ...] = (
    ("following", "lead_speed_mps", "lead_speed_kmh", KMH_PER_MPS),
    ("following", "gap_m", "gap_m", 1.0),
    ("following", "tiv_s", "tiv_s", 1.0),
    ("following", "ttc_s", "ttc_s", 1.0),
    (None, "lateral_offset_m", "lateral_offset_m", 1.0),
    (None, "heading_error_rad", "heading_error_rad", 1.0),
    (None, "steering_rad", "steering_rad", 1.0),
    (None, "lateral_accel_mps2", "lateral_accel_mps2", 1.0),
)
# Violation units shown in the API's unit (the evaluation reports SI).
_VIOLATION_UNITS = {"m/s": ("km/h", KMH_PER_MPS)}


# --- summary -------------------------------------------------------------------------------


def _jerk_integral(ev: Evaluation) -> float:
    """Integral of jerk^2 over time (m^2/s^5), with the evaluation's jerk and midpoint spacing."""
    dt = ev.intervals.dt_s
    if dt.size < 2:
        return 0.0
    # In place: the arrays are long (~23,000 on WLTC); the same products and the same np.sum.
    dt_mid = np.add(dt[1:], dt[:-1])
    dt_mid *= 0.5
    j2 = np.square(ev.jerk_mps3)
    j2 *= dt_mid
    return float(np.sum(j2))


def _baseline(plan_ev: Evaluation, baseline: Evaluation) -> BaselineResponse:
    e, b = plan_ev.summary.energy_j, baseline.summary.energy_j
    return BaselineResponse.model_construct(
        energy_kwh=b / J_PER_KWH,
        trip_time_s=baseline.summary.trip_time_s,
        savings_pct=PCT_PER_FRACTION * (b - e) / b if b != 0 else 0.0,
    )


def evaluation_summary(ev: Evaluation, prefs: Preferences, prices: Prices, baseline: Evaluation | None = None,
                       extras: Mapping[str, Any] | None = None) -> SummaryResponse:
    """The ``summary`` of api.md (kWh, km/h, the report's currency) for one evaluation, with the
    baseline when given and the planner's summary extras (API names, :data:`SUMMARY_FROM_EXTRAS`)."""
    s = ev.summary
    price = prices.energy_per_kwh
    energy_kwh = s.energy_j / J_PER_KWH
    fuel: dict[str, float | None] = {}
    if s.fuel_l is not None:
        fuel_cost = s.fuel_l * prices.fuel_per_l
        # The fuel's energy priced per kWh, so time and jerk convert at the fuel's price too.
        price = fuel_cost / energy_kwh if energy_kwh > 0 else 0.0
        fuel = {"fuel_l": s.fuel_l, "fuel_l_per_100km": s.fuel_l_per_100km, "fuel_kg": s.fuel_kg,
                "co2_kg": s.co2_kg, "fuel_cost": fuel_cost}
    drivability_j = (prefs.time_weight_w or 0.0) * s.trip_time_s + prefs.jerk_weight * _jerk_integral(ev)
    return SummaryResponse.model_construct(
        energy_kwh=energy_kwh,
        energy_wh_per_km=s.energy_j / s.distance_m * WH_PER_KM_PER_J_PER_M if s.distance_m > 0 else math.nan,
        trip_time_s=s.trip_time_s,
        distance_m=s.distance_m,
        mean_speed_kmh=s.mean_speed_mps * KMH_PER_MPS,
        regen_kwh=s.regen_j / J_PER_KWH,
        friction_brake_kwh=s.friction_brake_j / J_PER_KWH,
        max_accel_mps2=s.max_accel_mps2,
        max_decel_mps2=s.max_decel_mps2,
        rms_jerk_mps3=s.rms_jerk_mps3,
        energy_cost=energy_kwh * price,
        drivability_cost=drivability_j / J_PER_KWH * price,
        final_soc=s.final_soc if math.isfinite(s.final_soc) else None,
        min_soc=s.min_soc if math.isfinite(s.min_soc) else None,
        baseline=None if baseline is None else _baseline(ev, baseline),
        signals=[SignalPassageResponse.model_construct(s_m=p.s_m, arrival_s=p.arrival_s, departure_s=p.departure_s,
                                                       stopped=p.stopped, wait_s=p.wait_s)
                 for p in ev.signals] if ev.signals else None,
        **fuel,
        **{k: extras[k] for k in SUMMARY_FROM_EXTRAS if extras and k in extras},
    )


# --- profile -------------------------------------------------------------------------------


def _clip_int(x: IntArray, lo: int, hi: int) -> IntArray:
    """``np.clip`` of an integer array (the same values, at half the cost of its Python wrapper)."""
    return np.minimum(np.maximum(x, lo), hi)


def output_grid(ev: Evaluation, step_m: float, extra_m: Sequence[float] = ()) -> tuple[FloatArray, IntArray, IntArray]:
    """Output positions every ``step_m`` (plus the end and the ``extra_m`` positions: traffic signals),
    with both copies of each standing node.

    Returns the positions, the interval each lies in (for held interval values; the departure
    interval at a stop) and, for the standing nodes taken as they are, their node index (else -1).
    """
    s = ev.s_m
    length = float(s[-1])
    n_out = max(1, math.ceil(length / step_m - 1e-9))
    grid = np.minimum(np.arange(n_out + 1) * step_m, length)
    grid[-1] = length
    if len(extra_m):
        grid = np.unique(np.concatenate([grid, np.clip(np.asarray(extra_m, dtype=float), 0.0, length)]))
    # The grid is sorted. Interval index of a grid point: the last node at or before it.
    k_grid = np.searchsorted(s, grid, side="right") - 1
    standing = np.flatnonzero(s[1:] <= s[:-1])  # ds <= 0, without the diff array (s is long: ~23,000 on WLTC)
    if not standing.size:
        return grid, _clip_int(k_grid, 0, s.size - 2), np.full(grid.size, -1, dtype=np.int64)
    # Both nodes of each standing interval, once each (np.unique's own sort and checks cost twice this).
    dup_nodes = np.concatenate([standing, standing + 1]).astype(np.int64, copy=False)
    dup_nodes.sort()
    dup_nodes = dup_nodes[np.concatenate(([True], dup_nodes[1:] != dup_nodes[:-1]))]
    dup_s = s[dup_nodes]  # sorted: s never decreases; at least two
    # Grid points on a standing node give way to its two copies.
    j = _clip_int(np.searchsorted(dup_s, grid), 1, dup_s.size - 1)
    keep = np.minimum(np.abs(grid - dup_s[j - 1]), np.abs(grid - dup_s[j])) > 1e-9
    grid, k_grid = grid[keep], k_grid[keep]
    pos = np.concatenate([grid, dup_s])
    node = np.concatenate([np.full(grid.size, -1, dtype=np.int64), dup_nodes])
    order = np.lexsort((node, pos))
    # An exact node starts its own interval (the departure interval at a stop).
    k = np.concatenate([k_grid, dup_nodes])[order]
    return pos[order], _clip_int(k, 0, s.size - 2), node[order]


@dataclasses.dataclass(frozen=True, slots=True)
class _Core:
    """Node quantities on the output grid: positions, intervals, speed, time, energy, SOC
    (energy and SOC None when not asked for: a trace profile)."""

    pos: FloatArray
    k: IntArray
    v: FloatArray
    t: FloatArray
    e: FloatArray | None
    soc: FloatArray | None
    fuel_l: FloatArray | None = None


def _profile_core(ev: Evaluation, step_m: float, extra_m: Sequence[float] = (), energy: bool = True) -> _Core:
    """The evaluation's node quantities (SI) at the :func:`output_grid` positions: speed and time
    at constant acceleration between nodes, energy, SOC and fuel linear in time; ``energy=False``
    leaves out the last three (a trace profile shows only time and speed)."""
    s, v, t = ev.s_m, ev.speed_mps, ev.t_s
    pos, k, node = output_grid(ev, step_m, extra_m)
    # Each node array is gathered once at k and k + 1 (the expressions below reuse them).
    k1 = k + 1
    s_k, s_k1, v_k, t_k = s[k], s[k1], v[k], t[k]
    d = pos - s_k
    frac = np.clip(d / np.where(s_k1 > s_k, s_k1 - s_k, 1.0), 0.0, 1.0)
    # Constant acceleration in the interval: v^2 is linear in s; time from the mean speed.
    v2_k = v_k**2
    v_x = np.sqrt(np.maximum(v2_k + (v[k1] ** 2 - v2_k) * frac, 0.0))
    mean2 = v_k + v_x
    moving = mean2 > 0
    t_x = t_k + np.where(moving, 2 * d / np.where(moving, mean2, 1.0), 0.0)
    exact = node >= 0
    j = node[exact]
    v_x[exact] = v[j]
    if not energy:
        t_x[exact] = t[j]
        return _Core(pos, k, v_x, t_x, None, None)
    dt_int = ev.intervals.dt_s[k]
    timed = dt_int > 0
    tf = np.where(timed, np.clip((t_x - t_k) / np.where(timed, dt_int, 1.0), 0, 1), 0.0)
    t_x[exact] = t[j]
    e_k = ev.energy_j[k]
    e_x = e_k + (ev.energy_j[k1] - e_k) * tf
    soc_k = ev.soc[k]
    soc_x = soc_k + (ev.soc[k1] - soc_k) * tf
    e_x[exact], soc_x[exact] = ev.energy_j[j], ev.soc[j]
    fuel_x = None
    if ev.fuel_l is not None:
        fuel_k = ev.fuel_l[k]
        fuel_x = fuel_k + (ev.fuel_l[k1] - fuel_k) * tf
        fuel_x[exact] = ev.fuel_l[j]
    return _Core(pos, k, v_x, t_x, e_x, soc_x, fuel_x)


def _column(values: Any) -> Any:
    """A float column as a contiguous float64 array, which orjson (``OPT_SERIALIZE_NUMPY``) writes
    with the same bytes as the list of its floats (the same formatting, NaN and inf as null)
    without making a Python float per value (a WLTC plan has ~8,000)."""
    return np.ascontiguousarray(values, dtype=np.float64)


def _columns(ev: Evaluation, step_m: float, route: Route | None) -> dict[str, Any]:
    signals = route.signals if route is not None else ()
    core = _profile_core(ev, step_m, [sg.s_m for sg in signals])
    pos, k = core.pos, core.k
    r = ev.intervals
    if route is not None:
        seg = route.segment_at(np.minimum(pos, route.length_m))
        limit = route.effective_speed_limit_mps[seg]
        grade_rad = route.grade_rad[seg]
    else:
        limit, grade_rad = ev.speed_limit_mps[k], ev.grade_rad[k]
    brake = r.brake_force_n[k]
    out = {
        "s_m": pos,
        "t_s": core.t,
        "speed_kmh": core.v * KMH_PER_MPS,
        "speed_limit_kmh": limit * KMH_PER_MPS,
        "accel_mps2": r.accel_mps2[k],
        "grade_pct": PCT_PER_FRACTION * np.tan(grade_rad),
        "traction_force_n": r.wheel_force_n[k] + brake,  # the motors' share; the brakes take the rest
        "brake_force_n": brake,
        "motor_torque_nm": r.torque_nm[k],
        "motor_speed_rpm": r.omega_radps[k] * RPM_PER_RADPS,
        "battery_power_kw": r.battery_power_w[k] / W_PER_KW,
        "energy_kwh": core.e / J_PER_KWH,
        "soc": core.soc,
    }
    # Arrays, not lists: encode (orjson) writes them as JSON arrays with the same bytes.
    cols: dict[str, Any] = {key: _column(val) for key, val in out.items()}
    if r.gear is not None and r.fuel_rate_kg_per_s is not None and core.fuel_l is not None:
        # An engine: the electric-only columns are null, the engine's are added.
        nulls: list[Any] = [None] * pos.size
        cols.update({"motor_torque_nm": nulls, "motor_speed_rpm": nulls, "soc": nulls})
        cols["gear"] = r.gear[k].tolist()
        cols["engine_speed_rpm"] = _column(r.omega_radps[k] * RPM_PER_RADPS)
        cols["engine_torque_nm"] = _column(r.torque_nm[k])
        cols["fuel_rate_g_per_s"] = _column(r.fuel_rate_kg_per_s[k] * 1e3)
        cols["fuel_l"] = _column(core.fuel_l)
    if signals:
        cols["signal_state"] = signal_states(signals, core.pos, core.t)
    return cols


def signal_states(signals: Sequence[Signal], pos: FloatArray, t_s: FloatArray) -> list[str | None]:
    """``green``/``red`` on the rows at a signal's stop line (the light at that row's time, no margin),
    None elsewhere."""
    out: list[str | None] = [None] * pos.size
    for sg in signals:
        for i in np.flatnonzero(np.abs(pos - sg.s_m) <= 1e-6).tolist():
            out[i] = "green" if sg.is_green(float(t_s[i])) else "red"
    return out


def evaluation_profile(ev: Evaluation, step_m: float, route: Route | None = None,
                       extras: Mapping[str, Any] | None = None) -> ProfileResponse:
    """The ``profile`` of api.md on a grid of ``step_m`` (see :func:`output_grid`), with the mode
    columns a planner's ``extras`` carry (:data:`PROFILE_FROM_EXTRAS`)."""
    cols: dict[str, Any] = _columns(ev, step_m, route)
    if extras:
        cols.update(_mode_profile(extras, cols["s_m"]))
    return ProfileResponse.model_construct(**cols)


def _mode_profile(extras: Mapping[str, Any], pos: Sequence[float | None]) -> dict[str, list[float | None]]:
    """The car-following and path-following profile columns of api.md on the output positions."""
    out: dict[str, list[float | None]] = {}
    at = np.asarray(pos, dtype=float)
    for block, key, public, factor in PROFILE_FROM_EXTRAS:
        src = extras.get(block) if block else extras
        if not isinstance(src, Mapping) or key not in src or "s_m" not in src:
            continue
        s_src = np.asarray(src["s_m"], dtype=float)
        values = list(src[key])
        if s_src.size == 0 or len(values) != s_src.size:
            continue
        idx = np.clip(np.searchsorted(s_src, at + 1e-9, side="right") - 1, 0, s_src.size - 1)
        held = [None if values[i] is None else float(values[i]) * factor for i in idx.tolist()]
        out[public] = [x if x is None or math.isfinite(x) else None for x in held]
    return out


def _trace_profile(ev: Evaluation, step_m: float) -> TraceProfileResponse:
    core = _profile_core(ev, step_m, energy=False)
    return TraceProfileResponse.model_construct(s_m=_column(core.pos), t_s=_column(core.t),
                                                speed_kmh=_column(core.v * KMH_PER_MPS))


# --- solver block, violations -------------------------------------------------------------


def _scaled(value: Any, factor: float) -> Any:
    if isinstance(value, Mapping):
        return {k: _scaled(v, factor) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value * factor
    if isinstance(value, list | tuple):
        return [_scaled(v, factor) for v in value]
    if isinstance(value, int | float | np.number) and not isinstance(value, bool):
        return value * factor
    return value


def api_extras(extras: Mapping[str, Any]) -> dict[str, Any]:
    """A planner's extras with the keys of :data:`EXTRAS_TO_API` in the API's names and units."""
    out: dict[str, Any] = {}
    for key, value in extras.items():
        if key in EXTRAS_TO_API:
            name, factor = EXTRAS_TO_API[key]
            out[name] = _scaled(value, factor)
        else:
            out[str(key)] = value
    return out


def solver_block(plan: Plan, extras: Mapping[str, Any] | None = None) -> SolverResponse:
    """The ``solver`` block: name, time, iterations and the planner's extras (API names)."""
    s = plan.solver
    more = api_extras(s.extras) if extras is None else extras
    return SolverResponse.model_construct(**{**more, "name": s.name, "solve_time_ms": s.solve_time_ms,
                                             "iterations": s.iterations})


def _violation(v: Violation) -> ViolationResponse:
    unit, factor = _VIOLATION_UNITS.get(v.unit, (v.unit, 1.0))
    shown = dataclasses.replace(v, value=v.value * factor, limit=v.limit * factor, unit=unit) if factor != 1.0 else v
    return ViolationResponse.model_construct(
        constraint=v.constraint, start_s_m=v.start_s_m, end_s_m=v.end_s_m,
        start_t_s=v.start_t_s if math.isfinite(v.start_t_s) else None, count=v.count,
        value=shown.value, limit=shown.limit, unit=unit, message=v.describe(),
    )


# --- responses -----------------------------------------------------------------------------


def _usable(plan: Plan) -> Evaluation:
    """The plan's evaluation, or the problem to answer with when there is no usable plan."""
    ev = plan.evaluation
    if not plan.success or ev is None:
        raise ApiProblem(status_problem(plan.status, plan.planner, plan.detail,
                                        solver={"name": plan.solver.name, "solve_time_ms": plan.solver.solve_time_ms,
                                                "iterations": plan.solver.iterations}))
    if not ev.feasible:
        # A success status with violations breaks the planner contract: refuse rather than serve it.
        first = ev.violations[0].describe()
        raise ApiProblem(status_problem(plan.status, plan.planner, f"but its profile violates a constraint: {first}"))
    return ev


def plan_response(plan: Plan, problem: PlanningProblem, step_m: float, prices: Prices) -> PlanResponse:
    """The ``Plan`` of api.md, or an :class:`ApiProblem` for a run without a usable plan."""
    ev = _usable(plan)
    extras = api_extras(plan.solver.extras)
    return PlanResponse.model_construct(
        planner=plan.planner,
        status=plan.status.value,
        message=plan.message,
        summary=evaluation_summary(ev, problem.preferences, prices, plan.baseline, extras),
        profile=evaluation_profile(ev, step_m, problem.route, plan.solver.extras),
        solver=solver_block(plan, extras),
        warnings=list(dict.fromkeys([*plan.warnings, *ev.warnings])),
        baseline_profile=None if plan.baseline is None else _trace_profile(plan.baseline, step_m),
    )


def simulate_response(req: SimulateRequest, limits: Limits = DEFAULT_LIMITS) -> SimulateResponse:
    """``/v1/simulate``: what the request drives (:func:`~app.convert.problem.simulate_evaluation`), evaluated."""
    ev, problem = simulate_evaluation(req, limits)
    return evaluation_response(ev, problem, req.output_step_m, prices_from_request(req))


def evaluation_response(ev: Evaluation, problem: PlanningProblem, step_m: float, prices: Prices) -> SimulateResponse:
    """The ``SimulateResponse``: summary, profile, trace misses and the other violations (API units)."""
    viol = [_violation(v) for v in ev.violations]
    misses = [v for v in viol if v.constraint in MISS_CONSTRAINTS]
    return SimulateResponse.model_construct(
        summary=evaluation_summary(ev, problem.preferences, prices),
        profile=evaluation_profile(ev, step_m, problem.route),
        trace_miss=bool(misses),
        trace_misses=misses,
        violations=viol,
        warnings=list(ev.warnings),
    )


def compare_row(plan: Plan, problem: PlanningProblem, baseline: Evaluation, prices: Prices) -> CompareRow:
    """One planner's row: its summary against the shared ``baseline`` (or an :class:`ApiProblem`)."""
    ev = _usable(plan)
    return CompareRow.model_construct(planner=plan.planner, status=plan.status.value,
                                      summary=evaluation_summary(ev, problem.preferences, prices, baseline),
                                      solver=solver_block(plan), error=None)


def failed_row(planner: str, problem_body: dict[str, Any]) -> CompareRow:
    """The row of a planner that ended with a problem."""
    return CompareRow.model_construct(planner=planner, status="failed", summary=None, solver=None, error=problem_body)


def compare_response(baseline: Evaluation, rows: list[CompareRow]) -> CompareResponse:
    """Summaries side by side, each against ``baseline``."""
    base = BaselineResponse.model_construct(energy_kwh=baseline.summary.energy_j / J_PER_KWH,
                                            trip_time_s=baseline.summary.trip_time_s, savings_pct=0.0)
    return CompareResponse.model_construct(baseline=base, rows=rows)


# --- JSON ----------------------------------------------------------------------------------


def json_default(obj: Any) -> Any:
    """orjson's ``default``: a response model as its fields set (and extras), NumPy as lists and numbers."""
    if isinstance(obj, BaseModel):
        fields = obj.model_fields_set
        out = {k: v for k, v in obj.__dict__.items() if k in fields}
        if obj.__pydantic_extra__:
            out.update(obj.__pydantic_extra__)
        return out
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def jsonable(obj: Any) -> Any:
    """Plain JSON data (dicts, lists, numbers; NaN as None) of a response model or any encodable value."""
    return orjson.loads(orjson.dumps(obj, default=json_default, option=JSON_OPTIONS))
