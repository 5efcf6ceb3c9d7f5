"""Tune the time weight beta (W) so a planner meets a target trip time (a bracketed root find)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from scipy.optimize import brentq

from solvers.errors import InfeasibleRouteError

R = TypeVar("R")

TRIP_TIME_RTOL = 0.002  # api.md: target trip times are met within 0.2 %


@dataclass(frozen=True, slots=True)
class TunedTimeWeight(Generic[R]):
    """The beta found (W), the trip time it gives (s), the planner result, and the solves used."""

    time_weight_w: float
    trip_time_s: float
    result: R
    evaluations: int


def tune_time_weight(
    solve: Callable[[float], tuple[float, R]],
    target_trip_time_s: float,
    *,
    beta_lo_w: float = 1.0,
    beta_hi_w: float = 1e5,
    rtol: float = TRIP_TIME_RTOL,
    max_evaluations: int = 40,
    at_most: bool = False,
) -> TunedTimeWeight[R]:
    """Find beta with ``trip_time(beta)`` within ``rtol`` of the target (``at_most``: not above it).

    ``solve(beta)`` returns ``(trip_time_s, result)``; trip time must fall as beta grows. The root
    is bracketed in log beta (the bracket widens by decades as needed) and found with Brent's
    method. Raises :class:`InfeasibleRouteError` when even the largest beta is too slow.
    """
    cache: dict[float, tuple[float, R]] = {}

    def f(log_beta: float) -> float:
        beta = math.exp(log_beta)
        if beta not in cache:
            cache[beta] = solve(beta)
        return cache[beta][0] / target_trip_time_s - 1.0

    def done(log_beta: float) -> bool:
        err = f(log_beta)
        return (-rtol <= err <= 0.0) if at_most else abs(err) <= rtol

    lo, hi = math.log(beta_lo_w), math.log(beta_hi_w)
    while f(lo) < 0 and lo > math.log(1e-6):  # even slow is too fast: a smaller beta
        lo -= math.log(10)
    if f(lo) <= 0:
        # The target is no faster than the planner's slowest (most economical) answer.
        if at_most or done(lo):
            return _result(cache, lo)
        slowest = cache[math.exp(lo)][0]
        raise InfeasibleRouteError(
            f"the target trip time {target_trip_time_s:.1f} s is slower than the most economical plan "
            f"({slowest:.1f} s); use max_trip_time_s to allow up to a time instead",
            s_m=0.0,
            constraint="trip_time",
            needed=target_trip_time_s,
            limit=slowest,
            loc=("preferences", "target_trip_time_s"),
        )
    while f(hi) > 0 and hi < math.log(1e9):
        hi += math.log(10)
    if f(hi) > 0:
        fastest = cache[math.exp(hi)][0]
        raise InfeasibleRouteError(
            f"the target trip time {target_trip_time_s:.1f} s cannot be met; the fastest plan within the "
            f"limits takes {fastest:.1f} s",
            s_m=0.0,
            constraint="trip_time",
            needed=target_trip_time_s,
            limit=fastest,
            loc=("preferences", "target_trip_time_s"),
        )
    for end in (lo, hi):
        if done(end):
            return _result(cache, end)
    shift = rtol / 2 if at_most else 0.0  # aim inside the band when only one side is allowed

    def g(x: float) -> float:
        # Each solve is expensive: stop at the first one inside the band.
        if done(x):
            raise _StopInBandError(x)
        return f(x) + shift

    try:
        root = brentq(g, lo, hi, xtol=1e-6, rtol=1e-10, maxiter=max_evaluations, full_output=False)
    except _StopInBandError as hit:
        return _result(cache, hit.log_beta)
    except RuntimeError:  # no convergence in max_evaluations: take the closest solve below
        root = lo
    best = min(
        (b for b in cache if (not at_most or cache[b][0] <= target_trip_time_s * (1 + 1e-12))),
        key=lambda b: abs(cache[b][0] / target_trip_time_s - 1.0),
        default=math.exp(root),
    )
    return _result(cache, math.log(best))


class _StopInBandError(Exception):
    def __init__(self, log_beta: float) -> None:
        self.log_beta = log_beta


def _result(cache: dict[float, tuple[float, R]], log_beta: float) -> TunedTimeWeight[R]:
    beta = math.exp(log_beta)
    t, res = cache[beta]
    return TunedTimeWeight(time_weight_w=beta, trip_time_s=t, result=res, evaluations=len(cache))
