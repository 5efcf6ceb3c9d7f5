"""A planner for testing the job machinery (loaded through ``ECOPLAN_PLANNER_MODULES``).

It plans honestly but simply: the heuristic driver's profile, scored by the evaluation model,
so its Plan is real. Options make it slow (reporting progress and honouring cancel), raise,
hang without polling cancel, or kill its own process, which is what the worker pool must survive.
It is a planner family like the built-in ones (``PLANNER``), so the service registers it into
``solvers.planners.REGISTRY`` and lists its options.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from solvers import Plan, PlannerError, PlanningProblem, SolverStats, Status, baseline, evaluate, heuristic_profile
from solvers.plan import CancelCheck, PlannerFamily, ProgressCallback, WorkEstimate
from solvers.planners.options import option, parse_options

NAME = "probe"


@dataclass(frozen=True, slots=True)
class ProbeOptions:
    """Options of the probe planner (tests only)."""

    sleep_s: float = option(0.0, "Seconds of fake work, in 20 steps.", unit="s", ge=0, le=3600)
    fail: str = option("", "How to fail: raise a PlannerError, exit the process (always, or on the first run only: "
                       "the mark file was empty), or hang ignoring cancel.",
                       choices=("", "raise", "exit", "exit-first", "hang"))
    end_status: str = option("", "A Status value to end with instead of the evaluated one.",
                             choices=("", *(s.value for s in Status)))
    mark: str = option("", "A file to which each run appends a line (to count how often a job ran).")
    pad_bytes: int = option(0, "Extra bytes of solver statistics in the result (to make a result large).",
                            ge=0, le=2_000_000_000)


def plan(problem: PlanningProblem, options: Mapping[str, Any] | ProbeOptions | None = None, *,
         progress: ProgressCallback | None = None, cancel: CancelCheck | None = None) -> Plan:
    opts = parse_options(ProbeOptions, options)
    t0 = time.perf_counter()
    first = not (opts.mark and os.path.exists(opts.mark))
    if opts.mark:
        with open(opts.mark, "a", encoding="utf-8") as f:
            f.write(f"{os.getpid()}\n")
    if opts.fail == "raise":
        raise PlannerError("probe: the backend failed on purpose")
    if opts.fail == "exit" or (opts.fail == "exit-first" and first):
        os._exit(3)
    if opts.fail == "hang":
        time.sleep(3600)
    steps = 20
    for i in range(steps):
        if cancel is not None and cancel():
            return Plan(NAME, Status.CANCELLED, None, SolverStats(NAME, 1e3 * (time.perf_counter() - t0), i))
        time.sleep(opts.sleep_s / steps)
        if progress is not None:
            progress((i + 1) / steps)
    s, v = heuristic_profile(problem)
    p = problem.preferences
    ev = evaluate(problem.vehicle, problem.route, s, v, initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
                  max_accel_mps2=p.max_accel_mps2, max_decel_mps2=p.max_decel_mps2, max_jerk_mps3=p.max_jerk_mps3)
    status = Status(opts.end_status) if opts.end_status else Status.FEASIBLE if ev.feasible else Status.INFEASIBLE
    # The OS priority of the thread that ran it (the pool lowers the slow class's: app.pool.local).
    nice = os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) if hasattr(os, "getpriority") else None
    extras: dict[str, Any] = {"probe": True, "nice": nice}
    if opts.pad_bytes:
        extras["pad"] = "x" * opts.pad_bytes
    return Plan(NAME, status, ev, SolverStats(NAME, 1e3 * (time.perf_counter() - t0), steps, extras),
                baseline=baseline(problem))


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | ProbeOptions | None = None) -> WorkEstimate:
    """The heuristic driver at 1 m, the padding and the sleep: tiny, whatever the route."""
    opts = parse_options(ProbeOptions, options)
    nodes = int(problem.route.length_m) + 1
    return WorkEstimate(64 * nodes + opts.pad_bytes, float(nodes), 0.01 + opts.sleep_s, nodes)


PLANNER = PlannerFamily(NAME, ProbeOptions, plan, estimate)
