"""DP on a diesel truck: the gear is chosen per interval (the bi-level result), which equals an
exhaustive search over speeds and gears; the plan never asks for more than full load."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Status, Stop, Vehicle
from solvers.planners import dp
from solvers.powertrain import ConventionalPowertrain
from tests.conftest import SAME_MODEL_RTOL
from tests.solvers.planners.dp import ENGINE_ROUTE, traced_peak


def _exhaustive(problem: PlanningProblem, ds_m: float, dv_mps: float, beta: float) -> tuple[float, np.ndarray]:
    """Every sequence of grid speeds at the interior nodes and every gear in every interval (each
    gear forced through the powertrain; an unusable one is infeasible): the least fuel energy +
    beta * time. The cost of a speed sequence is a sum over intervals, so the best gear sequence for
    it is the best gear of each interval: that is the search over all gear sequences, done exactly."""
    pt = problem.vehicle.powertrain
    assert isinstance(pt, ConventionalPowertrain)
    grid = problem.route.discretise(ds_m)
    s, cap = grid.s_m, grid.max_speed_mps.copy()
    speeds = np.arange(0.0, cap.max() + 1e-9, dv_mps)
    choices = [np.array([problem.v0])] + [speeds[speeds <= cap[k] + 1e-12] for k in range(1, s.size - 1)] + [
        np.array([problem.vf])]
    seqs = np.array(list(itertools.product(*choices)))
    va, vb = seqs[:, :-1], seqs[:, 1:]
    ds = np.broadcast_to(np.diff(s), va.shape)
    moving = (va + vb) > 0
    dt = np.where(moving, 2 * ds / np.where(moving, va + vb, 1.0), 1.0)
    a = (vb**2 - va**2) / (2 * ds)
    v_bar = 0.5 * (va + vb)
    f_w = problem.vehicle.effective_mass_kg * a + problem.vehicle.resistance_force_n(
        v_bar, np.broadcast_to(grid.sin_grade, va.shape), np.broadcast_to(grid.cos_grade, va.shape))
    best_stage = np.full(va.shape, np.inf)
    for g in range(1, pt.gear_count + 1):
        r = pt.respond_in_gears(v_bar.ravel(), f_w.ravel(), np.full(v_bar.size, g))
        e = (r.source_power_w.reshape(va.shape)) * dt
        best_stage = np.minimum(best_stage, np.where(r.miss.reshape(va.shape), np.inf, e))
    pref = problem.preferences
    ok = moving.all(axis=1) & (a <= pref.max_accel_mps2 + 1e-9).all(axis=1) & (
        -a <= pref.max_decel_mps2 + 1e-9).all(axis=1)
    cost = np.where(ok, best_stage.sum(axis=1) + beta * dt.sum(axis=1), np.inf)
    k = int(np.argmin(cost))
    return float(cost[k]), seqs[k]


@pytest.mark.parametrize("gear_search", ["exhaustive", "table"])
@pytest.mark.parametrize("grade_pct", [0.0, 3.0, -4.0])
def test_dp_with_gears_equals_exhaustive_search(diesel_truck: Vehicle, grade_pct: float, gear_search: str) -> None:
    route = Route.from_segments([Segment(100.0, 16.0, grade_rad=math.atan(grade_pct / 100))],
                                initial_speed_mps=14.0, final_speed_mps=14.0)
    beta = 20_000.0
    problem = PlanningProblem(diesel_truck, route, Preferences(time_weight_w=beta, max_accel_mps2=3.0,
                                                               max_decel_mps2=3.0))
    best, seq = _exhaustive(problem, ds_m=20.0, dv_mps=1.0, beta=beta)
    assert math.isfinite(best)
    res = dp.plan(problem, {"ds_m": 20.0, "dv_mps": 1.0, "gear_search": gear_search})
    assert res.status is Status.OPTIMAL and res.evaluation is not None
    assert res.solver.extras["objective_j"] == pytest.approx(best, rel=SAME_MODEL_RTOL)
    np.testing.assert_allclose(res.evaluation.speed_mps, seq, atol=1e-12)
    # The evaluation of the plan picks the same gears the search found best (the rule is the argmin).
    assert res.evaluation.intervals.gear is not None


def test_dp_plans_the_truck_with_no_interval_above_full_load(diesel_truck: Vehicle) -> None:
    route = Route.from_segments([Segment(1500.0, 60 / 3.6), Segment(1500.0, 80 / 3.6, grade_rad=math.atan(0.02))],
                                [Stop(1500.0, 10.0)])
    problem = PlanningProblem(diesel_truck, route, Preferences(time_weight_w=5000.0, max_accel_mps2=1.0,
                                                               max_decel_mps2=1.5))
    res = dp.plan(problem, {"ds_m": 20.0, "dv_mps": 0.1})
    assert res.status is Status.OPTIMAL and res.evaluation is not None
    ev = res.evaluation
    assert ev.violations == () and not ev.intervals.miss.any()
    r = ev.intervals
    moving = r.v_bar_mps > 0
    assert np.all(r.torque_nm[moving] <= r.max_torque_nm[moving] * (1 + 1e-9))
    assert ev.summary.fuel_l is not None and ev.summary.fuel_l > 0
    # Standing at the stop idles: its dwell costs the idling engine's fuel power in the objective.
    assert res.solver.extras["objective_j"] == pytest.approx(ev.summary.energy_j + 5000.0 * ev.summary.trip_time_s,
                                                             rel=SAME_MODEL_RTOL)
    assert res.baseline is not None and res.baseline.summary.fuel_l is not None


@pytest.mark.parametrize("accel_weight", [0.0, 40.0])
def test_compiled_conventional_tables_are_the_evaluation_models(diesel_truck: Vehicle, accel_weight: float) -> None:
    """The compiled table fill of an engine gives exactly the energies of interval_response in chunks
    (``"exhaustive"``), and the per-speed envelopes (``"table"``) the same to rounding."""
    from unittest import mock

    from solvers.planners.dp import kernel
    from solvers.planners.dp.grid import key_bands, lay_out

    route = Route.from_segments([Segment(300.0, 50 / 3.6), Segment(300.0, 70 / 3.6, grade_rad=0.05),
                                 Segment(300.0, 70 / 3.6, grade_rad=-0.04)], [Stop(300.0, 5.0)])
    problem = PlanningProblem(diesel_truck, route, Preferences(time_weight_w=2000.0))
    pref = problem.preferences
    layout = lay_out(problem, 4.0, 0.1)
    bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
    k = layout.keys
    args = (layout.speeds, k[:, 0].copy(), k[:, 1].copy(), k[:, 2].copy(), bands, accel_weight)
    assert not kernel.chunked(diesel_truck)
    compiled = kernel.build_tables(diesel_truck, *args, gear_search="exhaustive")
    with mock.patch.object(kernel, "cv_params", lambda _vehicle: None):
        chunks = kernel.build_tables(diesel_truck, *args)
    np.testing.assert_array_equal(compiled.energy_j, chunks.energy_j)
    assert np.isinf(compiled.energy_j).any() and np.isfinite(compiled.energy_j).any()
    # The envelope of each mean speed ("table"): the same forbidden transitions, the rule's energies to
    # rounding (bit-identical for most).
    table = kernel.build_tables(diesel_truck, *args, gear_search="table")
    fin = np.isfinite(chunks.energy_j)
    np.testing.assert_array_equal(np.isinf(table.energy_j), ~fin)
    np.testing.assert_allclose(table.energy_j[fin], chunks.energy_j[fin], rtol=1e-13, atol=0)
    assert np.mean(table.energy_j[fin] == chunks.energy_j[fin]) > 0.5


def test_transition_speeds_group_every_pair_by_its_sum() -> None:
    """Pairs of the union of the keys' bands, once each, grouped by the exact float sum and by
    increasing to-speed (so the force increases along a group)."""
    from solvers.planners.dp import kernel
    from solvers.planners.dp.gears import transition_speeds

    speeds = np.array([0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.2777777777777778, 0.3])
    b1 = kernel.bands(speeds, 6, 8, 1.0, 0.05, 0.04)
    b2 = kernel.bands(speeds, 8, 8, 2.0, 0.05, 0.04)
    t = kernel._empty_tables(speeds, np.array([1.0, 2.0]), [b1, b2])
    sums, ptr, pi, pj = transition_speeds(speeds, t.row_base, t.key_rows, t.band_lo, t.band_w)
    want = {(i, int(j)) for lo, w in (b1, b2) for i in range(lo.size) for j in range(lo[i], lo[i] + w[i])}
    got = list(zip(pi.tolist(), pj.tolist(), strict=True))
    assert len(got) == len(set(got)) and set(got) == want
    assert np.all(np.diff(sums) > 0) and ptr[0] == 0 and ptr[-1] == len(got)
    for s in range(sums.size):
        i, j = pi[ptr[s]:ptr[s + 1]], pj[ptr[s]:ptr[s + 1]]
        assert np.all(speeds[i] + speeds[j] == sums[s]) and np.all(np.diff(j) > 0)


def test_estimate_prices_the_gear_search(diesel_truck: Vehicle, truck: Vehicle) -> None:
    """The rule over every gear per transition costs many times an electric drive's table entry, one
    envelope lookup about as much: the estimate says so before work starts."""
    route = Route.from_segments([Segment(1000.0, 80 / 3.6, grade_rad=0.005 * ((i % 7) - 3)) for i in range(20)])
    pref = Preferences(time_weight_w=5000.0)
    grid = {"ds_m": 50.0, "dv_mps": 0.05}
    e_table = dp.estimate(PlanningProblem(diesel_truck, route, pref), grid)
    e_exhaustive = dp.estimate(PlanningProblem(diesel_truck, route, pref), {**grid, "gear_search": "exhaustive"})
    e_ev = dp.estimate(PlanningProblem(truck, route, pref), grid)
    # Measured (CPU, under load): electric 0.195 s, "table" 0.274 s, "exhaustive" 0.621 s.
    assert e_exhaustive.seconds > 3 * e_ev.seconds
    assert e_ev.seconds < e_table.seconds < 0.5 * e_exhaustive.seconds


def test_reported_memory_bounds_the_measured_peak_of_an_engine(diesel_truck: Vehicle) -> None:
    """The engine's fill holds its pairs and envelopes beside the tables: ``peak_memory_bytes``
    counts them and bounds what tracemalloc measures (not by more than 3x)."""
    problem = PlanningProblem(diesel_truck, ENGINE_ROUTE, Preferences(time_weight_w=5000.0))
    opts = {"ds_m": 20.0, "dv_mps": 0.02, "grid_error": False}
    res, peak = traced_peak(problem, opts)
    reported = res.solver.extras["peak_memory_bytes"]
    assert peak <= reported <= 3 * peak
