"""Traffic signals (issue 16): the DP and the analytical planner through a 5 km corridor with 8 signals.

Goals: analytical <= 20 ms (median CPU of 5 requests, as a user sends them); DP on the corridor at
its default signal grid (``signal_ds_m`` 10, ``signal_dv_mps`` 0.25, ``time_step_s`` 1) <= 2 s,
the request as a user sends it (baseline, trip time matched to the stop-at-red baseline's, the
time-expanded pass, the evaluation). Recorded: wall and CPU time of this process (the machine is
shared: CPU time is the one-core figure), cells and transitions, the energy and trip time of the
baseline and of each plan, stops, and the saving at equal trip time.

The corridors (:func:`corridor`) are used by ``bench/validate.py`` too: 5 km, limits 50 and
60 km/h, 8 signals with cycles of 80 to 100 s; ``coordinated`` offsets follow a green wave at
45 km/h, ``uncoordinated`` ones are fixed pseudo-random numbers (a seed, so every run is the same).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from solvers import PlanningProblem, Route, Segment, load_preset, plan
from solvers.evaluate import Evaluation
from solvers.signals import Signal

GOAL_DP_S = 2.0
GOAL_ANALYTICAL_MS = 20.0
KMH = 1 / 3.6
SIGNAL_S_M = (420.0, 1010.0, 1530.0, 2180.0, 2760.0, 3350.0, 3990.0, 4560.0)
CYCLES_S = (90.0, 90.0, 80.0, 100.0, 90.0, 80.0, 100.0, 90.0)
GREENS_S = (40.0, 45.0, 35.0, 50.0, 40.0, 35.0, 45.0, 40.0)
WAVE_MPS = 45 * KMH


def corridor(kind: str = "uncoordinated") -> Route:
    """The 5 km urban corridor with 8 fixed-time signals (``kind``: ``coordinated`` or
    ``uncoordinated`` offsets)."""
    if kind == "coordinated":
        offsets = [s / WAVE_MPS for s in SIGNAL_S_M]
    elif kind == "uncoordinated":
        rng = np.random.default_rng(16)
        offsets = (rng.uniform(0, 1, len(SIGNAL_S_M)) * np.array(CYCLES_S)).tolist()
    else:
        raise ValueError(f"kind is coordinated or uncoordinated; got {kind!r}")
    signals = [Signal(s, c, g, round(o, 1)) for s, c, g, o in zip(SIGNAL_S_M, CYCLES_S, GREENS_S, offsets,
                                                                   strict=True)]
    segments = [Segment(1800.0, 50 * KMH), Segment(1700.0, 60 * KMH), Segment(1500.0, 50 * KMH)]
    return Route.from_segments(segments, signals=signals, name=f"signal corridor ({kind})")


def stops(evaluation: Evaluation) -> int:
    """Signals at which the profile stood still."""
    return sum(p.stopped for p in evaluation.signals)


def run() -> dict[str, Any]:
    out: dict[str, Any] = {"goal_dp_s": GOAL_DP_S, "goal_analytical_ms": GOAL_ANALYTICAL_MS}
    veh = load_preset("compact-ev")
    warm = PlanningProblem(veh, corridor("coordinated"))
    plan(warm, "dp")  # compile and load the kernels
    plan(warm, "analytical")
    for kind in ("uncoordinated", "coordinated"):
        problem = PlanningProblem(veh, corridor(kind))
        t0, c0 = time.perf_counter(), time.process_time()
        res = plan(problem, "dp")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ev, base = res.evaluation, res.baseline
        assert ev is not None and base is not None
        x = res.solver.extras
        out[kind] = {
            "status": str(res.status), "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "cells": x["cells"], "transitions": x["transitions"],
            "baseline_kwh": round(base.summary.energy_j / 3.6e6, 4), "baseline_trip_time_s": round(
                base.summary.trip_time_s, 1), "baseline_stops": stops(base),
            "dp_kwh": round(ev.summary.energy_j / 3.6e6, 4), "dp_trip_time_s": round(ev.summary.trip_time_s, 1),
            "dp_stops": stops(ev),
            "saving_pct": round(100 * (1 - ev.summary.energy_j / base.summary.energy_j), 2),
            "red_crossings": sum(not p.green for p in ev.signals),
            "meets_goal": cpu <= GOAL_DP_S,
        }
        cpu_ms = []
        for _ in range(5):
            c0 = time.process_time()
            ana = plan(problem, "analytical")
            cpu_ms.append((time.process_time() - c0) * 1e3)
        a_ev = ana.evaluation
        assert a_ev is not None
        out[kind]["analytical"] = {
            "status": str(ana.status), "cpu_ms_median": round(statistics.median(cpu_ms), 2),
            "kwh": round(a_ev.summary.energy_j / 3.6e6, 4), "trip_time_s": round(a_ev.summary.trip_time_s, 1),
            "over_dp_pct": round(100 * (a_ev.summary.energy_j / ev.summary.energy_j - 1), 2),
            "saving_pct": round(100 * (1 - a_ev.summary.energy_j / base.summary.energy_j), 2),
            "red_crossings": sum(not p.green for p in a_ev.signals),
            "meets_goal": statistics.median(cpu_ms) <= GOAL_ANALYTICAL_MS,
        }
    return out
