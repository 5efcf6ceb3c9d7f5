"""MPC mode ``long_horizon`` (Hamednia et al.): fits, the RTI closed loop, the time costate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solvers import (
    InfeasibleRouteError,
    PlannerError,
    PlanningProblem,
    Preferences,
    ProblemError,
    Route,
    Segment,
    Status,
    Stop,
    UnknownPlannerError,
    Vehicle,
    available_planners,
    plan,
)
from solvers.planners import mpc_long_horizon as lh
from solvers.planners._mpc_fit import fit_battery_power, fit_force_limits
from solvers.planners._mpc_qp import SparsePattern, SparseQP

KMH = 1 / 3.6
TRIP_TIME_RTOL = 0.002  # api.md: equal trip times mean within 0.2 %
FIRST_ITERATE_RTOL = 0.01  # issue 5: the first RTI iterate within 1 % of the converged cost
DP_ENERGY_RTOL = 0.02  # issue 5: the converged SQP within 2 % of DP's energy
N_SMALL = 60  # grid intervals for the short test routes: fast, still resolves the hills


@pytest.fixture()
def hilly_problem(compact_ev: Vehicle) -> PlanningProblem:
    """3 km: flat, a 3 % climb, a 3 % descent, under 70 km/h; cruise at 90 % of the limit."""
    route = Route.from_segments([
        Segment(1000.0, 70 * KMH),
        Segment(1000.0, 70 * KMH, grade_rad=0.03),
        Segment(1000.0, 70 * KMH, grade_rad=-0.03),
    ])
    return PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.1))


@pytest.fixture()
def stop_problem(compact_ev: Vehicle) -> PlanningProblem:
    route = Route.from_segments(
        [Segment(800.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=0.02)],
        [Stop(1200.0, 20.0), Stop(1800.0, 10.0)],  # the dwell at the end counts in the trip time too
    )
    return PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.1))


# --- fitted planning models ----------------------------------------------------------------


@pytest.mark.parametrize("preset", ["compact_ev", "truck"])
def test_force_limits_are_inner_and_tight(preset: str, request: pytest.FixtureRequest) -> None:
    veh: Vehicle = request.getfixturevalue(preset)
    lo, hi = fit_force_limits(veh, 1.0, 36.0)
    v = np.linspace(1.0, 36.0, 2000)
    f_max = veh.powertrain.max_wheel_force_n(v)
    f_min = -veh.powertrain.max_regen_wheel_force_n(v)
    # Inner approximation (Appendix B): never outside the envelope, to LP rounding (1e-6 N).
    assert np.all(hi.value_n(v) <= f_max + 1e-6)
    assert np.all(lo.value_n(v) >= f_min - 1e-6)
    # The envelope is min(T, P/omega) exactly, so the LP recovers it: within 0.5 % everywhere.
    assert np.max(np.abs(hi.value_n(v) - f_max) / f_max) < 0.005
    assert np.max(np.abs(lo.value_n(v) - f_min) / np.abs(f_min)) < 0.005


def test_battery_power_fit_matches_the_evaluation_model(compact_ev: Vehicle) -> None:
    fit = fit_battery_power(compact_ev, 2.0, 25.0)
    assert min(fit.p0_w, fit.p1_w_per_mps3, fit.p2, fit.p3_per_n) >= 0.0  # eq. (40) signs
    # Cruising at 20 m/s on the flat: the fit within 5 % of the evaluation model there.
    v = np.array([20.0])
    f = compact_ev.resistance_force_n(v)
    true = compact_ev.powertrain.respond(v, f).electric_power_w + compact_ev.battery.auxiliary_power_w
    assert fit.power_w(v, f)[0] == pytest.approx(true[0], rel=0.05)
    # Over the whole envelope the error stays below 5 % of the peak power.
    assert fit.rmse_w < 0.05 * compact_ev.powertrain.motor.max_power_w


# --- the QP boundary -----------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["osqp", "osqp_persistent"])
def test_qp_failure_is_a_planner_error(solver: str) -> None:
    h = SparsePattern.from_triplets(np.array([0]), np.array([0]), (1, 1))
    a = SparsePattern.from_triplets(np.array([0]), np.array([0]), (1, 1))
    qp = SparseQP(solver, h, a)
    ok = qp.solve(np.array([2.0]), np.array([-2.0]), np.array([1.0]), np.array([-10.0]), np.array([10.0]),
                  np.array([-10.0]), np.array([10.0]))
    assert ok.success and ok.x[0] == pytest.approx(1.0, abs=1e-5)  # min (x-1)^2
    infeasible = qp.solve(np.array([2.0]), np.array([0.0]), np.array([1.0]), np.array([1.0]), np.array([2.0]),
                          np.array([-1.0]), np.array([0.0]))
    assert not infeasible.success
    with pytest.raises(PlannerError):
        qp.solve(np.array([2.0]), np.zeros(3), np.array([1.0]), np.zeros(1), np.ones(1), np.zeros(1), np.ones(1))


def test_persistent_osqp_solves_the_rti_qps_as_casadi_osqp(hilly_problem: PlanningProblem) -> None:
    """The osqp package kept set up (new numbers each solve) gives the same QP solutions as CasADi's
    OSQP plugin (set up anew each call, eps 1e-7, polished), over a sequence of SQP iterations
    whose Hessian, constraint matrix and bounds all change."""
    model = lh.build_model(hilly_problem, lh.LongHorizonOptions(intervals=N_SMALL))
    lin = lh._initial_guess(hilly_problem, model)
    persistent = lh._QPBuilder(model, model.n, "osqp_persistent")
    casadi = lh._QPBuilder(model, model.n, "osqp")
    cur = lin
    for lam in (3000.0, 3000.0, 8000.0):
        a, _, _ = persistent.solve(0, cur, lam, 0, True, cur)
        b, _, _ = casadi.solve(0, cur, lam, 0, True, cur)
        v_a, v_b = model.speed_mps(a.e_j), model.speed_mps(b.e_j)
        assert np.max(np.abs(v_a - v_b)) < 1e-3  # m/s
        assert lh.nlp_cost_j(model, a, lam) == pytest.approx(lh.nlp_cost_j(model, b, lam), rel=1e-5)
        assert persistent.last_cpu_time_ms > 0.0
        cur = a
    # A fixed past (equal bounds) turns bound rows into equalities; the solution keeps them.
    fixed, _, _ = persistent.solve(0, cur, 3000.0, 5, False, cur)
    assert np.allclose(fixed.e_j[:6], cur.e_j[:6], rtol=1e-6, atol=1e-2)  # J (standing start: E = 0)


# --- closed loop ---------------------------------------------------------------------------


def test_closed_loop_meets_the_heuristic_time_with_less_energy(hilly_problem: PlanningProblem) -> None:
    seen: list[float] = []
    p = plan(hilly_problem, "mpc", {"mode": "long_horizon", "intervals": N_SMALL}, progress=seen.append)
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None and p.baseline is not None
    assert p.evaluation.feasible
    t, t_base = p.evaluation.summary.trip_time_s, p.baseline.summary.trip_time_s
    assert t == pytest.approx(t_base, rel=TRIP_TIME_RTOL)
    assert p.evaluation.summary.energy_j < p.baseline.summary.energy_j
    ex = p.solver.extras
    assert ex["updates"] == ex["intervals"] >= N_SMALL
    assert ex["update_time_ms_max"] >= ex["update_time_ms_p90"] >= ex["update_time_ms_median"] > 0
    assert ex["update_cpu_time_ms_median"] > 0
    assert ex["qp_solver"] == "osqp_persistent"
    assert ex["time_costate"] > 0
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_stops_and_standing_start(stop_problem: PlanningProblem) -> None:
    p = plan(stop_problem, "mpc", {"intervals": N_SMALL})
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None and p.baseline is not None
    k = int(np.argmin(np.abs(p.evaluation.s_m - 1200.0)))
    assert p.evaluation.speed_mps[k] == 0.0
    assert p.evaluation.summary.trip_time_s == pytest.approx(p.baseline.summary.trip_time_s, rel=TRIP_TIME_RTOL)


def test_target_trip_time_and_infeasible_target(hilly_problem: PlanningProblem) -> None:
    base = plan(hilly_problem, "mpc", {"intervals": N_SMALL})
    assert base.baseline is not None
    slower = base.baseline.summary.trip_time_s * 1.1
    pb = PlanningProblem(hilly_problem.vehicle, hilly_problem.route,
                         Preferences(speed_reduction=0.1, target_trip_time_s=slower))
    p = plan(pb, "mpc", {"intervals": N_SMALL})
    assert p.evaluation is not None
    assert p.evaluation.summary.trip_time_s == pytest.approx(slower, rel=TRIP_TIME_RTOL)
    assert p.evaluation.summary.energy_j < base.evaluation.summary.energy_j  # type: ignore[union-attr]
    impossible = PlanningProblem(hilly_problem.vehicle, hilly_problem.route, Preferences(target_trip_time_s=60.0))
    with pytest.raises(InfeasibleRouteError) as err:
        plan(impossible, "mpc", {"intervals": N_SMALL})
    assert err.value.constraint == "trip_time"


def test_fixed_time_weight_skips_the_newton_steps(hilly_problem: PlanningProblem) -> None:
    pb = PlanningProblem(hilly_problem.vehicle, hilly_problem.route, Preferences(time_weight_w=3000.0))
    p = plan(pb, "mpc", {"intervals": N_SMALL})
    assert p.status is Status.FEASIBLE
    assert set(p.solver.extras["per_update"]["time_costate_w"]) == {3000.0}


def test_arrival_time_change_reconverges(hilly_problem: PlanningProblem) -> None:
    first = plan(hilly_problem, "mpc", {"intervals": N_SMALL})
    t_allowed = first.solver.extras["max_trip_time_s"]
    new_t = 1.08 * t_allowed
    p = plan(hilly_problem, "mpc", {"intervals": N_SMALL, "new_max_trip_time_s": new_t,
                                    "new_max_trip_time_at_m": 1000.0})
    assert p.evaluation is not None
    assert p.evaluation.summary.trip_time_s == pytest.approx(new_t, rel=TRIP_TIME_RTOL)
    lam = p.solver.extras["per_update"]["time_costate_w"]
    assert lam[-1] < 0.9 * lam[0]  # more time allowed: time is worth less
    assert any("allowed arrival changed" in w for w in p.warnings)


def test_moving_horizon(hilly_problem: PlanningProblem) -> None:
    p = plan(hilly_problem, "mpc", {"intervals": N_SMALL, "max_horizon_m": 1000.0})
    assert p.status is Status.FEASIBLE, p.message
    assert p.evaluation is not None and p.baseline is not None
    # A 1 km window splits the allowed time by the heuristic's shares: arrival within 1 %.
    assert p.evaluation.summary.trip_time_s == pytest.approx(p.baseline.summary.trip_time_s, rel=0.01)
    assert p.solver.extras["horizon"].startswith("moving")


def test_jerk_penalty_smooths(hilly_problem: PlanningProblem) -> None:
    rough = plan(hilly_problem, "mpc", {"intervals": N_SMALL})
    smooth = plan(hilly_problem, "mpc", {"intervals": N_SMALL, "jerk_weight": 1e6})
    assert rough.evaluation is not None and smooth.evaluation is not None
    assert smooth.evaluation.summary.rms_jerk_mps3 < 0.8 * rough.evaluation.summary.rms_jerk_mps3


def test_cancel_returns_cancelled(hilly_problem: PlanningProblem) -> None:
    calls = iter(range(1000))
    p = plan(hilly_problem, "mpc", {"intervals": N_SMALL}, cancel=lambda: next(calls) >= 5)
    assert p.status is Status.CANCELLED
    assert p.evaluation is None


def test_options_are_checked(hilly_problem: PlanningProblem) -> None:
    with pytest.raises(UnknownPlannerError):
        plan(hilly_problem, "mpc", {"intervalz": 10})
    with pytest.raises(ProblemError) as err:
        plan(hilly_problem, "mpc", {"qp_solver": "nope"})
    assert err.value.loc == ("options", "qp_solver")
    with pytest.raises(ProblemError):
        plan(hilly_problem, "mpc", {"new_max_trip_time_s": 100.0})


# --- SQP convergence and the cross-check with DP -------------------------------------------


def test_first_rti_iterate_is_close_to_converged(hilly_problem: PlanningProblem) -> None:
    r = lh.solve_sqp(hilly_problem, 3000.0, {"intervals": N_SMALL})
    assert r.iterations >= 2
    converged = r.costs_j[-1]
    assert abs(r.costs_j[1] - converged) <= FIRST_ITERATE_RTOL * abs(converged)
    assert r.costs_j[1] <= r.costs_j[0]  # the first QP improves on the heuristic guess


@pytest.mark.skipif("dp" not in available_planners(), reason="the dp planner (solvers/planners/dp.py) is not built")
def test_converged_sqp_within_2pct_of_dp(hilly_problem: PlanningProblem) -> None:
    from solvers import evaluate
    from solvers.planners._time_weight import tune_time_weight

    # A trip time both can meet: 5 % slower than the heuristic driver.
    base = plan(hilly_problem, "mpc", {"intervals": N_SMALL}).baseline
    assert base is not None
    target = 1.05 * base.summary.trip_time_s
    grid_s = lh.build_model(hilly_problem, lh.LongHorizonOptions(intervals=N_SMALL)).grid.s_m

    def sqp_at(beta: float) -> tuple[float, lh.SQPResult]:
        r = lh.solve_sqp(hilly_problem, beta, {"intervals": N_SMALL})
        return r.trip_time_s, r

    tuned = tune_time_weight(sqp_at, target, beta_lo_w=100.0, beta_hi_w=1e5)
    ev = evaluate(hilly_problem.vehicle, hilly_problem.route, grid_s, tuned.result.speed_mps,
                  initial_speed_mps=hilly_problem.v0, final_speed_mps=hilly_problem.vf)
    pb = PlanningProblem(hilly_problem.vehicle, hilly_problem.route,
                         Preferences(speed_reduction=0.1, target_trip_time_s=target))
    dp = plan(pb, "dp", {"ds_m": 10.0, "dv_mps": 0.1})
    assert dp.evaluation is not None
    assert ev.summary.trip_time_s == pytest.approx(dp.evaluation.summary.trip_time_s, rel=TRIP_TIME_RTOL)
    assert ev.summary.energy_j == pytest.approx(dp.evaluation.summary.energy_j, rel=DP_ENERGY_RTOL)


# --- the 118 km route ----------------------------------------------------------------------


def test_hilly_route_data_is_reproducible() -> None:
    from bench.bench_mpc_long_horizon import ROUTE_PATH, make_hilly_route_data

    stored = json.loads(ROUTE_PATH.read_text())
    assert stored == json.loads(json.dumps(make_hilly_route_data()))
    route = lh.load_hilly_route()
    assert route.length_m == pytest.approx(118_000.0)
    grade_pct = 100 * np.tan(route.grade_rad)
    assert np.abs(grade_pct).max() == pytest.approx(4.5, abs=0.01)
    assert route.initial_speed_mps == pytest.approx(80 * KMH)
