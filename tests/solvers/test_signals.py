"""Traffic signals (solvers/signals.py): green windows, validation on the route, the margin, passages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Stop, Vehicle
from solvers.planners import estimate, plan
from solvers.signals import Signal, signal_passages
from tests.conftest import KMH


def _route(*signals: Signal, length: float = 1000.0, stops: tuple[Stop, ...] = ()) -> Route:
    return Route.from_segments([Segment(length, 50 * KMH)], stops, signals=signals)


def test_fixed_time_windows_follow_the_formula() -> None:
    sig = Signal(400, cycle_s=60, green_s=25, offset_s=10)
    # Green while (t - 10) mod 60 < 25 (edges included): [10, 35], [70, 95], ...
    w = sig.windows(0, 100)
    assert w.tolist() == [[10, 35], [70, 95]]
    assert sig.windows(0, 100, margin_s=1).tolist() == [[11, 34], [71, 94]]
    for t in np.linspace(-100, 300, 801):
        assert sig.is_green(float(t)) == (((t - 10) % 60) <= 25), t
    assert sig.is_green(10.5) and not sig.is_green(10.5, margin_s=1)
    assert sig.next_green_s(36, margin_s=1) == 71 and sig.next_green_s(20, margin_s=1) == 20


def test_forecast_windows_and_red_after_the_last() -> None:
    sig = Signal(700, green_windows_s=((0, 20), (75, 120)))
    assert sig.windows(0, 1e9, 1).tolist() == [[1, 19], [76, 119]]
    assert sig.next_green_s(20, 1) == 76 and math.isinf(sig.next_green_s(119.5, 1))
    assert not sig.is_green(121) and sig.last_green_end_s(1) == 119


@pytest.mark.parametrize(
    ("signal", "field", "text"),
    [
        (Signal(0, 60, 20), "s_m", "inside the route"),
        (Signal(1000, 60, 20), "s_m", "inside the route"),
        (Signal(500, 60, 60), "green_s", "shorter than the cycle"),
        (Signal(500, 0, 10), "cycle_s", "[10, 86400]"),
        (Signal(500, 5, 2), "cycle_s", "[10, 86400]"),
        (Signal(500, 60, None), "green_s", "needs cycle_s and green_s"),
        (Signal(500, 60, 20, math.nan), "offset_s", "finite"),
        (Signal(500, green_windows_s=((0, 20), (15, 40))), "green_windows_s", "disjoint"),
        (Signal(500, green_windows_s=((30, 40), (0, 20))), "green_windows_s", "time order"),
        (Signal(500, green_windows_s=((10, 10),)), "green_windows_s", "end must be after start"),
        (Signal(500, green_windows_s=((-5, 10),)), "green_windows_s", "start >= 0"),
        (Signal(500, green_windows_s=()), "green_windows_s", "at least one"),
        (Signal(500, 60, 20, 0, ((0, 10),)), None, "not both"),
    ],
)
def test_route_refuses_bad_signals_naming_the_field(signal: Signal, field: str | None, text: str) -> None:
    with pytest.raises(ProblemError) as err:
        _route(Signal(200, 60, 30), signal)
    assert text in str(err.value)
    assert err.value.loc[:2] == ("signals", 1)
    if field is not None:
        assert field in err.value.loc


def test_route_wants_signals_in_order_and_refuses_duplicates_and_a_stop_there() -> None:
    with pytest.raises(ProblemError, match="route order") as err:
        _route(Signal(700, 60, 30), Signal(300, 60, 30))
    assert err.value.loc == ("signals", 1, "s_m")
    with pytest.raises(ProblemError, match="same place"):
        _route(Signal(300, 60, 30), Signal(300, 90, 30))
    with pytest.raises(ProblemError, match="either a stop or a signal"):
        _route(Signal(300, 60, 30), stops=(Stop(300, 5),))


def test_grid_has_a_node_at_every_signal() -> None:
    r = _route(Signal(333.3, 60, 30), Signal(701, 60, 30))
    g = r.discretise(7.0)
    assert np.allclose(g.s_m[g.signal_nodes], [333.3, 701])


def test_margin_refuses_a_green_no_plan_can_use(compact_ev: Vehicle) -> None:
    r = _route(Signal(300, 60, 30), Signal(600, 60, 2.0))
    with pytest.raises(ProblemError) as err:
        PlanningProblem(compact_ev, r)
    assert err.value.loc == ("route", "signals", 1, "green_s") and "2 s per cycle" in str(err.value)
    PlanningProblem(compact_ev, r, Preferences(signal_margin_s=0.5))  # 2 s > 2 x 0.5 s
    with pytest.raises(ProblemError) as err:
        Preferences(signal_margin_s=-1)
    assert err.value.loc == ("preferences", "signal_margin_s")
    fc = _route(Signal(600, green_windows_s=((0, 1.5), (50, 51))))
    with pytest.raises(ProblemError, match="no green window longer"):
        PlanningProblem(compact_ev, fc)


def test_passages_wait_at_the_line_until_the_shrunk_green() -> None:
    sig = Signal(100, cycle_s=60, green_s=20, offset_s=30)  # green [30, 50], [90, 110]
    s = np.array([0.0, 50.0, 100.0, 150.0])
    v = np.array([10.0, 10.0, 0.0, 10.0])  # 5 s, then 10 s braking to the line: arrives at 15 s
    out, waits = signal_passages([sig], s, v, np.zeros(4), 1.0, 1e-6)
    p = out[0]
    assert p.stopped and p.arrival_s == pytest.approx(15.0) and p.departure_s == pytest.approx(31.0)
    assert waits == [(2, pytest.approx(16.0))] and p.green
    # Driving through between nodes: the crossing time at constant acceleration.
    s2 = np.array([0.0, 80.0, 150.0])
    out, waits = signal_passages([sig], s2, np.array([10.0, 10.0, 10.0]), np.zeros(3), 1.0, 1e-6)
    assert out[0].arrival_s == pytest.approx(10.0) and not out[0].green and out[0].next_green_s == 30.0
    assert waits == []


@pytest.mark.parametrize("mode", ["path_following"])
def test_planners_without_signals_refuse_them(compact_ev: Vehicle, mode: str) -> None:
    p = PlanningProblem(compact_ev, _route(Signal(400, 60, 30)))
    for call in (lambda: plan(p, "mpc", {"mode": mode}), lambda: estimate(p, "mpc", {"mode": mode})):
        with pytest.raises(ProblemError) as err:
            call()
        assert err.value.loc == ("route", "signals") and "does not plan through traffic signals" in str(err.value)


@pytest.mark.parametrize("margin", [0.0, 1.0, 2.5])
def test_fixed_time_shortcuts_agree_with_the_windows(margin: float) -> None:
    sig = Signal(400, cycle_s=70, green_s=25, offset_s=-13.3)
    for t in np.linspace(-50, 400, 1801):
        w = sig.windows(float(t) - 200, float(t) + 200, margin)
        inside = bool(np.any((w[:, 0] <= t) & (t <= w[:, 1])))
        assert sig.is_green(float(t), margin) == inside, t
        nxt = next((max(a, t) for a, b in w if b >= t), math.inf)
        assert sig.next_green_s(float(t), margin) == pytest.approx(nxt, abs=1e-9), t
