"""The DP planner's request (solvers/planners/dp/planner.py): optimality against enumeration, grid
convergence, time goals, the baseline on every branch, the solver block, refinement, progress and
cancellation."""

from __future__ import annotations

import itertools
import math
import tracemalloc

import numpy as np
import pytest

import solvers
from solvers import (
    InfeasibleRouteError,
    PlanningProblem,
    Preferences,
    ProblemError,
    Route,
    Segment,
    Status,
    Stop,
    UnknownPlannerError,
    Vehicle,
    evaluate,
    heuristic_baseline,
    heuristic_profile,
    interval_response,
    load_cycle,
    planners,
)
from solvers.planners import dp
from tests.conftest import DP_GRID_RTOL, KMH, SAME_MODEL_RTOL, TRIP_TIME_RTOL

# SAME_MODEL_RTOL: the DP objective is a sum of the evaluation model's interval energies in another
# order, and its stage keys group ds and grade at 1e-9 m / 1e-12 (rounding noise): ~1e-10 relative.
# DP_GRID_RTOL: the default grid is within 0.5 % of ds = 2 m, dv = 0.01 m/s.


def _stage_data(route: Route, ds_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    g = route.discretise(ds_m)
    return g.s_m, g.sin_grade, g.cos_grade, g.dwell_s


def _enumerate(
    problem: PlanningProblem, ds_m: float, dv_mps: float, beta: float, accel_weight: float = 0.0
) -> tuple[float, np.ndarray]:
    """Brute force: every sequence of grid speeds at the interior nodes, costed with the evaluation
    model's kernel; the minimum of energy + beta * time (+ comfort) over the feasible ones."""
    route, pref = problem.route, problem.preferences
    s, sin_g, cos_g, dwell = _stage_data(route, ds_m)
    grid = route.discretise(ds_m)
    cap = grid.max_speed_mps.copy()
    cap[1:-1] *= 1 - pref.speed_reduction
    cap[grid.stop_nodes] = 0.0
    cap[0], cap[-1] = problem.v0, problem.vf
    extra = set(cap.tolist())
    speeds = np.array(sorted({round(k * dv_mps, 12) for k in range(int(cap.max() / dv_mps) + 1)} | extra))
    choices = [np.array([problem.v0])]
    for k in range(1, s.size - 1):
        choices.append(speeds[speeds <= cap[k] + 1e-12])
    choices.append(np.array([problem.vf]))
    seqs = np.array(list(itertools.product(*choices)))
    va, vb = seqs[:, :-1], seqs[:, 1:]
    ds = np.broadcast_to(np.diff(s), va.shape)
    moving = (va + vb) > 0
    dt = np.where(moving, 2 * ds / np.where(moving, va + vb, 1.0), 1.0)
    r = interval_response(
        problem.vehicle, va.ravel(), vb.ravel(), dt.ravel(), ds.ravel(),
        np.broadcast_to(sin_g, va.shape).ravel(), np.broadcast_to(cos_g, va.shape).ravel(),
    )
    a = r.accel_mps2.reshape(va.shape)
    ok = moving.all(axis=1)
    ok &= ~r.miss.reshape(va.shape).any(axis=1)
    ok &= (a <= pref.max_accel_mps2 + 1e-9).all(axis=1) & (-a <= pref.max_decel_mps2 + 1e-9).all(axis=1)
    cost = (r.energy_j.reshape(va.shape) + accel_weight * a**2 * dt).sum(axis=1) + beta * dt.sum(axis=1)
    cost = np.where(ok, cost, np.inf)
    best = int(np.argmin(cost))
    const = (problem.vehicle.battery.auxiliary_power_w + beta) * dwell.sum()
    return float(cost[best] + const), seqs[best]


ENUMERATION_CASES = {
    # 5 stages, 8 speeds (0..7 m/s), flat
    "flat": (Route.from_segments([Segment(20.0, 7.0)], initial_speed_mps=3.0, final_speed_mps=2.0), {}, 500.0),
    # 5 stages on a 6 % climb, a comfort weight, the limit times 0.9 (6.3 m/s) on the grid
    "climb": (
        Route.from_segments([Segment(20.0, 7.0, grade_rad=math.atan(0.06))], initial_speed_mps=3.0),
        {"speed_reduction": 0.1},
        800.0,
    ),
    # 6 stages: 12 m down 4 %, a stop with 5 s dwell, 12 m at a lower limit
    "stop": (
        Route.from_segments(
            [Segment(12.0, 7.0, grade_rad=math.atan(-0.04)), Segment(12.0, 5.0)], [Stop(12.0, 5.0)],
            initial_speed_mps=4.0, final_speed_mps=0.0,
        ),
        {},
        300.0,
    ),
}


@pytest.mark.parametrize("case", sorted(ENUMERATION_CASES))
def test_dp_equals_exhaustive_enumeration(compact_ev: Vehicle, case: str) -> None:
    route, pref_kw, beta = ENUMERATION_CASES[case]
    accel_weight = 50.0 if case == "climb" else 0.0
    pref = Preferences(time_weight_w=beta, max_accel_mps2=10.0, max_decel_mps2=10.0, **pref_kw)
    problem = PlanningProblem(compact_ev, route, pref)
    best, seq = _enumerate(problem, ds_m=4.0, dv_mps=1.0, beta=beta, accel_weight=accel_weight)
    assert math.isfinite(best)
    res = dp.plan(problem, {"ds_m": 4.0, "dv_mps": 1.0, "accel_weight": accel_weight})
    assert res.status is Status.OPTIMAL
    assert res.solver.extras["objective_j"] == pytest.approx(best, rel=SAME_MODEL_RTOL)
    assert res.evaluation is not None
    # The DP's profile costs exactly that in the evaluation model (less the comfort term).
    v_dp = res.evaluation.speed_mps[np.r_[True, np.diff(res.evaluation.s_m) > 0]]  # dwell nodes once
    assert v_dp.size == seq.size
    np.testing.assert_allclose(v_dp, seq, atol=1e-12)


def test_objective_is_the_evaluation_models_energy_plus_time(small_problem: PlanningProblem) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))
    res = dp.plan(problem)
    assert res.status is Status.OPTIMAL and res.success
    ev = res.evaluation
    assert ev is not None and ev.violations == ()
    assert res.solver.extras["objective_j"] == pytest.approx(
        ev.summary.energy_j + 2000.0 * ev.summary.trip_time_s, rel=SAME_MODEL_RTOL
    )
    # Reported on the DP's own grid: the route's 4 m grid, stop and limits respected.
    grid = problem.route.discretise(4.0)
    assert np.unique(ev.s_m).size == grid.s_m.size
    assert ev.summary.max_accel_mps2 <= 1.5 + 1e-9 and ev.summary.max_decel_mps2 <= 2.5 + 1e-9
    assert ev.speed_mps[np.argmin(np.abs(ev.s_m - 1200.0))] == 0.0
    extras = res.solver.extras
    assert extras["grid"]["ds_m"] == 4.0 and extras["grid"]["dv_mps"] == 0.05
    assert extras["grid"]["stages"] == grid.s_m.size - 1
    # speeds: 0..70 km/h in 0.05 m/s steps plus the 50 km/h limit, which is not a multiple of 0.05.
    assert extras["grid"]["speeds"] == math.floor(70 * KMH / 0.05) + 1 + 2
    # One pass at the given weight, one for the grid-error estimate.
    assert extras["transitions"] > 0 and extras["time_weight_w"] == 2000.0 and extras["passes"] == 2
    assert 0 < extras["peak_memory_bytes"] < 64 * 2**20
    assert res.solver.iterations == 2 and res.solver.solve_time_ms > 0


def test_grid_convergence(compact_ev: Vehicle) -> None:
    """Default grid vs ds = 2 m, dv = 0.01 m/s at one time weight (tuned on the default grid to
    1.1 x the heuristic driver's time): energy and trip time within 0.5 %."""
    route = Route.from_segments(
        [Segment(500.0, 50 * KMH), Segment(300.0, 70 * KMH, grade_rad=0.02)], [Stop(500.0, 10.0)]
    )
    t_heur = heuristic_baseline(PlanningProblem(compact_ev, route)).summary.trip_time_s
    coarse = dp.plan(PlanningProblem(compact_ev, route, Preferences(target_trip_time_s=1.1 * t_heur)))
    beta = coarse.solver.extras["time_weight_w"]
    fine = dp.plan(PlanningProblem(compact_ev, route, Preferences(time_weight_w=beta)), {"ds_m": 2.0, "dv_mps": 0.01})
    assert coarse.evaluation is not None and fine.evaluation is not None
    e_c, e_f = coarse.evaluation.summary.energy_j, fine.evaluation.summary.energy_j
    t_c, t_f = coarse.evaluation.summary.trip_time_s, fine.evaluation.summary.trip_time_s
    assert abs(e_c / e_f - 1) <= DP_GRID_RTOL
    assert abs(t_c / t_f - 1) <= DP_GRID_RTOL
    # The finer grid's optimum is at least as good on the objective, to its own grid error.
    j_c, j_f = coarse.solver.extras["objective_j"], fine.solver.extras["objective_j"]
    assert j_f <= j_c * (1 + 1e-3)
    assert fine.solver.extras["grid"]["stages"] == 2 * coarse.solver.extras["grid"]["stages"] == 400
    # 0..70 km/h in steps of dv, plus the 50 km/h limit (70 km/h = 19.44 m/s is on neither grid).
    assert fine.solver.extras["grid"]["speeds"] == math.floor(70 * KMH / 0.01) + 1 + 2


def test_heuristic_driver_never_beats_dp(compact_ev: Vehicle, small_route: Route) -> None:
    """The heuristic driver with gentler comfort limits is a feasible profile of the DP's problem;
    at its trip time (or less) the DP uses less energy, and at the DP's time weight the heuristic's
    energy + beta * time is not lower than the DP optimum (the heuristic on the DP's 4 m grid)."""
    gentle = PlanningProblem(compact_ev, small_route, Preferences(max_accel_mps2=1.0, max_decel_mps2=1.5))
    heur = heuristic_baseline(gentle)
    t_h, e_h = heur.summary.trip_time_s, heur.summary.energy_j
    for pref in (Preferences(target_trip_time_s=t_h), Preferences(max_trip_time_s=t_h)):
        res = dp.plan(PlanningProblem(compact_ev, small_route, pref))
        assert res.evaluation is not None
        t_dp, e_dp = res.evaluation.summary.trip_time_s, res.evaluation.summary.energy_j
        assert t_dp <= t_h * (1 + TRIP_TIME_RTOL)
        assert e_dp < e_h * (1 - 0.02)  # the DP saves several per cent here (5 % measured)
        beta = res.solver.extras["time_weight_w"]
        s, v = heuristic_profile(gentle, ds_m=4.0)
        ev = evaluate(compact_ev, small_route, s, v)
        assert ev.violations == ()
        j_heur = ev.summary.energy_j + beta * ev.summary.trip_time_s
        assert res.solver.extras["objective_j"] <= j_heur


def test_target_and_max_trip_time(small_problem: PlanningProblem) -> None:
    t_h = heuristic_baseline(small_problem).summary.trip_time_s
    veh, route = small_problem.vehicle, small_problem.route
    target = 1.25 * t_h
    res = dp.plan(PlanningProblem(veh, route, Preferences(target_trip_time_s=target)))
    assert res.evaluation is not None
    assert abs(res.evaluation.summary.trip_time_s / target - 1) <= TRIP_TIME_RTOL
    assert res.solver.extras["passes"] == res.solver.iterations >= 3  # two or more to tune, one grid-error
    cap = 1.1 * t_h
    res_max = dp.plan(PlanningProblem(veh, route, Preferences(max_trip_time_s=cap)))
    assert res_max.evaluation is not None
    t = res_max.evaluation.summary.trip_time_s
    assert cap * (1 - TRIP_TIME_RTOL) <= t <= cap
    # More time, less energy.
    assert res.evaluation.summary.energy_j < res_max.evaluation.summary.energy_j


def test_default_time_is_the_reference_cycles(compact_ev: Vehicle) -> None:
    cyc = load_cycle("ece15")
    problem = PlanningProblem.from_cycle(cyc, compact_ev)
    res = dp.plan(problem)
    assert res.status is Status.OPTIMAL and res.evaluation is not None and res.baseline is not None
    assert res.baseline.summary.trip_time_s == pytest.approx(cyc.duration_s)
    assert abs(res.evaluation.summary.trip_time_s / cyc.duration_s - 1) <= TRIP_TIME_RTOL
    # At the cycle's own trip time the DP saves energy (6 % measured).
    assert res.evaluation.summary.energy_j < 0.97 * res.baseline.summary.energy_j


def test_default_time_on_segments_is_the_heuristic_drivers(small_problem: PlanningProblem) -> None:
    """The heuristic driver is (nearly) minimum-time; on the speed grid alone the DP's fastest was a
    little slower (0.3 % measured: the grid rounds each comfort-limited start down), so the default
    target fell back to the nearest. Along the fastest profile (fastest.py) it meets it."""
    res = dp.plan(small_problem)
    assert res.status is Status.OPTIMAL and res.evaluation is not None and res.baseline is not None
    t_h = res.baseline.summary.trip_time_s
    assert t_h == pytest.approx(heuristic_baseline(small_problem).summary.trip_time_s)
    assert abs(res.evaluation.summary.trip_time_s / t_h - 1) <= TRIP_TIME_RTOL
    assert not any("cannot be matched on the DP grid" in w for w in res.warnings)
    assert res.evaluation.summary.energy_j < res.baseline.summary.energy_j


def test_narrow_band_refines_the_speed_grid(compact_ev: Vehicle) -> None:
    """60 -> 0 km/h in 1.02x the shortest distance at 4 m/s^2: the feasible band of speeds is
    narrower than a few 0.02 m/s steps and the grid's rounding closes it. With refinement off
    that is a dead end naming the speed grid; by default the DP halves dv until it plans, says so,
    and the plan keeps the deceleration limit. (On the grid's paths alone: along the fastest profile,
    the default, braking at the limit in time, the DP plans on the requested grid.)"""
    v0 = 60 * KMH
    dist = 1.02 * v0**2 / (2 * 4.0)
    route = Route.from_segments([Segment(dist, v0)], initial_speed_mps=v0)
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=0.0, max_decel_mps2=4.0))
    chain = dp.plan(problem, {"ds_m": 0.5, "dv_mps": 0.02, "refine_speed_grid": 0})
    assert chain.status is Status.OPTIMAL and chain.evaluation is not None and chain.evaluation.feasible
    assert chain.solver.extras["grid"]["dv_mps"] == 0.02
    opts = {"ds_m": 0.5, "dv_mps": 0.02, "fastest_profile": False}
    with pytest.raises(InfeasibleRouteError) as err:
        dp.plan(problem, {**opts, "refine_speed_grid": 0})
    assert err.value.constraint == "speed_grid" and err.value.loc == ("options", "dv_mps")
    res = dp.plan(problem, opts)
    assert res.status is Status.OPTIMAL and res.evaluation is not None and res.evaluation.feasible
    used = res.solver.extras["grid"]["dv_mps"]
    assert used < 0.02 and math.log2(0.02 / used) == pytest.approx(round(math.log2(0.02 / used)))
    assert any(f"dv_mps={used:g}" in w for w in res.warnings)
    assert res.evaluation.summary.max_decel_mps2 <= 4.0 + 1e-9
    with pytest.raises(ProblemError, match="whole number") as perr:
        dp.plan(problem, {**opts, "refine_speed_grid": 1.5})
    assert perr.value.loc == ("options", "refine_speed_grid")


def test_cancellation(small_problem: PlanningProblem) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))
    res = dp.plan(problem, cancel=lambda: True)
    assert res.status is Status.CANCELLED and not res.success and res.evaluation is None
    assert "cancelled" in res.message
    # Cancelled midway: progress stops short of 1.
    seen: list[float] = []
    res = dp.plan(problem, progress=seen.append, cancel=lambda: bool(seen) and seen[-1] >= 0.3)
    assert res.status is Status.CANCELLED
    assert 0.3 <= seen[-1] < 1.0


@pytest.mark.parametrize("pref", [Preferences(time_weight_w=2000.0), Preferences(max_trip_time_s=170.0)])
def test_progress_reaches_one(small_problem: PlanningProblem, pref: Preferences) -> None:
    seen: list[float] = []
    res = dp.plan(PlanningProblem(small_problem.vehicle, small_problem.route, pref), progress=seen.append)
    assert res.status is Status.OPTIMAL
    assert seen[-1] == 1.0
    assert all(0.0 <= x <= 1.0 for x in seen)
    assert all(b >= a for a, b in itertools.pairwise(seen))
    assert len(seen) >= 50  # about one call per 1 % of stages


def test_registry_and_options(small_problem: PlanningProblem) -> None:
    assert "dp" in solvers.available_planners()
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))
    res = solvers.plan(problem, "dp", {"ds_m": 5.0, "dv_mps": 0.1})
    assert res.planner == "dp" and res.solver.extras["grid"]["ds_m"] == 5.0
    # An option typo is an option error (no longer "unknown planner"), listing the valid names.
    with pytest.raises(ProblemError) as err:
        solvers.plan(problem, "dp", {"dx": 1})
    assert not isinstance(err.value, UnknownPlannerError)
    assert err.value.loc == ("options", "dx") and "ds_m" in err.value.details["valid"]
    with pytest.raises(ProblemError) as perr:
        solvers.plan(problem, "dp", {"ds_m": -1})
    assert perr.value.loc == ("options", "ds_m")
    # The memory limit is the operator's, not an option: the estimate says what a grid needs.
    with pytest.raises(ProblemError) as perr:
        solvers.plan(problem, "dp", {"dv_mps": 0.001, "memory_limit_mb": 8})
    assert perr.value.loc == ("options", "memory_limit_mb")
    assert planners.estimate(problem, "dp", {"dv_mps": 0.001}).memory_bytes > 8 * 2**20


def test_jerk_preferences_are_named_not_honoured(small_problem: PlanningProblem) -> None:
    pref = Preferences(time_weight_w=2000.0, max_jerk_mps3=2.0)
    res = dp.plan(PlanningProblem(small_problem.vehicle, small_problem.route, pref))
    assert any("max_jerk_mps3" in w for w in res.warnings)


def test_reported_memory_bounds_the_measured_peak(sports_ev: Vehicle, small_route: Route) -> None:
    """``peak_memory_bytes`` is accounted, not traced (tracing slows the tables 7x); it must bound
    what tracemalloc measures for the whole plan (grid-error pass and baseline included), and not
    by more than 3x."""
    problem = PlanningProblem(sports_ev, small_route, Preferences(time_weight_w=2000.0))
    dp.plan(problem, {"dv_mps": 0.02})  # compile and warm caches outside the trace
    tracemalloc.start()
    try:
        res = dp.plan(problem, {"dv_mps": 0.02})
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    reported = res.solver.extras["peak_memory_bytes"]
    assert peak <= reported <= 3 * peak


@pytest.mark.parametrize(
    "pref",
    [Preferences(time_weight_w=2000.0), Preferences(target_trip_time_s=200.0), Preferences(max_trip_time_s=170.0),
     Preferences()],
    ids=["time_weight", "target", "max", "default"],
)
def test_the_baseline_is_attached_on_every_branch(small_problem: PlanningProblem, pref: Preferences) -> None:
    """Today's tail attached it only for the default goal; every plan is compared with it now."""
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, pref)
    res = dp.plan(problem)
    assert res.success and res.baseline is not None
    assert res.baseline.summary.trip_time_s == pytest.approx(heuristic_baseline(problem).summary.trip_time_s)
    cancelled = dp.plan(problem, cancel=lambda: True)
    assert cancelled.status is Status.CANCELLED and cancelled.baseline is not None


def test_the_solver_block_says_what_optimal_means(small_problem: PlanningProblem) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))
    res = dp.plan(problem)
    ex = res.solver.extras
    assert res.status is Status.OPTIMAL
    assert "Global optimum of the evaluation model" in ex["optimality"]
    assert "ds_m=4" in ex["optimality"] and "dv_mps=0.05" in ex["optimality"]
    assert "grid_error_estimate_j" in ex["optimality"] and "grid_error_estimate_j" in res.detail
    assert res.detail.startswith("optimal on its grid (ds_m=4, dv_mps=0.05)")
    assert ex["grid_error_estimate_j"] > 0 and ex["grid_error_ms"] > 0
    assert res.evaluation is not None
    assert ex["grid_error_estimate"] == pytest.approx(ex["grid_error_estimate_j"] / res.evaluation.summary.energy_j)
    # Units at the edge: no MB, kWh or km/h in the extras' names.
    assert not any(k.endswith(("_mb", "_kwh", "_kmh", "_pct")) for k in ex)


def test_iterations_count_every_backward_pass(small_problem: PlanningProblem) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(target_trip_time_s=200.0))
    res = dp.plan(problem)
    no_estimate = dp.plan(problem, {"grid_error": False})
    # The grid-error pass is one more, unless the tuning's ladder ran it already (the same beta on
    # the 2 dv grid).
    extra = 0 if res.solver.extras["grid_error_reused"] else 1
    assert res.solver.iterations == res.solver.extras["passes"] == no_estimate.solver.iterations + extra
    assert res.solver.extras["passes"] == res.solver.extras["passes_fine"] + res.solver.extras["passes_coarse"]
    assert no_estimate.solver.extras["grid_error_estimate_j"] is None
    assert "not estimated" in no_estimate.detail and "options.grid_error is false" in no_estimate.solver.extras[
        "optimality"]
    # The grid-error pass changes nothing of the plan itself.
    assert res.evaluation is not None and no_estimate.evaluation is not None
    np.testing.assert_array_equal(res.evaluation.speed_mps, no_estimate.evaluation.speed_mps)


def test_an_unreachable_maximum_trip_time_names_max_trip_time(small_problem: PlanningProblem) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(max_trip_time_s=100.0))
    with pytest.raises(InfeasibleRouteError) as err:
        dp.plan(problem)
    assert err.value.constraint == "trip_time" and err.value.loc == ("preferences", "max_trip_time_s")


def test_refinement_stays_within_its_memory_cap(compact_ev: Vehicle) -> None:
    """The narrow band of the refinement test, followed by 8 km more road: halving dv would need
    more than REFINE_MEMORY_BYTES, so the first dead end is the answer, saying why, and the
    estimate the service checked (the requested grid's) stays the bound."""
    v0 = 60 * KMH
    dist = 1.02 * v0**2 / (2 * 4.0)
    route = Route.from_segments([Segment(dist, v0), Segment(8000.0, v0)], [Stop(dist, 1.0)], initial_speed_mps=v0)
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=0.0, max_decel_mps2=4.0))
    opts = {"ds_m": 0.5, "dv_mps": 0.02, "grid_error": False, "fastest_profile": False}
    with pytest.raises(InfeasibleRouteError) as err:
        dp.plan(problem, opts)
    e = err.value
    assert e.constraint == "speed_grid" and e.loc == ("options", "dv_mps")
    assert e.details["refinement_bytes"] > dp.options.REFINE_MEMORY_BYTES
    assert "refines by itself only to grids of at most 64 MiB" in str(e)
    assert planners.estimate(problem, "dp", opts).memory_bytes < e.details["refinement_bytes"]
