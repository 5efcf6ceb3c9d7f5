"""MPC mode path_following (Rocha et al.): the bicycle model, its spatial form, the closed loop."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Stop, Vehicle
from solvers.errors import PlannerError, ProblemError, UnknownPlannerError
from solvers.plan import Plan
from solvers.planners import _bicycle as bike
from solvers.planners import mpc
from solvers.planners._path_ocp import PathOcp
from solvers.tracks import Corner, build_test_track

KMH = 1 / 3.6
# RK4 with 10 sub-steps per metre against an adaptive integrator at 1e-11: both far below this.
INTEGRATION_TOL = 1e-6
# Energy bookkeeping of the plant closes to the RK4 error of the quadratures (relative).
BALANCE_RTOL = 1e-6
# The paper's softened limits are 3 m/s^2; slack may exceed them by a little at corner entry.
ACCEL_SOFT_TOL_MPS2 = 0.1


@pytest.fixture(scope="module")
def params(sports_ev: Vehicle) -> bike.BicycleParams:
    coeffs, _ = bike.fit_loss_polynomial(sports_ev, 25.0)
    return bike.BicycleParams.from_vehicle(sports_ev, coeffs)


def _xi0(speed_mps: float = 19.0) -> np.ndarray:
    return np.array([0.2, 0.01, speed_mps, 0.0, 0.0, 0.0, 100.0])


def test_spatial_dynamics_agree_with_time_domain_integration(params: bike.BicycleParams) -> None:
    u = np.array([0.02, 50.0])  # steering in, torque up: a manoeuvre that exercises every state
    kappa = 0.01
    plant = bike.spatial_plant(params, steps=10)
    xi = _xi0()
    length_m, t_spatial = 40.0, 0.0
    for _ in range(40):
        nxt, q = plant(xi, u, kappa, 1.0)
        xi = np.asarray(nxt).ravel()
        t_spatial += float(np.asarray(q).ravel()[0])
    x = ca.SX.sym("x", 8)
    uu = ca.SX.sym("u", 2)
    f = ca.Function("f", [x, uu], [bike.time_dynamics(params, x, uu, kappa)])

    def reach(t: float, y: np.ndarray) -> float:
        return float(y[0] - length_m)

    reach.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(lambda t, y: np.asarray(f(y, u)).ravel(), (0.0, 10.0), np.r_[0.0, _xi0()],
                    rtol=1e-11, atol=1e-11, events=reach)
    x_time = sol.y_events[0][0][1:]
    assert np.max(np.abs(x_time - xi)) < INTEGRATION_TOL
    assert sol.t_events[0][0] == pytest.approx(t_spatial, abs=INTEGRATION_TOL)


def test_power_balance_closes(params: bike.BicycleParams) -> None:
    plant = bike.spatial_plant(params, steps=10)
    xi = _xi0()
    k0 = bike.kinetic_energy_j(params, xi)
    total = np.zeros(len(bike.PLANT_QUADRATURES))
    for i in range(60):
        u = np.array([0.03 * math.sin(i / 8), 300.0 * math.cos(i / 10)])
        nxt, q = plant(xi, u, 0.02 if i > 20 else 0.0, 1.0)
        xi = np.asarray(nxt).ravel()
        total += np.asarray(q).ravel()
    names = list(bike.PLANT_QUADRATURES)
    sources = (bike.kinetic_energy_j(params, xi) - k0) + sum(
        total[names.index(n)] for n in ("lateral_slip_j", "longitudinal_slip_j", "rolling_j", "drag_j")
    )
    mech = total[names.index("mechanical_j")]
    assert sources == pytest.approx(mech, rel=BALANCE_RTOL)
    # Every dissipation is a loss (>= 0); the manoeuvre brakes and drives, so slip losses are > 0.
    for n in ("lateral_slip_j", "longitudinal_slip_j", "rolling_j", "drag_j", "electric_loss_j"):
        assert total[names.index(n)] > 0


def test_loss_fit_recovers_the_vehicles_polynomial_and_fits_others(sports_ev: Vehicle, compact_ev: Vehicle) -> None:
    coeffs, rmse = bike.fit_loss_polynomial(sports_ev, 40.0)
    # The preset's loss is itself of the eq. (3) form: the fit is exact to rounding (W).
    assert rmse < 1e-6
    assert coeffs[0][0] == pytest.approx(60.0, abs=1e-6)
    assert coeffs[4][2] == coeffs[5][1] == coeffs[5][2] == 0.0
    _, rmse_q = bike.fit_loss_polynomial(compact_ev, 40.0)
    # A quadratic loss is inside the polynomial's span too.
    assert rmse_q < 1e-6


def _short_track_problem(vehicle: Vehicle) -> PlanningProblem:
    track = build_test_track((Corner(80.0, math.radians(90), True), Corner(30.0, math.radians(120), False)),
                             straight_m=60.0)
    return PlanningProblem(vehicle, track.route, Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0))


@pytest.fixture(scope="module")
def closed_loop(sports_ev: Vehicle) -> tuple[PlanningProblem, Plan]:
    problem = _short_track_problem(sports_ev)
    return problem, mpc.plan(problem, {"mode": "path_following"})


def test_closed_loop_stays_on_track_within_limits(closed_loop: tuple[PlanningProblem, Plan]) -> None:
    problem, plan = closed_loop
    assert plan.status is Status.FEASIBLE, plan.message
    ev = plan.evaluation
    assert ev is not None and not ev.violations
    x = plan.solver.extras
    s = np.asarray(x["s_m"])
    assert np.allclose(s, ev.s_m)  # extras on the evaluation's nodes
    d = np.asarray(x["lateral_offset_m"])
    hw = problem.route.half_width_m[problem.route.segment_at(s)]
    assert np.all(np.abs(d) + 0.95 <= hw)
    assert x["min_edge_margin_m"] > 0
    assert np.max(np.abs(x["lateral_accel_mps2"])) <= 3.0 + ACCEL_SOFT_TOL_MPS2
    assert ev.summary.max_accel_mps2 <= 3.0 and ev.summary.max_decel_mps2 <= 3.0
    # The 30 m corner forces a slow-down to about sqrt(3 * 30) = 9.5 m/s; the straights run near 70 km/h.
    v = np.asarray(x["longitudinal_speed_mps"])
    assert v.min() < 11.0
    assert v.max() > 65 * KMH
    # Centre-line tracking with q_d = 10: the paper reports MAD(d) of 0.05-0.06 m.
    assert x["mad_lateral_offset_m"] < 0.1
    assert x["failed_steps"] == 0


def test_closed_loop_energy_by_source_adds_up(closed_loop: tuple[PlanningProblem, Plan]) -> None:
    _, plan = closed_loop
    x = plan.solver.extras
    by_source = x["energy_by_source_kwh"]
    assert set(by_source) == {"inertial", "longitudinal_slip", "lateral_slip", "rolling", "drag"}
    assert sum(by_source.values()) == pytest.approx(x["mechanical_energy_kwh"], rel=BALANCE_RTOL)
    total = x["mechanical_energy_kwh"] + x["electric_loss_kwh"] + x["auxiliary_energy_kwh"]
    assert x["model_battery_energy_kwh"] == pytest.approx(total, rel=1e-12)
    # The evaluation model (driveline efficiency, no tyre slip) and the bicycle model agree on the
    # battery energy of the same speed profile to within 15 % on this short, corner-heavy piece.
    assert plan.evaluation is not None
    assert plan.evaluation.summary.energy_j / 3.6e6 == pytest.approx(x["model_battery_energy_kwh"], rel=0.15)
    assert x["step_time_ms_mean"] > 0 and x["step_time_ms_max"] >= x["step_time_ms_mean"]


def test_lateral_freedom_raises_speed(sports_ev: Vehicle) -> None:
    # One tight corner: with little penalty on d the car cuts it (Fig. 4 trend: faster).
    route = Route.from_segments(
        [Segment(40.0, 70 * KMH, half_width_m=3.5), Segment(45.0, 70 * KMH, curvature_1pm=1 / 30, half_width_m=3.5),
         Segment(40.0, 70 * KMH, half_width_m=3.5)],
        initial_speed_mps=50 * KMH, final_speed_mps=50 * KMH,
    )
    problem = PlanningProblem(sports_ev, route, Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0))
    tight = mpc.plan(problem, {"mode": "path_following", "q_d": 10.0})
    loose = mpc.plan(problem, {"mode": "path_following", "q_d": 1e-3})
    # Using the width does not leave the road: the softened track limit is planned inside it.
    assert tight.status is Status.FEASIBLE and loose.status is Status.FEASIBLE, loose.message
    t, lo = tight.solver.extras, loose.solver.extras
    assert lo["min_edge_margin_m"] >= 0
    assert lo["mad_lateral_offset_m"] > t["mad_lateral_offset_m"] + 0.2
    assert lo["mean_speed_kmh"] > t["mean_speed_kmh"] + 0.5


def test_invalid_inputs_are_named(sports_ev: Vehicle, compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(100.0, 50 * KMH, half_width_m=3.0)], initial_speed_mps=10.0,
                                final_speed_mps=10.0)
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(compact_ev, route), {"mode": "path_following"})
    assert err.value.loc == ("vehicle", "chassis")
    stopped = Route.from_segments([Segment(100.0, 50 * KMH)], [Stop(50.0, 5.0)], initial_speed_mps=10.0,
                                  final_speed_mps=10.0)
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(sports_ev, stopped), {"mode": "path_following"})
    assert err.value.loc == ("route", "stops")
    slow = Route.from_segments([Segment(100.0, 50 * KMH)])
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(sports_ev, slow), {"mode": "path_following"})
    assert err.value.loc == ("initial_speed_kmh",)
    with pytest.raises(UnknownPlannerError):
        mpc.plan(PlanningProblem(sports_ev, route), {"mode": "path_following", "horizon": 10})
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(sports_ev, route), {"mode": "path_following", "solver": "snopt"})
    assert err.value.loc == ("options", "solver")


def test_cancel_and_backend_failure(sports_ev: Vehicle, monkeypatch: pytest.MonkeyPatch) -> None:
    route = Route.from_segments([Segment(30.0, 50 * KMH, half_width_m=3.0)], initial_speed_mps=10.0,
                                final_speed_mps=10.0)
    problem = PlanningProblem(sports_ev, route)
    calls: list[float] = []
    plan = mpc.plan(problem, {"mode": "path_following"}, progress=calls.append, cancel=lambda: len(calls) >= 3)
    assert plan.status is Status.CANCELLED and plan.evaluation is None
    assert plan.solver.extras["steps_done"] == 3

    def broken(self: PathOcp, **kwargs: object) -> None:
        raise RuntimeError("simulated CasADi failure")

    monkeypatch.setattr(PathOcp, "_make_solver", lambda self, nlp: broken.__get__(self))
    with pytest.raises(PlannerError, match="simulated CasADi failure"):
        mpc.plan(problem, {"mode": "path_following"})
