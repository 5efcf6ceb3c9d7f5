"""What a request may cost: operator limits, checked from the inputs before any work starts.

Every request's cost is estimated from its inputs alone and refused with a 422 ``limit-exceeded``
problem naming the field and the server setting when it is over a limit:

- points of the returned profile (route length / ``output_step_m``): :func:`check_output_nodes`;
- a planner run (DP cells, transitions and memory from its grid; MPC intervals x updates, steps x
  horizon; ...): the planner's own ``estimate`` (:class:`~solvers.plan.WorkEstimate`) against
  ``max_memory_mb`` and ``max_work_seconds``: :func:`check_work` (generic: any endpoint that runs a
  planner calls it with the estimate), :func:`plan_cost` (estimate, blame, check);
- an evaluation without a planner (``/v1/simulate``: the trace's samples, the profile's points or
  the heuristic driver's grid): :func:`simulate_cost`;
- a compare (its planners one after the other in one task) and a batch (the sum of its items):
  :func:`request_cost`, :func:`check_batch`.

The limits are the operator's (``ECOPLAN_*`` settings, passed in the task payload's ``limits``);
no client option can raise them. The same functions run in the API process (before a request is
queued) and in the worker (before the planner is called), so a request is refused the same way
wherever it is checked.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from app.problems import ApiProblem
from solvers import Route
from solvers.plan import Planner, WorkEstimate
from solvers.problem import PlanningProblem

__all__ = [
    "BYTES_PER_MB",
    "DEFAULT_LIMITS",
    "Limits",
    "RequestCost",
    "check_batch",
    "check_output_nodes",
    "check_work",
    "output_nodes",
    "plan_cost",
    "request_cost",
    "simulate_cost",
    "too_large",
]

BYTES_PER_MB = 2**20
"""``max_memory_mb`` counts MiB (2^20 bytes)."""

# /v1/simulate's evaluation, measured (tracemalloc peak, CPU time; 2 shared cores): a recorded
# trace ~600 B and ~33 us per sample (100 000 samples: 61 MB, 3.3 s), a distance grid ~200 B and
# ~1.1 us per node (the heuristic driver on 1000 km at its 200 000 nodes: 39 MB, 0.22 s).
_EVAL_FIXED_BYTES = 2_000_000
_EVAL_TRACE_SAMPLE_BYTES = 650
_EVAL_NODE_BYTES = 220
_EVAL_FIXED_S = 0.01
_EVAL_TRACE_SAMPLE_S = 35e-6
_EVAL_NODE_S = 1.2e-6
# The heuristic driver's grid: 1 m, coarser on routes over 200 km (solvers.baselines._default_step).
_HEURISTIC_NODES = 200_000


@dataclass(frozen=True, slots=True)
class Limits:
    """The operator limits of one request (``ECOPLAN_*`` settings of the same names): route points and
    length, points of the returned profile, and what one planner run and one batch may cost."""

    max_route_points: int = 100_000
    max_route_length_m: float = 2_000_000.0
    max_output_nodes: int = 200_000
    max_memory_mb: float = 2048.0
    max_work_seconds: float = 300.0
    max_batch_work_seconds: float = 3600.0


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True, slots=True)
class RequestCost:
    """What a request will cost: ``seconds`` (estimated on the reference machine) and ``work`` summed
    over its runs, ``memory_bytes`` of the largest run, ``output_nodes`` of its profile and each run's
    estimate by name (``runs``: planner names, ``"simulate"``)."""

    seconds: float
    memory_bytes: int
    work: float
    output_nodes: float
    runs: tuple[tuple[str, WorkEstimate], ...] = field(default=())

    def as_payload(self) -> dict[str, float]:
        """The figures as plain numbers (the task payload's ``cost``: what the worker pool reads);
        ``unestimated`` is 1.0 when a run's planner gives no estimate (its seconds are unknown)."""
        unestimated = any(est.details.get("unestimated") for _, est in self.runs)
        return {"seconds": self.seconds, "memory_bytes": float(self.memory_bytes), "work": self.work,
                "output_nodes": self.output_nodes, "unestimated": float(unestimated)}


def too_large(what: str, n: int, limit: int, loc: Sequence[str | int]) -> ApiProblem:
    """The 413 problem for ``what`` with ``n`` points against ``limit``."""
    return ApiProblem.of(
        "too-large", f"{what} has {n} points; the limit is {limit}",
        errors=[(("body", *loc), f"at most {limit} points")], limit=limit, given=n,
    )


def output_nodes(route: Route, step_m: float) -> float:
    """Points of the returned profile: every ``step_m`` (m) along the route, the end, and the arrival
    and departure of every stop (a float: ``inf`` for a step too small to count with)."""
    with_step = route.length_m / step_m if step_m > 0 else math.inf
    return math.ceil(with_step) + 1 + 2 * len(route.stops) if math.isfinite(with_step) else math.inf


def check_output_nodes(route: Route, step_m: float, limits: Limits) -> None:
    """Refuse, before any work, an ``output_step_m`` that makes more profile points than allowed."""
    n = output_nodes(route, step_m)
    if n > limits.max_output_nodes:
        shown = f"about {n:.3g}" if math.isfinite(n) else "too many to count"
        least = route.length_m / max(1, limits.max_output_nodes - 1 - 2 * len(route.stops))
        raise ApiProblem.of(
            "limit-exceeded",
            f"a step of {step_m:g} m on the {route.length_m:.0f} m route gives {shown} profile points; the limit "
            f"is {limits.max_output_nodes} (the server's ECOPLAN_MAX_OUTPUT_NODES): give a larger output_step_m",
            errors=[(("body", "output_step_m"), f"must be at least {least:.3g} m on this route")],
            limit=limits.max_output_nodes, given=n if math.isfinite(n) else None, setting="ECOPLAN_MAX_OUTPUT_NODES",
        )


# --- planner runs -------------------------------------------------------------------------------

Blame = Sequence[tuple[Sequence[str | int], str]]


def _over(estimate: WorkEstimate, limits: Limits) -> list[tuple[str, float, float, str, str]]:
    """The figures of ``estimate`` over a limit: (name, given, limit, setting, unit)."""
    out = []
    mb = estimate.memory_bytes / BYTES_PER_MB
    if mb > limits.max_memory_mb:
        out.append(("memory", mb, limits.max_memory_mb, "ECOPLAN_MAX_MEMORY_MB", "MB"))
    if estimate.seconds > limits.max_work_seconds:
        out.append(("time", estimate.seconds, limits.max_work_seconds, "ECOPLAN_MAX_WORK_SECONDS", "s"))
    return out


def check_work(estimate: WorkEstimate, limits: Limits, *, what: str,
               blame: Blame | Callable[[], Blame] = ((("body",), "the request costs too much"),)) -> None:
    """Refuse a run whose ``estimate`` (a planner's :class:`~solvers.plan.WorkEstimate`, or any other)
    needs more memory than ``max_memory_mb`` or longer than ``max_work_seconds``: a 422
    ``limit-exceeded`` naming the setting, with ``blame`` (error locations and messages: the
    fields that make it costly; a callable is asked only when refusing) as its ``errors``.

    ``what`` names the run in the message (``"the dp plan"``). Estimates are of the reference
    machine (2 cores); ``job_time_limit_s`` still bounds the real run.
    """
    over = _over(estimate, limits)
    if not over:
        return
    _, given, limit, setting, _ = over[0]
    needs = " and ".join(f"about {g:.3g} {u} of {n} (the limit is {lim:g} {u}, the server's {st})"
                         for n, g, lim, st, u in over)
    errors = list(blame() if callable(blame) else blame)
    fields = ", ".join(".".join(str(x) for x in loc[1:]) for loc, _ in errors if len(loc) > 1)
    raise ApiProblem.of(
        "limit-exceeded",
        f"{what} would need {needs}, estimated before any work" + (f": change {fields}" if fields else ""),
        errors=errors, limit=limit, given=given, setting=setting,
        estimate={"memory_mb": estimate.memory_bytes / BYTES_PER_MB, "seconds": estimate.seconds,
                  "work": estimate.work, "nodes": estimate.nodes,
                  **{k: v for k, v in estimate.details.items() if isinstance(v, int | float)}},
    )


def _figure(estimate: WorkEstimate, limits: Limits) -> float:
    """How far over its limits ``estimate`` is (the larger ratio; <= 1 within them)."""
    return max(estimate.memory_bytes / BYTES_PER_MB / limits.max_memory_mb, estimate.seconds / limits.max_work_seconds)


def _blame_options(problem: PlanningProblem, planner: Planner, options: Mapping[str, Any], estimate: WorkEstimate,
                   limits: Limits, loc: Sequence[str | int]) -> Blame:
    """The options (API names) that make the run costly: each the client set whose default lowers the
    estimate (most first); the route when none does."""
    from app.convert.options import options_to_si

    base = _figure(estimate, limits)
    found: list[tuple[float, Sequence[str | int], str]] = []
    for key, value in options.items():
        if key == "mode":  # the mode picks the method; its own options carry the cost
            continue
        try:
            without = planner.estimate(problem, options_to_si({k: v for k, v in options.items() if k != key}) or None)
        except Exception:  # a required option: without it there is no estimate to compare
            continue
        lower = _figure(without, limits)
        if lower < base * 0.98:
            found.append((lower, (*loc, key), f"{key} = {value!r} makes the run {base / max(lower, 1e-12):.3g} "
                                              "times as costly as its default"))
    found.sort(key=lambda t: t[0])
    if found:
        return [(where, msg) for _, where, msg in found]
    return [(("body", "route"), f"the route ({problem.route.length_m:.0f} m) is too long for planner "
                                f"{planner.name!r} with these options")]


def plan_cost(problem: PlanningProblem, planner: Planner, options: Mapping[str, Any] | None, limits: Limits, *,
              loc: Sequence[str | int] = ("body", "options")) -> WorkEstimate:
    """The :class:`~solvers.plan.WorkEstimate` of planning ``problem`` with ``planner`` and the
    request's ``options`` (API names and units), refused by :func:`check_work` when over a limit
    (the options that make it costly named under ``loc``). The estimate validates the options as
    the plan would (a typo is a problem at the option)."""
    from app.convert.options import options_to_si

    api = dict(options or {})
    estimate = planner.estimate(problem, options_to_si(api) or None)
    check_work(estimate, limits, what=f"the {planner.name} plan",
               blame=lambda: _blame_options(problem, planner, api, estimate, limits, loc))
    return estimate


def simulate_cost(problem: PlanningProblem, profile_points: int | None, limits: Limits) -> WorkEstimate:
    """The cost of ``/v1/simulate``'s evaluation: ``profile_points`` given, else the recorded trace's
    samples (a cycle or trace route), else the heuristic driver's grid; refused like a plan (a profile
    of more than ``max_route_points`` points: 413 ``too-large``)."""
    if profile_points is not None and profile_points > limits.max_route_points:
        raise too_large("profile", profile_points, limits.max_route_points, ("profile", "s_m"))
    route = problem.route
    what: tuple[str, ...] = ("body", "route")
    if profile_points is not None:
        nodes, per_b, per_s, what = profile_points, _EVAL_NODE_BYTES, _EVAL_NODE_S, ("body", "profile", "s_m")
    elif problem.reference_time_s is not None:
        nodes, per_b, per_s = len(problem.reference_time_s), _EVAL_TRACE_SAMPLE_BYTES, _EVAL_TRACE_SAMPLE_S
    else:
        step = max(1.0, route.length_m / _HEURISTIC_NODES)
        nodes = math.ceil(route.length_m / step) + 1 + len(route.breaks_m) + 2 * len(route.stops)
        per_b, per_s = _EVAL_NODE_BYTES, _EVAL_NODE_S
    estimate = WorkEstimate(memory_bytes=int(_EVAL_FIXED_BYTES + per_b * nodes), work=float(nodes),
                            seconds=_EVAL_FIXED_S + per_s * nodes, nodes=int(nodes), details={"samples": float(nodes)})
    check_work(estimate, limits, what="the simulation", blame=[(what, f"{nodes} points to evaluate")])
    return estimate


def request_cost(kind: str, req: Any, problem: PlanningProblem, limits: Limits,
                 planner_of: Callable[[str], Planner]) -> RequestCost:
    """The cost of a ``plan``, ``compare`` or ``simulate`` request (the validated request model and its
    planning problem), refused before any work when a run is over a limit.

    A compare's planners run one after the other in one task: their seconds are summed against
    ``max_work_seconds``. A compare row whose planner or options are invalid is left to fail in
    its row (as it would when run); a plan's raise here.
    """
    nodes = output_nodes(problem.route, req.output_step_m)
    if kind == "simulate":
        profile = getattr(req, "profile", None)
        est = simulate_cost(problem, None if profile is None else len(profile.s_m), limits)
        return RequestCost(est.seconds, est.memory_bytes, est.work, nodes, (("simulate", est),))
    if kind == "plan":
        est = plan_cost(problem, planner_of(req.planner), req.options, limits)
        return RequestCost(est.seconds, est.memory_bytes, est.work, nodes, ((req.planner, est),))
    if kind != "compare":
        raise ValueError(f"no cost model for task kind {kind!r}")
    runs: list[tuple[str, WorkEstimate]] = []
    for name in req.planners:
        by_name = name in req.options_by_planner
        options = req.options_by_planner[name] if by_name else req.options
        loc = ("body", "options_by_planner", name) if by_name else ("body", "options")
        try:
            planner = planner_of(name)
            runs.append((name, plan_cost(problem, planner, options, limits, loc=loc)))
        except ApiProblem:
            raise
        except Exception:  # unknown planner, invalid options: the row reports it
            continue
    total = WorkEstimate(memory_bytes=max((e.memory_bytes for _, e in runs), default=0),
                         work=sum(e.work for _, e in runs), seconds=sum(e.seconds for _, e in runs),
                         nodes=sum(e.nodes for _, e in runs))
    check_work(total, limits, what=f"the compare of {len(runs)} planners (run one after the other)",
               blame=[(("body", "planners"), "these planners together cost too much; compare fewer")])
    return RequestCost(total.seconds, total.memory_bytes, total.work, nodes, tuple(runs))


def check_batch(costs: Sequence[RequestCost], limits: Limits) -> None:
    """Refuse a batch whose items' estimated seconds sum to more than ``max_batch_work_seconds``."""
    total = sum(c.seconds for c in costs)
    if total > limits.max_batch_work_seconds:
        worst = max(range(len(costs)), key=lambda i: costs[i].seconds)
        raise ApiProblem.of(
            "limit-exceeded",
            f"the batch's {len(costs)} requests would take about {total:.3g} s together (estimated before any work; "
            f"the costliest is request {worst} at {costs[worst].seconds:.3g} s); the limit is "
            f"{limits.max_batch_work_seconds:g} s (the server's ECOPLAN_MAX_BATCH_WORK_SECONDS): split the batch",
            errors=[(("body", "requests"), f"at most {limits.max_batch_work_seconds:g} s of estimated work together")],
            limit=limits.max_batch_work_seconds, given=total, setting="ECOPLAN_MAX_BATCH_WORK_SECONDS",
        )

