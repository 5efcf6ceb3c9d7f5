"""Evaluation model speed: a 100 km route at 1 m resolution (goal: under 50 ms on one core for the
electric compact-ev, under 60 ms for the diesel truck with its 12-gear optimal-gear rule)."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from solvers import Route, Segment, evaluate, load_preset

GOAL_MS = 50.0
GOAL_TRUCK_MS = 60.0


def _route_and_profile(v_base_mps: float, swing_mps: float) -> tuple[Route, np.ndarray, np.ndarray]:
    """100 km of rolling road with 1 km segments of varying limit and grade, and a smooth profile under it."""
    rng = np.random.default_rng(7)
    segs = [
        Segment(1000.0, rng.choice([50, 70, 90, 110, 130]) / 3.6, grade_rad=float(np.arctan(rng.uniform(-0.04, 0.04))))
        for _ in range(100)
    ]
    route = Route.from_segments(segs, initial_speed_mps=v_base_mps, final_speed_mps=v_base_mps)
    grid = route.discretise(1.0)
    s = grid.s_m
    v = np.minimum(grid.max_speed_mps, v_base_mps + swing_mps * np.sin(s / 700.0) ** 2)
    v[0] = v[-1] = v_base_mps
    return route, s, v


def _time(vehicle_id: str, route: Route, s: np.ndarray, v: np.ndarray, repeats: int = 15) -> tuple[float, float]:
    """Median and minimum CPU time (ms) of ``evaluate`` (process time: robust to a loaded machine)."""
    veh = load_preset(vehicle_id)
    evaluate(veh, route, s, v)  # compile and warm
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        evaluate(veh, route, s, v)
        times.append((time.process_time() - t0) * 1e3)
    return statistics.median(times), min(times)


def run() -> dict[str, Any]:
    route, s, v = _route_and_profile(10.0, 5.0)
    med, low = _time("compact-ev", route, s, v)
    # The truck: the same road, a profile a 40 t truck can follow (60..80 km/h).
    route_t, s_t, v_t = _route_and_profile(60 / 3.6, 20 / 3.6)
    med_t, low_t = _time("diesel-truck-40t", route_t, s_t, v_t)
    return {
        "what": "evaluate() on a 100 km route at 1 m (100 000 intervals), compact-ev (quadratic loss) and "
                "diesel-truck-40t (12 gears, optimal-gear rule, Delaunay fuel map); CPU time",
        "intervals": int(s.size - 1),
        "median_ms": round(med, 2),
        "min_ms": round(low, 2),
        "goal_ms": GOAL_MS,
        "meets_goal": med < GOAL_MS,
        "truck_median_ms": round(med_t, 2),
        "truck_min_ms": round(low_t, 2),
        "truck_goal_ms": GOAL_TRUCK_MS,
        "truck_meets_goal": med_t < GOAL_TRUCK_MS,
    }


if __name__ == "__main__":
    print(run())
