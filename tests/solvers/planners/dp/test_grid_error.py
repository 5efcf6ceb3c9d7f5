"""The grid-error estimate of the DP optimum (solvers/planners/dp/grid_error.py)."""

from __future__ import annotations

import math

import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Vehicle
from solvers.planners import dp
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.grid_error import estimate_grid_error
from solvers.planners.dp.solve import backward, build_stages
from tests.conftest import KMH, SAME_MODEL_RTOL

# How loose the first-order estimate may be: measured 1.3 to 4x the true gain on the routes of
# the module docstring; beyond this it would no longer tell the grids apart.
MAX_OVERESTIMATE = 4.0


@pytest.fixture()
def weighted(small_problem: PlanningProblem) -> PlanningProblem:
    return PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))


@pytest.mark.parametrize("fine", [{"ds_m": 4.0, "dv_mps": 0.01}, {"ds_m": 2.0, "dv_mps": 0.01}])
def test_the_estimate_brackets_the_gain_of_a_much_finer_grid(weighted: PlanningProblem, fine: dict[str, float]) -> None:
    """At one beta, the default grid's optimum is above a 5x finer grid's (in dv; and 2x in ds) by
    less than the estimate, and by more than a quarter of it (measured: 0.52 and 0.76)."""
    coarse = dp.plan(weighted)
    finer = dp.plan(weighted, fine)
    est = coarse.solver.extras["grid_error_estimate_j"]
    gain = coarse.solver.extras["objective_j"] - finer.solver.extras["objective_j"]
    assert 0 < gain <= est <= MAX_OVERESTIMATE * gain
    # What it bounds: at the same trip time no profile uses less energy than E - (J - J*); the
    # finer grid's plan, at its own trip time, is within the estimate on that account.
    assert coarse.evaluation is not None and finer.evaluation is not None
    e_c, t_c = coarse.evaluation.summary.energy_j, coarse.evaluation.summary.trip_time_s
    e_f, t_f = finer.evaluation.summary.energy_j, finer.evaluation.summary.trip_time_s
    assert (e_c + 2000.0 * t_c) - (e_f + 2000.0 * t_f) <= est


def test_the_coarse_optimum_is_the_plain_dp_on_twice_the_step(weighted: PlanningProblem) -> None:
    """The coarse pass reads its tables out of the fine ones; its optimum equals the grid-only DP's on
    dv = 0.1 m/s (the same speeds: every other one of 0.05 m/s, and every cap). The plan's own grid
    also runs along the fastest profile (solvers/planners/dp/fastest.py), so the estimate counts
    what that gained too: at least the grid-only DP's difference, and the same without it."""
    grid_only = {"fastest_profile": False}
    for opts in ({}, grid_only):
        fine = dp.plan(weighted, opts)
        double = dp.plan(weighted, {"dv_mps": 0.1, **grid_only})
        est = fine.solver.extras["grid_error_estimate_j"]
        diff = double.solver.extras["objective_j"] - fine.solver.extras["objective_j"]
        # Bitwise the same energies; only the order of the sums differs.
        assert est == pytest.approx(diff, abs=SAME_MODEL_RTOL * fine.solver.extras["objective_j"])
        assert double.solver.extras["grid"]["speeds"] == 2 + math.floor(70 * KMH / 0.1) + 1
    chain = dp.plan(weighted)
    assert chain.solver.extras["objective_j"] < fine.solver.extras["objective_j"]  # the chain's starts: 112 J
    assert chain.solver.extras["grid_error_estimate_j"] > est


def test_the_coarse_pass_costs_about_a_quarter_of_a_pass(weighted: PlanningProblem) -> None:
    pref = weighted.preferences
    layout = lay_out(weighted, 4.0, 0.05)
    st = build_stages(weighted, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    sol = backward(weighted, st, 2000.0, None, None)
    ge = estimate_grid_error(weighted, st, 2000.0, sol.objective_j, None)
    assert ge.dv_mps == 0.1 and ge.estimate_j is not None and ge.estimate_j > 0
    assert 0.2 * sol.transitions <= ge.transitions <= 0.3 * sol.transitions
    # Its stages (tables gathered, no temporaries of the model) are a fraction of the fine ones.
    assert ge.memory_bytes < 0.5 * st.memory_bytes


def test_no_estimate_where_the_coarse_grid_has_no_path(compact_ev: Vehicle) -> None:
    """The narrow band of the refinement test: the plan needed dv = 0.005 m/s; 0.01 has no path."""
    v0 = 60 * KMH
    route = Route.from_segments([Segment(1.02 * v0**2 / (2 * 4.0), v0)], initial_speed_mps=v0)
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=0.0, max_decel_mps2=4.0))
    res = dp.plan(problem, {"ds_m": 0.5, "dv_mps": 0.02, "fastest_profile": False})
    assert res.success and res.solver.extras["grid"]["dv_mps"] == 0.005
    assert res.solver.extras["grid_error_estimate_j"] is None and res.solver.extras["grid_error_estimate"] is None
    assert "no grid-error estimate: the speed grid of 0.01 m/s has no path" in res.detail
