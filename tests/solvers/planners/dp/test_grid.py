"""The DP's grid (solvers/planners/dp/grid.py): stages, caps, the speed grid, admitted speeds, keys."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Stop, Vehicle
from solvers.planners import dp
from solvers.planners.dp.grid import caps, lay_out, speed_grid, subset
from tests.conftest import KMH


def test_speed_grid_holds_every_cap_exactly() -> None:
    fixed = np.array([0.0, 50 * KMH, 13.9, 0.3 + 1e-10])
    v = speed_grid(0.1, fixed)
    assert np.all(np.diff(v) > 0)
    for f in fixed:
        assert f in v
    assert v[-1] == fixed.max() and v[0] == 0.0
    # A uniform node within 1e-9 m/s of a cap gives way to it: 0.3 is not there, 0.3 + 1e-10 is.
    assert not np.any(np.abs(v - 0.3) < 1e-12)
    assert np.count_nonzero(np.abs(v - 0.3) <= 1e-9) == 1


def test_speed_grid_merges_exactly_as_a_sort_would() -> None:
    """:func:`speed_grid` finds the uniform nodes a fixed speed displaces from the fixed speeds and
    merges: the same array as sorting the uniform nodes not within the snap of any fixed speed
    together with the fixed speeds (np.unique), on and next to grid nodes, with repeats and zero."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        dv = float(rng.choice([0.001, 0.003, 0.0125, 0.02, 0.05, 0.1, 0.25, 1 / 3, 5.0]))
        f = rng.uniform(0.0, 40.0, int(rng.integers(1, 30)))
        if rng.random() < 0.6:  # on a node, or within / just outside the 1e-9 m/s snap
            f = np.abs(np.round(f / dv) * dv + rng.choice([0.0, 5e-10, -5e-10, 1e-9, -1e-9, 2e-9], f.size))
        f[0] = 0.0 if rng.random() < 0.3 else f[0]
        uniform = dv * np.arange(int(np.floor(f.max() / dv + 1e-9)) + 1)
        near = np.any(np.abs(uniform[:, None] - np.unique(f)[None, :]) <= 1e-9, axis=1)
        expected = np.unique(np.concatenate([uniform[~near], f]))
        got = speed_grid(dv, f)
        assert got.dtype == expected.dtype and np.array_equal(got, expected), (dv, f)


def test_caps_and_admitted_speeds(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(400.0, 50 * KMH), Segment(400.0, 30 * KMH)], [Stop(200.0, 5.0)],
                                initial_speed_mps=10.0, final_speed_mps=5.0)
    problem = PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.1))
    lay = lay_out(problem, 4.0, 0.05)
    cap = caps(problem, lay.grid)
    assert cap[0] == 10.0 and cap[-1] == 5.0 and cap[lay.grid.stop_nodes].tolist() == [0.0]
    assert cap[1] == pytest.approx(0.9 * 50 * KMH)
    v = lay.speeds
    # Each node admits a contiguous range within its cap; the ends and the stop exactly one speed.
    assert np.all(v[lay.node_hi - 1] <= cap + 1e-9)
    for k in (0, lay.stages, int(lay.grid.stop_nodes[0])):
        assert lay.node_hi[k] - lay.node_lo[k] == 1 and v[lay.node_lo[k]] == cap[k]
    # Braking into the stop at 2.5 m/s^2 bounds the node before it.
    k = int(lay.grid.stop_nodes[0]) - 1
    assert v[lay.node_hi[k] - 1] <= np.sqrt(2 * 2.5 * 4.0) + 1e-9
    # Stages of the same step and grade share a table.
    assert lay.keys.shape[0] == np.unique(np.round(np.diff(lay.grid.s_m), 9)).size
    assert lay.cells == int((lay.node_hi - lay.node_lo)[:-1].sum())


def test_subset_is_the_grid_of_twice_the_step(small_problem: PlanningProblem) -> None:
    lay = lay_out(small_problem, 4.0, 0.05)
    coarse, sub = subset(lay, 2)
    np.testing.assert_array_equal(coarse.speeds, speed_grid(0.1, lay.cap_mps))
    np.testing.assert_array_equal(lay.speeds[sub], coarse.speeds)
    # Every coarse node admits a subset of the fine node's speeds.
    lo_f, hi_f = lay.speeds[lay.node_lo], lay.speeds[lay.node_hi - 1]
    lo_c, hi_c = coarse.speeds[coarse.node_lo], coarse.speeds[coarse.node_hi - 1]
    assert np.all(lo_c >= lo_f) and np.all(hi_c <= hi_f)
    assert coarse.dv_mps == 0.1 and np.array_equal(coarse.stage_key, lay.stage_key)


def test_a_step_too_fine_for_the_route_is_an_option_error(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(300_000.0, 25.0)])
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=1000.0))
    with pytest.raises(ProblemError) as err:
        dp.plan(problem, {"ds_m": 0.01})
    assert err.value.loc == ("options", "ds_m") and "20 000 000" in str(err.value)
