"""Imported once where planner processes are made (the local pool's forkserver, a Dask worker):
imports the numerics, runs every planner family's ``warm_up`` (:class:`solvers.plan.PlannerFamily`:
a tiny plan that loads its Numba kernels, OSQP workspaces, SciPy solvers) and one tiny task of each
kind through the service's own path (conversion, response, encoding), so that the first real task
runs at full speed.

Local workers are forked from the forkserver after this ran, so each one, a replacement after a
crash included, starts warm; a worker made another way imports this module itself before it says
it is ready. A Dask worker imports it at start (``app.pool.dask``). Every worker reports
:func:`warm_state` (which families warmed up, in how long), so a test or an operator can check it;
the first real task's time limit then measures the planner, not imports and compilation.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any

from app.pool.tasks import run_task_safely

__all__ = ["WARM_UP_TASKS", "warm_state", "warm_up"]

log = logging.getLogger("ecoplan.pool")

_ROUTE: dict[str, Any] = {"segments": [{"length_m": 300, "speed_limit_kmh": 40},
                                       {"length_m": 200, "speed_limit_kmh": 30, "grade_pct": 1.0}]}
WARM_UP_TASKS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("plan", {"vehicle": "compact-ev", "route": _ROUTE, "planner": "analytical", "output_step_m": 50}),
    ("plan", {"vehicle": "compact-ev", "route": _ROUTE, "planner": "dp", "output_step_m": 50}),
    ("simulate", {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "output_step_m": 50}),
)

_STATE: dict[str, Any] = {"families": {}, "tasks": {}, "seconds": None}


def warm_up() -> float:
    """Run every registered family's ``warm_up``, then the warm-up tasks; returns the seconds it
    took. A failing one is logged and reported in :func:`warm_state`, never raised."""
    from solvers.planners import REGISTRY

    t0 = time.perf_counter()
    for name, family in list(REGISTRY.items()):
        t = time.perf_counter()
        try:
            family.warm_up()
            _STATE["families"][name] = {"ok": True, "seconds": time.perf_counter() - t}
        except Exception as exc:  # a worker that cannot warm a family still serves the others
            log.warning("warm-up of planner family %s failed: %s: %s", name, type(exc).__name__, exc)
            _STATE["families"][name] = {"ok": False, "seconds": time.perf_counter() - t,
                                        "error": f"{type(exc).__name__}: {exc}"}
    for kind, request in WARM_UP_TASKS:
        t = time.perf_counter()
        ok, body = run_task_safely(kind, {"request": request, "encode": True})
        _STATE["tasks"][f"{kind}:{request.get('planner', '-')}"] = {"ok": ok, "seconds": time.perf_counter() - t}
        if not ok:
            log.warning("warm-up %s task failed: %s", kind, body.get("detail"))
    seconds = time.perf_counter() - t0
    _STATE["seconds"] = seconds
    return seconds


def warm_state() -> dict[str, Any]:
    """What this process's warm-up did: ``families`` (name -> ``ok``, ``seconds``, ``error``),
    ``tasks`` (the service-path tasks, likewise), ``seconds`` in all, and ``pid`` (the process
    asking: a forked worker inherits the forkserver's state with its memory)."""
    return {**_STATE, "families": dict(_STATE["families"]), "tasks": dict(_STATE["tasks"]), "pid": os.getpid(),
            "warmed_in_pid": _WARMED_IN_PID}


_WARMED_IN_PID = os.getpid()
_WARMED_IN_S = warm_up()
