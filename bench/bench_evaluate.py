"""Evaluation model speed: a 100 km route at 1 m resolution (goal: under 50 ms on one core)."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from solvers import Route, Segment, evaluate, load_preset

GOAL_MS = 50.0


def run() -> dict[str, Any]:
    veh = load_preset("compact-ev")
    # 100 km of rolling road with 1 km segments of varying limit and grade.
    rng = np.random.default_rng(7)
    segs = [
        Segment(1000.0, rng.choice([50, 70, 90, 110, 130]) / 3.6, grade_rad=float(np.arctan(rng.uniform(-0.04, 0.04))))
        for _ in range(100)
    ]
    route = Route.from_segments(segs, initial_speed_mps=10.0, final_speed_mps=10.0)
    grid = route.discretise(1.0)
    s = grid.s_m
    v = np.minimum(grid.max_speed_mps, 10.0 + 5.0 * np.sin(s / 700.0) ** 2)
    v[0] = v[-1] = 10.0
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        evaluate(veh, route, s, v)
        times.append((time.perf_counter() - t0) * 1e3)
    med = statistics.median(times)
    return {
        "what": "evaluate() on a 100 km route at 1 m (100 000 intervals), compact-ev, quadratic loss",
        "intervals": int(s.size - 1),
        "median_ms": round(med, 2),
        "min_ms": round(min(times), 2),
        "goal_ms": GOAL_MS,
        "meets_goal": med < GOAL_MS,
    }
