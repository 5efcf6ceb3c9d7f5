"""MPC mode ``car_following`` as a plan (solvers/planners/mpc/car_following/planner.py)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Stop, Vehicle, plan
from solvers.errors import InfeasibleRouteError, ProblemError
from solvers.planners.mpc import car_following as cf
from tests.conftest import KMH, LIMIT_ATOL
from tests.solvers.planners.mpc.car_following.conftest import (
    CUT_IN,
    GAP0_M,
    GAP_TOL_M,
    MIN_GAP_M,
    TIV_MIN_S,
    braking_lead,
    trace,
)

SPEED_TOL_MPS = LIMIT_ATOL  # the evaluation model's own slack on limits


def test_a_lead_that_blocks_the_road_is_a_time_limit(compact_ev: Vehicle, highway: Route) -> None:
    # The whole plan reports the stop as a time limit (the lead blocks the road), not a success.
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=2.5))
    p = plan(pb, "mpc", {"mode": "car_following", **braking_lead(GAP0_M)})
    assert p.status is Status.TIME_LIMIT
    assert p.solver.extras["min_gap_m"] >= MIN_GAP_M - GAP_TOL_M
    assert p.baseline is not None and p.evaluation is not None  # what was driven, for the record


def test_collision_is_reported(compact_ev: Vehicle, highway: Route) -> None:
    # Without emergency braking, 2.5 m/s^2 cannot avoid the stopping lead: the plan says so.
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=2.5))
    p = plan(pb, "mpc", {"mode": "car_following", "emergency_decel_mps2": None, **braking_lead(GAP0_M)})
    assert p.status is Status.INFEASIBLE
    assert "collision" in p.detail
    assert p.solver.extras["min_gap_m"] < 0
    assert p.baseline is not None


def test_follows_a_trace_to_the_end_with_blended_braking(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1500.0, 70 * KMH), Segment(1000.0, 50 * KMH, grade_rad=0.01)])
    pb = PlanningProblem(compact_ev, route, Preferences())
    t = np.arange(0.0, 400.0, 1.0)
    v_lead = np.clip(np.minimum(t * 1.2, 60.0) - 20 * np.exp(-(((t - 80) / 10) ** 2)), 0, None) * KMH
    v_lead = np.where(t > 115, np.minimum(v_lead, 45 * KMH), v_lead)
    p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"trace": trace(t, v_lead), "initial_gap_m": 20.0}})
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None
    ev = p.evaluation
    assert ev.summary.distance_m == pytest.approx(route.length_m, abs=0.1)
    assert np.all(ev.speed_mps <= ev.speed_limit_mps + SPEED_TOL_MPS)
    ex = p.solver.extras
    assert ex["min_gap_m"] >= MIN_GAP_M - GAP_TOL_M
    assert ex["min_tiv_s"] >= TIV_MIN_S * 0.98
    assert ex["step_time_ms_max"] >= ex["step_time_ms_mean"] > 0
    assert ex["lead_energy_j"] > 0 and ex["savings_vs_lead"] is not None
    # SI: energy per metre and the saving as a fraction of the lead's.
    assert ex["energy_j_per_m"] == pytest.approx(ev.summary.energy_j / ev.summary.distance_m)
    assert ex["savings_vs_lead"] == pytest.approx(1 - ex["energy_j_per_m"] / ex["lead_energy_j_per_m"])
    assert -1.0 < ex["savings_vs_lead"] < 1.0
    f = ex["following"]
    assert len(f["gap_m"]) == len(f["tiv_s"]) == len(f["ttc_s"]) == len(f["t_s"])
    assert ex["target"].startswith(("analytical", "(1 - tau)"))
    # iterations = the step problems solved (one per step here: no jerk limit, no emergency).
    assert p.solver.iterations == ex["steps"]
    assert "not proven optimal" in ex["optimality"]


def test_speed_reduction_target_without_analytical(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1200.0, 60 * KMH)])
    pb = PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.2))
    opts = {"mode": "car_following", "target": "speed_reduction",
            "lead_vehicle": {"speed_mps": 0.0, "accel_mps2": 1.0, "initial_gap_m": 30.0}}
    p = plan(pb, "mpc", opts)
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None
    # Free flow behind a faster lead: never above (1 - tau) V = 48 km/h (1 % for the QP's pull
    # tolerance); the energy term keeps it a little below, within 10 %.
    assert p.evaluation.speed_mps.max() <= 0.8 * 60 * KMH * 1.01
    assert p.evaluation.speed_mps.max() >= 0.8 * 60 * KMH * 0.90


def test_options_are_checked(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1000.0, 50 * KMH)])
    pb = PlanningProblem(compact_ev, route)
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following"})  # no lead vehicle
    assert err.value.loc == ("options", "lead_vehicle")
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_mps": 50 * KMH}})  # no gap
    assert err.value.loc == ("options", "lead_vehicle", "initial_gap_m")
    with pytest.raises(ProblemError) as err:  # the API's km/h is the service's to convert, not ours
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_kmh": 50.0, "initial_gap_m": 30.0}})
    assert err.value.loc == ("options", "lead_vehicle", "speed_kmh")


def test_short_term_solver_option_is_checked(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway)
    lead = {"speed_mps": 50 * KMH, "initial_gap_m": 30.0}
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead, "short_term_solver": "lp"})
    assert err.value.loc == ("options", "short_term_solver")
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead, "dp_accel_step_mps2": 0.0})


@pytest.mark.parametrize("solver", ["qp", "dp"])
def test_the_ego_serves_stops_the_lead_drives_past(compact_ev: Vehicle, solver: str) -> None:
    route = Route.from_segments([Segment(1000.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=0.01)],
                                [Stop(700.0, 15.0), Stop(1500.0, 5.0)])
    pb = PlanningProblem(compact_ev, route, Preferences())
    opts = {"mode": "car_following", "short_term_solver": solver,
            "lead_vehicle": {"speed_mps": 40 * KMH, "accel_mps2": 0.5, "initial_gap_m": 30.0}}
    p = plan(pb, "mpc", opts)
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None
    f = p.solver.extras["following"]
    s, t, v = np.array(f["s_m"]), np.array(f["t_s"]), p.evaluation.speed_mps
    assert np.all(np.diff(s) >= 0)
    for s_stop, dwell in ((700.0, 15.0), (1500.0, 5.0)):
        at = np.flatnonzero(np.abs(s - s_stop) <= 0.05)
        assert at.size >= 2 and t[at[-1]] - t[at[0]] >= dwell - 1e-9  # stood there for the dwell
        assert np.all(np.array(f["gap_m"])[at] > 0)
        k = int(np.argmin(np.abs(p.evaluation.s_m - s_stop)))
        assert v[k] == 0.0
    # The trip includes both dwells: slower than the lead's free run by at least 20 s.
    assert p.evaluation.summary.trip_time_s >= 20.0 + route.length_m / (70 * KMH)
    assert p.evaluation.summary.distance_m == pytest.approx(route.length_m, abs=0.1)
    # Landing on each stop and on the end is reported when it changes the plan by more than rounding.
    assert p.solver.extras["plant_misses"] + p.solver.extras["plant_corrections"] == 3


def test_cancel_and_progress(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(800.0, 60 * KMH)])
    pb = PlanningProblem(compact_ev, route)
    opts = {"mode": "car_following", "lead_vehicle": {"speed_mps": 60 * KMH, "initial_gap_m": 40.0}}
    calls = iter(range(10_000))
    p = plan(pb, "mpc", opts, cancel=lambda: next(calls) >= 20)
    assert p.status is Status.CANCELLED and p.evaluation is None and p.baseline is not None
    seen: list[float] = []
    done = plan(pb, "mpc", opts, progress=seen.append)
    assert done.status is Status.FEASIBLE, done.message
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_jerk_limit_gives_way_to_safety_at_a_cut_in(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway, Preferences(max_jerk_mps3=1.0))
    p = plan(pb, "mpc", {"mode": "car_following", **CUT_IN})
    ex = p.solver.extras
    assert ex["min_gap_m"] > 0.0
    assert ex["jerk_limit_relaxed_steps"] >= 1
    assert any("jerk limit" in w and "safety first" in w for w in p.warnings)
    # The evaluation reports the jerk the cut-in forced: the plan does not pretend comfort.
    assert p.evaluation is not None
    assert any(v.constraint == "max_jerk" for v in p.evaluation.violations)
    # Every step problem solved counts: the relaxed steps solved twice.
    assert p.solver.iterations >= ex["steps"] + ex["jerk_limit_relaxed_steps"]


@pytest.mark.parametrize(("field", "value"), [("target_trip_time_s", 1e308), ("max_accel_mps2", 1e-9),
                                              ("max_decel_mps2", 1e-9)])
def test_extreme_preferences_are_named_errors(compact_ev: Vehicle, small_route: Route, field: str,
                                              value: float) -> None:
    """Issue 13: 1e308 s or 1e-9 m/s^2 is a problem naming the field, never an exception or a
    silently ignored preference (the long-term target is planned with it)."""
    pb = PlanningProblem(compact_ev, small_route, Preferences(**{field: value}))
    with pytest.raises(InfeasibleRouteError) as err:
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": 30.0}})
    assert err.value.loc == ("preferences", field)


def test_tau_sweep_is_si(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(800.0, 60 * KMH)])
    rows = cf.tau_sweep(PlanningProblem(compact_ev, route), {"mode": "car_following", "lead_vehicle": {
        "speed_mps": 60 * KMH, "initial_gap_m": 40.0}}, taus=(0.0, 0.2))
    assert [r["speed_reduction"] for r in rows] == [0.0, 0.2]
    assert rows[1]["mean_speed_mps"] < rows[0]["mean_speed_mps"] <= 60 * KMH
    assert all(r["energy_j"] > 0 and -1 < r["savings_vs_lead"] < 1 for r in rows)


def test_estimate_counts_steps_and_horizon(compact_ev: Vehicle, small_route: Route) -> None:
    pb = PlanningProblem(compact_ev, small_route)
    opts = {"lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": 30.0}}
    t0 = time.perf_counter()
    est = cf.estimate(pb, opts)
    assert time.perf_counter() - t0 < 0.05
    p = plan(pb, "mpc", {"mode": "car_following", **opts})
    # Steps from the route's time at the limits: the run takes more (it accelerates, stops, follows),
    # within a factor 2 here.
    assert 0.5 * p.solver.extras["steps"] <= est.details["steps"] <= 2 * p.solver.extras["steps"]
    assert est.details["qp_variables"] == 6 * 24
    assert est.work == est.details["steps"] * est.details["qp_variables"]
    dp = cf.estimate(pb, {**opts, "short_term_solver": "dp"})
    assert dp.seconds > est.seconds  # the DP step is dearer
    with pytest.raises(ProblemError):
        cf.estimate(pb, {})


def test_estimate_counts_the_time_a_slow_lead_holds_the_ego_back(compact_ev: Vehicle, small_route: Route) -> None:
    pb = PlanningProblem(compact_ev, small_route)
    fast = cf.estimate(pb, {"lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": 30.0}})
    crawl = cf.estimate(pb, {"lead_vehicle": {"speed_mps": 20 * KMH, "initial_gap_m": 30.0}})
    # The lead needs (L - gap) / v to clear the way; the run cannot end sooner.
    assert crawl.details["route_time_s"] == pytest.approx((small_route.length_m - 30.0) / (20 * KMH))
    assert crawl.seconds > 2 * fast.seconds
    # ... but no later than the simulated time (3x the route's time plus a minute by default).
    creep = cf.estimate(pb, {"lead_vehicle": {"speed_mps": 1 * KMH, "initial_gap_m": 30.0}})
    assert creep.details["route_time_s"] == pytest.approx(3 * fast.details["route_time_s"] + 60)
    # A lead that stops for good: the run lasts the whole simulated time, which max_time_s sets.
    stopped = {"lead_vehicle": {"speed_mps": 10 * KMH, "accel_mps2": -1.0, "initial_gap_m": 30.0}}
    assert cf.estimate(pb, {**stopped, "max_time_s": 1e5}).details["steps"] == pytest.approx(1e5 / 0.5)
    assert cf.estimate(pb, stopped).details["route_time_s"] > fast.details["route_time_s"]
    # A trace the lead drives, then holds its last speed.
    trace = {"lead_vehicle": {"trace": {"time_s": [0.0, 10.0], "speed_mps": [10.0, 10.0]}, "initial_gap_m": 30.0}}
    assert cf.estimate(pb, trace).details["route_time_s"] == pytest.approx((small_route.length_m - 30.0) / 10.0)
