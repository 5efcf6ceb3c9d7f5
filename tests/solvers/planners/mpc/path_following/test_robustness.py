"""Path following on tight tracks (issue 18, item 4): a circuit with corners of radius 60, 40, 25 and
15 m that used to stall before the hairpin ("the plant left the model's range", a 500), and a lap the
controller truly cannot drive, which ends as a plan with a status and the reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Vehicle
from solvers.planners import mpc
from solvers.planners.mpc.path_following.horizon import braking_envelope
from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.planners.mpc.path_following.settings import model_rk4_steps
from solvers.tracks import Corner, build_circuit_track
from tests.conftest import KMH

PREFS = Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0)
ACCEL_SOFT_TOL_MPS2 = 0.35  # the high-fidelity plant's a_y may exceed the controller's softened 3 m/s^2


def _tight_circuit() -> Route:
    """The user's circuit: corners of 60, 40, 25 and 15 m (90 deg each), 100 m straights, 7 m wide,
    70 km/h, in and out at 50 km/h; 930 m, the 15 m hairpin at s = 806 m after a 160 m straight."""
    corners = [Corner(r, math.radians(90), True) for r in (60.0, 40.0, 25.0, 15.0)]
    return build_circuit_track(corners, straight_m=100.0, closing_straights=(2, 3), clothoid_m=10.0).route


@pytest.mark.parametrize("q_ax", [0.0, 1.0])
def test_tight_circuit_laps_slow_for_the_hairpin_without_stalling(sports_ev: Vehicle, q_ax: float) -> None:
    route = _tight_circuit()
    problem = PlanningProblem(sports_ev, route, PREFS)
    plan = mpc.plan(problem, {"mode": "path_following", "q_ax": q_ax, "q_e": 0.0})
    assert plan.status is Status.FEASIBLE, plan.detail
    x = plan.solver.extras
    assert x["failed_steps"] == 0 and x["min_edge_margin_m"] > 0
    assert x["max_abs_lateral_accel_mps2"] <= 3.0 + ACCEL_SOFT_TOL_MPS2
    s = np.asarray(x["s_m"])
    v = np.asarray(x["longitudinal_speed_mps"])
    # Slowed from 70 km/h for the 15 m corner in time (v_ref there is sqrt(3 x 15) = 6.7 m/s; the car
    # may then take a wider line than the centre line and speed up inside it, a_y staying bounded).
    assert v[np.argmin(np.abs(s - 807.0))] < 7.5
    assert v.max() > 65 * KMH
    assert v.min() > 4.5  # and did not stall (the MPC's floor is min_speed_mps = 5 m/s)


def test_model_steps_follow_the_slowest_corner(sports_ev: Vehicle) -> None:
    # One RK4 step per metre is unstable for the lateral modes below about 9 m/s (docs).
    opts = PathFollowingOptions()
    fast = PlanningProblem(sports_ev, Route.from_segments([Segment(100.0, 70 * KMH, half_width_m=3.5)],
                                                         initial_speed_mps=19.0, final_speed_mps=19.0))
    assert model_rk4_steps(fast, opts) == 1
    assert model_rk4_steps(PlanningProblem(sports_ev, _tight_circuit(), PREFS), opts) == 3


def test_reference_brakes_into_corners_beyond_the_horizon() -> None:
    # From 70 km/h a 15 m corner at 3 m/s^2 needs 55 m of braking, more than the 50 m horizon.
    breaks = np.array([0.0, 200.0, 220.0, 300.0])
    v_seg = np.array([19.44, math.sqrt(45.0), 19.44])
    env = braking_envelope(breaks, v_seg, 19.44, 2.9)
    assert env[0] == pytest.approx(19.44)  # 200 m before the corner: no braking yet
    assert env[1] == pytest.approx(math.sqrt(45.0))  # the corner's start is its own speed
    assert env[2] == pytest.approx(19.44) and env[3] == pytest.approx(19.44)
    # 55 m before the corner, beyond the 50 m horizon's reach, the reference is already braking.
    assert math.sqrt(env[1] ** 2 + 2 * 2.9 * 55.0) < 19.44


def test_a_lap_it_cannot_drive_ends_as_a_plan_with_the_reason(sports_ev: Vehicle) -> None:
    # Steering limited to 0.02 rad cannot take a 15 m corner (it needs about 0.19 rad): the car runs
    # wide and the lap ends as infeasible, saying where and why, with the profile up to there.
    route = Route.from_segments(
        [Segment(30.0, 50 * KMH, half_width_m=3.5), Segment(40.0, 50 * KMH, curvature_1pm=1 / 15, half_width_m=3.5),
         Segment(30.0, 50 * KMH, half_width_m=3.5)], initial_speed_mps=30 * KMH, final_speed_mps=30 * KMH)
    plan = mpc.plan(PlanningProblem(sports_ev, route, PREFS), {"mode": "path_following", "max_steer_rad": 0.02})
    assert plan.status is Status.INFEASIBLE
    assert "left the track" in plan.detail and "s_m=" in plan.detail
    assert plan.evaluation is None and plan.baseline is not None
