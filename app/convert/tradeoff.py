"""A trade-off request -> :func:`solvers.tradeoff.tradeoff` (SI) -> the ``TradeoffResponse`` (kWh, %).

Also the cost of a request before any work (:func:`check_tradeoff_cost`): the planner's estimate
for each point, bounded by the operator's ``ECOPLAN_MAX_TRADEOFF_SECONDS`` and ``ECOPLAN_MAX_MEMORY_MB``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from app.convert.limits import DEFAULT_LIMITS, Limits
from app.convert.options import options_to_si
from app.convert.problem import Prices, prices_from_request, problem_from_request
from app.convert.response import evaluation_summary
from app.convert.units import J_PER_KWH
from app.problems import ApiProblem, problem_from_exception, status_problem
from app.schemas.plan import BaselineResponse, SolverResponse
from app.schemas.tradeoff import DEFAULT_POINTS, TradeoffPoint, TradeoffRequest, TradeoffResponse
from solvers import EcoplanError, PlanningProblem, Preferences, Status
from solvers.plan import CancelCheck, ProgressCallback, WorkEstimate
from solvers.tradeoff import Tradeoff, estimate_tradeoff, tradeoff

__all__ = ["check_tradeoff_cost", "run_tradeoff", "tradeoff_cost", "tradeoff_response"]


def _args(req: TradeoffRequest) -> dict[str, Any]:
    if req.points is not None and req.trip_times_s is not None:
        msg = "give points or trip_times_s, not both"
        raise ApiProblem.of("validation", msg, errors=[(("body", "points"), msg), (("body", "trip_times_s"), msg)])
    return {"points": req.points if req.points is not None else DEFAULT_POINTS, "trip_times_s": req.trip_times_s}


def tradeoff_cost(req: TradeoffRequest, limits: Limits = DEFAULT_LIMITS) -> WorkEstimate:
    """The planner's estimate of the whole request (every point; see :func:`solvers.tradeoff.estimate_tradeoff`)."""
    problem = problem_from_request(req, limits)
    from solvers.planners import get_planner

    get_planner(req.planner)
    return estimate_tradeoff(problem, req.planner, options_to_si(req.options) or None, **_args(req))


def check_tradeoff_cost(req: TradeoffRequest, *, max_seconds: float, max_memory_mb: float,
                        limits: Limits = DEFAULT_LIMITS) -> WorkEstimate:
    """The request's estimate, refused (422 ``limit-exceeded``) before any work when it is estimated to
    take more than ``max_seconds`` (s) or ``max_memory_mb`` (MiB)."""
    est = tradeoff_cost(req, limits)
    n = int(est.details.get("points", 0))
    if est.seconds > max_seconds:
        raise ApiProblem.of(
            "limit-exceeded",
            f"the trade-off of {n} points with {req.planner} is estimated at {est.seconds:.3g} s; the limit is "
            f"{max_seconds:g} s (the server's ECOPLAN_MAX_TRADEOFF_SECONDS): ask for fewer points or a coarser grid",
            errors=[(("body", "trip_times_s" if req.trip_times_s is not None else "points"),
                     f"{n} points at about {est.details.get('seconds_per_point', 0.0):.3g} s each exceed the limit")],
            limit=max_seconds, given=est.seconds, setting="ECOPLAN_MAX_TRADEOFF_SECONDS",
        )
    if est.memory_bytes > max_memory_mb * 2**20:
        raise ApiProblem.of(
            "limit-exceeded",
            f"the trade-off with {req.planner} is estimated to need {est.memory_bytes / 2**20:.4g} MiB; the limit is "
            f"{max_memory_mb:g} MiB (the server's ECOPLAN_MAX_MEMORY_MB): use a coarser grid",
            errors=[(("body", "options"), "the grid needs more memory than the server allows")],
            limit=max_memory_mb, given=est.memory_bytes / 2**20, setting="ECOPLAN_MAX_MEMORY_MB",
        )
    return est


def run_tradeoff(req: TradeoffRequest, limits: Limits = DEFAULT_LIMITS, progress: ProgressCallback | None = None,
                 cancel: CancelCheck | None = None) -> TradeoffResponse:
    """Plan the request's front and convert it to the response."""
    args = _args(req)
    problem = problem_from_request(req, limits)

    def cancelled() -> ApiProblem:
        return ApiProblem(status_problem(Status.CANCELLED, req.planner, "(the trade-off was cancelled)"))

    try:
        tr = tradeoff(problem, req.planner, options_to_si(req.options) or None,
                      max_slowdown=req.max_slowdown_pct / 100, progress=progress, cancel=cancel, **args)
    except EcoplanError:
        if cancel is not None and cancel():
            raise cancelled() from None
        raise
    if cancel is not None and cancel():  # nobody waits for a cancelled front, however far it got
        raise cancelled()
    return tradeoff_response(tr, problem, prices_from_request(req))


def _with_weight(pref: Preferences, beta_w: float | None) -> Preferences:
    return dataclasses.replace(pref, time_weight_w=beta_w, target_trip_time_s=None, max_trip_time_s=None,
                               extra_time=None)


def tradeoff_response(tr: Tradeoff, problem: PlanningProblem, prices: Prices) -> TradeoffResponse:
    """The response of a front: every point a plan summary (flattened), its status and time weight."""
    base_s = tr.baseline.summary
    points: list[TradeoffPoint] = []
    for p in tr.points:
        ev = p.evaluation
        if p.plan is None or ev is None:
            err = problem_from_exception(p.error) if p.error is not None else None
            status = "failed" if p.plan is None else p.plan.status.value
            points.append(TradeoffPoint.model_construct(
                trip_time_s=None, energy_kwh=None, status=status, time_weight_w=p.time_weight_w,
                target_trip_time_s=p.target_trip_time_s, fastest=p.fastest, rises=False, savings_pct=None,
                extra_time_pct=None, baseline=None, solver=None, warnings=[], error=err))
            continue
        summ = evaluation_summary(ev, _with_weight(problem.preferences, p.time_weight_w), prices, tr.baseline)
        fields = {k: v for k, v in summ.__dict__.items() if k in summ.model_fields_set}
        fields.update(summ.__pydantic_extra__ or {})
        baseline = fields.pop("baseline")
        s = p.plan.solver
        points.append(TradeoffPoint.model_construct(
            **fields,
            status=p.plan.status.value, time_weight_w=p.time_weight_w, target_trip_time_s=p.target_trip_time_s,
            fastest=p.fastest, rises=p.rises, savings_pct=baseline.savings_pct if baseline is not None else None,
            extra_time_pct=100.0 * (ev.summary.trip_time_s / base_s.trip_time_s - 1.0),
            baseline=baseline,
            solver=SolverResponse.model_construct(name=s.name, solve_time_ms=s.solve_time_ms, iterations=s.iterations),
            warnings=list(p.plan.warnings), error=None))
    base = BaselineResponse.model_construct(energy_kwh=base_s.energy_j / J_PER_KWH, trip_time_s=base_s.trip_time_s,
                                            savings_pct=0.0)
    return TradeoffResponse.model_construct(
        planner=tr.planner, points=points, fastest_trip_time_s=tr.fastest_trip_time_s, baseline=base,
        warnings=list(tr.warnings), solver={"solve_time_ms": tr.solve_time_ms, "shared_work": tr.shared_work})
