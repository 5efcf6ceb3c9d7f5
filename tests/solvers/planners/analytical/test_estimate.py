"""The cost of a request before it runs (solvers/planners/analytical/estimate.py), against what
plan() then does: its counts exactly or nearly, its seconds and bytes within a factor."""

from __future__ import annotations

import math
import time
import tracemalloc
from collections.abc import Callable

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Stop, Vehicle, load_preset, plan
from solvers.planners.analytical import estimate
from tests.conftest import KMH
from tests.solvers.planners.analytical import cycle_problem

# The estimate is calibrated within ~1.5x on a quiet machine (its docstring); CPU time on the
# shared 2-core machine is inflated by contention (up to ~40 %), hence the margin here.
COST_FACTOR = 3.0
NODES_RTOL = 0.02  # the node count leaves out only the arcs shorter than a node spacing


def _segment_route() -> Route:
    """6 km, four limits, a 4 % climb and a 3 % descent, a stop at 2.5 km."""
    return Route.from_segments(
        [Segment(1500.0, 50 * KMH), Segment(2000.0, 70 * KMH, grade_rad=math.atan(0.04)),
         Segment(1500.0, 90 * KMH, grade_rad=math.atan(-0.03)), Segment(1000.0, 50 * KMH)],
        [Stop(2500.0, 20.0)],
    )


def _hilly_route() -> Route:
    rng = np.random.default_rng(42)
    return Route.from_segments([
        Segment(2000.0, float(rng.choice([60, 80, 90])) * KMH, grade_rad=float(np.arctan(rng.uniform(-0.04, 0.04))))
        for _ in range(25)
    ])


def _cpu_s(fn: Callable[[], object], repeat: int = 5) -> float:
    """This thread's CPU seconds, the least of `repeat` warm runs.

    thread_time, not process_time: the suite's process also holds live-server and cluster threads
    whose work process_time would add (CI measured 14 ms for a 2.4 ms plan). The least run is the
    one least disturbed by the other processes on the machine."""
    fn()  # warm: compiled code loaded, fit memoised
    times = []
    for _ in range(repeat):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return min(times)


@pytest.fixture(scope="module")
def measured_problems(compact_ev: Vehicle, truck: Vehicle) -> dict[str, PlanningProblem]:
    return {
        "wltc": cycle_problem(compact_ev, "wltc_class3b"),
        "segments_6km": PlanningProblem(compact_ev, _segment_route()),
        "hilly_50km_truck": PlanningProblem(truck, _hilly_route()),
        # An engine: coasting decelerations, the engine's evaluation (issue 15).
        "wltc_diesel_truck": PlanningProblem(
            load_preset("diesel-truck-40t"), cycle_problem(compact_ev, "wltc_class3b").route,
            Preferences(target_trip_time_s=2400.0),
        ),
    }


@pytest.mark.parametrize("name", ["wltc", "segments_6km", "hilly_50km_truck", "wltc_diesel_truck"])
def test_the_estimate_is_within_a_factor_of_the_measured_cost(measured_problems: dict[str, PlanningProblem],
                                                              name: str) -> None:
    problem = measured_problems[name]
    est = estimate(problem)
    result = plan(problem, "analytical")
    assert result.evaluation is not None and result.baseline is not None
    assert est.nodes == pytest.approx(result.evaluation.s_m.size, rel=NODES_RTOL)
    assert est.details["baseline_nodes"] == pytest.approx(result.baseline.s_m.size, rel=NODES_RTOL)
    assert est.details["subtrips"] == result.solver.extras["subtrips"]
    solves = est.details["expected_solves"]
    assert solves / COST_FACTOR <= result.solver.iterations <= solves * COST_FACTOR
    seconds = _cpu_s(lambda: plan(problem, "analytical"))
    assert est.seconds / COST_FACTOR <= seconds <= est.seconds * COST_FACTOR, (seconds, est.seconds)
    tracemalloc.start()
    plan(problem, "analytical")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert est.memory_bytes / COST_FACTOR <= peak <= est.memory_bytes * COST_FACTOR, (peak, est.memory_bytes)
    assert est.work >= est.details["subtrips"] * est.details["expected_solves"]


def test_counts_follow_the_goal_and_the_options(compact_ev: Vehicle, small_route: Route) -> None:
    fixed = estimate(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=500.0)))
    assert (fixed.details["expected_solves"], fixed.details["tuning_rounds"]) == (1, 0)
    tuned = estimate(PlanningProblem(compact_ev, small_route))
    assert tuned.details["expected_solves"] > 1 and tuned.seconds > fixed.seconds
    coarse = estimate(PlanningProblem(compact_ev, small_route), {"ds_m": 4.0})
    assert coarse.nodes < 0.3 * tuned.nodes and coarse.memory_bytes < tuned.memory_bytes
    psi = estimate(PlanningProblem(compact_ev, small_route, Preferences(speed_reduction=0.1)))
    assert psi.details["expected_solves"] == 1
    eps = estimate(cycle_problem(compact_ev, "eudc"), {"epsilon_mps": 1.0})
    assert eps.details["expected_solves"] == 1 and eps.details["baseline_nodes"] == 401


def test_dehkordi_decelerations_are_counted(compact_ev: Vehicle) -> None:
    """NEDC: the estimate counts 22 candidate decelerations per profile; a plan replaces 16."""
    problem = cycle_problem(compact_ev, "nedc")
    est = estimate(problem, {"braking": "dehkordi"})
    result = plan(problem, "analytical", {"braking": "dehkordi"})
    per_profile = est.details["decelerations"] / est.details["profiles"]
    assert len(result.solver.extras["decelerations"]) <= per_profile <= 1.5 * len(result.solver.extras["decelerations"])
    assert estimate(problem).details["decelerations"] == 0
