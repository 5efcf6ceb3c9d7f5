"""What the path-following step's time is made of (issue 18, item 4), asserted as numbers, not
timings: the RTI's QP in scaled variables keeps HPIPM's iterations few and even, a QP stopped at
the iteration cap is applied with its own status and reported, the per-step times are reported."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Status, Vehicle
from solvers.planners import mpc
from solvers.planners.mpc.path_following import ocp as ocp_mod
from solvers.tracks import Corner, build_test_track

PREFS = Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0)


def _corner_problem(vehicle: Vehicle) -> PlanningProblem:
    # One 25 m corner between 40 m straights: the kind of corner where the unscaled QP took up to
    # 26 interior-point iterations (rocha_circuit's 30 m and 15 m corners).
    track = build_test_track((Corner(25.0, math.radians(90), True),), straight_m=40.0)
    return PlanningProblem(vehicle, track.route, PREFS)


def test_scaled_qp_takes_few_and_even_iterations(sports_ev: Vehicle) -> None:
    plan = mpc.plan(_corner_problem(sports_ev), {"mode": "path_following"})
    assert plan.status is Status.FEASIBLE, plan.detail
    x = plan.solver.extras
    assert x["failed_steps"] == 0 and x["qp_iteration_limit_steps"] == 0
    # Measured 6-9 on average and at most 11-13 on the Rocha laps (docs/path_following.md).
    assert x["qp_solver_iterations_mean"] <= 10.0
    assert x["qp_solver_iterations_max"] <= 15 < ocp_mod.QP_ITERATION_CAP + 1
    per_step = np.asarray(x["step_cpu_time_ms_per_step"])
    assert per_step.size == x["steps"] and np.all(per_step > 0)
    assert x["step_cpu_time_ms_max"] == pytest.approx(per_step.max())


def test_a_qp_stopped_at_the_cap_is_applied_when_feasible_and_reported(sports_ev: Vehicle,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ocp_mod, "QP_ITERATION_CAP", 6)  # below the 7-9 most QPs need
    plan = mpc.plan(_corner_problem(sports_ev), {"mode": "path_following"})
    x = plan.solver.extras
    assert x["qp_solver_iterations_max"] <= 6
    # Stopped QPs whose step satisfies the QP's constraints are applied with their own status ...
    assert x["qp_iteration_limit_steps"] > 0
    assert any("iteration cap (6)" in w and "QP_iteration_limit" in w for w in plan.warnings)
    # ... the others (an interior-point iterate six steps in is mostly not yet feasible: 49 of 52
    # here) are failed solves, for which the previous plan stands in, and the plan says so.
    assert x["failed_steps"] > 0 and x["fallback_steps"] == x["failed_steps"]
    assert any("did not converge" in w for w in plan.warnings)
    assert plan.status in (Status.FEASIBLE, Status.ITERATION_LIMIT, Status.INFEASIBLE)
