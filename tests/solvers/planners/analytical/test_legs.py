"""Sub-trips, their input limits and boundary speeds (solvers/planners/analytical/legs.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import (
    InfeasibleRouteError,
    PlanningProblem,
    Preferences,
    Route,
    Segment,
    Status,
    Stop,
    Vehicle,
    load_cycle,
    plan,
)
from solvers.planners.analytical.fit import fit_simplified_model
from solvers.planners.analytical.legs import (
    REACH_SHARE,
    boundary_speeds,
    boundary_speeds_array,
    leg_arrays,
    prepare_legs,
)
from tests.conftest import KMH


def test_infeasible_stop_names_the_place(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(500.0, 60 * KMH)], [Stop(20.0, 5.0)], initial_speed_mps=60 * KMH)
    with pytest.raises(InfeasibleRouteError) as info:
        plan(PlanningProblem(compact_ev, route, Preferences(time_weight_w=1000.0)), "analytical")
    assert info.value.s_m == pytest.approx(20.0)
    assert info.value.constraint == "max_decel"


def test_truck_on_a_climb_is_capped_where_the_motors_run_out(truck: Vehicle) -> None:
    route = Route.from_segments([Segment(3000.0, 90 * KMH, grade_rad=math.atan(0.05))])
    result = plan(PlanningProblem(truck, route, Preferences(time_weight_w=5000.0)), "analytical")
    assert result.status is Status.FEASIBLE and result.evaluation is not None
    cap = result.solver.extras["mode_sequences"][0]["max_speed_mps"]
    assert cap < 90 * KMH
    # At the cap the motors still have the planner's minimum acceleration in hand.
    f_max = float(truck.powertrain.max_wheel_force_n(np.array([cap]))[0])
    f_res = float(truck.resistance_force_n(np.array([cap]), math.sin(math.atan(0.05)), math.cos(math.atan(0.05)))[0])
    assert (0.98 * f_max - f_res) / truck.effective_mass_kg >= 0.05 - 1e-9

def test_legs_and_boundary_speeds_of_the_small_route(compact_ev: Vehicle, small_route: Route) -> None:
    """Sub-trips at the limit change (800 m) and the stop (1200 m); 0 at the stop and the end,
    the lower adjacent limit between (eq. 20), each reachable within REACH_SHARE of its leg."""
    problem = PlanningProblem(compact_ev, small_route)
    pref = problem.preferences
    model = fit_simplified_model(compact_ev, 70 * KMH, pref.max_accel_mps2, pref.max_decel_mps2)
    legs = prepare_legs(problem, model)
    assert [(leg.start_m, leg.end_m, leg.ends_at_stop) for leg in legs] == [
        (0.0, 800.0, False), (800.0, 1200.0, True), (1200.0, 1800.0, False)
    ]
    assert all(0 < leg.accel_mps2 <= pref.max_accel_mps2 and leg.decel_mps2 == pref.max_decel_mps2 for leg in legs)
    assert legs[1].c0_mps2 > legs[0].c0_mps2  # the 2 % climb adds g sin(theta) m / m_eff
    b = boundary_speeds(problem, legs, [leg.limit_mps for leg in legs])
    assert b[0] == 0.0 and b[2] == 0.0 and b[3] == 0.0
    assert b[1] == pytest.approx(min(legs[0].limit_mps, legs[1].limit_mps))
    for i, leg in enumerate(legs):
        assert b[i + 1] ** 2 <= b[i] ** 2 + 2 * leg.accel_mps2 * leg.length_m * REACH_SHARE + 1e-9


def test_a_final_speed_out_of_reach_names_the_place(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(30.0, 100 * KMH)], final_speed_mps=90 * KMH)
    with pytest.raises(InfeasibleRouteError) as info:
        plan(PlanningProblem(compact_ev, route, Preferences(time_weight_w=1000.0)), "analytical")
    assert info.value.constraint == "final_speed" and info.value.s_m == pytest.approx(30.0)


def test_the_compiled_boundary_pass_is_the_python_one(compact_ev: Vehicle) -> None:
    """boundary_speeds_array (the solves' fast path) gives boundary_speeds' speeds bit for bit on
    the WLTC at caps that bind in both passes, and raises what it raises for a fixed speed out of
    reach; the legs' arrays are the legs' fields."""
    problem = PlanningProblem.from_cycle(load_cycle("wltc_class3b"), compact_ev)
    pref = problem.preferences
    model = fit_simplified_model(compact_ev, 131 * KMH, pref.max_accel_mps2, pref.max_decel_mps2)
    legs = prepare_legs(problem, model)
    arr = leg_arrays(legs)
    assert arr is leg_arrays(legs)  # made once per legs
    assert arr.length_m.tolist() == [leg.length_m for leg in legs]
    assert arr.dwell_s == tuple(leg.dwell_s for leg in legs) and not arr.has_climbs
    for caps in ([leg.limit_mps for leg in legs], [min(leg.limit_mps, 14.0) for leg in legs]):
        assert boundary_speeds_array(problem, legs, np.array(caps)).tolist() == boundary_speeds(problem, legs, caps)
    route = Route.from_segments([Segment(30.0, 100 * KMH)], final_speed_mps=90 * KMH)
    short = PlanningProblem(compact_ev, route)
    short_legs = prepare_legs(short, model)
    caps = [leg.limit_mps for leg in short_legs]
    with pytest.raises(InfeasibleRouteError) as fast:
        boundary_speeds_array(short, short_legs, np.array(caps))
    with pytest.raises(InfeasibleRouteError) as slow:
        boundary_speeds(short, short_legs, caps)
    assert fast.value.msg == slow.value.msg and fast.value.constraint == "final_speed"
