"""The DP's time weight for a trip-time goal on a ladder of coarse grids (solvers/planners/dp/tuning.py)."""

from __future__ import annotations

import math

import pytest

from solvers import PlanningProblem, load_cycle
from solvers.planners import dp
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.grid_error import estimate_grid_error
from solvers.planners.dp.solve import Solution, Stages, backward, build_stages, trip_time_s
from solvers.planners.dp.tuning import (
    COARSEST_PASSES,
    LEVEL_PASSES,
    Level,
    WeightTuner,
    first_guess_w,
    ladder_factors,
)
from solvers.planners.trip_time import TripTimeGoal, tune_time_weight
from tests.conftest import TRIP_TIME_RTOL


def _stages(problem: PlanningProblem, dv: float = 0.05) -> Stages:
    pref = problem.preferences
    layout = lay_out(problem, 4.0, dv)
    return build_stages(problem, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)


def _tuner(problem: PlanningProblem, st: Stages) -> tuple[WeightTuner, list[float]]:
    """A tuner whose passes are counted per speed step (the dv of each pass, in order)."""
    seen: list[float] = []

    def one(stages: Stages, beta: float) -> Solution:
        seen.append(stages.layout.dv_mps)
        return backward(problem, stages, beta, None, None)

    return WeightTuner(problem, st, one), seen


def test_the_ladder_coarsens_while_the_acceleration_steps_stay_fine() -> None:
    assert ladder_factors(4.0, 0.05) == [4, 2]  # 0.2 and 0.1 m/s
    assert ladder_factors(4.0, 0.02) == [8, 4, 2]  # 0.16, 0.08, 0.04 m/s
    assert ladder_factors(1.0, 0.05) == []  # 0.1 m/s at 1 m is already too coarse
    assert ladder_factors(20.0, 0.05) == [16, 8, 4, 2]


def test_the_first_guess_is_eq_21b_at_the_mean_moving_speed(small_problem: PlanningProblem) -> None:
    veh = small_problem.vehicle
    route = small_problem.route
    v = route.length_m / (180.0 - 20.0)
    rl = veh.road_load
    expected = v * v * (rl.f1_n_per_mps + 2 * rl.f2_n_per_mps2 * v)
    assert first_guess_w(small_problem, 180.0, 20.0) == pytest.approx(expected)
    assert first_guess_w(small_problem, 10.0, 20.0) >= 10.0  # a target inside the dwell: still a weight


def test_a_slope_is_taken_over_a_real_step_in_beta(small_problem: PlanningProblem) -> None:
    st = _stages(small_problem)
    lv = Level(1, st)
    sol = Solution(st.layout.speeds[:1], 0.0, 0)
    lv.points = {1000.0: (200.0, sol), 1001.0: (200.0, sol)}  # a tread of the staircase: no slope
    assert lv.slope(1000.0) is None
    lv.points[2000.0] = (180.0, sol)
    assert lv.slope(1000.0) == pytest.approx(math.log(180.0 / 200.0) / math.log(2.0))
    assert lv.interpolated(190.0) == pytest.approx(math.exp(0.5 * (math.log(1001.0) + math.log(2000.0))), rel=0.02)
    assert lv.interpolated(250.0) is None


@pytest.mark.parametrize("kind", ["exact", "at_most"])
def test_tuning_meets_the_goal_with_few_passes_on_the_plans_grid(small_problem: PlanningProblem, kind: str) -> None:
    st = _stages(small_problem)
    tuner, seen = _tuner(small_problem, st)
    goal = TripTimeGoal(kind, "target_trip_time_s" if kind == "exact" else "max_trip_time_s", trip_time_s=190.0)
    tuned = tuner.tune(goal)
    t = trip_time_s(st.layout, tuned.solution.speed_mps)
    assert goal.met_by(t) and tuned.warning is None
    fine = seen.count(0.05)
    assert 1 <= fine <= 3
    assert seen.count(0.2) <= COARSEST_PASSES and seen.count(0.1) <= LEVEL_PASSES + 1
    assert tuned.passes_by_dv == {"0.2": seen.count(0.2), "0.1": seen.count(0.1), "0.05": fine}


def test_the_same_optimum_as_the_generic_root_find(small_problem: PlanningProblem) -> None:
    """The ladder changes how beta is found, not what the plan is: at equal trip time its energy is
    the generic root find's (E + beta T is the optimum, so E_a - E_b ~ beta (T_b - T_a))."""
    st = _stages(small_problem)
    goal = TripTimeGoal("exact", "target_trip_time_s", trip_time_s=190.0)
    tuner, _ = _tuner(small_problem, st)
    ladder = tuner.tune(goal)

    def f(beta: float) -> tuple[float, Solution]:
        sol = backward(small_problem, st, beta, None, None)
        return trip_time_s(st.layout, sol.speed_mps), sol

    generic = tune_time_weight(f, goal)
    moving = float(st.layout.grid.dwell_s.sum())
    t_a = trip_time_s(st.layout, ladder.solution.speed_mps) - moving
    t_b = generic.trip_time_s - moving
    e_a = ladder.solution.objective_j - ladder.time_weight_w * t_a
    e_b = generic.result.objective_j - generic.time_weight_w * t_b
    assert e_a + ladder.time_weight_w * (t_a - t_b) == pytest.approx(e_b, rel=2e-3)


def test_a_second_goal_reuses_the_passes(small_problem: PlanningProblem) -> None:
    """A trade-off's next trip time on the same tables starts from the passes already run."""
    st = _stages(small_problem)
    tuner, seen = _tuner(small_problem, st)
    tuner.tune(TripTimeGoal("exact", "target_trip_time_s", trip_time_s=180.0))
    first = len(seen)
    again = tuner.tune(TripTimeGoal("exact", "target_trip_time_s", trip_time_s=180.0))
    assert len(seen) == first and not again.passes_by_dv  # the same goal: nothing to run
    fine = sorted(t for t, _ in tuner.levels[1].points.values())
    assert len(fine) >= 2 and fine[0] < fine[-1]
    between = 0.5 * (fine[0] + fine[-1])  # bracketed by the plan's grid already: no coarse pass
    second = tuner.tune(TripTimeGoal("exact", "target_trip_time_s", trip_time_s=between))
    assert seen[first:] == [0.05] * len(seen[first:]) and len(seen) - first <= 3
    assert abs(trip_time_s(st.layout, second.solution.speed_mps) / between - 1) <= TRIP_TIME_RTOL


def test_the_grid_error_pass_is_the_ladders_when_it_ran_at_the_plans_beta(small_problem: PlanningProblem) -> None:
    st = _stages(small_problem)
    tuner, seen = _tuner(small_problem, st)
    beta = 2000.0
    sol = tuner.at(beta)
    fresh = tuner.grid_error(beta, sol.objective_j)
    assert not fresh.reused and seen.count(0.1) == 1
    again = tuner.grid_error(beta, sol.objective_j)
    assert again.reused and seen.count(0.1) == 1 and again.ms == 0.0
    reference = estimate_grid_error(small_problem, st, beta, sol.objective_j, None)
    assert again.estimate_j == pytest.approx(reference.estimate_j, rel=1e-12)


@pytest.mark.parametrize("grid", [{}, {"ds_m": 4.0, "dv_mps": 0.02}], ids=["default", "paper"])
def test_wltc_trip_time_matched_in_few_passes(compact_ev, grid: dict[str, float]) -> None:  # type: ignore[no-untyped-def]
    """The request a user sends (issue 14): the WLTC route from the cycle, its duration matched.
    Passes on the plan's grid (the dear ones) are few; the coarse ones cost 1/4 to 1/64 of one."""
    cyc = load_cycle("wltc_class3b")
    problem = PlanningProblem.from_cycle(cyc, compact_ev)
    res = dp.plan(problem, grid)
    ex = res.solver.extras
    assert res.success and res.evaluation is not None
    assert abs(res.evaluation.summary.trip_time_s / cyc.duration_s - 1) <= TRIP_TIME_RTOL
    assert ex["passes_fine"] <= 2
    assert ex["passes"] == ex["passes_fine"] + ex["passes_coarse"] == res.solver.iterations <= 14
    assert sum(ex["passes_by_dv_mps"].values()) + (0 if ex["grid_error_reused"] else 1) == ex["passes"]
