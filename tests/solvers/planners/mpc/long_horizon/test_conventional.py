"""MPC mode ``long_horizon`` with a diesel truck (Hamednia et al., Sec. V-A): the plan is scored by
the evaluation model with the engine, gearbox and brakes (solvers/planners/mpc/fuel_fit.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Vehicle, load_preset, plan
from solvers.errors import ProblemError
from tests.conftest import KMH, TRIP_TIME_RTOL
from tests.solvers.planners.mpc.long_horizon.conftest import N_SMALL


@pytest.fixture(scope="module")
def diesel() -> Vehicle:
    return load_preset("diesel-truck-40t")


@pytest.fixture(scope="module")
def truck_hills(diesel: Vehicle) -> PlanningProblem:
    """6 km under 90 km/h: flat, +3 %, -4 % (steeper than the engine brake holds), flat; cruise
    80 km/h as the paper's, entered and left at it."""
    route = Route.from_segments(
        [Segment(1500.0, 90 * KMH), Segment(1500.0, 90 * KMH, grade_rad=math.atan(0.03)),
         Segment(1500.0, 90 * KMH, grade_rad=math.atan(-0.04)), Segment(1500.0, 90 * KMH)],
        initial_speed_mps=80 * KMH, final_speed_mps=80 * KMH,
    )
    pref = Preferences(speed_reduction=1 - 80 / 90, max_accel_mps2=0.5, max_decel_mps2=1.0)
    return PlanningProblem(diesel, route, pref)


@pytest.fixture(scope="module")
def truck_plan(truck_hills: PlanningProblem):  # type: ignore[no-untyped-def]
    return plan(truck_hills, "mpc", {"mode": "long_horizon", "intervals": N_SMALL})


def test_truck_plan_is_feasible_with_no_interval_above_full_load(truck_plan) -> None:  # type: ignore[no-untyped-def]
    p = truck_plan
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None and p.evaluation.feasible
    iv = p.evaluation.intervals
    assert not iv.miss.any()  # the evaluation model's full-load check, interval by interval
    assert iv.gear is not None and iv.fuel_rate_kg_per_s is not None
    moving = iv.v_bar_mps > 0
    assert np.all(iv.torque_nm[moving] <= iv.max_torque_nm[moving] * (1 + 1e-9) + 1e-9)
    assert p.solver.extras["plant_misses"] == 0
    assert p.solver.extras["unconverged_steps"] == 0
    assert p.solver.extras["power_fit"]["p2"] > 0
    # The lower limit is the fuel cut-off line F = -p0 / (p2 v): the fitted fuel power stays >= 0.
    lo, fit = p.solver.extras["force_limits"]["lower"], p.solver.extras["power_fit"]
    assert lo["cap_n"] < 0 and lo["x1_nmps"] == pytest.approx(-fit["p0_w"] / fit["p2"])
    share = p.solver.extras["gear_distance_share"]
    assert len(share) == 13 and sum(share) == pytest.approx(1.0)


def test_truck_plan_is_cheaper_than_the_heuristic_at_equal_trip_time(truck_plan) -> None:  # type: ignore[no-untyped-def]
    p = truck_plan
    assert p.evaluation is not None and p.baseline is not None
    su, base = p.evaluation.summary, p.baseline.summary
    assert su.trip_time_s == pytest.approx(base.trip_time_s, rel=TRIP_TIME_RTOL)
    assert su.fuel_kg is not None and base.fuel_kg is not None
    assert su.fuel_kg < 0.95 * base.fuel_kg  # measured: 17 % less on this route
    assert su.energy_j == pytest.approx(su.fuel_kg * 43e6, rel=0.05)  # the energy is the fuel's


def test_truck_plan_uses_engine_braking_on_the_descent(truck_plan) -> None:  # type: ignore[no-untyped-def]
    p = truck_plan
    br = p.solver.extras["braking"]
    assert br["engine_brake_and_retarder_j"] > 0
    assert br["total_j"] == pytest.approx(br["engine_brake_and_retarder_j"] + br["service_brake_j"])
    ev = p.evaluation
    assert ev is not None
    iv = ev.intervals
    s_mid = 0.5 * (ev.s_m[:-1] + ev.s_m[1:])
    descent = (s_mid > 3000) & (s_mid < 4500)
    # Engine braking: the engine is dragged (negative torque), the pads take less than all of it.
    engine_braking = descent & (iv.torque_nm < 0) & (iv.brake_force_n < -iv.wheel_force_n - 1.0)
    assert engine_braking.sum() >= 3
    assert iv.fuel_rate_kg_per_s is not None
    assert np.all(iv.fuel_rate_kg_per_s[engine_braking] == 0.0)  # fuel cut-off while engine braking
    # Braking at the pads is less than the heuristic's, which rides the limit down the hill.
    assert p.baseline is not None
    assert ev.summary.friction_brake_j < p.baseline.summary.friction_brake_j


@pytest.mark.parametrize("mode", ["path_following"])  # car following plans an engine (issue 15.3)
def test_electric_only_modes_refuse_the_truck(truck_hills: PlanningProblem, mode: str) -> None:
    with pytest.raises(ProblemError) as err:
        plan(truck_hills, "mpc", {"mode": mode})
    assert err.value.loc[-1] == "powertrain"


def test_estimate_counts_the_engines_slower_start_up(truck_hills: PlanningProblem, truck_plan) -> None:  # type: ignore[no-untyped-def]
    from solvers.planners import estimate

    ev_like = PlanningProblem(load_preset("ev-truck-40t"), truck_hills.route, truck_hills.preferences)
    est_cv = estimate(truck_hills, "mpc", {"intervals": N_SMALL})
    est_ev = estimate(ev_like, "mpc", {"intervals": N_SMALL})
    assert est_cv.seconds > est_ev.seconds
    assert est_cv.details["seconds_per_startup_qp"] > est_cv.details["seconds_per_qp"]
