"""Plots rendered outside the API process: a small process of their own draws every SVG.

Drawing a plan's SVG (:mod:`app.plot`, matplotlib) takes about 0.3 s of CPU in pure Python that
holds the GIL throughout; on the API process's threads it stalled the event loop, and so every
other answer (issue 13: with 2 clients fetching plots, ``/healthz`` p99 went from 7 to 227 ms).
Here the plot process gets the stored JSON bytes as they are, decodes them and draws: the API
process neither decodes the plan nor draws.

The process starts at the first plot (matplotlib is loaded only when someone asks for one), from
the local pool's forkserver when there is one (the numerics already imported), and runs
``nice`` steps below the server's OS priority (``ECOPLAN_SLOW_NICE``: a plot costs about what a
slow-class task does, so it takes the CPU that fast work and the event loop leave). A process that
dies (killed from outside, out of memory) is replaced and its plots are drawn once more on the new
one (:data:`CRASH_RETRIES`); dying again, the plot fails with a ``worker-crashed`` problem. An
exception raised while drawing reaches the caller as it was raised (as before, when the API
process drew).
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing as mp
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Literal

import orjson

from app.problems import ApiProblem

__all__ = ["CRASH_RETRIES", "PlotRenderer", "render"]

log = logging.getLogger("ecoplan.plots")
CRASH_RETRIES = 1  # a plot whose process died is drawn this many times more before it fails
PlotKind = Literal["plan", "tradeoff"]


def _lower_priority(nice: int) -> None:
    """The plot process's initializer: ``nice`` steps below the priority it was started with."""
    if nice > 0:
        try:
            os.nice(nice)
        except OSError as exc:  # a sandbox may refuse it: plots still render
            log.warning("could not lower the plot process's priority: %s", exc)


def render(kind: PlotKind, data: bytes | Any, request: dict[str, Any] | None = None) -> bytes | None:
    """The SVG bytes of a plan (``kind="plan"``; its ``request``'s vehicle and route in the title)
    or a trade-off front, from its JSON bytes (or, for a job stored before results had their own
    table, the decoded value); None when that is not a JSON object (nothing to draw). Runs in the
    plot process (importing :mod:`app.plot` loads matplotlib)."""
    from app.plot import describe_request, plan_svg, tradeoff_svg

    value = orjson.loads(data) if isinstance(data, bytes | bytearray | memoryview) else data
    if not isinstance(value, dict):
        return None
    if kind == "tradeoff":
        return tradeoff_svg(value)
    return plan_svg(value, describe_request(request) if isinstance(request, dict) else None)


class PlotRenderer:
    """A pool of ``processes`` plot processes (default 1: plots are rare next to plans), started at
    the first plot; :meth:`svg` draws one without blocking the event loop."""

    def __init__(self, *, processes: int = 1, nice: int = 0, start_method: str = "forkserver") -> None:
        self.processes = max(1, processes)
        self.nice = max(0, min(19, nice))
        self.start_method = start_method
        self.restarts = 0
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._closed = False

    def _current(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise ApiProblem.of("unavailable", "the service is shutting down")
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.processes, mp_context=mp.get_context(self.start_method),
                                                 initializer=_lower_priority, initargs=(self.nice,))
            return self._pool

    def _replace(self, broken: ProcessPoolExecutor) -> None:
        """Drop ``broken`` (once, whichever of its plots notices first); the next plot starts a new pool."""
        with self._lock:
            if self._pool is not broken:
                return
            self._pool = None
            self.restarts += 1
        log.warning("the plot process died; starting a replacement")
        broken.shutdown(wait=False, cancel_futures=True)

    def pids(self) -> list[int]:
        """The process ids of the plot processes running now (none before the first plot)."""
        with self._lock:
            procs = dict(getattr(self._pool, "_processes", None) or {})
        return [p.pid for p in procs.values() if p.is_alive()]

    async def svg(self, kind: PlotKind, data: bytes | Any, request: dict[str, Any] | None = None) -> bytes | None:
        """:func:`render` in a plot process."""
        loop = asyncio.get_running_loop()
        for attempt in range(CRASH_RETRIES + 1):
            pool = self._current()
            try:
                out: bytes | None = await loop.run_in_executor(pool, render, kind, data, request)
                return out
            except BrokenProcessPool:
                self._replace(pool)
                log.warning("a plot's process died (try %d of %d)", attempt + 1, CRASH_RETRIES + 1)
        raise ApiProblem.of("worker-crashed", f"the process drawing this plot died, on {CRASH_RETRIES + 1} processes")

    def close(self) -> None:
        """Stop the plot processes (plots in flight fail)."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
