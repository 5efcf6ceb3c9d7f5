"""Several betas in one pass (solvers/planners/dp/lanes.py) and the trade-off's points run ahead in lanes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from solvers import PlanningProblem, Route, Segment, Stop, load_preset
from solvers.errors import InfeasibleRouteError
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.lanes import LANES, backward_lanes, lanes_bytes
from solvers.planners.dp.planner import plan_goals
from solvers.planners.dp.solve import CancelledError, backward, build_stages
from solvers.planners.trip_time import TripTimeGoal
from solvers.tradeoff import tradeoff


def _hilly() -> PlanningProblem:
    route = Route.from_segments([Segment(600, 50 / 3.6), Segment(800, 80 / 3.6, grade_rad=0.04),
                                 Segment(500, 60 / 3.6, grade_rad=-0.03)], [Stop(600, 5)])
    return PlanningProblem(load_preset("ev-truck-40t"), route)


@pytest.mark.parametrize("chain", [True, False])
def test_each_lane_is_the_single_pass(chain: bool) -> None:
    problem = _hilly()
    pref = problem.preferences
    layout = lay_out(problem, 5.0, 0.1)
    st = build_stages(problem, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    assert st.chain is not None and st.chain.on.any()  # the climb puts the fastest profile off the grid
    if not chain:
        st = dataclasses.replace(st, chain=None)
    betas = [300.0, 2000.0, 9000.0, 40000.0]
    many = backward_lanes(problem, st, betas, None)
    for beta, got in zip(betas, many, strict=True):
        one = backward(problem, st, beta, None, None)
        assert got.objective_j == one.objective_j  # bit-identical: the same sums in the same order
        assert np.array_equal(got.speed_mps, one.speed_mps)
        assert got.transitions == one.transitions
    # Fewer betas than lanes: the same solutions (the spare lanes repeat the last beta).
    few = backward_lanes(problem, st, betas[:2], None)
    assert [s.objective_j for s in few] == [s.objective_j for s in many[:2]]
    assert lanes_bytes(st) >= LANES * st.policy.nbytes
    with pytest.raises(ValueError, match="betas"):
        backward_lanes(problem, st, [1.0] * (LANES + 1), None)
    with pytest.raises(CancelledError):
        backward_lanes(problem, st, betas, lambda: True)


def test_a_lane_pass_names_the_dead_end_as_the_single_pass_does() -> None:
    # 18 m/s at the top of a 150 m climb at 30 %: beyond the compact EV's power (test_feasibility).
    route = Route.from_segments([Segment(150.0, 25.0, grade_rad=math.atan(0.3))], final_speed_mps=18.0)
    problem = PlanningProblem(load_preset("compact-ev"), route)
    pref = problem.preferences
    layout = lay_out(problem, 4.0, 0.05)
    st = build_stages(problem, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    with pytest.raises(InfeasibleRouteError) as one:
        backward(problem, st, 1000.0, None, None)
    with pytest.raises(InfeasibleRouteError) as many:
        backward_lanes(problem, st, [1000.0, 2000.0], None)
    assert one.value.constraint == "torque_envelope"
    assert many.value.constraint == one.value.constraint and many.value.s_m == one.value.s_m


def test_a_trade_off_runs_its_later_points_ahead_in_lanes_and_meets_them() -> None:
    problem = _hilly()
    opts = {"ds_m": 5.0, "dv_mps": 0.05}
    tr = tradeoff(problem, "dp", opts, points=8, max_slowdown=0.25)
    tuned = [p for p in tr.points if not p.fastest]
    assert all(p.plan is not None and p.target_trip_time_s is not None for p in tuned)
    lanes = sum(p.plan.solver.extras["lane_passes"] for p in tuned if p.plan is not None)
    assert lanes >= 2  # the points after the first share passes
    for p in tuned:  # every point within its band (a quarter of the spacing)
        assert p.trip_time_s is not None and p.target_trip_time_s is not None
        assert abs(p.trip_time_s / p.target_trip_time_s - 1) <= 0.25 * 0.25 / 7 + 1e-12
        # Each point is the optimum at its own beta: the single plan at that weight is the same profile.
        assert p.plan is not None and p.time_weight_w is not None
        goal = TripTimeGoal("weight", "time_weight_w", time_weight_w=p.time_weight_w)
        alone = plan_goals(problem, [goal], opts)[0]
        assert not isinstance(alone, InfeasibleRouteError) and alone.evaluation is not None
        assert alone.evaluation.summary.energy_j == p.plan.evaluation.summary.energy_j  # type: ignore[union-attr]
        ge = p.plan.solver.extras["grid_error_estimate_j"]
        assert ge is not None and ge >= 0  # the grid error is estimated for every point, lanes or not
    energies = [p.energy_j for p in tr.points]
    assert energies == sorted(energies, reverse=True)  # type: ignore[type-var]


def test_a_trade_off_estimate_counts_the_lanes_memory() -> None:
    from solvers.planners.dp import estimate
    from solvers.tradeoff import estimate_tradeoff

    problem = _hilly()
    one = estimate(dataclasses.replace(problem, preferences=dataclasses.replace(
        problem.preferences, target_trip_time_s=200.0)))
    lanes = one.details["lanes_bytes"]
    assert lanes >= LANES * one.details["policy_bytes"]
    front = estimate_tradeoff(problem, "dp", points=6)
    assert front.memory_bytes >= one.memory_bytes + lanes
    # A single point shares no pass: no lanes.
    assert estimate_tradeoff(problem, "dp", trip_times_s=[200.0]).memory_bytes < one.memory_bytes + lanes
