"""Imported once where planner processes are made (the local pool's forkserver, a Dask worker):
imports the numerics and runs one tiny task of each kind, so that Numba's compiled kernels (loaded
from its on-disk cache on first call, ~1 s) are in memory before the first real task.

Local workers are forked from the forkserver after this ran, so each one, a replacement after a
crash included, starts warm; a Dask worker runs :func:`warm_up` at start (``app.pool.dask``). The
first real task's time limit then measures the planner, not imports and compilation.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from app.pool.tasks import run_task_safely

__all__ = ["WARM_UP_TASKS", "warm_up"]

log = logging.getLogger("ecoplan.pool")

_ROUTE: dict[str, Any] = {"segments": [{"length_m": 300, "speed_limit_kmh": 40},
                                       {"length_m": 200, "speed_limit_kmh": 30, "grade_pct": 1.0}]}
WARM_UP_TASKS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("plan", {"vehicle": "compact-ev", "route": _ROUTE, "planner": "analytical", "output_step_m": 50}),
    ("plan", {"vehicle": "compact-ev", "route": _ROUTE, "planner": "dp", "output_step_m": 50}),
    ("simulate", {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "output_step_m": 50}),
)


def warm_up() -> float:
    """Run the warm-up tasks; returns the seconds it took. A failing one is logged, never raised."""
    t0 = time.perf_counter()
    for kind, request in WARM_UP_TASKS:
        ok, body = run_task_safely(kind, {"request": request, "encode": True})
        if not ok:
            log.warning("warm-up %s task failed: %s", kind, body.get("detail"))
    return time.perf_counter() - t0


_WARMED_IN_S = warm_up()
