"""What a DP request will cost, from its inputs alone (solvers/planners/dp/cost.py)."""

from __future__ import annotations

import tracemalloc
from typing import Any

import numpy as np
import pytest

from solvers import (
    PlanningProblem,
    Preferences,
    Route,
    Segment,
    Stop,
    Vehicle,
    load_cycle,
    load_preset,
    route_from_cycle,
)
from solvers.planners import dp
from solvers.planners.dp.cost import COARSEST_PASSES_EXPECTED, LEVEL_PASSES_EXPECTED, TUNING_PASSES
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.options import REFINE_MEMORY_BYTES
from solvers.planners.dp.solve import backward, build_stages
from tests.conftest import KMH

# The arithmetic against the grid it describes (measured: cells and transitions within 2 %; table
# entries 0.98 to 1.75x: a graded key is counted as two tables for the rounding noise of its grade,
# which splits it in one to three).
COUNT_RTOL = 0.05
ENTRIES_RANGE = (0.9, 2.05)


def _hilly(vehicle: Vehicle) -> PlanningProblem:
    s = np.arange(0.0, 5001.0, 250.0)
    z = 30.0 * np.sin(s / 700.0)
    route = Route.from_elevation(s, z, 80 * KMH, initial_speed_mps=80 * KMH, final_speed_mps=80 * KMH)
    return PlanningProblem(vehicle, route, Preferences(time_weight_w=3000.0))


def _cycle(vehicle: Vehicle) -> PlanningProblem:
    return PlanningProblem(vehicle, route_from_cycle(load_cycle("ece15")), Preferences(time_weight_w=3000.0))


@pytest.mark.parametrize("case", ["small", "cycle", "hilly"])
def test_counts_match_the_grid(small_problem: PlanningProblem, truck: Vehicle, case: str) -> None:
    problem = {
        "small": PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0)),
        "cycle": _cycle(small_problem.vehicle),
        "hilly": _hilly(truck),
    }[case]
    pref = problem.preferences
    est = dp.estimate(problem, {"grid_error": False, "refine_speed_grid": 0})
    layout = lay_out(problem, 4.0, 0.05)
    st = build_stages(problem, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    sol = backward(problem, st, float(pref.time_weight_w or 0.0), None, None)
    d = est.details
    assert d["stages"] == layout.stages and d["speeds"] == layout.speeds.size
    assert d["cells"] == pytest.approx(layout.cells, rel=COUNT_RTOL)
    assert d["transitions_per_pass"] == pytest.approx(sol.transitions, rel=COUNT_RTOL)
    lo, hi = ENTRIES_RANGE
    assert lo <= d["table_entries"] / st.tables.energy_j.size <= hi
    assert lo <= est.memory_bytes / st.memory_bytes <= hi
    assert est.nodes == layout.stages + 1 + sum(s.dwell_s > 0 for s in problem.route.stops)


@pytest.mark.parametrize("pref", [Preferences(time_weight_w=2000.0), Preferences(target_trip_time_s=200.0)])
def test_memory_bounds_the_plans_own_accounting(small_problem: PlanningProblem, pref: Preferences) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, pref)
    for opts in ({"refine_speed_grid": 0}, {}):
        est = dp.estimate(problem, opts)
        res = dp.plan(problem, opts)
        peak = res.solver.extras["peak_memory_bytes"]
        assert 0.95 * peak <= est.memory_bytes
        # With refinement allowed the estimate reserves room for the finer grids, within the cap.
        assert est.memory_bytes <= (ENTRIES_RANGE[1] * peak if opts else 1.5 * REFINE_MEMORY_BYTES)
        assert res.solver.iterations == est.details["passes"] or pref.time_weight_w is None


def test_passes_work_and_seconds(small_problem: PlanningProblem) -> None:
    fixed = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))
    tuned = small_problem
    e_fixed, e_tuned = dp.estimate(fixed), dp.estimate(tuned)
    e_bare = dp.estimate(fixed, {"grid_error": False})
    # A trip-time goal: its passes on the plan's grid, the coarse ladder (0.2 and 0.1 m/s at the
    # default grid) and the grid-error pass.
    assert (e_fixed.details["passes"], e_tuned.details["passes"], e_bare.details["passes"]) == (
        2, TUNING_PASSES + COARSEST_PASSES_EXPECTED + LEVEL_PASSES_EXPECTED + 1, 1)
    assert e_tuned.details["passes_fine"] == TUNING_PASSES and e_fixed.details["passes_coarse"] == 1
    assert e_bare.details["grid_error_bytes"] == 0 < e_fixed.details["grid_error_bytes"]
    assert e_bare.work == pytest.approx(e_bare.details["transitions_per_pass"] + e_bare.details["table_entries"])
    assert 0 < e_bare.seconds < e_fixed.seconds < e_tuned.seconds
    # A finer grid costs more of everything.
    e_fine = dp.estimate(fixed, {"dv_mps": 0.02})
    assert e_fine.seconds > e_fixed.seconds
    # Memory of the grids themselves: with refinement allowed each estimate also reserves the finer
    # grids up to REFINE_MEMORY_BYTES, which the default grid reaches at a finer step than 0.02 does.
    no_refine = {"refine_speed_grid": 0}
    assert dp.estimate(fixed, {"dv_mps": 0.02, **no_refine}).memory_bytes > dp.estimate(fixed, no_refine).memory_bytes


def test_a_huge_grid_is_estimated_without_allocating_it(compact_ev: Vehicle) -> None:
    """The request that took 24 s and 2.7 GB before it was refused: 100 km at ds 0.01 m and
    dv 0.001 m/s. The estimate is arithmetic per piece of the route."""
    route = Route.from_segments([Segment(20_000.0, v * KMH) for v in (50, 90, 130, 70, 100)])
    problem = PlanningProblem(compact_ev, route)
    tracemalloc.start()
    try:
        est = dp.estimate(problem, {"ds_m": 0.01, "dv_mps": 0.001})
        traced = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert est.details["stages"] == 10_000_000 and est.details["speeds"] > 36_000
    assert est.memory_bytes > 10**11 and est.seconds > 1000
    assert traced < 8 * 2**20


@pytest.mark.parametrize("pref", [Preferences(), Preferences(target_trip_time_s=200.0),
                                  Preferences(max_trip_time_s=170.0)], ids=["default", "target", "max"])
def test_the_expected_passes_are_the_ladders(small_problem: PlanningProblem, pref: Preferences) -> None:
    """The seconds are a linear model in the passes: the expected ones (per grid) within 2x of the
    plan's own count (measured on the calibration routes: fine 1 to 4 against 2, all 8 to 14
    against 10.5)."""
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, pref)
    est = dp.estimate(problem)
    ex = dp.plan(problem).solver.extras
    assert 0.5 <= ex["passes"] / est.details["passes"] <= 2.0
    assert ex["passes_fine"] <= 2 * est.details["passes_fine"]


def _pinned_problem(case: str) -> tuple[PlanningProblem, dict[str, Any]]:
    """The pinned estimates' requests: WLTC 3b (the EV at the default options, the diesel truck with
    the gear state), the small route's stop and climb (a trip-time goal, its speed-grid
    refinements within the cap), a fixed beta without the grid-error pass, 100 km at ds 1 cm / dv 1 mm."""
    wltc = route_from_cycle(load_cycle("wltc_class3b"))
    small = Route.from_segments([Segment(800.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=0.02)],
                                [Stop(1200.0, 20.0)], initial_speed_mps=10.0, final_speed_mps=5.0)
    long = Route.from_segments([Segment(50_000.0, 100 * KMH), Segment(50_000.0, 80 * KMH)])
    ev, diesel = load_preset("compact-ev"), load_preset("diesel-truck-40t")
    return {
        "wltc_ev": (PlanningProblem(ev, wltc), {}),
        "wltc_diesel_gears": (PlanningProblem(diesel, wltc), {"shift_penalty_g": 50.0}),
        "small_target": (PlanningProblem(ev, small, Preferences(target_trip_time_s=200.0)), {"ds_m": 2.0}),
        "wltc_fixed_bare": (PlanningProblem(ev, wltc, Preferences(time_weight_w=3000.0)), {"grid_error": False}),
        "long_fine": (PlanningProblem(ev, long), {"ds_m": 0.01, "dv_mps": 0.001}),
    }[case]


# The figures of the estimate as it was computed before its shortcuts (band areas once per route,
# each speed grid once, a refinement's coarse grids only when it fits): any change of them is a
# change of the cost model, not of its speed. (Equal bit for bit on the development machine; the
# tolerance is for another libm's log.)
PINNED: dict[str, dict[str, float]] = {
    "wltc_ev": {
        "memory_bytes": 44933627, "work": 339698530.18623793, "seconds": 0.5435722042402062, "nodes": 5865,
        "stages": 5855.0, "speeds": 728.0, "cells": 2778626.5, "transitions_per_pass": 106101753.23657277,
        "table_entries": 1142241.3292664466, "tables": 75.0, "passes": 10.5, "passes_fine": 2.0, "passes_coarse": 8.5,
        "table_bytes": 19175901.268263146, "policy_bytes": 5557253.0, "lanes_bytes": 22463028.0,
        "transient_bytes": 0.0, "grid_error_bytes": 8207578.0, "coarse_bytes": 11381330.0, "gear_state_bytes": 0.0,
        "refinement_seconds": 0.0,
    },
    "wltc_diesel_gears": {
        "memory_bytes": 319495995, "work": 4146543104.344912, "seconds": 10.417651017958974, "nodes": 5865,
        "stages": 5855.0, "speeds": 728.0, "cells": 2778626.5, "transitions_per_pass": 106101753.23657277,
        "table_entries": 1142241.3292664466, "tables": 75.0, "passes": 9.5, "passes_fine": 2.0, "passes_coarse": 7.5,
        "table_bytes": 19175901.268263146, "policy_bytes": 5557253.0, "lanes_bytes": 22463028.0,
        "transient_bytes": 0.0, "grid_error_bytes": 0.0, "coarse_bytes": 11381330.0, "gear_state_bytes": 276582360.0,
        "refinement_seconds": 0.0,
    },
    "small_target": {
        "memory_bytes": 51112203, "work": 29178411.95051906, "seconds": 0.04990487521393512, "nodes": 902,
        "stages": 900.0, "speeds": 391.0, "cells": 290150.0, "transitions_per_pass": 8326440.113690441,
        "table_entries": 28697.242082015207, "tables": 3.0, "passes": 8.0, "passes_fine": 2.0, "passes_coarse": 6.0,
        "table_bytes": 501595.8733122433, "policy_bytes": 580300.0, "lanes_bytes": 2375088.0, "transient_bytes": 0.0,
        "grid_error_bytes": 490186.0, "coarse_bytes": 490186.0, "gear_state_bytes": 0.0,
        "refinement_seconds": 2.791155569706623,
    },
    "wltc_fixed_bare": {
        "memory_bytes": 33552297, "work": 107243994.56583922, "seconds": 0.18846330718399512, "nodes": 5865,
        "stages": 5855.0, "speeds": 728.0, "cells": 2778626.5, "transitions_per_pass": 106101753.23657277,
        "table_entries": 1142241.3292664466, "tables": 75.0, "passes": 1.0, "passes_fine": 1.0, "passes_coarse": 0.0,
        "table_bytes": 19175901.268263146, "policy_bytes": 5557253.0, "lanes_bytes": 22463028.0,
        "transient_bytes": 0.0, "grid_error_bytes": 0.0, "coarse_bytes": 0.0, "gear_state_bytes": 0.0,
        "refinement_seconds": 0.0,
    },
    "long_fine": {
        "memory_bytes": 835439556109, "work": 5399504286615.969, "seconds": 10567.341057493613, "nodes": 10000001,
        "stages": 10000000.0, "speeds": 27780.0, "cells": 250020000000.0, "transitions_per_pass": 2399779547139.9287,
        "table_entries": 244440.90320162105, "tables": 1.0, "passes": 3.0, "passes_fine": 2.0, "passes_coarse": 1.0,
        "table_bytes": 5022254.451225936, "policy_bytes": 500040000000.0, "lanes_bytes": 2000481777984.0,
        "transient_bytes": 0.0, "grid_error_bytes": 250681866848.0, "coarse_bytes": 250681866848.0,
        "gear_state_bytes": 0.0, "refinement_seconds": 0.0,
    },
}


@pytest.mark.parametrize("case", list(PINNED))
def test_the_estimates_figures_are_pinned(case: str) -> None:
    problem, options = _pinned_problem(case)
    est = dp.estimate(problem, options)
    got = {"memory_bytes": est.memory_bytes, "work": est.work, "seconds": est.seconds, "nodes": est.nodes,
           **est.details}
    assert got.keys() == PINNED[case].keys()
    for name, value in PINNED[case].items():
        assert got[name] == pytest.approx(value, rel=1e-12, abs=0.0), name

