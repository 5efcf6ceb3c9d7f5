"""The trip-time rule and the bracketed root find on beta (solvers/planners/trip_time.py)."""

from __future__ import annotations

import math

import pytest

from solvers import InfeasibleRouteError, PlanningProblem, Preferences, heuristic_baseline
from solvers.planners.trip_time import TripTimeGoal, trip_time_goal, tune_time_weight
from tests.conftest import TRIP_TIME_RTOL


def _planner(beta: float) -> tuple[float, str]:
    # Trip time falls with beta and saturates at 300 s (the limits), like a real planner.
    return 300.0 + 3000.0 / math.sqrt(1.0 + beta / 50.0), f"plan@{beta:.6g}"


def _exact(t: float) -> TripTimeGoal:
    return TripTimeGoal("exact", "target_trip_time_s", trip_time_s=t)


def _at_most(t: float) -> TripTimeGoal:
    return TripTimeGoal("at_most", "max_trip_time_s", trip_time_s=t)


@pytest.mark.parametrize("target", [320.0, 700.0, 2500.0])
def test_meets_target_within_tolerance(target: float) -> None:
    tuned = tune_time_weight(_planner, _exact(target))
    assert abs(tuned.trip_time_s / target - 1) <= TRIP_TIME_RTOL
    assert tuned.result == f"plan@{tuned.time_weight_w:.6g}"
    assert tuned.warning is None


def test_at_most_never_exceeds() -> None:
    tuned = tune_time_weight(_planner, _at_most(700.0))
    assert 700.0 * (1 - TRIP_TIME_RTOL) <= tuned.trip_time_s <= 700.0


def test_unreachable_user_target_is_infeasible_at_its_field() -> None:
    with pytest.raises(InfeasibleRouteError) as err:
        tune_time_weight(_planner, _exact(250.0))
    assert err.value.constraint == "trip_time" and err.value.limit is not None and err.value.limit > 250.0
    assert err.value.loc == ("preferences", "target_trip_time_s")


def test_an_error_about_max_trip_time_names_max_trip_time() -> None:
    with pytest.raises(InfeasibleRouteError) as err:
        tune_time_weight(_planner, _at_most(250.0))
    assert err.value.loc == ("preferences", "max_trip_time_s")
    assert "max_trip_time_s" in str(err.value)


def test_target_slower_than_the_most_economical_plan() -> None:
    with pytest.raises(InfeasibleRouteError, match="max_trip_time_s"):
        tune_time_weight(_planner, _exact(5000.0))
    assert tune_time_weight(_planner, _at_most(5000.0)).trip_time_s <= 5000.0


def test_a_default_target_out_of_reach_takes_the_nearest_with_a_warning() -> None:
    goal = TripTimeGoal("exact", "baseline", trip_time_s=250.0)
    tuned = tune_time_weight(_planner, goal)
    assert tuned.trip_time_s == pytest.approx(_planner(1e9)[0])  # the fastest solve: the top of the bracket
    assert tuned.warning is not None and "250.0 s" in tuned.warning


def test_a_target_the_fastest_solve_meets_within_the_band_is_met() -> None:
    """The fastest solve (300.67 s at 1e9 W) is 0.06 % slower than 300.5 s: inside the 0.2 %
    band, so the goal is met, for the user's target and the default alike (no error, no warning)."""
    for source in ("target_trip_time_s", "baseline"):
        tuned = tune_time_weight(_planner, TripTimeGoal("exact", source, trip_time_s=300.5))
        assert abs(tuned.trip_time_s / 300.5 - 1) <= TRIP_TIME_RTOL
        assert tuned.warning is None


def test_the_rule(small_problem: PlanningProblem) -> None:
    base = heuristic_baseline(small_problem)
    default = trip_time_goal(small_problem, base)
    assert (default.kind, default.source, default.user_given) == ("exact", "baseline", False)
    assert default.trip_time_s == base.summary.trip_time_s and default.loc == ()
    cases = {
        Preferences(time_weight_w=500.0): ("weight", "time_weight_w"),
        Preferences(target_trip_time_s=200.0): ("exact", "target_trip_time_s"),
        Preferences(max_trip_time_s=200.0): ("at_most", "max_trip_time_s"),
    }
    for pref, (kind, source) in cases.items():
        pb = PlanningProblem(small_problem.vehicle, small_problem.route, pref)
        goal = trip_time_goal(pb, base)
        assert (goal.kind, goal.source, goal.loc) == (kind, source, ("preferences", source))


def test_met_by_and_miss_warning() -> None:
    goal = _at_most(100.0)
    assert goal.met_by(100.1) and not goal.met_by(100.3)
    assert goal.miss_warning(99.0) is None
    warning = goal.miss_warning(110.0)
    assert warning is not None and "+10.00 %" in warning


@pytest.mark.parametrize("source", ["baseline", "target_trip_time_s"])
def test_a_target_just_below_the_fastest_plan_within_the_band_is_met(source: str) -> None:
    # The fastest plan is slower than the target by less than the tolerance: met, no warning, no
    # error (it was taken as out of reach, and the nearest-solve warning read "None: ...").
    t_fast = _planner(1e9)[0]
    goal = TripTimeGoal("exact", source, trip_time_s=t_fast * (1 - TRIP_TIME_RTOL / 2))
    tuned = tune_time_weight(_planner, goal)
    assert tuned.warning is None
    assert tuned.trip_time_s == pytest.approx(t_fast)
    assert goal.met_by(tuned.trip_time_s)


def _beta_for(target: float) -> float:
    return 50.0 * ((3000.0 / (target - 300.0)) ** 2 - 1.0)


@pytest.mark.parametrize("factor", [1e-4, 0.1, 0.5, 3.0, 10.0, 1e4])
@pytest.mark.parametrize("target", [320.0, 700.0, 2500.0])
def test_from_a_guess_meets_the_target(factor: float, target: float) -> None:
    tuned = tune_time_weight(_planner, _exact(target), beta_start_w=factor * _beta_for(target))
    assert abs(tuned.trip_time_s / target - 1) <= TRIP_TIME_RTOL
    assert tuned.result == f"plan@{tuned.time_weight_w:.6g}"
    # A guess within a decade: a few solves; four decades off: a decade per step, then the root.
    assert tuned.evaluations <= (6 if 0.1 <= factor <= 10 else 10)


def test_from_a_good_guess_and_slope_one_or_two_solves() -> None:
    beta_true = _beta_for(700.0)
    tuned = tune_time_weight(_planner, _exact(700.0), beta_start_w=1.3 * beta_true, log_slope=-0.4)
    assert abs(tuned.trip_time_s / 700.0 - 1) <= TRIP_TIME_RTOL
    assert tuned.evaluations <= 3
    assert tune_time_weight(_planner, _exact(700.0), beta_start_w=beta_true).evaluations == 1


def test_from_a_guess_at_most_and_out_of_reach_as_before() -> None:
    tuned = tune_time_weight(_planner, _at_most(700.0), beta_start_w=10.0)
    assert 700.0 * (1 - TRIP_TIME_RTOL) <= tuned.trip_time_s <= 700.0
    with pytest.raises(InfeasibleRouteError):
        tune_time_weight(_planner, _exact(250.0), beta_start_w=100.0)
    with pytest.raises(InfeasibleRouteError):
        tune_time_weight(_planner, _exact(5000.0), beta_start_w=100.0)
    assert tune_time_weight(_planner, _at_most(5000.0), beta_start_w=100.0).trip_time_s <= 5000.0
    slowest = tune_time_weight(_planner, TripTimeGoal("exact", "baseline", trip_time_s=250.0), beta_start_w=100.0)
    assert slowest.warning is not None


def test_extra_time_is_the_baselines_time_plus_the_share() -> None:
    from solvers import Route, Segment, load_preset

    route = Route.from_segments([Segment(800, 50 / 3.6)])
    problem = PlanningProblem(load_preset("compact-ev"), route, Preferences(extra_time=0.03))
    base = heuristic_baseline(problem)
    goal = trip_time_goal(problem, base)
    assert goal.kind == "exact" and goal.source == "extra_time" and goal.user_given
    assert goal.trip_time_s == pytest.approx(base.summary.trip_time_s * 1.03, rel=1e-12)
    assert goal.loc == ("preferences", "extra_time")


@pytest.mark.parametrize("other", ["time_weight_w", "target_trip_time_s", "max_trip_time_s"])
def test_extra_time_excludes_the_other_time_preferences(other: str) -> None:
    from solvers import ProblemError

    with pytest.raises(ProblemError, match=rf"{other} and extra_time|extra_time.*{other}"):
        Preferences(extra_time=0.03, **{other: 100.0})


@pytest.mark.parametrize("bad", [-0.01, math.inf, math.nan, 10.5])
def test_extra_time_out_of_range_is_refused(bad: float) -> None:
    from solvers import ProblemError

    with pytest.raises(ProblemError) as err:
        Preferences(extra_time=bad)
    assert err.value.loc == ("preferences", "extra_time")
