"""The time weight of a plan: the shared trip-time goal, eq. (21) epsilon, Dehkordi eq. (17) psi
and the re-tune on the sampled time (solvers/planners/analytical/tuning.py)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from solvers import InfeasibleRouteError, PlanningProblem, Preferences, Route, Segment, Status, Vehicle, plan
from solvers.planners.analytical.tuning import reference_mean_speed_mps
from tests.conftest import KMH, TRIP_TIME_RTOL
from tests.solvers.planners.analytical import cycle_problem


@pytest.mark.parametrize("cycle", ["eudc", "nedc", "wltc_class3b", "artemis_road"])
def test_eco_cycle_meets_the_reference_trip_time(compact_ev: Vehicle, cycle: str) -> None:
    problem = cycle_problem(compact_ev, cycle)
    result = plan(problem, "analytical")
    assert result.status is Status.FEASIBLE
    assert result.evaluation is not None and result.baseline is not None
    assert result.evaluation.feasible
    duration = problem.reference_time_s[-1] - problem.reference_time_s[0]  # type: ignore[index]
    assert result.evaluation.summary.trip_time_s == pytest.approx(duration, rel=TRIP_TIME_RTOL)
    # Equal trip time, less energy than the cycle itself (the paper: 7 to 29 % savings).
    assert result.evaluation.summary.energy_j < result.baseline.summary.energy_j
    extras = result.solver.extras
    assert extras["time_weight_source"] == "reference_cycle"
    assert len(extras["mode_sequences"]) == extras["subtrips"]
    assert extras["fit_rmse_w"] < 850.0


def test_plan_on_segments_matches_the_baseline_time(small_problem: PlanningProblem) -> None:
    result = plan(small_problem, "analytical", {"ds_m": 2.0})
    assert result.status is Status.FEASIBLE
    assert result.evaluation is not None and result.baseline is not None
    summary, base = result.evaluation.summary, result.baseline.summary
    assert summary.trip_time_s == pytest.approx(base.trip_time_s, rel=TRIP_TIME_RTOL)
    # The heuristic driver is (nearly) minimum-time, so at its trip time both drive bang-bang:
    # the energies agree to well under 1 %.
    assert summary.energy_j == pytest.approx(base.energy_j, rel=0.01)
    assert summary.max_accel_mps2 <= small_problem.preferences.max_accel_mps2 + 1e-9
    seqs = result.solver.extras["mode_sequences"]
    assert [round(m["start_m"], 6) for m in seqs] == [0.0, 800.0, 1200.0]
    assert all(m["switching_times_s"] == sorted(m["switching_times_s"]) for m in seqs)
    # 10 % more time than the heuristic: the closed forms save energy.
    slower = PlanningProblem(
        small_problem.vehicle, small_problem.route, Preferences(target_trip_time_s=1.1 * base.trip_time_s)
    )
    relaxed = plan(slower, "analytical")
    assert relaxed.evaluation is not None and relaxed.evaluation.feasible
    assert relaxed.evaluation.summary.trip_time_s == pytest.approx(1.1 * base.trip_time_s, rel=TRIP_TIME_RTOL)
    assert relaxed.evaluation.summary.energy_j < 0.97 * base.energy_j


def test_time_weight_and_target_time(compact_ev: Vehicle, small_route: Route) -> None:
    slow = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=200.0)), "analytical")
    fast = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=5000.0)), "analytical")
    assert slow.evaluation is not None and fast.evaluation is not None
    assert slow.solver.extras["time_weight_w"] == 200.0
    assert fast.evaluation.summary.trip_time_s < slow.evaluation.summary.trip_time_s
    assert fast.evaluation.summary.energy_j > slow.evaluation.summary.energy_j
    target = 0.5 * (fast.evaluation.summary.trip_time_s + slow.evaluation.summary.trip_time_s)
    tuned = plan(PlanningProblem(compact_ev, small_route, Preferences(target_trip_time_s=target)), "analytical")
    assert tuned.evaluation is not None
    assert tuned.evaluation.summary.trip_time_s == pytest.approx(target, rel=TRIP_TIME_RTOL)


def test_speed_reduction_uses_dehkordi_psi(compact_ev: Vehicle) -> None:
    """tau alone: psi of eq. (17) for v_c = (1 - tau) V; the cruise happens at v_c."""
    route = Route.from_segments([Segment(2000.0, 80 * KMH)])
    result = plan(PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.1)), "analytical")
    assert result.status is Status.FEASIBLE and result.evaluation is not None
    assert result.solver.extras["time_weight_source"] == "speed_reduction"
    assert result.solver.extras["mode_sequences"][0]["sequence"].count("CS") == 1
    assert float(result.evaluation.speed_mps.max()) == pytest.approx(72 * KMH, abs=1e-6)


def test_fixed_epsilon_and_max_trip_time(compact_ev: Vehicle, small_route: Route) -> None:
    problem = cycle_problem(compact_ev, "eudc")
    fixed = plan(problem, "analytical", {"epsilon_mps": 2.0})
    assert fixed.solver.iterations == 1  # no tuning
    assert fixed.solver.extras["epsilon_mps"] == pytest.approx(2.0, abs=1e-6)  # m/s, eq. (21b) inverted
    free = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=300.0)), "analytical")
    assert free.evaluation is not None
    limit = 0.95 * free.evaluation.summary.trip_time_s
    capped = plan(PlanningProblem(compact_ev, small_route, Preferences(max_trip_time_s=limit)), "analytical")
    assert capped.evaluation is not None and capped.status is Status.FEASIBLE
    assert limit * (1 - TRIP_TIME_RTOL) <= capped.evaluation.summary.trip_time_s <= limit


def test_cycle_the_vehicle_cannot_follow_gives_the_fastest_plan(truck: Vehicle) -> None:
    """The 40 t truck cannot drive EUDC in its 400 s (the cycle itself misses the envelope): the
    default target is out of reach, so the fastest feasible plan comes back with a warning."""
    problem = cycle_problem(truck, "eudc")
    result = plan(problem, "analytical")
    assert result.status is Status.FEASIBLE and result.evaluation is not None
    assert result.baseline is not None and result.baseline.trace_misses
    assert result.solver.extras["fastest_fallback"] is True
    assert "epsilon_mps" not in result.solver.extras
    assert any("cannot be met" in w for w in result.warnings)
    assert result.evaluation.summary.trip_time_s > 400.0



def test_the_fastest_fallback_counts_every_solve(truck: Vehicle) -> None:
    """The out-of-reach default goal is met by the shared tuning's nearest solve (the top of the
    bracket, beta >= 1e9 W): one tuning round, and iterations counts every solve it took."""
    result = plan(cycle_problem(truck, "eudc"), "analytical")
    extras = result.solver.extras
    assert extras["time_weight_w"] >= 1e9 and extras["tuning_rounds"] == 1
    assert result.solver.iterations >= 3  # the bracket walked up by decades
    assert sum("nearest trip time" in w for w in result.warnings) == 1  # one warning, not the tail's too


def test_the_fastest_fallback_warns_with_the_plans_own_trip_time(diesel_truck: Vehicle) -> None:
    """The diesel's decelerations coast (no recuperation), so its sampled profile is minutes slower
    than the closed forms' time: the warning states the time the plan reports, not the closed form's
    (it said 707.7 s for a plan of 815.9 s on this route)."""
    route = Route.from_segments([Segment(3000.0, 80 * KMH, grade_rad=math.atan(g / 100)) for g in (0, 6, -6, 0)])
    result = plan(PlanningProblem(diesel_truck, route), "analytical")
    assert result.evaluation is not None and result.solver.extras["fastest_fallback"] is True
    t = result.evaluation.summary.trip_time_s
    (note,) = [w for w in result.warnings if "nearest trip time" in w]
    assert note.startswith(f"the plan takes {t:.1f} s against the baseline's trip time"), note
    # The last stop's deceleration, entered on the descent, is a short coast then braking: the
    # fastest plan is as fast as the closed forms (it coasted 5.2 km, +108 s, when the backward coast
    # was judged by its speed back on the descent).
    assert t <= 1.01 * result.solver.extras["closed_form_trip_time_s"]
    (last,) = [d for d in result.solver.extras["decelerations"] if d["end_m"] == route.length_m]
    assert route.length_m - last["coast_start_m"] < 200.0


def test_reference_mean_speed_is_the_cycles_distance_over_its_duration(compact_ev: Vehicle) -> None:
    problem = cycle_problem(compact_ev, "eudc")
    t, v = problem.reference_time_s, problem.reference_speed_mps
    assert t is not None and v is not None
    dist = sum(0.5 * (v[i] + v[i + 1]) * (t[i + 1] - t[i]) for i in range(len(t) - 1))
    assert reference_mean_speed_mps(problem) == pytest.approx(dist / (t[-1] - t[0]), rel=1e-12)
    with pytest.raises(ValueError, match="no reference"):
        reference_mean_speed_mps(PlanningProblem(compact_ev, problem.route))


@pytest.mark.parametrize("field", ["target_trip_time_s", "max_trip_time_s"])
def test_a_user_goal_out_of_reach_is_refused_at_its_field(compact_ev: Vehicle, small_route: Route, field: str) -> None:
    with pytest.raises(InfeasibleRouteError) as info:
        plan(PlanningProblem(compact_ev, small_route, Preferences(**{field: 30.0})), "analytical")
    assert info.value.loc == ("preferences", field) and info.value.constraint == "trip_time"


def test_a_default_goal_the_fastest_plan_meets_gives_no_warning(compact_ev: Vehicle) -> None:
    """Without a reference, WLTC's heuristic baseline takes 1473.4 s and the fastest analytical
    plan 1473.6 s: inside the 0.2 % band, so the goal is met (no fallback, no warning)."""
    problem = cycle_problem(compact_ev, "wltc_class3b")
    result = plan(PlanningProblem(compact_ev, problem.route), "analytical")
    assert result.evaluation is not None and result.baseline is not None and not result.warnings
    assert "fastest_fallback" not in result.solver.extras
    t, t_base = result.evaluation.summary.trip_time_s, result.baseline.summary.trip_time_s
    assert t == pytest.approx(t_base, rel=TRIP_TIME_RTOL)


def test_a_retune_solves_no_weight_twice(compact_ev: Vehicle, monkeypatch: pytest.MonkeyPatch) -> None:
    """ECE-15 from its cycle needs a second round (the sampled trip time corrects the aim): its
    bracket's ends and every weight the first round tried are not solved again."""
    from solvers.planners.analytical.runner import CycleRunner

    betas: list[float] = []
    solve = CycleRunner.solve

    def counted(self: CycleRunner, time_weight_w: float) -> Any:
        betas.append(time_weight_w)
        return solve(self, time_weight_w)

    monkeypatch.setattr(CycleRunner, "solve", counted)
    result = plan(cycle_problem(compact_ev, "ece15"), "analytical")
    assert result.solver.extras["tuning_rounds"] >= 2
    assert len(betas) == len(set(betas)) == result.solver.iterations
