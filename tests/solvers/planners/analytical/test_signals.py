"""The analytical planner through traffic signals (solvers/planners/analytical/signals.py)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import InfeasibleRouteError, PlanningProblem, Preferences, Route, Segment, Stop, Vehicle, load_preset
from solvers.planners import estimate, plan
from solvers.planners.analytical.signals import choose_crossings, leg_route
from solvers.signals import Signal
from tests.conftest import KMH, TRIP_TIME_RTOL

SIGNALS = [Signal(350, 80, 35, 50), Signal(800, 90, 40, 10), Signal(1300, 80, 30, 65)]


def _problem(vehicle: Vehicle, with_stop: bool = True, **prefs: float) -> PlanningProblem:
    if with_stop:
        route = Route.from_segments([Segment(900, 50 * KMH), Segment(700, 60 * KMH)], [Stop(1000, 5.0)],
                                    signals=SIGNALS)
    else:
        route = Route.from_segments([Segment(1600, 50 * KMH)], signals=SIGNALS)
    return PlanningProblem(vehicle, route, Preferences(**prefs))


@pytest.mark.parametrize("with_stop", [False, True])
def test_analytical_crosses_only_on_green_near_the_dp(compact_ev: Vehicle, with_stop: bool) -> None:
    problem = _problem(compact_ev, with_stop)
    res = plan(problem, "analytical")
    ev, base = res.evaluation, res.baseline
    assert res.status == "feasible" and ev is not None and base is not None
    assert ev.feasible and all(p.green and not p.stopped for p in ev.signals)
    margin = problem.preferences.signal_margin_s
    for sig in SIGNALS:  # the crossing read from the returned columns
        k = np.flatnonzero(np.abs(ev.s_m - sig.s_m) < 1e-6)
        assert k.size == 1 and sig.is_green(float(ev.t_s[k[0]]), margin - 1e-6)
    if with_stop:  # the baseline catches its last green at the limit: the nearest time, with a warning
        assert base.summary.trip_time_s < ev.summary.trip_time_s <= 1.02 * base.summary.trip_time_s
        assert any("baseline's trip time" in w for w in res.warnings)
    else:
        assert ev.summary.trip_time_s == pytest.approx(base.summary.trip_time_s, rel=TRIP_TIME_RTOL)
    dp = plan(problem, "dp")
    assert dp.evaluation is not None
    assert ev.summary.energy_j <= 1.05 * dp.evaluation.summary.energy_j
    assert ev.summary.energy_j < base.summary.energy_j
    assert res.solver.extras["legs"] == 4 and len(res.solver.extras["crossing_times_s"]) == 3
    assert estimate(problem, "analytical").details["legs"] == 4


def test_crossing_choice_keeps_inside_the_shrunk_windows(compact_ev: Vehicle) -> None:
    problem = _problem(compact_ev, signal_margin_s=2.0)
    cr = choose_crossings(problem, 200.0)
    for sig, t in zip(SIGNALS, cr.times_s, strict=True):
        assert sig.is_green(float(t), 2.0)
    assert np.all(np.diff(cr.times_s) > 0) and cr.end_s == 200.0


def test_a_window_the_legs_cannot_reach_is_reported(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(600, 50 * KMH)], signals=[Signal(300, green_windows_s=((0, 10),))])
    with pytest.raises(InfeasibleRouteError) as err:
        choose_crossings(PlanningProblem(compact_ev, route), 100.0)
    assert err.value.constraint == "signal" and err.value.s_m == 300


def test_leg_route_cuts_segments_and_moves_stops() -> None:
    route = Route.from_segments([Segment(900, 50 * KMH), Segment(700, 60 * KMH)], [Stop(1000, 5.0)])
    leg = leg_route(route, 800.0, 1300.0)
    assert leg.length_m == pytest.approx(500.0) and leg.breaks_m.tolist() == pytest.approx([0, 100, 500])
    assert [(st.s_m, st.dwell_s) for st in leg.stops] == [(pytest.approx(200.0), 5.0)]


def test_a_late_leg_floors_its_time_instead_of_widening_the_end(diesel_truck: Vehicle) -> None:
    """The coordinated corridor with the diesel truck: a leg whose coasting decelerations make it
    slower than its crossing time floors that leg's time and the crossings are chosen again at the
    same end (it used to widen the end time in 0.25 % steps: 424 s against the baseline's 406 s)."""
    from bench.bench_signals import corridor

    problem = PlanningProblem(diesel_truck, corridor("coordinated"))
    res = plan(problem, "analytical")
    ev, base = res.evaluation, res.baseline
    assert res.status == "feasible" and ev is not None and base is not None
    assert all(p.green and not p.stopped for p in ev.signals)
    assert ev.summary.trip_time_s == pytest.approx(base.summary.trip_time_s, rel=TRIP_TIME_RTOL)
    assert not any("nearest" in w for w in res.warnings)


def test_an_engine_crosses_the_first_signal_at_the_next_legs_speed(diesel_truck: Vehicle) -> None:
    """A leg from rest does not bound an engine's crossing speed (its mean speed is below its
    cruise: crossing at it braked 1.47 MJ before the first signal of the coordinated corridor, then
    pulled back up); the next leg's mean speed does. An EV keeps the lower of the two means."""
    from bench.bench_signals import corridor

    problem = PlanningProblem(diesel_truck, corridor("coordinated"))
    cr = choose_crossings(problem, 406.3)
    b = cr.bounds_m
    t_leg = np.diff(np.concatenate([[0.0], cr.times_s, [cr.end_s]]))
    v_mean = np.diff(b) / t_leg
    assert cr.speeds_mps[0] == pytest.approx(min(v_mean[1], 50 * KMH))
    assert cr.speeds_mps[0] > v_mean[0] + 0.5
    assert cr.speeds_mps[-1] == pytest.approx(min(v_mean[-2], 50 * KMH))
    ev_problem = PlanningProblem(load_preset("compact-ev"), corridor("coordinated"))
    cr_ev = choose_crossings(ev_problem, 410.0)
    t_ev = np.diff(np.concatenate([[0.0], cr_ev.times_s, [cr_ev.end_s]]))
    assert cr_ev.speeds_mps[0] == pytest.approx(min(b[1] / t_ev[0], (b[2] - b[1]) / t_ev[1], 50 * KMH))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["coordinated", "uncoordinated"])
def test_the_diesel_truck_within_five_percent_of_dp_on_the_corridor(diesel_truck: Vehicle, kind: str) -> None:
    """Issue 16 (docs/validation.md part 6): the analytical plan's fuel within 5 % of DP's at the
    baseline's trip time. Measured 2026-12-17: coordinated 1.032 against 1.060 kg (was 1.114, +5.1 %,
    while the first crossing was at the first leg's mean speed), uncoordinated 1.031 against 1.072 kg."""
    from bench.bench_signals import corridor

    problem = PlanningProblem(diesel_truck, corridor(kind))
    a, d = plan(problem, "analytical"), plan(problem, "dp")
    assert a.evaluation is not None and d.evaluation is not None and a.status == "feasible"
    fa, fd = a.evaluation.summary.fuel_kg, d.evaluation.summary.fuel_kg
    assert fa is not None and fd is not None
    assert a.evaluation.summary.trip_time_s == pytest.approx(d.evaluation.summary.trip_time_s, rel=0.01)
    assert fa <= 1.05 * fd, (fa, fd)
