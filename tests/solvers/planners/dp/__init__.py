"""Shared pieces of the DP tests."""

from __future__ import annotations

import tracemalloc
from collections.abc import Mapping
from typing import Any

from solvers import Plan, PlanningProblem, Route, Segment
from solvers.planners import dp

# 1.2 km for an engine: a cruise and a 3 % climb (the memory tests' route).
ENGINE_ROUTE = Route.from_segments([Segment(600.0, 60 / 3.6), Segment(600.0, 80 / 3.6, grade_rad=0.03)])


def traced_peak(problem: PlanningProblem, options: Mapping[str, Any]) -> tuple[Plan, int]:
    """The plan of ``problem`` and the peak of what it allocated (bytes, tracemalloc), after a run
    outside the trace (compiled code and caches warm)."""
    dp.plan(problem, options)
    tracemalloc.start()
    try:
        res = dp.plan(problem, options)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return res, peak
