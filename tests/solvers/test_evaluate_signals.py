"""The evaluation model at traffic signals (solvers/evaluate.py): waits at the line, red crossings."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import Route, Segment, Vehicle, evaluate
from solvers.signals import Signal
from tests.conftest import KMH, SAME_MODEL_RTOL


def test_a_crossing_on_red_is_a_violation_with_numbers(compact_ev: Vehicle) -> None:
    r = Route.from_segments([Segment(200, 50 * KMH)], signals=[Signal(100, cycle_s=60, green_s=20, offset_s=30)])
    s = np.array([0.0, 20.0, 100.0, 180.0, 200.0])
    v = np.array([0.0, 10.0, 10.0, 10.0, 0.0])  # at the line at 4 + 8 = 12 s: red until 30 s
    ev = evaluate(compact_ev, r, s, v)
    (viol,) = [x for x in ev.violations if x.constraint == "signal"]
    assert viol.start_s_m == 100 and viol.value == pytest.approx(12.0) and viol.limit == 30.0 and viol.unit == "s"
    assert "signal at s=100.0 m" in viol.describe()
    (p,) = ev.signals
    assert not p.green and not p.stopped and p.arrival_s == pytest.approx(12.0)


def test_standing_at_the_line_waits_until_green_and_pays_the_auxiliary_power(compact_ev: Vehicle) -> None:
    sig = Signal(100, cycle_s=60, green_s=20, offset_s=30)
    r = Route.from_segments([Segment(200, 50 * KMH)], signals=[sig])
    plain = Route.from_segments([Segment(200, 50 * KMH)])
    s = np.array([0.0, 50.0, 100.0, 150.0, 200.0])
    v = np.array([0.0, 10.0, 0.0, 10.0, 0.0])  # 20 s to the line, stands; the margin makes it leave at 31 s
    ev = evaluate(compact_ev, r, s, v, signal_margin_s=1.0)
    ref = evaluate(compact_ev, plain, s, v)
    assert ev.feasible
    (p,) = ev.signals
    assert p.stopped and p.arrival_s == pytest.approx(20.0) and p.departure_s == pytest.approx(31.0)
    assert p.wait_s == pytest.approx(11.0) and p.green
    assert ev.summary.trip_time_s == pytest.approx(ref.summary.trip_time_s + 11.0, rel=SAME_MODEL_RTOL)
    aux = compact_ev.battery.auxiliary_power_w
    assert ev.summary.energy_j == pytest.approx(ref.summary.energy_j + aux * 11.0, rel=SAME_MODEL_RTOL)
    # The node appears twice (arrival and departure), as at a stop with dwell.
    k = np.flatnonzero(ev.s_m == 100.0)
    assert k.size == 2 and ev.t_s[k[1]] - ev.t_s[k[0]] == pytest.approx(11.0)


def test_a_route_without_signals_is_scored_as_before(compact_ev: Vehicle) -> None:
    r = Route.from_segments([Segment(200, 50 * KMH)])
    ev = evaluate(compact_ev, r, np.array([0.0, 100.0, 200.0]), np.array([0.0, 10.0, 0.0]))
    assert ev.signals == () and ev.feasible
