"""Energy against trip time: the energy-optimal plan for each of several trip times (SI units).

The question a fleet engineer asks first is "how much do we save if we accept 3 % more time?". A
trade-off answers it for a whole range at once:

1. the baseline (:func:`solvers.baselines.baseline`) and the planner's *fastest* plan, a fixed
   time weight of :data:`FASTEST_TIME_WEIGHT_W` (time is worth far more than any energy the
   vehicle can spend in it, so the plan drives as fast as the limits and the powertrain allow);
   the DP's is its fastest profile itself (an infinite weight, no pass:
   :mod:`solvers.planners.dp.fastest`; its point reports the fixed weight);
2. trip times from that fastest one up to ``max_slowdown`` (a fraction) more, evenly spaced, or
   the caller's ``trip_times_s``; each planned with its time weight tuned to that trip time (the
   planners' shared rule, :mod:`solvers.planners.trip_time`): a given trip time within 0.2 %, an
   evenly spaced one within a quarter of the spacing (:func:`points_rtol`, at most 1 %);
3. the front, sorted by trip time, checked: energy must not rise with time (more time never costs
   energy at the optimum: the faster plan is admissible at the slower trip time by waiting). A
   point whose energy rises above the previous one's (a planner's grid, a closed form's
   simplification) is flagged (``rises``) with a warning naming both points.

Work is shared across points where a planner can: the DP builds its transition tables once (they
do not depend on the time weight), its tuning ladder carries the passes of one point to the
next, and from the second point on it solves four points per backward pass
(:func:`solvers.planners.dp.planner.plan_goals`, :mod:`solvers.planners.dp.lanes`); the
analytical planner fits its simplified model once (:func:`solvers.planners.analytical.planner.plan_goals`).
Any other registered planner is called once per point through the registry (:func:`solvers.planners.plan`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from solvers.baselines import baseline as baseline_evaluation
from solvers.errors import InfeasibleRouteError, PlannerError, ProblemError
from solvers.evaluate import Evaluation
from solvers.plan import CancelCheck, Plan, ProgressCallback, WorkEstimate
from solvers.planners import estimate as planner_estimate
from solvers.planners import get_planner
from solvers.planners import plan as planner_plan
from solvers.planners.trip_time import TRIP_TIME_RTOL, TripTimeGoal
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = [
    "DEFAULT_MAX_SLOWDOWN", "DEFAULT_POINTS", "FASTEST_TIME_WEIGHT_W", "MAX_POINTS", "POINTS_RTOL_MAX", "RISE_RTOL",
    "SLOWER_RTOL", "Tradeoff", "TradeoffPoint", "estimate_tradeoff", "points_rtol", "target_trip_times", "tradeoff",
]

FASTEST_TIME_WEIGHT_W = 1e7
"""Time weight (W) of the fastest plan: 10 MW, a hundred times a 40 t truck's peak power, so a
second saved outweighs any energy spent to save it."""
DEFAULT_POINTS = 12
DEFAULT_MAX_SLOWDOWN = 0.30
MAX_POINTS = 100
POINTS_RTOL_MAX = 0.01
"""The widest band of an evenly spaced point's trip time (1 %); given ``trip_times_s`` get 0.2 %."""
SLOWER_RTOL = 1e-4
"""A fastest plan slower than the baseline by more than this share is warned about (0.01 %)."""
RISE_RTOL = 1e-6
"""A point's energy above the faster point's by more than this share "rises" (flagged)."""


@dataclass(frozen=True, slots=True, eq=False)
class TradeoffPoint:
    """One point of the front: the trip time aimed at (s; None for the fastest plan, which aims at a
    time weight), the plan (None with ``error`` when the point could not be planned), the time
    weight it used (W), and ``rises`` when its energy is above the faster point's before it."""

    target_trip_time_s: float | None
    plan: Plan | None
    time_weight_w: float | None
    fastest: bool = False
    rises: bool = False
    error: ProblemError | None = None

    @property
    def evaluation(self) -> Evaluation | None:
        return None if self.plan is None else self.plan.evaluation

    @property
    def trip_time_s(self) -> float | None:
        ev = self.evaluation
        return None if ev is None else ev.summary.trip_time_s

    @property
    def energy_j(self) -> float | None:
        ev = self.evaluation
        return None if ev is None else ev.summary.energy_j


@dataclass(frozen=True, slots=True, eq=False)
class Tradeoff:
    """The front of one planner on one problem: points sorted by trip time (unplanned ones last), the
    fastest feasible trip time (s), the baseline, warnings and the wall time of the whole sweep (ms)."""

    planner: str
    points: tuple[TradeoffPoint, ...]
    fastest_trip_time_s: float
    baseline: Evaluation
    warnings: tuple[str, ...]
    solve_time_ms: float
    shared_work: bool


def target_trip_times(fastest_s: float, points: int, max_slowdown: float) -> list[float]:
    """``points - 1`` trip times (s) after the fastest, evenly spaced up to ``(1 + max_slowdown)`` times it."""
    if points < 2:
        return []
    return [fastest_s * (1.0 + max_slowdown * i / (points - 1)) for i in range(1, points)]


def points_rtol(points: int, max_slowdown: float) -> float:
    """The band of an evenly spaced point's trip time: a quarter of the spacing, between the
    requests' 0.2 % and :data:`POINTS_RTOL_MAX`. Every point is the optimum of its own trip time;
    the band only says where the front is sampled, and a wider one saves passes."""
    return min(max(0.25 * max_slowdown / max(points - 1, 1), TRIP_TIME_RTOL), POINTS_RTOL_MAX)


def _validate(points: int, trip_times_s: Sequence[float] | None, max_slowdown: float) -> None:
    if trip_times_s is None:
        if not (2 <= points <= MAX_POINTS):
            raise ProblemError(f"must be in [2, {MAX_POINTS}]; got {points}", ("points",))
    else:
        if not (1 <= len(trip_times_s) <= MAX_POINTS):
            raise ProblemError(f"needs 1 to {MAX_POINTS} trip times; got {len(trip_times_s)}", ("trip_times_s",))
        for i, t in enumerate(trip_times_s):
            if not (math.isfinite(t) and t > 0):
                raise ProblemError(f"must be > 0 s; got {t!r}", ("trip_times_s", i))
    if not (math.isfinite(max_slowdown) and 0 < max_slowdown <= 10):
        raise ProblemError(f"must be a fraction in (0, 10]; got {max_slowdown!r}", ("max_slowdown",))


def estimate_tradeoff(
    problem: PlanningProblem,
    planner: str,
    options: Mapping[str, Any] | None = None,
    *,
    points: int = DEFAULT_POINTS,
    trip_times_s: Sequence[float] | None = None,
) -> WorkEstimate:
    """What a trade-off would cost: the planner's estimate of one plan for each point plus the
    fastest plan (seconds and work add; memory is one plan's, the points run one after another,
    plus the planner's ``lanes_bytes`` detail where it solves several points in one pass, as the
    DP does). An upper bound where the planner shares work across points."""
    one = planner_estimate(_fixed_weight(problem, FASTEST_TIME_WEIGHT_W), planner, options)
    tuned = planner_estimate(_at_time(problem, 1.0), planner, options)
    n = len(trip_times_s) if trip_times_s is not None else points - 1
    lanes = int(tuned.details.get("lanes_bytes", 0.0)) if n > 1 else 0
    return WorkEstimate(
        memory_bytes=max(one.memory_bytes, tuned.memory_bytes) + lanes,
        work=one.work + n * tuned.work,
        seconds=one.seconds + n * tuned.seconds,
        nodes=max(one.nodes, tuned.nodes),
        details={"points": float(n + 1), "seconds_per_point": tuned.seconds},
    )


def _with_time(problem: PlanningProblem, *, beta_w: float | None = None,
               trip_time_s: float | None = None) -> PlanningProblem:
    """``problem`` with one trip-time preference: a fixed time weight or a target trip time."""
    pref = dataclasses.replace(problem.preferences, time_weight_w=beta_w, target_trip_time_s=trip_time_s,
                               max_trip_time_s=None, extra_time=None)
    return dataclasses.replace(problem, preferences=pref)


def _fixed_weight(problem: PlanningProblem, beta_w: float) -> PlanningProblem:
    return _with_time(problem, beta_w=beta_w)


def _at_time(problem: PlanningProblem, trip_time_s: float) -> PlanningProblem:
    return _with_time(problem, trip_time_s=trip_time_s)


PlanGoals = Callable[..., list[Plan | InfeasibleRouteError]]


def _shared(planner: str) -> PlanGoals | None:
    """The planner's own many-goal entry, when it shares work across goals (the built-in DP and
    analytical planners, while the registry holds them)."""
    from solvers.planners import analytical, dp
    from solvers.planners.analytical.planner import plan_goals as analytical_goals
    from solvers.planners.dp.planner import plan_goals as dp_goals

    family = get_planner(planner)
    if family is dp.PLANNER:
        return dp_goals
    if family is analytical.PLANNER:
        return analytical_goals
    return None


def _is_dp(planner: str) -> bool:
    from solvers.planners import dp

    return get_planner(planner) is dp.PLANNER


def _time_weight(plan: Plan) -> float | None:
    beta = plan.solver.extras.get("time_weight_w")
    if isinstance(beta, int | float) and math.isfinite(beta):
        return float(beta)
    return None


def tradeoff(
    problem: PlanningProblem,
    planner: str,
    options: Mapping[str, Any] | None = None,
    *,
    points: int = DEFAULT_POINTS,
    trip_times_s: Sequence[float] | None = None,
    max_slowdown: float = DEFAULT_MAX_SLOWDOWN,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Tradeoff:
    """The front of ``planner`` on ``problem`` (module docstring). ``problem``'s own trip-time
    preference is ignored (each point sets its own). ``points`` (2..100) spaced from the fastest
    plan to ``1 + max_slowdown`` (a fraction) times its trip time, or the given ``trip_times_s``
    (s; a time faster than the fastest plan is a point with its error). Raises what the fastest plan
    raises (an invalid problem or options, a route no profile can drive), and
    :class:`~solvers.errors.PlannerError` when it ends without a profile (cancelled, for one)."""
    _validate(points, trip_times_s, max_slowdown)
    t0 = time.perf_counter()
    base = baseline_evaluation(problem)
    warnings: list[str] = []
    shared = _shared(planner)
    fast_problem = _fixed_weight(problem, FASTEST_TIME_WEIGHT_W)

    def stop_requested() -> bool:
        return cancel is not None and cancel()

    n_total = (len(trip_times_s) if trip_times_s is not None else points - 1) + 1

    def report(done: float) -> None:
        if progress is not None:
            progress(min(max(done / n_total, 0.0), 1.0))

    # The DP's fastest point is its fastest profile (an infinite weight: no pass, and no slower than
    # the 10 MW plan, which may brake more gently to save energy); the others plan at 10 MW.
    fast_w = math.inf if shared is not None and _is_dp(planner) else FASTEST_TIME_WEIGHT_W
    fast_goal = TripTimeGoal("weight", "time_weight_w", time_weight_w=fast_w)
    rtol = TRIP_TIME_RTOL if trip_times_s is not None else points_rtol(points, max_slowdown)
    found: dict[str, list[float]] = {}

    def targets_after(plans: list[Plan | InfeasibleRouteError]) -> list[TripTimeGoal]:
        first = plans[0] if plans else None
        if not isinstance(first, Plan) or first.evaluation is None:
            return []
        t_fast = first.evaluation.summary.trip_time_s
        found["targets"] = (list(trip_times_s) if trip_times_s is not None
                            else target_trip_times(t_fast, points, max_slowdown))
        return [TripTimeGoal("exact", "target_trip_time_s", trip_time_s=t, rtol=rtol) for t in found["targets"]]

    results: list[Plan | InfeasibleRouteError | None] = []
    fastest: Plan | InfeasibleRouteError | None = None
    if shared is not None:
        try:
            got = shared(fast_problem, [fast_goal], options, cancel=cancel, then=targets_after,
                         progress=lambda f: report(f * n_total))
            fastest, results = got[0], list(got[1:])
        except InfeasibleRouteError as err:
            warnings.append(f"the planner's shared tables could not be used ({err}); each point planned alone")
            shared = None
        except Exception:  # cancelled inside the shared run: what was not planned is reported so
            if not stop_requested():
                raise
            shared = None
    if isinstance(fastest, InfeasibleRouteError):
        raise fastest
    if fastest is None:
        fastest = planner_plan(fast_problem, planner, options, cancel=cancel)
    if fastest.evaluation is None:  # cancelled, or a planner's status without a profile
        raise PlannerError(f"the fastest {planner} plan ended {fastest.status.value}: {fastest.message}")
    fastest_s = fastest.evaluation.summary.trip_time_s
    report(1.0)
    targets = found.get("targets")
    if targets is None:
        targets = list(trip_times_s) if trip_times_s is not None else target_trip_times(fastest_s, points, max_slowdown)
    if shared is None:
        results = []
        for i, t in enumerate(targets):
            if stop_requested():
                break
            try:
                results.append(planner_plan(_at_time(problem, t), planner, options, cancel=cancel))
            except InfeasibleRouteError as err:
                results.append(err)
            report(2.0 + i)
    results += [None] * (len(targets) - len(results))
    pts = [TradeoffPoint(None, fastest, FASTEST_TIME_WEIGHT_W, fastest=True)]
    for t, res in zip(targets, results, strict=True):
        if isinstance(res, Plan):
            pts.append(TradeoffPoint(t, res, _time_weight(res)))
        elif res is None:
            pts.append(TradeoffPoint(t, None, None, error=ProblemError("not planned: the request was cancelled")))
        else:
            pts.append(TradeoffPoint(t, None, None, error=res))
    ordered = _flag_rises(pts, warnings)
    if fastest_s > base.summary.trip_time_s * (1 + SLOWER_RTOL):
        warnings.append(f"the fastest {planner} plan takes {fastest_s:.2f} s, slower than the baseline's "
                        f"{base.summary.trip_time_s:.2f} s ({100 * (fastest_s / base.summary.trip_time_s - 1):+.2f} %)")
    return Tradeoff(planner, tuple(ordered), fastest_s, base, tuple(warnings), (time.perf_counter() - t0) * 1e3,
                    shared is not None)


def _flag_rises(pts: list[TradeoffPoint], warnings: list[str]) -> list[TradeoffPoint]:
    """Sorted by trip time (planned points first); a planned point whose energy is above the
    lowest energy of the faster points is flagged ``rises`` (the front never rises with time)."""
    planned = sorted((p for p in pts if p.evaluation is not None and p.plan is not None and p.plan.status
                      not in (Status.CANCELLED,)), key=lambda p: (p.trip_time_s, not p.fastest))
    rest = [p for p in pts if p not in planned]
    out: list[TradeoffPoint] = []
    best: TradeoffPoint | None = None
    for p in planned:
        e = p.energy_j
        assert e is not None
        if best is not None and best.energy_j is not None and e > best.energy_j + RISE_RTOL * abs(best.energy_j):
            warnings.append(
                f"the point at {p.trip_time_s:.1f} s uses {e / 3.6e6:.4f} kWh, more than the faster point at "
                f"{best.trip_time_s:.1f} s ({best.energy_j / 3.6e6:.4f} kWh): the planner's resolution, not the "
                "physics (that plan is flagged rises=true)")
            p = dataclasses.replace(p, rises=True)
        elif best is None or best.energy_j is None or e < best.energy_j:
            best = p
        out.append(p)
    return out + rest
