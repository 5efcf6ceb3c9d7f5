"""Car following with a diesel truck (issue 15.3): the fuel model of the long horizon (eq. 37-39)
in the step problem, a standard cycle as the lead (solvers/planners/mpc/car_following/)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Vehicle, load_cycle, plan
from solvers.planners.mpc.car_following.controller import make_ego
from solvers.planners.mpc.car_following.options import CarFollowingOptions
from solvers.planners.mpc.car_following.step_qp import StepArgs, StepQP
from solvers.planners.mpc.car_following.weights import energy_scale_kg, step_weights
from solvers.planners.options import parse_options
from tests.conftest import KMH
from tests.solvers.planners.mpc.car_following.conftest import GAP_TOL_M, MIN_GAP_M, TIV_MIN_S

GAP0_M = 20.0


def _behind_ece15(vehicle: Vehicle) -> tuple[PlanningProblem, dict[str, object]]:
    """The ECE-15 (four launches from rest, four stops) as the lead, 20 m ahead at rest; the ego's
    route ends 25 m short of where the lead stops for good."""
    cyc = load_cycle("ece15")
    route = Route.from_segments([Segment(float(cyc.distance_m[-1]) - GAP0_M - 5.0, 90 * KMH)])
    lead = {"trace": {"time_s": cyc.time_s.tolist(), "speed_mps": cyc.speed_mps.tolist()}, "initial_gap_m": GAP0_M}
    return PlanningProblem(vehicle, route, Preferences()), {"mode": "car_following", "lead_vehicle": lead}


@pytest.fixture(scope="module")
def truck_plan(diesel_truck: Vehicle):  # type: ignore[no-untyped-def]
    pb, opts = _behind_ece15(diesel_truck)
    return pb, plan(pb, "mpc", opts)


def test_the_truck_follows_the_ece15_lead_safely_within_full_load(truck_plan) -> None:  # type: ignore[no-untyped-def]
    pb, p = truck_plan
    assert p.status is Status.FEASIBLE, p.message
    ev, ex = p.evaluation, p.solver.extras
    assert ev is not None
    assert ev.summary.distance_m == pytest.approx(pb.route.length_m, abs=0.1)
    # The gap rules of eq. (28), kept in every step of the executed trace.
    gap = np.array(ex["following"]["gap_m"])
    assert gap.min() >= MIN_GAP_M - GAP_TOL_M
    assert ex["min_tiv_s"] >= TIV_MIN_S * 0.98
    # No interval above full load, no other violation; every step solved (no fallback).
    assert ev.violations == ()
    assert ex["unconverged_steps"] == 0 and ex["qp_fallbacks"] == 0 and ex["emergency_steps"] == 0
    # Fuel is reported, the braking split and the gear shares as in the long horizon.
    assert ev.summary.fuel_l is not None and 0.2 < ev.summary.fuel_l < 2.0
    assert "eq. (37)" in ex["fuel_model"]
    br = ex["braking"]
    assert br["total_j"] == pytest.approx(br["engine_brake_and_retarder_j"] + br["service_brake_j"])
    assert sum(ex["gear_distance_share"]) == pytest.approx(1.0)
    # It drives off behind the lead after each of the lead's three inner stops (the launch region:
    # clutch slip, first gears), and from rest at the start (where it creeps up first).
    v = np.asarray(ev.speed_mps)
    assert int(np.sum((v[1:] > 0.5) & (v[:-1] <= 0.5))) >= 3


def test_the_truck_burns_more_than_a_dp_at_its_trip_time(truck_plan) -> None:  # type: ignore[no-untyped-def]
    # The DP at the follower's trip time on the same road, without the lead, is a lower bound (it
    # need not stop behind anyone): the follower stays above it (0.56 l against 0.20 l: the
    # ECE-15's three stops and launches of 40 t are what following costs). The lead's own drive
    # (a car's launches at 1 m/s^2) is beyond a 40 t truck's full load: the comparison says so.
    pb, p = truck_plan
    ev = p.evaluation
    t = ev.summary.trip_time_s
    dp = plan(PlanningProblem(pb.vehicle, pb.route, Preferences(target_trip_time_s=t)), "dp")
    assert dp.evaluation is not None and dp.evaluation.summary.fuel_l is not None
    assert dp.evaluation.summary.trip_time_s == pytest.approx(t, rel=0.02)  # the DP meets a target to its grid
    assert dp.evaluation.summary.fuel_l < ev.summary.fuel_l < 3.5 * dp.evaluation.summary.fuel_l
    ex = p.solver.extras
    assert ex["lead_beyond_envelope"] is True


def test_default_weights_scale_with_the_energy(compact_ev: Vehicle, diesel_truck: Vehicle) -> None:
    route = Route.from_segments([Segment(1000.0, 90 * KMH)])
    opts = parse_options(CarFollowingOptions, {"lead_vehicle": {"speed_mps": 10.0, "initial_gap_m": 30.0}})
    w = {}
    for veh in (compact_ev, diesel_truck):
        ego = make_ego(PlanningProblem(veh, route))
        w[veh.name] = (step_weights(opts, ego.fit, ego.m_eff_kg), energy_scale_kg(ego.fit, ego.m_eff_kg))
    car, truck = w[compact_ev.name], w[diesel_truck.name]
    assert car[0].target == pytest.approx(0.12 * car[1]) and 180 < car[0].target < 210  # about the former 200
    assert truck[0].target / car[0].target == pytest.approx(truck[1] / car[1]) and truck[1] / car[1] > 40
    given = parse_options(CarFollowingOptions, {"lead_vehicle": {"speed_mps": 10.0, "initial_gap_m": 30.0},
                                                "target_weight": 5.0, "jerk_weight": 7.0})
    ego = make_ego(PlanningProblem(diesel_truck, route))
    chosen = step_weights(given, ego.fit, ego.m_eff_kg)
    assert (chosen.target, chosen.jerk) == (5.0, 7.0)


def test_the_truck_brakes_for_a_standing_lead_instead_of_entering_the_gap(diesel_truck: Vehicle) -> None:
    # An engine has no negative traction: all braking is the brake variable. Its regularisation
    # once cost 0.5e-6 m^2 b^2 (8e10 J for 10 kN on the truck), and the QP coasted into the gap.
    pb = PlanningProblem(diesel_truck, Route.from_segments([Segment(2000.0, 90 * KMH)]))
    opts = parse_options(CarFollowingOptions, {"lead_vehicle": {"speed_mps": 0.0, "initial_gap_m": 60.0}})
    qp = StepQP(make_ego(pb), opts)
    p, dt, v0 = opts.horizon_steps, opts.step_s, 10.0
    v_hat = np.maximum(v0 - 1.0 * dt * np.arange(1, p + 1), 0.5)
    one = np.ones(p)
    args = StepArgs(v0, 0.0, v_hat, np.zeros(p), 60.0 * one, 0.0 * one, 25.0 * one, 25.0 * one, 1e4, 0 * one, one)
    sol, rec = qp.solve(args, 2.5, None)
    assert rec.converged and sol is not None
    assert float(np.max(sol.s_next_m)) <= 60.0 - MIN_GAP_M + GAP_TOL_M  # stops short of the minimum gap
    assert float(np.max(sol.slack_m)) < 1e-3
    assert float(np.min(sol.force_n)) >= -1e-6 and float(np.max(sol.brake_n)) > 1e3  # F >= 0, the brake brakes
