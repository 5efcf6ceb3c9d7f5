"""Planners against each other at equal trip time, on the one evaluation model.

DP is the optimum on its grid: no other plan of the same trip time may use less energy than DP by
more than the grid tolerance, and DP must beat the heuristic driver.
"""

from __future__ import annotations

import pytest

import solvers as sv
from solvers.planners.trip_time import TRIP_TIME_RTOL

# DP's optimum is on a speed grid of 0.05 m/s and 4 m steps; the convergence check allows
# 0.5 % between that grid and a fine one, so a continuous planner may beat the grid by that much.
DP_GRID_RTOL = 0.005
# Time-matched energies compared at trip times equal within 0.2 % each; energy moves by roughly the
# same fraction with time, so allow the two tolerances together.
EQUAL_TIME_RTOL = DP_GRID_RTOL + 2 * TRIP_TIME_RTOL

needs = pytest.mark.skipif


def _cycle_problem(name: str, vehicle: sv.Vehicle, **prefs: float) -> sv.PlanningProblem:
    return sv.PlanningProblem.from_cycle(name, vehicle, sv.Preferences(**prefs))


@needs("dp" not in sv.available_planners(), reason="the dp planner is not built")
def test_dp_beats_the_heuristic_driver_at_its_trip_time(small_problem: sv.PlanningProblem) -> None:
    # The heuristic at full limits is the time-optimal profile, faster than any grid can follow;
    # cruising at 90 % of the limits leaves DP room to meet its time.
    slow = sv.PlanningProblem(small_problem.vehicle, small_problem.route, sv.Preferences(speed_reduction=0.1))
    heur = sv.heuristic_baseline(slow)
    prob = sv.PlanningProblem(
        small_problem.vehicle, small_problem.route, sv.Preferences(max_trip_time_s=heur.summary.trip_time_s)
    )
    dp = sv.plan(prob, "dp")
    assert dp.success and dp.evaluation is not None
    assert dp.evaluation.summary.trip_time_s <= heur.summary.trip_time_s * (1 + TRIP_TIME_RTOL)
    assert dp.evaluation.summary.energy_j < heur.summary.energy_j


@needs(not {"dp", "analytical"} <= set(sv.available_planners()), reason="needs the dp and analytical planners")
def test_analytical_never_beats_dp_on_eudc(compact_ev: sv.Vehicle) -> None:
    prob = _cycle_problem("eudc", compact_ev)
    ana = sv.plan(prob, "analytical")
    assert ana.success and ana.evaluation is not None
    t_ana = ana.evaluation.summary.trip_time_s
    dp = sv.plan(
        sv.PlanningProblem(
            compact_ev,
            prob.route,
            sv.Preferences(target_trip_time_s=t_ana),
            reference_time_s=prob.reference_time_s,
            reference_speed_mps=prob.reference_speed_mps,
        ),
        "dp",
    )
    assert dp.success and dp.evaluation is not None
    assert dp.evaluation.summary.trip_time_s == pytest.approx(t_ana, rel=TRIP_TIME_RTOL)
    e_ana, e_dp = ana.evaluation.summary.energy_j, dp.evaluation.summary.energy_j
    assert e_ana >= e_dp * (1 - EQUAL_TIME_RTOL)
    # Issue 8's goal: the analytical plan within 5 % of DP (paper: 0.86 % on EUDC).
    assert e_ana <= e_dp * 1.05
    # Both save energy against the cycle itself.
    assert e_dp < sv.baseline(prob).summary.energy_j
