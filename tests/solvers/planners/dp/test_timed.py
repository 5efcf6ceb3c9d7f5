"""The DP through traffic signals (solvers/planners/dp/timed.py): the time-expanded pass."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Stop, Vehicle, evaluate, load_preset
from solvers.errors import InfeasibleRouteError
from solvers.planners import estimate, plan
from solvers.signals import Signal
from tests.conftest import KMH, SAME_MODEL_RTOL, TRIP_TIME_RTOL

SMALL = {"signal_ds_m": 10.0, "signal_dv_mps": 1.0}


def _small(vehicle: Vehicle, max_time_s: float = 40.0) -> PlanningProblem:
    # 60 m at <= 5 m/s; the light at 30 m is green [0, 8] and [20, 40] (shrunk by 1 s: [1, 7], [21, 39]).
    route = Route.from_segments([Segment(60.0, 18 * KMH)], signals=[Signal(30.0, green_windows_s=((0, 8), (20, 40)))])
    return PlanningProblem(vehicle, route, Preferences(max_trip_time_s=max_time_s))


def _exhaustive(problem: PlanningProblem) -> tuple[float, np.ndarray]:
    """The least energy over every speed sequence on the grid {0..5} m/s at the 7 nodes."""
    pref = problem.preferences
    s = np.linspace(0.0, 60.0, 7)
    limit = (pref.max_trip_time_s or np.inf) * (1 + TRIP_TIME_RTOL)
    best, arg = np.inf, np.zeros(7)
    for mid in itertools.product(range(6), repeat=5):
        v = np.array([0.0, *mid, 0.0])
        if np.any(v[:-1] + v[1:] == 0):
            continue
        ev = evaluate(problem.vehicle, problem.route, s, v, max_accel_mps2=pref.max_accel_mps2,
                      max_decel_mps2=pref.max_decel_mps2, signal_margin_s=pref.signal_margin_s)
        if not ev.feasible or ev.summary.trip_time_s > limit:
            continue
        # Crossing strictly inside the shrunk windows (the evaluation's check has no margin).
        if not all(p.stopped or problem.route.signals[0].is_green(p.arrival_s, pref.signal_margin_s)
                   for p in ev.signals):
            continue
        if ev.summary.energy_j < best:
            best, arg = ev.summary.energy_j, v
    return best, arg


def test_dp_is_the_exhaustive_optimum_on_a_small_case(compact_ev: Vehicle) -> None:
    problem = _small(compact_ev)
    best, _ = _exhaustive(problem)
    fine = plan(problem, "dp", {**SMALL, "time_step_s": 0.01})
    assert fine.status == "optimal" and fine.evaluation is not None
    assert fine.evaluation.summary.energy_j == pytest.approx(best, rel=SAME_MODEL_RTOL)
    assert fine.solver.extras["objective_j"] == pytest.approx(best, rel=SAME_MODEL_RTOL)
    # The default bins keep one label per second: never below the optimum, within 3 % of it here.
    coarse = plan(problem, "dp", SMALL)
    assert coarse.evaluation is not None
    assert best * (1 - 1e-12) <= coarse.evaluation.summary.energy_j <= best * 1.03


def _crossings_on_green(problem: PlanningProblem, s_m: np.ndarray, t_s: np.ndarray, speed: np.ndarray) -> None:
    """Every signal crossed, read from the returned columns: the last time at the line is inside a
    green window shrunk by the margin (up to rounding)."""
    margin = problem.preferences.signal_margin_s
    for sig in problem.route.signals:
        k = np.flatnonzero(np.abs(s_m - sig.s_m) < 1e-6)
        assert k.size, sig
        assert sig.is_green(float(t_s[k[-1]]), margin - 1e-6), (sig, t_s[k])
        if k.size == 1:
            assert speed[k[0]] > 0 or sig.is_green(float(t_s[k[0]]), margin - 1e-6)


def test_dp_crosses_a_corridor_only_on_green_and_beats_the_baseline(compact_ev: Vehicle) -> None:
    sigs = [Signal(350, 80, 35, 50), Signal(800, 90, 40, 10), Signal(1300, 80, 30, 65)]
    problem = PlanningProblem(compact_ev, Route.from_segments([Segment(1600, 50 * KMH)], signals=sigs))
    res = plan(problem, "dp")
    ev, base = res.evaluation, res.baseline
    assert res.status == "optimal" and ev is not None and base is not None
    assert ev.feasible and all(p.green for p in ev.signals)
    _crossings_on_green(problem, ev.s_m, ev.t_s, ev.speed_mps)
    _crossings_on_green(problem, base.s_m, base.t_s, base.speed_mps)
    assert sum(p.stopped for p in base.signals) >= 1
    assert ev.summary.trip_time_s <= base.summary.trip_time_s * (1 + TRIP_TIME_RTOL)
    assert ev.summary.energy_j < 0.95 * base.summary.energy_j
    est = estimate(problem, "dp")
    assert est.details["cells"] >= res.solver.extras["cells"] * 0.5
    assert est.memory_bytes >= res.solver.extras["peak_memory_bytes"] * 0.5


def test_a_signal_no_green_can_be_reached_is_reported_with_numbers(compact_ev: Vehicle) -> None:
    # The only green is over before the vehicle can be there (it needs ~9 s for 60 m from rest).
    route = Route.from_segments([Segment(300, 50 * KMH)], signals=[Signal(100, green_windows_s=((0, 5),))])
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=1000.0))
    with pytest.raises(InfeasibleRouteError) as err:
        plan(problem, "dp")
    assert err.value.constraint == "signal" and err.value.s_m == 100


def test_a_user_target_the_windows_forbid_names_the_preference(compact_ev: Vehicle) -> None:
    with pytest.raises(ProblemError) as err:
        plan(_small(compact_ev, max_time_s=15.0), "dp", SMALL)
    assert err.value.loc == ("preferences", "max_trip_time_s") and "15" in str(err.value)


def test_a_default_target_the_signal_grid_cannot_reach_says_what_gets_nearer() -> None:
    """A 40 t diesel truck climbing 4 % behind a stop: the coarse signal grid's fastest plan is slower
    than the heuristic driver's, and the plan says so and what to change; the finer speed grid gets
    within about 1 % of the driver's time."""
    route = Route.from_segments(
        [Segment(800.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=float(np.arctan(0.04))),
         Segment(700.0, 50 * KMH, grade_rad=float(np.arctan(-0.03)))],
        [Stop(1200.0, 20.0)],
        signals=[Signal(500.0, cycle_s=60.0, green_s=25.0, offset_s=10.0),
                 Signal(2000.0, green_windows_s=((100.0, 130.0), (200.0, 240.0)))],
    )
    problem = PlanningProblem(load_preset("diesel-truck-40t"), route)
    coarse = plan(problem, "dp")
    assert coarse.evaluation is not None and coarse.baseline is not None
    target = coarse.baseline.summary.trip_time_s
    assert coarse.evaluation.summary.trip_time_s > target * (1 + TRIP_TIME_RTOL)
    assert any("fastest plan on the signal grid" in w and "finer signal_dv_mps" in w for w in coarse.warnings)
    fine = plan(problem, "dp", {"signal_dv_mps": 0.1, "time_step_s": 0.5})
    assert fine.evaluation is not None
    assert fine.evaluation.summary.trip_time_s < coarse.evaluation.summary.trip_time_s
    assert fine.evaluation.summary.trip_time_s == pytest.approx(target, rel=0.015)
