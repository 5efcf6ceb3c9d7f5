"""The long-horizon MPC through traffic signals (solvers/planners/mpc/long_horizon/signals.py).

Every crossing is read from the returned columns (``s_m``, ``t_s``) and checked against the green
windows shrunk by ``preferences.signal_margin_s``.
"""

from __future__ import annotations

import numpy as np
import pytest

from solvers import InfeasibleRouteError, PlanningProblem, Preferences, Route, Segment, Vehicle
from solvers.evaluate import evaluate
from solvers.planners import estimate, plan
from solvers.planners.mpc.long_horizon import build_model
from solvers.planners.mpc.long_horizon.model import interval_time_s, trajectory_from_speeds
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.planners.mpc.long_horizon.planner import _signal_check
from solvers.planners.mpc.long_horizon.rti_qp import NV, QPBuilder, TimeWindows
from solvers.planners.mpc.long_horizon.signals import red_crossings
from solvers.signals import Signal
from solvers.status import Status
from tests.conftest import KMH

S_M = (420.0, 1010.0, 1530.0, 2180.0)
CYCLES = (80.0, 90.0, 80.0, 100.0)
GREENS = (35.0, 40.0, 35.0, 45.0)
WAVE_MPS = 45 * KMH
N = 200


def _corridor(kind: str) -> Route:
    """2.6 km at 50/60 km/h with 4 fixed-time signals: a green wave at 45 km/h or fixed scattered offsets."""
    offsets = [s / WAVE_MPS for s in S_M] if kind == "coordinated" else [61.0, 12.5, 47.0, 88.0]
    signals = [Signal(s, c, g, o) for s, c, g, o in zip(S_M, CYCLES, GREENS, offsets, strict=True)]
    return Route.from_segments([Segment(1200.0, 50 * KMH), Segment(1400.0, 60 * KMH)], signals=signals)


def _check_crossings(problem: PlanningProblem, s_m: np.ndarray, t_s: np.ndarray) -> None:
    margin = problem.preferences.signal_margin_s
    for sig in problem.route.signals:
        rows = np.flatnonzero(np.abs(s_m - sig.s_m) < 1e-6)
        assert rows.size >= 1, f"no row at the signal {sig.s_m}"
        t = float(t_s[rows[-1]])  # the crossing: the last row at the line
        assert sig.is_green(t, margin - 1e-6), f"{sig.s_m} m crossed at {t:.2f} s"


@pytest.mark.parametrize("kind", ["uncoordinated", "coordinated"])
@pytest.mark.parametrize("vehicle", ["compact_ev", "diesel_truck"])
def test_mpc_crosses_every_signal_on_green(vehicle: str, kind: str, request: pytest.FixtureRequest) -> None:
    veh: Vehicle = request.getfixturevalue(vehicle)
    problem = PlanningProblem(veh, _corridor(kind), Preferences(signal_margin_s=1.5))
    res = plan(problem, "mpc", {"intervals": N})
    ev, base = res.evaluation, res.baseline
    assert res.status == Status.FEASIBLE, res.message
    assert ev is not None and base is not None and ev.feasible
    _check_crossings(problem, ev.s_m, ev.t_s)
    assert not any(p.stopped for p in ev.signals)
    # At the stop-at-red baseline's trip time (or the nearest later one the windows allow, +0.25 % steps).
    assert base.summary.trip_time_s * 0.998 <= ev.summary.trip_time_s <= base.summary.trip_time_s * 1.03
    assert ev.summary.energy_j < base.summary.energy_j
    x = res.solver.extras["signals"]
    lo, hi = np.array(x["window_lo_s"]), np.array(x["window_hi_s"])
    crossing = np.array([p.departure_s for p in ev.signals])
    assert np.all(lo - 0.1 <= crossing) and np.all(crossing <= hi + 0.1)
    assert estimate(problem, "mpc", {"intervals": N}).details["qp_rows"] == 5 * res.solver.extras["intervals"] + 4


def test_mpc_is_near_the_dp_through_signals(compact_ev: Vehicle) -> None:
    problem = PlanningProblem(compact_ev, _corridor("uncoordinated"))
    mpc = plan(problem, "mpc", {"intervals": N})
    dp = plan(problem, "dp")
    assert mpc.evaluation is not None and dp.evaluation is not None
    assert mpc.evaluation.summary.energy_j <= 1.03 * dp.evaluation.summary.energy_j


def test_the_signal_rows_are_the_exact_time_at_the_linearisation_point(compact_ev: Vehicle) -> None:
    """The linearised time to each signal, at the linearisation point itself, is the profile's time."""
    problem = PlanningProblem(compact_ev, _corridor("uncoordinated"))
    model = build_model(problem, LongHorizonOptions(intervals=N))
    g = model.grid
    assert np.allclose(g.s_m[g.signal_nodes], S_M)
    v = np.clip(np.interp(g.s_m, [0, 800, 2600], [0, 13, 0]) + 1.0, g.v_min_mps, g.v_max_mps)
    lin = trajectory_from_speeds(model, v)
    t_nodes = np.concatenate([[0.0], np.cumsum(interval_time_s(model, lin.e_j))])
    win = TimeWindows(g.signal_nodes, np.zeros(4), np.full(4, 1e4))
    b = QPBuilder(model, model.n, "osqp_persistent", win)
    k, t_now = 10, float(t_nodes[10])
    vals, lo, hi = b._time_rows(0, b._linearise(0, lin), k, False, t_now)
    e = lin.e_j
    rows = vals.reshape(4, model.n + 1) @ e
    assert np.allclose(rows - lo, t_nodes[g.signal_nodes], rtol=1e-12, atol=1e-9)
    assert np.allclose(hi - lo, 1e4)
    assert b.a_pattern.shape == (5 * model.n + 4, NV * model.n + 2)


def test_a_profile_on_red_is_a_miss_and_one_on_green_is_not(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(600.0, 50 * KMH)], signals=[Signal(300.0, green_windows_s=((0.0, 40.0),))])
    problem = PlanningProblem(compact_ev, route)
    s = np.linspace(0, 600, 61)
    for top, is_red in ((12.0, False), (4.0, True)):  # ~31 s vs ~77 s to the line
        v = np.minimum(top, np.minimum(np.sqrt(2 * 1.0 * s), np.sqrt(2 * 1.0 * (600 - s))))
        v[0] = v[-1] = 0.0
        ev = evaluate(compact_ev, route, s, v, signal_margin_s=1.0)
        t = ev.signals[0].departure_s
        assert bool(red_crossings(problem, ev)) == (not (1.0 <= t <= 39.0)), t
        failed = _signal_check(problem, ev)()
        if is_red:
            assert "outside its green windows" in red_crossings(problem, ev)[0]
            assert failed is not None and failed[0] == Status.INFEASIBLE and "s_m=300.0" in failed[1]
        else:
            assert failed is None


def test_a_window_no_plan_can_reach_is_an_error_with_numbers(compact_ev: Vehicle) -> None:
    """A forecast whose only green ends before any vehicle can reach the line: never crossed on red."""
    route = Route.from_segments([Segment(1200.0, 50 * KMH)], signals=[Signal(800.0, green_windows_s=((0.0, 20.0),))])
    problem = PlanningProblem(compact_ev, route)
    with pytest.raises(InfeasibleRouteError) as err:
        plan(problem, "mpc", {"intervals": 60})
    assert err.value.constraint == "signal" and err.value.s_m == 800.0


def test_a_users_trip_time_the_windows_forbid_is_an_error_at_its_field(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(1200.0, 50 * KMH)],
                                signals=[Signal(600.0, green_windows_s=((40.0, 60.0), (200.0, 260.0)))])
    # 100 s for 1200 m: the line at 600 m must be crossed in [41, 59] s, the rest takes at least 43 s.
    problem = PlanningProblem(compact_ev, route, Preferences(target_trip_time_s=80.0))
    with pytest.raises(InfeasibleRouteError) as err:
        plan(problem, "mpc", {"intervals": 60})
    assert err.value.loc == ("preferences", "target_trip_time_s")
