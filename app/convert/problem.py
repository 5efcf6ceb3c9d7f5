"""A plan, compare or simulate request -> the :class:`~solvers.problem.PlanningProblem` it describes (SI).

Also what the service needs beside the problem: the prices of the report (``solvers`` plans
energy, not money) and, for ``/v1/simulate``, the evaluation of what the request drives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.convert.limits import DEFAULT_LIMITS, Limits, check_output_nodes, simulate_cost
from app.convert.route import route_from_spec, shipped_cycle_reference
from app.convert.units import KMH_PER_MPS
from app.convert.vehicle import vehicle_from_ref
from app.schemas.plan import PlanRequest, PreferencesSpec, SimulateRequest
from solvers import (
    Evaluation,
    PlanningProblem,
    Preferences,
    ProblemError,
    evaluate,
    evaluate_trace,
    heuristic_baseline,
)

__all__ = ["Prices", "prices_from_request", "problem_from_request", "simulate_evaluation"]

# Preferences of the API that are the report's, not the planners'.
_REPORT_PREFERENCES = frozenset({"energy_price_per_kwh", "fuel_price_per_l"})


@dataclass(frozen=True, slots=True)
class Prices:
    """What the report prices energy at (the request's currency per kWh)."""

    energy_per_kwh: float = 0.18
    fuel_per_l: float = 1.51


def prices_from_request(req: PlanRequest | SimulateRequest) -> Prices:
    """The prices of the request's preferences."""
    return Prices(energy_per_kwh=req.preferences.energy_price_per_kwh, fuel_per_l=req.preferences.fuel_price_per_l)


# The API's trip-time preferences: at most one per request (SI names in ``solvers.TIME_PREFERENCES``).
TIME_PREFERENCES_API = ("time_weight_w", "target_trip_time_s", "max_trip_time_s", "extra_time_pct")


def _preferences(p: PreferencesSpec) -> Preferences:
    given = [name for name in TIME_PREFERENCES_API if getattr(p, name) is not None]
    if len(given) > 1:
        msg = (f"give at most one of {', '.join(TIME_PREFERENCES_API)}: each sets the trip time; "
               f"got {' and '.join(given)}")
        raise ProblemError(msg, ("preferences",), errors=[(("preferences", name), msg) for name in given])
    values = {k: v for k, v in p.model_dump().items() if k not in _REPORT_PREFERENCES}
    pct = values.pop("extra_time_pct")
    return Preferences(**values, extra_time=None if pct is None else pct / 100.0)


def _kmh(value: float | None) -> float | None:
    return None if value is None else value / KMH_PER_MPS


def problem_from_request(req: PlanRequest | SimulateRequest, limits: Limits = DEFAULT_LIMITS) -> PlanningProblem:
    """The planning problem a request describes (SI units), refused before any work when its returned
    profile would exceed ``limits.max_output_nodes``."""
    vehicle = vehicle_from_ref(req.vehicle)
    route, cycle = route_from_spec(req.route, limits)
    check_output_nodes(route, req.output_step_m, limits)
    ref_t: tuple[float, ...] | None = None
    ref_v: tuple[float, ...] | None = None
    if req.route.cycle is not None and cycle is not None:  # a shipped cycle: its tuples are made once
        ref_t, ref_v = shipped_cycle_reference(req.route.cycle)
    elif cycle is not None:
        ref_t, ref_v = tuple(cycle.time_s.tolist()), tuple(cycle.speed_mps.tolist())
    return PlanningProblem(
        vehicle,
        route,
        _preferences(req.preferences),
        initial_speed_mps=_kmh(req.initial_speed_kmh),
        final_speed_mps=_kmh(req.final_speed_kmh),
        reference_time_s=ref_t,
        reference_speed_mps=ref_v,
    )


def simulate_evaluation(req: SimulateRequest, limits: Limits = DEFAULT_LIMITS) -> tuple[Evaluation, PlanningProblem]:
    """Drive what the request says: its profile, else the cycle/trace as recorded, else the heuristic."""
    problem = problem_from_request(req, limits)
    pref = problem.preferences
    comfort: dict[str, Any] = {"max_accel_mps2": pref.max_accel_mps2, "max_decel_mps2": pref.max_decel_mps2,
                               "max_jerk_mps3": pref.max_jerk_mps3}
    # Its size and cost first (the profile's points, the trace's samples or the heuristic's grid):
    # refused before the evaluation when over the operator limits.
    simulate_cost(problem, None if req.profile is None else len(req.profile.s_m), limits)
    if req.profile is not None:
        p = req.profile
        if len(p.speed_kmh) != len(p.s_m):
            raise ProblemError(f"needs one speed per position ({len(p.s_m)}); got {len(p.speed_kmh)}",
                               ("profile", "speed_kmh"))
        ev = evaluate(problem.vehicle, problem.route, p.s_m, np.asarray(p.speed_kmh, dtype=float) / KMH_PER_MPS,
                      initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
                      signal_margin_s=pref.signal_margin_s, **comfort)
    elif problem.reference_time_s is not None and problem.reference_speed_mps is not None:
        ev = evaluate_trace(problem.vehicle, problem.reference_time_s, problem.reference_speed_mps,
                            route=problem.route, **comfort)
    else:
        ev = heuristic_baseline(problem)
    return ev, problem
