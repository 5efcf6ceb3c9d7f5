"""The heuristic driver at traffic signals (solvers/baselines.py): stops at red, passes on green."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import InfeasibleRouteError, PlanningProblem, Preferences, Route, Segment, Vehicle, heuristic_baseline
from solvers.evaluate import LIMIT_ATOL
from solvers.signals import Signal
from tests.conftest import KMH


def test_the_driver_passes_on_green_and_stops_at_red(compact_ev: Vehicle) -> None:
    # At 50 km/h from rest the driver reaches 400 m at ~33 s and 900 m at ~69 s.
    sigs = [Signal(400, cycle_s=60, green_s=40, offset_s=10), Signal(900, cycle_s=90, green_s=30, offset_s=0)]
    problem = PlanningProblem(compact_ev, Route.from_segments([Segment(1500, 50 * KMH)], signals=sigs))
    ev = heuristic_baseline(problem)
    assert ev.feasible
    p0, p1 = ev.signals
    assert not p0.stopped and sigs[0].is_green(p0.arrival_s, 1.0)
    assert p1.stopped and p1.wait_s > 0 and p1.departure_s == pytest.approx(91.0)  # green at 90 s, plus the margin
    # It brakes comfortably to the line and starts at green: the accelerations stay in the limits.
    assert ev.summary.max_decel_mps2 <= problem.preferences.max_decel_mps2 + LIMIT_ATOL
    assert ev.summary.max_accel_mps2 <= problem.preferences.max_accel_mps2 + LIMIT_ATOL
    # Every crossing read from the s_m/t_s columns: moving through inside a shrunk window, or
    # leaving the line at one.
    for sig in sigs:
        k = np.flatnonzero(np.abs(ev.s_m - sig.s_m) < 1e-6)
        assert sig.is_green(float(ev.t_s[k[-1]]), 1.0 - 1e-9)


def test_a_forecast_with_no_green_after_arrival_is_reported_with_numbers(compact_ev: Vehicle) -> None:
    sigs = [Signal(600, green_windows_s=((0.0, 20.0),))]
    problem = PlanningProblem(compact_ev, Route.from_segments([Segment(1000, 50 * KMH)], signals=sigs))
    with pytest.raises(InfeasibleRouteError) as err:
        heuristic_baseline(problem)
    assert err.value.constraint == "signal" and err.value.s_m == 600 and "last green ends at 19.0 s" in str(err.value)


def test_the_margin_moves_the_start(compact_ev: Vehicle) -> None:
    sigs = [Signal(300, cycle_s=100, green_s=50, offset_s=60)]
    route = Route.from_segments([Segment(800, 50 * KMH)], signals=sigs)
    for margin in (0.0, 2.5):
        ev = heuristic_baseline(PlanningProblem(compact_ev, route, Preferences(signal_margin_s=margin)))
        (p,) = ev.signals
        assert p.stopped and p.departure_s == pytest.approx(60.0 + margin)
