"""Car following through traffic signals (issue 16.2; solvers/planners/mpc/car_following/signals.py):
the gap rules to the lead and the green windows, crossings checked on the returned s_m/t_s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Vehicle, plan
from solvers.baselines import baseline
from solvers.errors import InfeasibleRouteError, ProblemError
from solvers.planners.mpc.car_following.signals import signal_bounds
from solvers.signals import Signal
from tests.conftest import KMH
from tests.solvers.planners.mpc.car_following.conftest import GAP_TOL_M, MIN_GAP_M

MARGIN_S = 1.0
GAP0_M = 30.0
# Three fixed-time signals of the corridor (bench/bench_signals.py), uncoordinated offsets.
SIGNALS = (Signal(420.0, 90.0, 40.0, 61.3), Signal(1010.0, 90.0, 45.0, 24.9), Signal(1530.0, 80.0, 35.0, 7.7))


def _route(signals: tuple[Signal, ...] = SIGNALS, length_m: float = 1800.0) -> Route:
    return Route.from_segments([Segment(length_m, 50 * KMH)], signals=list(signals))


def _crossings(s_m: np.ndarray, t_s: np.ndarray, v: np.ndarray, x: float) -> float:
    """The time the trace crosses ``x`` (constant acceleration between samples)."""
    k = int(np.searchsorted(s_m, x, side="left"))
    dt, ds = t_s[k] - t_s[k - 1], x - s_m[k - 1]
    acc = (v[k] - v[k - 1]) / dt
    tau = ds / v[k - 1] if abs(acc) < 1e-12 else (math.sqrt(max(v[k - 1] ** 2 + 2 * acc * ds, 0.0)) - v[k - 1]) / acc
    return float(t_s[k - 1] + tau)


def _assert_green_crossings(p, signals: tuple[Signal, ...]) -> None:  # type: ignore[no-untyped-def]
    f = p.solver.extras["following"]
    s, t = np.array(f["s_m"]), np.array(f["t_s"])
    v = np.interp(t, p.evaluation.t_s, p.evaluation.speed_mps)
    assert np.all(np.diff(s) >= -1e-9)
    for sig in signals:
        t_c = _crossings(s, t, v, sig.s_m)
        assert sig.is_green(t_c, MARGIN_S - 1e-6), (sig.s_m, t_c)  # inside a green shrunk by the margin
    gap = np.array(f["gap_m"])
    assert gap.min() >= MIN_GAP_M - GAP_TOL_M


def test_never_crosses_on_red_behind_a_lead_that_ignores_the_lights(compact_ev: Vehicle) -> None:
    # The lead drives 50 km/h straight through (it crosses on red): the ego still does not.
    pb = PlanningProblem(compact_ev, _route(), Preferences(signal_margin_s=MARGIN_S))
    p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": GAP0_M}})
    assert p.status is Status.FEASIBLE, p.message
    _assert_green_crossings(p, SIGNALS)
    ev = p.evaluation
    assert ev is not None and len(ev.signals) == 3 and all(ps.green for ps in ev.signals)
    # The lead's own crossings: at least one is on red (so the test means something).
    lead_t = [(sig.s_m - GAP0_M) / (50 * KMH) for sig in SIGNALS]
    assert any(not sig.is_green(t) for sig, t in zip(SIGNALS, lead_t, strict=True))


def test_stops_behind_a_lead_that_stops_at_red(compact_ev: Vehicle) -> None:
    # The lead is the stop-at-red driver of the same lights (its stop lines GAP0_M ahead of the
    # ego's, as its positions are) and stops at all three. The ego keeps the gap and the windows
    # (measured: it hangs back and glides through each on green, 28.6 m minimum gap).
    lead_route = _route(tuple(Signal(s.s_m - GAP0_M, s.cycle_s, s.green_s, s.offset_s) for s in SIGNALS))
    lead = baseline(PlanningProblem(compact_ev, lead_route, Preferences(signal_margin_s=MARGIN_S)))
    assert all(ps.stopped for ps in lead.signals)
    trace = {"time_s": lead.t_s.tolist(), "speed_mps": lead.speed_mps.tolist()}
    pb = PlanningProblem(compact_ev, _route(), Preferences(signal_margin_s=MARGIN_S))
    p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"trace": trace, "initial_gap_m": GAP0_M}})
    assert p.status is Status.FEASIBLE, p.message
    _assert_green_crossings(p, SIGNALS)
    assert p.solver.extras["emergency_steps"] == 0


def test_a_diesel_truck_keeps_the_windows(diesel_truck: Vehicle) -> None:
    pb = PlanningProblem(diesel_truck, _route(), Preferences(signal_margin_s=MARGIN_S))
    p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": GAP0_M}})
    assert p.status is Status.FEASIBLE, p.message
    _assert_green_crossings(p, SIGNALS)
    assert p.evaluation is not None and p.evaluation.summary.fuel_l is not None and p.evaluation.violations == ()


def test_a_forecast_without_a_green_left_is_reported_not_crossed(compact_ev: Vehicle) -> None:
    # The last green [30, 40] s is over before the ego, held back by a lead at 18 km/h, gets
    # there: it waits at the line until the simulated time ends, and says why, with the numbers.
    sig = Signal(300.0, green_windows_s=((30.0, 40.0),))
    pb = PlanningProblem(compact_ev, _route((sig,), 600.0), Preferences(signal_margin_s=MARGIN_S))
    opts = {"mode": "car_following", "max_time_s": 120.0,
            "lead_vehicle": {"speed_mps": 18 * KMH, "initial_gap_m": GAP0_M}}
    p = plan(pb, "mpc", opts)
    assert p.status is Status.TIME_LIMIT
    s = np.array(p.solver.extras["following"]["s_m"])
    assert 290.0 < s.max() < 300.0  # at the line, never across
    assert any("s_m=300" in w and "no green window left" in w and "39.0 s" in w for w in p.warnings), p.warnings
    # A green no driver can reach at all: refused up front with the numbers (a 422), never a plan.
    early = PlanningProblem(compact_ev, _route((Signal(300.0, green_windows_s=((2.0, 6.0),)),), 600.0))
    with pytest.raises(InfeasibleRouteError) as err:
        plan(early, "mpc", opts)
    assert "s_m=300" in str(err.value) and "5.0 s" in str(err.value)


def test_the_step_dp_refuses_signals(compact_ev: Vehicle) -> None:
    pb = PlanningProblem(compact_ev, _route())
    with pytest.raises(ProblemError) as err:
        plan(pb, "mpc", {"mode": "car_following", "short_term_solver": "dp",
                         "lead_vehicle": {"speed_mps": 10.0, "initial_gap_m": 30.0}})
    assert err.value.loc == ("options", "short_term_solver")


def test_bounds_keep_behind_until_the_window_and_past_it_by_its_end() -> None:
    sig = Signal(100.0, green_windows_s=((5.0, 8.0), (20.0, 40.0)))
    b = signal_bounds((sig,), 0.0, 0.0, 0.5, 24, 500.0, 1.0)
    # Window [6, 7] shrunk: behind the line over steps starting before 6 s, past it by 7 s.
    starts = 0.5 * np.arange(24)
    assert np.all(b.s_hi[starts < 6.0] < 100.0) and np.all(np.isinf(b.s_hi[starts >= 6.0]))
    assert np.isfinite(b.s_lo).sum() == 1 and b.s_lo[13] > 100.0  # the step ending at 7.0 s
    nxt = signal_bounds((sig,), 0.0, 0.0, 0.5, 24, 500.0, 1.0, skip=1)
    assert nxt.window_s == (21.0, 39.0) and np.all(nxt.s_hi < 100.0) and not np.isfinite(nxt.s_lo).any()
