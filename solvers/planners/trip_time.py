"""Which trip time a plan aims at, and tuning the time weight beta (W) to reach it.

The rule, the same for every planner (design: plans are compared with their baseline at equal trip
time unless the request says otherwise):

1. ``preferences.time_weight_w`` given: plan with that beta; no trip time is aimed at.
2. ``preferences.target_trip_time_s``: beta tuned so the trip time is within 0.2 % of it.
3. ``preferences.max_trip_time_s``: beta tuned so the trip time is at most it (and within 0.2 %
   below it when the most economical plan is slower).
4. ``preferences.extra_time`` (a fraction): the baseline's trip time (as in 5) times
   ``1 + extra_time``, matched within 0.2 %; a user's goal, so out of reach it is an error.
5. Otherwise the baseline's trip time (the reference cycle's duration on a route from a cycle, the
   heuristic driver's on other routes), matched within 0.2 %. This target is the service's default,
   not the user's: a planner that cannot meet it plans the nearest it can and warns.

:func:`trip_time_goal` applies the rule; :func:`tune_time_weight` finds beta for a goal by a
bracketed root find in ``log(beta)``, from a generic bracket or from a planner's own first guess
(``beta_start_w``: secant steps from it until the root is bracketed, then Brent's method).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

from scipy.optimize import brentq

from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation
from solvers.problem import PlanningProblem

__all__ = [
    "DEFAULT_LOG_SLOPE", "TRIP_TIME_RTOL", "GoalQueue", "TripTimeGoal", "TunedTimeWeight", "trip_time_goal",
    "tune_time_weight",
]

R = TypeVar("R")

TRIP_TIME_RTOL = 0.002
"""Relative tolerance of a matched trip time: 0.2 % (the API contract)."""

class GoalQueue(Generic[R]):
    """The trip-time goals of one multi-goal request (a trade-off): ``goals`` in order, then, once,
    the goals ``then(results so far)`` returns (the slower points, known once the fastest plan is).
    Iterating gives ``(index, goal)``; the caller appends each goal's result to ``results``."""

    def __init__(self, goals: Sequence[TripTimeGoal], then: Callable[[list[R]], Sequence[TripTimeGoal]] | None,
                 results: list[R]) -> None:
        self.todo = list(goals)
        self._then = then
        self._results = results

    def __iter__(self) -> Iterator[tuple[int, TripTimeGoal]]:
        i = 0
        while True:
            if i == len(self.todo):
                if self._then is None:
                    return
                then, self._then = self._then, None
                self.todo += list(then(list(self._results)))
                continue
            yield i, self.todo[i]
            i += 1

    def share_done(self, i: int) -> float:
        """The share of the goals known so far that is done once goal ``i`` is (for progress)."""
        return (i + 1) / len(self.todo)


GoalKind = Literal["weight", "exact", "at_most"]
GoalSource = Literal["time_weight_w", "target_trip_time_s", "max_trip_time_s", "extra_time", "reference_cycle",
                     "baseline"]


@dataclass(frozen=True, slots=True)
class TripTimeGoal:
    """What the plan aims at: a fixed ``time_weight_w`` (kind ``weight``) or a trip time (s), met
    exactly (within :data:`TRIP_TIME_RTOL`) or as an upper bound (kind ``at_most``).

    ``source`` names where it came from: a preference field, or the default (``reference_cycle``,
    ``baseline``). ``loc`` is the field an error about it names (empty for defaults). ``rtol`` is
    the band of an exact goal (:data:`TRIP_TIME_RTOL` for every request; a trade-off's evenly spaced
    points take a wider one, their trip times being only where the front is sampled).
    """

    kind: GoalKind
    source: GoalSource
    time_weight_w: float | None = None
    trip_time_s: float | None = None
    rtol: float = TRIP_TIME_RTOL

    @property
    def user_given(self) -> bool:
        """True when the request set it (a preference), False for the default equal-time target."""
        return self.source in ("time_weight_w", "target_trip_time_s", "max_trip_time_s", "extra_time")

    @property
    def loc(self) -> tuple[str, ...]:
        return ("preferences", self.source) if self.user_given else ()

    @property
    def at_most(self) -> bool:
        return self.kind == "at_most"

    def met_by(self, trip_time_s: float, rtol: float | None = None) -> bool:
        """Whether a trip time (s) meets the goal within ``rtol`` (default the goal's; always, for a
        fixed weight)."""
        if self.trip_time_s is None:
            return True
        rtol = self.rtol if rtol is None else rtol
        err = trip_time_s / self.trip_time_s - 1.0
        return err <= rtol if self.at_most else abs(err) <= rtol

    def miss_warning(self, trip_time_s: float) -> str | None:
        """A warning when ``trip_time_s`` misses the goal, else None."""
        if self.met_by(trip_time_s) or self.trip_time_s is None:
            return None
        what = {
            "target_trip_time_s": "the target trip time",
            "max_trip_time_s": "the maximum trip time",
            "extra_time": "the baseline's trip time plus the extra time",
            "reference_cycle": "the reference cycle's duration",
            "baseline": "the baseline's trip time",
        }[self.source]
        return (f"the plan takes {trip_time_s:.1f} s against {what} {self.trip_time_s:.1f} s "
                f"({100 * (trip_time_s / self.trip_time_s - 1):+.2f} %)")


def trip_time_goal(problem: PlanningProblem, baseline: Evaluation) -> TripTimeGoal:
    """The goal the rule of this module gives ``problem``; ``baseline`` is its baseline evaluation."""
    pref = problem.preferences
    if pref.time_weight_w is not None:
        return TripTimeGoal("weight", "time_weight_w", time_weight_w=pref.time_weight_w)
    if pref.target_trip_time_s is not None:
        return TripTimeGoal("exact", "target_trip_time_s", trip_time_s=pref.target_trip_time_s)
    if pref.max_trip_time_s is not None:
        return TripTimeGoal("at_most", "max_trip_time_s", trip_time_s=pref.max_trip_time_s)
    if pref.extra_time is not None:
        return TripTimeGoal("exact", "extra_time", trip_time_s=baseline.summary.trip_time_s * (1.0 + pref.extra_time))
    source: GoalSource = "reference_cycle" if problem.reference_time_s is not None else "baseline"
    return TripTimeGoal("exact", source, trip_time_s=baseline.summary.trip_time_s)


@dataclass(frozen=True, slots=True)
class TunedTimeWeight(Generic[R]):
    """The beta found (W), the trip time it gives (s), the planner result, and the solves used."""

    time_weight_w: float
    trip_time_s: float
    result: R
    evaluations: int
    warning: str | None = None
    """Set when a default goal was out of reach and the nearest solve was taken instead."""


def _unreachable(goal: TripTimeGoal, target: float, limit: float, slower: bool) -> InfeasibleRouteError:
    name = goal.source if goal.user_given else "the default target"
    if slower:
        msg = (f"{name}: the trip time {target:.1f} s is slower than the most economical plan ({limit:.1f} s); "
               "use max_trip_time_s to allow up to a time instead")
    else:
        msg = (f"{name}: the trip time {target:.1f} s cannot be met; the fastest plan within the limits takes "
               f"{limit:.1f} s")
    return InfeasibleRouteError(msg, s_m=0.0, constraint="trip_time", needed=target, limit=limit, loc=goal.loc)


def tune_time_weight(
    solve: Callable[[float], tuple[float, R]],
    goal: TripTimeGoal,
    *,
    beta_lo_w: float = 1.0,
    beta_hi_w: float = 1e5,
    rtol: float | None = None,
    max_evaluations: int = 40,
    nearest_on_miss: bool | None = None,
    beta_start_w: float | None = None,
    log_slope: float | None = None,
) -> TunedTimeWeight[R]:
    """Find beta with ``trip_time(beta)`` meeting ``goal`` (kind ``exact`` or ``at_most``).

    ``solve(beta)`` returns ``(trip_time_s, result)``; trip time must fall as beta grows. The root
    is bracketed in log beta (the bracket widens by decades as needed, from 1e-6 to 1e9 W) and found
    with Brent's method, stopping at the first solve inside the band. With ``beta_start_w`` (a
    planner's guess, W) the bracket is found from there instead of ``[beta_lo_w, beta_hi_w]``:
    Newton steps in log beta with ``log_slope`` (``d ln T / d ln beta`` expected near the root;
    default :data:`DEFAULT_LOG_SLOPE`), then secants on the latest two solves, each step at most a
    decade, so a good guess costs one or two solves. A goal out of reach raises
    :class:`InfeasibleRouteError` located at the goal's preference; with ``nearest_on_miss``
    (default: for the default goals, not the user's) the nearest solve is returned with a warning.
    """
    if nearest_on_miss is None:
        nearest_on_miss = not goal.user_given
    rtol = goal.rtol if rtol is None else rtol
    try:
        return _tune(solve, goal, beta_lo_w, beta_hi_w, rtol, max_evaluations, beta_start_w, log_slope)
    except _MissError as miss:
        if not nearest_on_miss:
            raise miss.error from None
        cache, target = miss.cache, miss.target
        beta = min(cache, key=lambda b: abs(cache[b][0] / target - 1.0))
        t, res = cache[beta]
        warning = f"{goal.miss_warning(t)}: the nearest trip time this planner reaches"
        return TunedTimeWeight(beta, t, res, len(cache), warning)


class _MissError(Exception):
    def __init__(self, error: InfeasibleRouteError, cache: dict[float, tuple[float, Any]], target: float) -> None:
        self.error, self.cache, self.target = error, cache, target


def _tune(
    solve: Callable[[float], tuple[float, R]],
    goal: TripTimeGoal,
    beta_lo_w: float,
    beta_hi_w: float,
    rtol: float,
    max_evaluations: int,
    beta_start_w: float | None = None,
    log_slope: float | None = None,
) -> TunedTimeWeight[R]:
    if goal.trip_time_s is None:
        raise ValueError("a fixed time weight needs no tuning")
    target = goal.trip_time_s
    at_most = goal.at_most
    cache: dict[float, tuple[float, R]] = {}

    def f(log_beta: float) -> float:
        beta = math.exp(log_beta)
        if beta not in cache:
            cache[beta] = solve(beta)
        return cache[beta][0] / target - 1.0

    def done(log_beta: float) -> bool:
        err = f(log_beta)
        return (-rtol <= err <= 0.0) if at_most else abs(err) <= rtol

    shift = rtol / 2 if at_most else 0.0  # aim inside the band when only one side is allowed
    lo, hi = math.log(beta_lo_w), math.log(beta_hi_w)
    if beta_start_w is not None:
        found = _bracket_from(f, done, math.log(beta_start_w), log_slope or DEFAULT_LOG_SLOPE, shift)
        if isinstance(found, float):
            return _result(cache, found)
        lo, hi = found
    while f(lo) < 0 and lo > math.log(1e-6):  # even slow is too fast: a smaller beta
        lo -= math.log(10)
    if f(lo) <= 0:
        # The target is no faster than the planner's slowest (most economical) answer.
        if at_most or done(lo):
            return _result(cache, lo)
        raise _MissError(_unreachable(goal, target, cache[math.exp(lo)][0], slower=True), cache, target)
    while f(hi) > 0 and hi < math.log(1e9):
        hi += math.log(10)
    if f(hi) > 0 and not done(hi):  # the fastest solve may still be inside the band
        raise _MissError(_unreachable(goal, target, cache[math.exp(hi)][0], slower=False), cache, target)
    for end in (lo, hi):
        if done(end):
            return _result(cache, end)

    def g(x: float) -> float:
        if done(x):  # each solve is expensive: stop at the first one inside the band
            raise _StopInBandError(x)
        return f(x) + shift

    try:
        root = brentq(g, lo, hi, xtol=1e-6, rtol=1e-10, maxiter=max_evaluations, full_output=False)
    except _StopInBandError as hit:
        return _result(cache, hit.log_beta)
    except RuntimeError:  # no convergence in max_evaluations: take the closest solve below
        root = lo
    best = min(
        (b for b in cache if (not at_most or cache[b][0] <= target * (1 + 1e-12))),
        key=lambda b: abs(cache[b][0] / target - 1.0),
        default=math.exp(root),
    )
    return _result(cache, math.log(best))


DEFAULT_LOG_SLOPE = -0.25
"""``d ln T / d ln beta`` a first step from ``beta_start_w`` assumes: -0.14 to -0.2 measured with
the DP on the WLTC, -1/3 for a cruise against air drag alone (beta ~ v^3)."""
_MAX_STEP = math.log(10.0)  # a step from the guess changes beta by at most a decade
_LOG_BETA_RANGE = (math.log(1e-6), math.log(1e9))
_MAX_STEPS = 12  # solves before the search hands over to the generic bracket


def _bracket_from(
    f: Callable[[float], float], done: Callable[[float], bool], x0: float, log_slope: float, shift: float
) -> float | tuple[float, float]:
    """From ``x0`` (log beta) towards the root of ``f + shift`` (``f`` falls): the first point
    inside the band, or a bracket ``(lo, hi)`` with ``f(lo) + shift > 0 >= f(hi) + shift`` (or
    the last two points, when the search reached the end of the range first)."""
    xs: list[float] = []
    x = min(max(x0, _LOG_BETA_RANGE[0]), _LOG_BETA_RANGE[1])
    while True:
        if done(x):
            return x
        xs.append(x)
        y = f(x) + shift
        above = [p for p in xs if f(p) + shift > 0]
        below = [p for p in xs if f(p) + shift <= 0]
        if above and below:
            return max(above), min(below)
        # Newton on ln T: d f / d x = (1 + f) * log_slope; then the secant of the latest two.
        slope = (1.0 + f(x)) * log_slope
        if len(xs) >= 2 and xs[-1] != xs[-2]:
            secant = (f(xs[-1]) - f(xs[-2])) / (xs[-1] - xs[-2])
            if math.isfinite(secant) and secant < 0:
                slope = secant
        step = min(max(-y / slope, -_MAX_STEP), _MAX_STEP)
        nxt = min(max(x + step, _LOG_BETA_RANGE[0]), _LOG_BETA_RANGE[1])
        if nxt == x or len(xs) >= _MAX_STEPS:  # the caller's widening and reach checks take over
            return min(xs), max(xs)
        x = nxt


class _StopInBandError(Exception):
    def __init__(self, log_beta: float) -> None:
        self.log_beta = log_beta


def _result(cache: dict[float, tuple[float, R]], log_beta: float) -> TunedTimeWeight[R]:
    beta = math.exp(log_beta)
    t, res = cache[beta]
    return TunedTimeWeight(time_weight_w=beta, trip_time_s=t, result=res, evaluations=len(cache))
