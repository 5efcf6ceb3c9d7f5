"""MPC mode ``car_following`` (Dehkordi et al.): safety in the closed loop, energy, options."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Status, Stop, Vehicle, plan
from solvers.planners import mpc_car_following as cf

KMH = 1 / 3.6
SPEED_TOL_MPS = 1e-6  # the evaluation model's own slack on limits
GAP_TOL_M = 1e-3  # the QP meets the minimum gap to its tolerance (1e-5 scaled), well inside 1 mm
TIV_MIN_S, TTC_MIN_S, MIN_GAP_M = 2.0, 6.0, 5.0


def _trace(t: np.ndarray, v_mps: np.ndarray) -> dict[str, list[float]]:
    return {"time_s": t.tolist(), "speed_kmh": (v_mps * 3.6).tolist()}


@pytest.fixture()
def highway(compact_ev: Vehicle) -> Route:
    return Route.from_segments([Segment(1500.0, 90 * KMH)], initial_speed_mps=80 * KMH, final_speed_mps=0.0)


def _braking_lead(gap_m: float) -> dict[str, object]:
    """At TIV 2 s behind a lead at 80 km/h that brakes to a stop at 6 m/s^2 after 5 s."""
    t = np.arange(0.0, 60.0, 0.1)
    v_lead = np.where(t < 5.0, 80 * KMH, np.maximum(80 * KMH - 6.0 * (t - 5.0), 0.0))
    return {"lead_vehicle": {"trace": _trace(t, v_lead), "initial_gap_m": gap_m}, "max_time_s": 30.0}


GAP0_M = 80 * KMH * TIV_MIN_S + MIN_GAP_M + 1.0


@pytest.mark.parametrize("max_decel", [2.5, 4.0])
def test_lead_braking_at_6_mps2_from_80_kmh(compact_ev: Vehicle, highway: Route, max_decel: float) -> None:
    # Comfort braking of 2.5 m/s^2 cannot stop within that gap (it needs about 3.5): the MPC
    # brakes harder (emergency_decel_mps2, 8 by default) only then; at 4 m/s^2 comfort suffices.
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=max_decel))
    run = cf.run_closed_loop(pb, _braking_lead(GAP0_M))
    assert run.gap_m.min() >= MIN_GAP_M - GAP_TOL_M  # never closer than the minimum gap
    assert not run.fallbacks
    tiv = [x for x in run.tiv_s if x is not None]
    assert min(tiv) >= TIV_MIN_S * 0.98  # TIV held (to 2 %) through the emergency
    # Stopping behind the stopped lead: only the creep the TIV rule allows in the gap that is left.
    assert run.speed_mps[-1] <= (run.gap_m[-1] - MIN_GAP_M) / TIV_MIN_S + 0.01
    assert run.lead_speed_mps[-1] == 0.0
    if max_decel < 3.5:
        assert run.emergency_t_s and -8.0 - 1e-9 <= run.accel_mps2.min() < -max_decel
    else:
        assert not run.emergency_t_s and run.accel_mps2.min() >= -max_decel - 1e-9
    # The whole plan reports the stop as a time limit (the lead blocks the road), not a success.
    p = plan(pb, "mpc", {"mode": "car_following", **_braking_lead(GAP0_M)})
    assert p.status is Status.TIME_LIMIT
    assert p.solver.extras["min_gap_m"] >= MIN_GAP_M - GAP_TOL_M


def test_collision_is_reported(compact_ev: Vehicle, highway: Route) -> None:
    # Without emergency braking, 2.5 m/s^2 cannot avoid the stopping lead: the plan says so.
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=2.5))
    p = plan(pb, "mpc", {"mode": "car_following", "emergency_decel_mps2": None, **_braking_lead(GAP0_M)})
    assert p.status is Status.INFEASIBLE
    assert "collision" in p.detail
    assert p.solver.extras["min_gap_m"] < 0


def test_cut_in_never_collides(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway, Preferences())
    opts = {
        "lead_vehicle": {"speed_kmh": 80.0, "accel_mps2": 0.0, "initial_gap_m": 200.0},
        "cut_in": {"time_s": 10.0, "gap_m": 15.0, "speed_kmh": 60.0},
        "max_time_s": 40.0,
    }
    run = cf.run_closed_loop(pb, opts)
    assert run.gap_m.min() > 0.0  # no collision, no negative gap, ever
    tiv = np.array([np.nan if x is None else x for x in run.tiv_s])
    after = run.t_s >= 10.0 + 8.0
    assert np.nanmin(tiv[after]) >= TIV_MIN_S * 0.98  # restored within 8 s of the cut-in
    assert run.accel_mps2.min() >= -2.5 - 1e-9  # comfort braking sufficed


def test_follows_a_trace_to_the_end_with_blended_braking(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1500.0, 70 * KMH), Segment(1000.0, 50 * KMH, grade_rad=0.01)])
    pb = PlanningProblem(compact_ev, route, Preferences())
    t = np.arange(0.0, 400.0, 1.0)
    v_lead = np.clip(np.minimum(t * 1.2, 60.0) - 20 * np.exp(-(((t - 80) / 10) ** 2)), 0, None) * KMH
    v_lead = np.where(t > 115, np.minimum(v_lead, 45 * KMH), v_lead)
    p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"trace": _trace(t, v_lead), "initial_gap_m": 20.0}})
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None
    ev = p.evaluation
    assert ev.summary.distance_m == pytest.approx(route.length_m, abs=0.1)
    assert np.all(ev.speed_mps <= ev.speed_limit_mps + SPEED_TOL_MPS)
    ex = p.solver.extras
    assert ex["min_gap_m"] >= MIN_GAP_M - GAP_TOL_M
    assert ex["min_tiv_s"] >= TIV_MIN_S * 0.98
    assert ex["step_time_ms_max"] >= ex["step_time_ms_mean"] > 0
    assert ex["lead_energy_j"] > 0 and ex["savings_vs_lead_pct"] is not None
    f = ex["following"]
    assert len(f["gap_m"]) == len(f["tiv_s"]) == len(f["ttc_s"]) == len(f["t_s"])
    assert ex["target"].startswith(("analytical", "(1 - tau)"))


def test_speed_reduction_target_without_analytical(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1200.0, 60 * KMH)])
    pb = PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.2))
    opts = {"mode": "car_following", "target": "speed_reduction",
            "lead_vehicle": {"speed_kmh": 0.0, "accel_mps2": 1.0, "initial_gap_m": 30.0}}
    p = plan(pb, "mpc", opts)
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None
    # Free flow behind a faster lead: never above (1 - tau) V = 48 km/h (1 % for the QP's pull
    # tolerance); the energy term keeps it a little below, within 10 %.
    assert p.evaluation.speed_mps.max() <= 0.8 * 60 * KMH * 1.01
    assert p.evaluation.speed_mps.max() >= 0.8 * 60 * KMH * 0.90


def test_options_and_route_checks(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1000.0, 50 * KMH)], [Stop(500.0, 10.0)])
    pb = PlanningProblem(compact_ev, route)
    lead = {"speed_kmh": 50.0, "initial_gap_m": 30.0}
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following"})  # no lead vehicle
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_kmh": 50.0}})  # no gap
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead})  # an inner stop
    assert err.value.loc == ("route", "stops")


def test_constant_accel_prediction_saturates() -> None:
    s, v, a = cf._constant_accel(np.array([0.0, 1.0, 10.0]), 10.0, -2.0, np.inf, 100.0)
    assert v.tolist() == [10.0, 8.0, 0.0]
    assert s[-1] == pytest.approx(100.0 + 25.0)  # stopped after 10^2 / (2 * 2) m
    assert a.tolist() == [-2.0, -2.0, 0.0]


def test_cancel_and_progress(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(800.0, 60 * KMH)])
    pb = PlanningProblem(compact_ev, route)
    opts = {"mode": "car_following", "lead_vehicle": {"speed_kmh": 60.0, "initial_gap_m": 40.0}}
    calls = iter(range(10_000))
    p = plan(pb, "mpc", opts, cancel=lambda: next(calls) >= 20)
    assert p.status is Status.CANCELLED and p.evaluation is None
    seen: list[float] = []
    done = plan(pb, "mpc", opts, progress=seen.append)
    assert done.status is Status.FEASIBLE, done.message
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
