"""MPC mode ``car_following`` (Dehkordi et al.): safety in the closed loop, energy, options."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Status, Stop, Vehicle, plan
from solvers.planners import mpc_car_following as cf
from solvers.planners._mpc_fit import fit_battery_power, fit_force_limits
from solvers.planners._mpc_step_dp import StepDP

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


def test_options_are_checked(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1000.0, 50 * KMH)])
    pb = PlanningProblem(compact_ev, route)
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following"})  # no lead vehicle
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_kmh": 50.0}})  # no gap


@pytest.mark.parametrize("solver", ["qp", "dp"])
def test_the_ego_serves_stops_the_lead_drives_past(compact_ev: Vehicle, solver: str) -> None:
    route = Route.from_segments([Segment(1000.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=0.01)],
                                [Stop(700.0, 15.0), Stop(1500.0, 5.0)])
    pb = PlanningProblem(compact_ev, route, Preferences())
    opts = {"mode": "car_following", "short_term_solver": solver,
            "lead_vehicle": {"speed_kmh": 40.0, "accel_mps2": 0.5, "initial_gap_m": 30.0}}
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
    if solver == "dp":
        return  # the stop check below is the same for both
    run = cf.run_closed_loop(pb, {k: val for k, val in opts.items() if k != "mode"})
    assert cf._stops_served(run, [(700.0, 15.0), (1500.0, 5.0)]) == ""
    assert "did not stand" in cf._stops_served(run, [(1200.0, 5.0)])  # a stop it never made
    assert "did not stand" in cf._stops_served(run, [(700.0, 60.0)])  # too short a stand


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


# --- the short-term DP, and the jerk limit as a constraint ---------------------------------


def _step_setup(vehicle: Vehicle, **options: object) -> tuple[cf._StepQP, StepDP, cf.CarFollowingOptions]:
    pref = Preferences()
    ego = cf._Ego(vehicle, vehicle.effective_mass_kg, fit_battery_power(vehicle, 2.0, 25.0),
                  *fit_force_limits(vehicle, 1.0, 25.0), pref)
    opts = cf.CarFollowingOptions(lead_vehicle={"speed_kmh": 50.0, "initial_gap_m": 30.0}, **options)  # type: ignore[arg-type]
    return cf._StepQP(ego, opts), cf._step_dp(ego, opts), opts


def test_step_dp_equals_exhaustive_search(compact_ev: Vehicle) -> None:
    # With no gap constraint active the position is only bookkeeping, so keeping one path per
    # lattice speed loses nothing: the DP must equal enumerating every control sequence.
    _, dp, opts = _step_setup(compact_ev, horizon_steps=4, dp_accel_step_mps2=0.5)
    p, dt, da = 4, opts.step_s, 0.5
    v0, a_prev = 10.1, 0.3
    far_s, far_v = np.full(p, 1e5), np.full(p, 30.0)
    sin_g = np.array([0.03, 0.03, -0.02, 0.0])
    cos_g = np.sqrt(1 - sin_g**2)
    v_tgt, v_cap = np.full(p, 12.0), np.array([13.0, 13.0, 11.0, 11.0])
    best = dp.solve(v0, a_prev, far_s, far_v, v_tgt, v_cap, 1e5, sin_g, cos_g, 2.5)
    dv = da * dt
    first = [j * dv for j in range(int(20 / dv)) if -2.5 - 1e-9 <= (j * dv - v0) / dt <= 1.5 + 1e-9]
    steps = [i * dv for i in range(-5, 4)]  # a = i * da, -2.5 ... 1.5 m/s^2
    costs = []
    for v1 in first:
        for rest in itertools.product(steps, repeat=p - 1):
            v = np.maximum(v1 + np.cumsum((0.0, *rest)), 0.0)
            if np.any(v > v_cap + 1e-9) or np.any(np.diff(v) < -2.5 * dt - 1e-9):
                continue
            costs.append(dp.path_cost_j(v0, a_prev, v, far_s, far_v, v_tgt, sin_g, cos_g))
    assert len(costs) > 1000
    assert best.cost_j == pytest.approx(min(costs), rel=1e-12)
    assert best.cost_j == pytest.approx(dp.path_cost_j(v0, a_prev, best.v_next_mps, far_s, far_v, v_tgt, sin_g,
                                                       cos_g), rel=1e-12)


@pytest.mark.parametrize("grade", [0.0, 0.04])
def test_step_dp_and_qp_agree_in_free_flow(compact_ev: Vehicle, grade: float) -> None:
    """The same step problem solved both ways: the DP (exact models, 0.1 m/s^2 lattice) is at least
    as cheap as the converged QP plan scored on the DP's model, and the first moves agree."""
    qp, dp, opts = _step_setup(compact_ev)
    p, dt = opts.horizon_steps, opts.step_s
    t = dt * np.arange(1, p + 1)
    sin_g = np.where(t < 6.0, grade, -grade)
    cos_g = np.sqrt(1 - sin_g**2)
    far_s, far_v = np.full(p, 1e5), np.full(p, 30.0)
    v_tgt, v_cap = np.full(p, 18.0), np.full(p, 19.0)
    v_hat, f_hat = np.full(p, 15.0), np.zeros(p)
    for _ in range(8):  # converge the QP's linearisation (RTI does one per step)
        a, _, f, _, v1, _, _, _ = qp.solve(15.0, 0.0, v_hat, f_hat, far_s, far_v, v_tgt, v_cap, 1e5, sin_g, cos_g, 2.5)
        v_hat, f_hat = v1, f
    r = dp.solve(15.0, 0.0, far_s, far_v, v_tgt, v_cap, 1e5, sin_g, cos_g, 2.5)
    qp_cost = dp.path_cost_j(15.0, 0.0, v1, far_s, far_v, v_tgt, sin_g, cos_g)
    assert r.cost_j <= qp_cost + 0.002 * abs(qp_cost)
    assert r.accel_mps2[0] == pytest.approx(a[0], abs=0.06)  # within the lattice step (0.1)


def test_closed_loop_with_the_dp_keeps_the_minimum_gap(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=4.0))
    run = cf.run_closed_loop(pb, {**_braking_lead(GAP0_M), "short_term_solver": "dp"})
    assert run.gap_m.min() >= MIN_GAP_M - GAP_TOL_M
    assert not run.fallbacks and not run.emergency_t_s
    assert run.accel_mps2.min() >= -4.0 - 1e-9
    assert run.lead_speed_mps[-1] == 0.0 and run.speed_mps[-1] <= (run.gap_m[-1] - MIN_GAP_M) / TIV_MIN_S + 0.01


@pytest.mark.parametrize("solver", ["qp", "dp"])
def test_jerk_limit_is_a_constraint(compact_ev: Vehicle, highway: Route, solver: str) -> None:
    jerk = 2.0
    pb = PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=4.0, max_jerk_mps3=jerk))
    free = cf.run_closed_loop(pb, {**_braking_lead(GAP0_M), "short_term_solver": solver})
    assert np.max(np.abs(np.diff(free.accel_mps2))) / 0.5 <= jerk + 1e-6
    assert not free.jerk_relaxed_t_s and not free.emergency_t_s
    assert free.gap_m.min() >= MIN_GAP_M - GAP_TOL_M
    # Without the limit the same scenario jerks harder: the constraint is what holds it.
    unlimited = cf.run_closed_loop(PlanningProblem(compact_ev, highway, Preferences(max_decel_mps2=4.0)),
                                   {**_braking_lead(GAP0_M), "short_term_solver": solver})
    assert np.max(np.abs(np.diff(unlimited.accel_mps2))) / 0.5 > 2 * jerk


def test_jerk_limit_gives_way_to_safety_at_a_cut_in(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway, Preferences(max_jerk_mps3=1.0))
    opts = {
        "mode": "car_following",
        "lead_vehicle": {"speed_kmh": 80.0, "accel_mps2": 0.0, "initial_gap_m": 200.0},
        "cut_in": {"time_s": 10.0, "gap_m": 15.0, "speed_kmh": 60.0},
        "max_time_s": 40.0,
    }
    p = plan(pb, "mpc", opts)
    ex = p.solver.extras
    assert ex["min_gap_m"] > 0.0
    assert ex["jerk_limit_relaxed_steps"] >= 1
    assert any("jerk limit" in w and "safety first" in w for w in p.warnings)
    # The evaluation reports the jerk the cut-in forced: the plan does not pretend comfort.
    assert p.evaluation is not None
    assert any(v.constraint == "max_jerk" for v in p.evaluation.violations)


def test_short_term_solver_option_is_checked(compact_ev: Vehicle, highway: Route) -> None:
    pb = PlanningProblem(compact_ev, highway)
    lead = {"speed_kmh": 50.0, "initial_gap_m": 30.0}
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead, "short_term_solver": "lp"})
    assert err.value.loc == ("options", "short_term_solver")
    with pytest.raises(ProblemError):
        plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead, "dp_accel_step_mps2": 0.0})
