"""The time costate's start-up and Newton steps (solvers/planners/mpc/long_horizon/costate.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import InfeasibleRouteError
from solvers.planners.mpc.closed_loop import LoopStop, Solve
from solvers.planners.mpc.long_horizon.costate import TimeCostate
from solvers.planners.mpc.long_horizon.model import Trajectory
from solvers.planners.mpc.long_horizon.rti_qp import WindowSolution
from solvers.planners.trip_time import TripTimeGoal
from solvers.status import Status

LAM_MAX = 1e5
_OK = Solve(True, "solved", 10, 1.0, 1.0)


def _model_arrival(lam: float) -> float:
    """A convex, falling arrival time (s) of lambda_t (W): crawling at 0, 300 s at lambda_max."""
    return 300.0 + 700.0 / (1.0 + lam / 500.0)


def _solver(arrival: list[float]) -> tuple[object, object]:
    traj = Trajectory(np.zeros(2), np.zeros(2), np.zeros(1), np.zeros(1), np.zeros(1))

    def solve(lam: float) -> WindowSolution:
        arrival.append(_model_arrival(lam))
        return WindowSolution(traj, _OK)

    return solve, lambda tr: arrival[-1]


def test_start_up_brackets_and_newton_steps_converge() -> None:
    c = TimeCostate(LAM_MAX)
    seen: list[float] = []
    solve, arrival = _solver(seen)
    goal = TripTimeGoal("exact", "baseline", trip_time_s=400.0)
    solves = c.start(solve, arrival, 400.0, 14, goal, "a test grid")  # type: ignore[arg-type]
    assert len(solves) >= 3 and c.slope_max < 0
    for _ in range(30):
        c.update(_model_arrival(c.lam) - 400.0, 400.0)
    assert _model_arrival(c.lam) == pytest.approx(400.0, rel=1e-4)
    assert c.notes == []


@pytest.mark.parametrize(("target", "source", "needle"), [(200.0, "target_trip_time_s", "cannot be met"),
                                                          (1e308, "target_trip_time_s", "most economical")])
def test_a_users_goal_out_of_reach_names_its_field(target: float, source: str, needle: str) -> None:
    c = TimeCostate(LAM_MAX)
    solve, arrival = _solver([])
    goal = TripTimeGoal("exact", source, trip_time_s=target)  # type: ignore[arg-type]
    with pytest.raises(InfeasibleRouteError, match=needle) as err:
        c.start(solve, arrival, target, 14, goal, "a test grid")  # type: ignore[arg-type]
    assert err.value.loc == ("preferences", source)
    limit = err.value.limit or math.nan
    assert math.isfinite(limit) and limit > 100.0  # the arrival itself, not lost to cancellation


def test_an_unbounded_maximum_keeps_the_newton_step_finite() -> None:
    c = TimeCostate(LAM_MAX)
    solve, arrival = _solver([])
    c.start(solve, arrival, 1e308, 14, TripTimeGoal("at_most", "max_trip_time_s", trip_time_s=1e308),  # type: ignore[arg-type]
            "a test grid")
    for _ in range(5):
        c.update(_model_arrival(c.lam) - 1e308, 1e308)
        assert math.isfinite(c.lam) and 0.0 <= c.lam <= LAM_MAX  # lambda_t = 0: time costs nothing


def test_a_failed_start_up_solve_stops_the_run() -> None:
    c = TimeCostate(LAM_MAX)
    failed = WindowSolution(None, Solve(False, "primal infeasible", 40, 1.0, 1.0))
    with pytest.raises(LoopStop) as stop:
        c.start(lambda lam: failed, lambda tr: 0.0, 400.0, 14, TripTimeGoal("exact", "baseline", trip_time_s=400.0),
                "a test grid")
    assert stop.value.status is Status.ITERATION_LIMIT and "primal infeasible" in stop.value.detail


def test_the_newton_bound_is_the_whole_brackets_chord_when_the_final_one_is_steeper() -> None:
    # The model's slope at its root (lambda_t = 3000 W) is -0.029 s/W; the chord of eq. (49) over
    # [0, lambda_max] -0.007 s/W. The bound is the flatter: the Newton steps may be as long as the
    # whole bracket says (the final bracket alone held lambda_t to small steps after the start-up).
    c = TimeCostate(LAM_MAX)
    solve, arrival = _solver([])
    c.start(solve, arrival, 400.0, 14, TripTimeGoal("exact", "baseline", trip_time_s=400.0),  # type: ignore[arg-type]
            "a test grid")
    eq49 = (_model_arrival(LAM_MAX) - _model_arrival(0.0)) / LAM_MAX
    assert c.slope_max == pytest.approx(eq49, rel=1e-12)
    assert c.lam == pytest.approx(3000.0, rel=1e-3)  # the final bracket still places lambda_t
