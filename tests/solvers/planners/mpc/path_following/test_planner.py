"""MPC mode path_following as a plan (solvers/planners/mpc/path_following/planner.py): the closed loop
on two corners, energy by source, the fair baseline, input errors, cancel, backend failure, estimate."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Stop, Vehicle
from solvers.errors import PlannerError, ProblemError
from solvers.plan import Plan
from solvers.planners import mpc
from solvers.planners.mpc import path_following as pf
from solvers.planners.mpc.path_following.ocp import PathOcp
from solvers.tracks import Corner, build_test_track
from tests.conftest import KMH

# Energy bookkeeping of the plant closes to the RK4 error of the quadratures (relative).
PLANT_BALANCE_RTOL = 1e-6
# The paper's softened limits are 3 m/s^2; slack may exceed them by a little at corner entry.
ACCEL_SOFT_TOL_MPS2 = 0.1


def _short_track_problem(vehicle: Vehicle) -> PlanningProblem:
    track = build_test_track((Corner(80.0, math.radians(90), True), Corner(30.0, math.radians(120), False)),
                             straight_m=60.0)
    return PlanningProblem(vehicle, track.route, Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0))


@pytest.fixture(scope="module")
def closed_loop(sports_ev: Vehicle) -> tuple[PlanningProblem, Plan]:
    # The controller against its own model: its limits and its energy bookkeeping hold exactly
    # (the high-fidelity plant's own checks are in test_plant.py).
    problem = _short_track_problem(sports_ev)
    return problem, mpc.plan(problem, {"mode": "path_following", "plant": "model"})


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
    # iterations = NLP solves: one per step plus the untimed set-up solve.
    assert plan.solver.iterations == x["steps"] + 1
    assert "not proven optimal" in x["optimality"]
    assert x["mean_speed_mps"] == pytest.approx(s[-1] / np.asarray(x["model_time_s"])[-1])


def test_closed_loop_energy_by_source_adds_up(closed_loop: tuple[PlanningProblem, Plan]) -> None:
    _, plan = closed_loop
    x = plan.solver.extras
    by_source = x["energy_by_source_j"]
    assert set(by_source) == {"inertial", "longitudinal_slip", "lateral_slip", "rolling", "drag"}
    assert sum(by_source.values()) == pytest.approx(x["mechanical_energy_j"], rel=PLANT_BALANCE_RTOL)
    total = x["mechanical_energy_j"] + x["electric_loss_j"] + x["auxiliary_energy_j"]
    assert x["model_battery_energy_j"] == pytest.approx(total, rel=1e-12)
    # The evaluation model (driveline efficiency, no tyre slip) and the bicycle model agree on the
    # battery energy of the same speed profile to within 15 % on this short, corner-heavy piece.
    assert plan.evaluation is not None
    assert plan.evaluation.summary.energy_j == pytest.approx(x["model_battery_energy_j"], rel=0.15)
    assert x["step_time_ms_mean"] > 0 and x["step_time_ms_max"] >= x["step_time_ms_mean"]


def test_savings_compare_with_a_baseline_that_ends_at_the_laps_speed(closed_loop: tuple[PlanningProblem, Plan]) -> None:
    """Issue 12, item 6: a lap ending at 66.5 km/h against a baseline braking to 50 km/h reported -45 %.
    The baseline is driven to the lap's own final speed; a difference beyond 0.5 km/h is warned."""
    problem, plan = closed_loop
    assert plan.evaluation is not None and plan.baseline is not None
    v_end = float(plan.evaluation.speed_mps[-1])
    assert plan.baseline.speed_mps[-1] == pytest.approx(v_end, abs=1e-6)
    requested = pf.fair_baseline(problem, None)
    assert requested.speed_mps[-1] == pytest.approx(problem.vf)
    # The kinetic energy between the two end speeds is what the unfair comparison counted as a loss.
    m = problem.vehicle.effective_mass_kg
    gap = requested.summary.energy_j - plan.baseline.summary.energy_j
    assert gap == pytest.approx(0.5 * m * (problem.vf**2 - v_end**2), rel=0.25)
    if abs(v_end - problem.vf) > 0.5 * KMH:
        assert any("baseline is driven to the lap's final speed" in w for w in plan.warnings)


def test_lateral_freedom_raises_speed(sports_ev: Vehicle) -> None:
    # One tight corner: with little penalty on d the car cuts it (Fig. 4 trend: faster).
    route = Route.from_segments(
        [Segment(40.0, 70 * KMH, half_width_m=3.5), Segment(45.0, 70 * KMH, curvature_1pm=1 / 30, half_width_m=3.5),
         Segment(40.0, 70 * KMH, half_width_m=3.5)],
        initial_speed_mps=50 * KMH, final_speed_mps=50 * KMH,
    )
    problem = PlanningProblem(sports_ev, route, Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0))
    tight = mpc.plan(problem, {"mode": "path_following", "q_d": 10.0, "plant": "model"})
    loose = mpc.plan(problem, {"mode": "path_following", "q_d": 1e-3, "plant": "model"})
    # Using the width does not leave the road: the softened track limit is planned inside it.
    assert tight.status is Status.FEASIBLE and loose.status is Status.FEASIBLE, loose.message
    t, lo = tight.solver.extras, loose.solver.extras
    assert lo["min_edge_margin_m"] >= 0
    assert lo["mad_lateral_offset_m"] > t["mad_lateral_offset_m"] + 0.2
    assert lo["mean_speed_mps"] > t["mean_speed_mps"] + 0.5 * KMH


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
    assert err.value.loc == ("initial_speed_mps",)
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(sports_ev, route), {"mode": "path_following", "horizon": 10})
    assert err.value.loc == ("options", "horizon")
    with pytest.raises(ProblemError) as err:
        mpc.plan(PlanningProblem(sports_ev, route), {"mode": "path_following", "solver": "snopt"})
    assert err.value.loc == ("options", "solver")
    for name in ("max_accel_mps2", "max_decel_mps2"):  # issue 13: 1e-9 m/s^2 names the field
        with pytest.raises(ProblemError) as err:
            mpc.plan(PlanningProblem(sports_ev, route, Preferences(**{name: 1e-9})), {"mode": "path_following"})
        assert err.value.loc == ("preferences", name)


def test_trip_time_preferences_are_said_to_be_unused(sports_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(30.0, 50 * KMH, half_width_m=3.0)], initial_speed_mps=10.0,
                                final_speed_mps=10.0)
    p = mpc.plan(PlanningProblem(sports_ev, route, Preferences(target_trip_time_s=1e308)), {"mode": "path_following"})
    assert p.status is Status.FEASIBLE, p.message
    assert any("target_trip_time_s is not used" in w for w in p.warnings)


def test_cancel_and_backend_failure(sports_ev: Vehicle, monkeypatch: pytest.MonkeyPatch) -> None:
    route = Route.from_segments([Segment(30.0, 50 * KMH, half_width_m=3.0)], initial_speed_mps=10.0,
                                final_speed_mps=10.0)
    problem = PlanningProblem(sports_ev, route)
    calls: list[float] = []
    plan = mpc.plan(problem, {"mode": "path_following"}, progress=calls.append, cancel=lambda: len(calls) >= 3)
    assert plan.status is Status.CANCELLED and plan.evaluation is None and plan.baseline is not None
    assert plan.solver.extras["steps_done"] == 3

    def broken(self: PathOcp, **kwargs: object) -> None:
        raise RuntimeError("simulated CasADi failure")

    monkeypatch.setattr(PathOcp, "_make_solver", lambda self, nlp: broken.__get__(self))
    with pytest.raises(PlannerError, match="simulated CasADi failure"):
        mpc.plan(problem, {"mode": "path_following"})


def test_a_failed_solve_applies_the_previous_plan_or_ends_as_iteration_limit(
        sports_ev: Vehicle, monkeypatch: pytest.MonkeyPatch) -> None:
    from solvers.planners.mpc.path_following import ocp as ocp_mod

    route = Route.from_segments([Segment(30.0, 50 * KMH, half_width_m=3.0)], initial_speed_mps=10.0,
                                final_speed_mps=10.0)
    problem = PlanningProblem(sports_ev, route)
    original = ocp_mod.PathOcp._accept
    calls = {"n": 0}

    def some_fail(self: PathOcp, *args: object) -> tuple[bool, float]:
        calls["n"] += 1
        ok, proj = original(self, *args)  # type: ignore[arg-type]
        return (False, proj) if calls["n"] in (5, 6) else (ok, proj)

    monkeypatch.setattr(ocp_mod.PathOcp, "_accept", some_fail)
    p = mpc.plan(problem, {"mode": "path_following"})
    assert p.status is Status.FEASIBLE, p.message
    assert p.solver.extras["failed_steps"] == 2 == p.solver.extras["fallback_steps"]
    assert any("did not converge" in w and "previous plan" in w for w in p.warnings)
    monkeypatch.setattr(ocp_mod.PathOcp, "_accept", lambda self, *a: (False, 0.0))
    p = mpc.plan(problem, {"mode": "path_following"})
    assert p.status is Status.ITERATION_LIMIT and "before any solve converged" in p.detail
    assert p.baseline is not None


def test_estimate_counts_steps_and_nodes(sports_ev: Vehicle) -> None:
    problem = PlanningProblem(sports_ev, build_test_track().route)
    t0 = time.perf_counter()
    est = pf.estimate(problem)
    assert time.perf_counter() - t0 < 0.05  # no CasADi, no fit
    assert est.details["steps"] == math.ceil(problem.route.length_m)  # 1 m control steps
    assert est.work == est.details["steps"] * 50
    slow = pf.estimate(problem, {"solver": "ipopt"})
    assert slow.seconds > 10 * est.seconds
    with pytest.raises(ProblemError) as err:
        pf.estimate(problem, {"horizon_nodes": 1})
    assert err.value.loc == ("options", "horizon_nodes")


def test_refuses_a_vehicle_that_is_not_electric() -> None:
    from solvers import load_preset

    diesel = load_preset("diesel-truck-40t")
    with pytest.raises(ProblemError, match="electric vehicles only") as err:
        mpc.plan(_short_track_problem(diesel), {"mode": "path_following"})
    assert err.value.loc == ("vehicle", "powertrain")


def test_warm_up_plans_a_short_straight_and_the_family_dispatches_to_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from solvers.planners.mpc.path_following import warm

    plans: list[Plan] = []
    original = warm.plan
    monkeypatch.setattr(warm, "plan", lambda problem: plans.append(original(problem)) or plans[-1])
    mpc.warm_up(("path_following",))
    assert len(plans) == 1 and plans[0].status is Status.FEASIBLE, plans[0].detail
    assert plans[0].solver.extras["plant"] == "high_fidelity"
