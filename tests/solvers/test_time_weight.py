"""The shared bracketed root find on beta."""

from __future__ import annotations

import math

import pytest

from solvers import InfeasibleRouteError
from solvers.planners._time_weight import TRIP_TIME_RTOL, tune_time_weight


def _planner(beta: float) -> tuple[float, str]:
    # Trip time falls with beta and saturates at 300 s (the limits), like a real planner.
    return 300.0 + 3000.0 / math.sqrt(1.0 + beta / 50.0), f"plan@{beta:.6g}"


@pytest.mark.parametrize("target", [320.0, 700.0, 2500.0])
def test_meets_target_within_tolerance(target: float) -> None:
    tuned = tune_time_weight(_planner, target)
    assert abs(tuned.trip_time_s / target - 1) <= TRIP_TIME_RTOL
    assert tuned.result == f"plan@{tuned.time_weight_w:.6g}"


def test_at_most_never_exceeds() -> None:
    tuned = tune_time_weight(_planner, 700.0, at_most=True)
    assert tuned.trip_time_s <= 700.0
    assert tuned.trip_time_s >= 700.0 * (1 - TRIP_TIME_RTOL)


def test_unreachable_target_is_infeasible() -> None:
    with pytest.raises(InfeasibleRouteError) as err:
        tune_time_weight(_planner, 250.0)
    assert err.value.constraint == "trip_time" and err.value.limit is not None and err.value.limit > 250.0


def test_target_slower_than_the_most_economical_plan() -> None:
    with pytest.raises(InfeasibleRouteError, match="max_trip_time_s"):
        tune_time_weight(_planner, 5000.0)
    assert tune_time_weight(_planner, 5000.0, at_most=True).trip_time_s <= 5000.0
