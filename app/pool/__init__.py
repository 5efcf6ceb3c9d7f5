"""Where planner work runs: local worker processes (:mod:`app.pool.local`) or a Dask cluster
(:mod:`app.pool.dask`), behind one small interface (:class:`Executor`).

Both give the same failure semantics: a planner that raises, hangs past the time limit, or kills
its process fails that task with a problem (:class:`TaskFailedError`), and the executor keeps serving.
Both serve two cost classes (:mod:`app.pool.classes`): each task is classed by its estimated cost
when it is submitted, and ``fast_workers`` workers take only fast work (analytical plans, simulate),
so cheap requests never wait behind dear ones (DP, MPC).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from app.problems import problem

__all__ = ["Executor", "ProgressHook", "QueueFullError", "StartHook", "Task", "TaskFailedError"]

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


@dataclass(eq=False)
class Task:
    """One submitted task as an executor keeps it (each executor adds its own bookkeeping)."""

    task_id: str
    kind: str
    payload: dict[str, Any]
    future: Future[dict[str, Any]]
    on_progress: ProgressHook | None
    on_start: StartHook | None
    cost_class: str
    started_at: float | None = None  # time.monotonic() when a worker took it
    cancel_at: float | None = None

    def settle(self, outcome: dict[str, Any] | TaskFailedError) -> None:
        """Resolve the future with the result or the failure (once: a later outcome is dropped)."""
        if self.future.done():
            return
        if isinstance(outcome, TaskFailedError):
            self.future.set_exception(outcome)
        else:
            self.future.set_result(outcome)


class Executor(ABC):
    """What the job layer needs from a place to run work: the two pools' common part.

    :meth:`submit` classes the task (:func:`app.pool.classes.cost_class`, unless the caller gives
    ``cost_class``) and hands a :class:`Task` to the pool's :meth:`_enqueue`.
    """

    queue_size: int
    fast_max_s: float
    time_limit_s: float
    cancel_grace_s: float
    restarts: int
    task_type: type[Task] = Task  # the pool's own subclass, with its bookkeeping

    def __init__(self, *, queue_size: int, time_limit_s: float, cancel_grace_s: float, fast_max_s: float) -> None:
        self.queue_size = queue_size
        self.time_limit_s = time_limit_s
        self.cancel_grace_s = cancel_grace_s
        self.fast_max_s = fast_max_s
        self.restarts = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()

    @abstractmethod
    def start(self) -> None:
        ...

    # The failures both pools report in the same words.
    def _time_limit_failure(self) -> TaskFailedError:
        return TaskFailedError(problem(
            "time-limit", f"the planner ran longer than the time limit of {self.time_limit_s:g} s",
            time_limit_s=self.time_limit_s))

    def _cancel_grace_failure(self, replaced: str) -> TaskFailedError:
        """A cancelled task whose planner did not stop in time (``replaced``: what was done about it)."""
        return TaskFailedError(problem("planner-cancelled",
                                       f"cancelled; the planner did not stop within {self.cancel_grace_s:g} s and "
                                       f"{replaced}"))

    @staticmethod
    def _cancelled_before_start() -> TaskFailedError:
        return TaskFailedError(problem("planner-cancelled", "cancelled before it started"))

    @staticmethod
    def _shutting_down() -> TaskFailedError:
        # The tasks left when an executor closes (their jobs resume on restart).
        return TaskFailedError(problem("unavailable", "the service is shutting down"))

    def submit(
        self,
        kind: str,
        payload: dict[str, Any],
        *,
        task_id: str,
        on_progress: ProgressHook | None = None,
        on_start: StartHook | None = None,
        force: bool = False,
        cost_class: str | None = None,
    ) -> Future[dict[str, Any]]:
        """Queue a task (``force`` skips the queue bound: resumed work is never refused);
        :class:`QueueFullError` when ``queue_size`` tasks already wait."""
        from app.pool.classes import cost_class as classify

        cls = cost_class or classify(kind, payload, self.fast_max_s)
        task = self.task_type(task_id, kind, payload, Future(), on_progress, on_start, cls)
        self._enqueue(task, force=force)
        return task.future

    @abstractmethod
    def _enqueue(self, task: Task, *, force: bool) -> None:
        ...

    @abstractmethod
    def cancel(self, task_id: str) -> bool:
        ...

    @abstractmethod
    def pending(self) -> int:
        """Tasks waiting for a worker."""
        ...

    @abstractmethod
    def running(self) -> int:
        """Tasks a worker runs now."""
        ...

    @abstractmethod
    def healthy(self) -> bool:
        ...

    @abstractmethod
    def close(self) -> None:
        ...
