"""Where planner work runs: local worker processes (:mod:`app.pool.local`) or a Dask cluster
(:mod:`app.pool.dask`), behind one small interface (:class:`Executor`).

Both give the same failure semantics: a planner that raises, hangs past the time limit, or kills
its process fails that task with a problem (:class:`TaskFailedError`), and the executor keeps serving.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol

__all__ = ["Executor", "ProgressHook", "QueueFullError", "StartHook", "TaskFailedError"]

ProgressHook = Callable[[str, float], None]
"""Called with ``(task_id, fraction)`` from the executor's thread."""
StartHook = Callable[[str], None]
"""Called with ``task_id`` when a worker picks the task up."""


class TaskFailedError(Exception):
    """A task ended without a result; ``problem`` is the RFC 9457 body explaining why."""

    def __init__(self, problem: dict[str, Any]) -> None:
        super().__init__(problem.get("detail") or problem.get("title"))
        self.problem = problem


class QueueFullError(Exception):
    """More work is waiting than the queue holds; retry after ``retry_after_s``."""

    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"queue full; retry after {retry_after_s} s")
        self.retry_after_s = retry_after_s


class Executor(Protocol):
    """What the job layer needs from a place to run work."""

    def start(self) -> None: ...

    def submit(
        self,
        kind: str,
        payload: dict[str, Any],
        *,
        task_id: str,
        on_progress: ProgressHook | None = None,
        on_start: StartHook | None = None,
        force: bool = False,
    ) -> Future[dict[str, Any]]:
        """Queue a task (``force`` skips the queue bound: resumed work is never refused)."""
        ...

    def cancel(self, task_id: str) -> bool: ...

    def pending(self) -> int: ...

    def running(self) -> int: ...

    def healthy(self) -> bool: ...

    def close(self) -> None: ...
