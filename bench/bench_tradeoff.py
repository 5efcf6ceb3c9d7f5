"""Trade-off speed (issue 17): fronts of energy against trip time, analytical and DP.

Goals (issue 17, "Benchmark"):

- ``analytical_6km_10``: an analytical trade-off of 10 points on a 6 km route with a stop,
  <= 200 ms for the whole sweep (``solvers.tradeoff.tradeoff``: baseline, fit, fastest plan, the
  points);
- ``dp_wltc_10``: a DP trade-off of 10 points on the WLTC at the default grid, <= 3x one DP plan
  of the same problem (``plan(problem, "dp")``, tuned to the cycle's duration) in the same run;
- ``*_wltc_8``: fronts of 8 points on the WLTC for both planners, recorded (time, energies, the
  fastest trip time against the baseline's, whether the planner shared its tables/fit).

Times are wall and CPU time of this process (``time.process_time``): the machine is shared, so
the CPU figure is the one-core number; the goals are checked on CPU time, the DP's ratio on the
least CPU time of ``repeats`` runs of each side.
"""

from __future__ import annotations

import time
from typing import Any

from solvers import PlanningProblem, Route, Segment, Stop, load_cycle, load_preset, plan, route_from_cycle
from solvers.tradeoff import Tradeoff, tradeoff

GOAL_ANALYTICAL_MS = 200.0
GOAL_DP_RATIO = 3.0


def _wltc() -> PlanningProblem:
    cyc = load_cycle("wltc_class3b")
    return PlanningProblem(load_preset("compact-ev"), route_from_cycle(cyc),
                           reference_time_s=tuple(cyc.time_s.tolist()),
                           reference_speed_mps=tuple(cyc.speed_mps.tolist()))


def _six_km() -> PlanningProblem:
    route = Route.from_segments([Segment(2500, 50 / 3.6), Segment(3500, 80 / 3.6, grade_rad=0.01)],
                                [Stop(2500, 20)])
    return PlanningProblem(load_preset("compact-ev"), route)


def _timed(fn: Any) -> tuple[Any, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _front(tr: Tradeoff, wall_s: float, cpu_s: float) -> dict[str, Any]:
    return {
        "wall_ms": round(wall_s * 1e3, 1), "cpu_ms": round(cpu_s * 1e3, 1),
        "points": len(tr.points), "shared_work": tr.shared_work,
        "fastest_trip_time_s": round(tr.fastest_trip_time_s, 2),
        "baseline_trip_time_s": round(tr.baseline.summary.trip_time_s, 2),
        "fastest_no_slower_than_baseline": tr.fastest_trip_time_s <= tr.baseline.summary.trip_time_s * (1 + 1e-9),
        "trip_time_s": [None if p.trip_time_s is None else round(p.trip_time_s, 2) for p in tr.points],
        "energy_kwh": [None if p.energy_j is None else round(p.energy_j / 3.6e6, 5) for p in tr.points],
        "rises": sum(p.rises for p in tr.points),
        "failed": sum(p.plan is None for p in tr.points),
        # Backward passes per point (DP: on the plan's grid and in all; the fastest point is the
        # fastest profile itself, no pass).
        "passes_fine": [None if p.plan is None else p.plan.solver.extras.get("passes_fine") for p in tr.points],
        "passes": [None if p.plan is None else p.plan.solver.iterations for p in tr.points],
        # DP: passes of four betas at once (solvers/planners/dp/lanes.py), counted in the point that ran them.
        "lane_passes": [None if p.plan is None else p.plan.solver.extras.get("lane_passes") for p in tr.points],
    }


def _min_cpu(fn: Any, repeats: int) -> tuple[Any, float, float]:
    """The result, wall and CPU time (s) of the repeat with the least CPU time."""
    best: tuple[Any, float, float] | None = None
    for _ in range(repeats):
        got = _timed(fn)
        if best is None or got[2] < best[2]:
            best = got
    assert best is not None
    return best


def run(repeats: int = 2) -> dict[str, Any]:
    """The fronts above; the DP goal's two timings are each the least CPU time of ``repeats`` runs."""
    import os

    out: dict[str, Any] = {"load_average_1min": round(os.getloadavg()[0], 2), "repeats": repeats}
    wltc, six = _wltc(), _six_km()
    plan(six, "analytical")  # load the compiled kernels before timing
    plan(wltc, "dp", {"ds_m": 40.0, "dv_mps": 0.5})
    tr, w, c = _timed(lambda: tradeoff(six, "analytical", points=10))
    out["analytical_6km_10"] = {**_front(tr, w, c), "goal_ms": GOAL_ANALYTICAL_MS,
                                "meets_goal_cpu": c * 1e3 <= GOAL_ANALYTICAL_MS}
    for planner in ("analytical", "dp"):
        tr, w, c = _timed(lambda planner=planner: tradeoff(wltc, planner, points=8))
        out[f"{planner}_wltc_8"] = _front(tr, w, c)
    single, ws, cs = _min_cpu(lambda: plan(wltc, "dp"), repeats)
    tr, w, c = _min_cpu(lambda: tradeoff(wltc, "dp", points=10), repeats)
    out["dp_wltc_10"] = {**_front(tr, w, c), "single_plan_cpu_ms": round(cs * 1e3, 1),
                         "single_plan_wall_ms": round(ws * 1e3, 1), "single_plan_passes": single.solver.iterations,
                         "ratio_cpu": round(c / cs, 2), "goal_ratio": GOAL_DP_RATIO,
                         "meets_goal_cpu": c / cs <= GOAL_DP_RATIO}
    return out


def figure(path: str = "docs/tradeoff_wltc.svg") -> None:
    """Write the figure of docs/tradeoff.md: the analytical front of 8 points on the WLTC, as the
    service draws it (``app.plot.tradeoff_svg`` of the ``POST /v1/tradeoff`` response)."""
    from pathlib import Path

    from app.convert.problem import Prices
    from app.convert.response import jsonable
    from app.convert.tradeoff import tradeoff_response
    from app.plot import tradeoff_svg

    problem = _wltc()
    front = jsonable(tradeoff_response(tradeoff(problem, "analytical", points=8), problem, Prices()))
    Path(path).write_bytes(tradeoff_svg(front))


if __name__ == "__main__":
    figure()
