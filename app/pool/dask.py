"""Planner work on a Dask cluster (``ECOPLAN_EXECUTOR=dask://host:8786``), same failure semantics.

- A task that raises fails with its problem (the worker turns every exception into one).
- A worker process that dies has its task run once more on another worker, then fails it with
  ``worker-crashed`` (``distributed.scheduler.allowed-failures: 1``, as compose sets it: the same
  rule as the local pool's ``CRASH_RETRIES``).
- A task past ``time_limit_s`` is cancelled and its worker restarted (the nanny starts a new one);
  the task fails with ``time-limit``. A cancel sets a ``distributed.Event`` the planner polls;
  one that does not stop within ``cancel_grace_s`` gets the same restart.
- Progress and start notices travel as scheduler events (topic ``ecoplan-progress``).
- ``queue_size`` bounds tasks submitted but not yet started; more gets ``QueueFullError``.
- Cost classes map to worker resources: a fast task asks for ``fast=1``, a slow one for ``slow=1``
  (and fast tasks have the higher priority). Workers kept for fast work declare ``--resources
  fast=1``, the others ``--resources fast=1,slow=1``. While no worker declares ``slow`` or none
  ``fast`` (a cluster without these resources), tasks are sent without resource constraints, as
  before.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from app.pool import Executor, QueueFullError, Task, TaskFailedError, classes
from app.pool.classes import CLASSES, FAST
from app.problems import problem

__all__ = ["DaskExecutor", "WarmUpPlugin"]

log = logging.getLogger("ecoplan.dask")
TOPIC = "ecoplan-progress"
PROGRESS_MIN_INTERVAL_S = 0.2  # events go through the scheduler: keep them sparse
CANCEL_POLL_INTERVAL_S = 0.25
RESOURCES_CHECK_S = 2.0  # how often the workers' declared resources are looked at again
FAST_PRIORITY = 10


def _cancel_event_name(task_id: str) -> str:
    return f"ecoplan-cancel-{task_id}"


def _warm() -> None:
    # The import is the point: the numerics, and a tiny task of each kind (Numba kernels loaded);
    # then the heap frozen (app.heap), as a local worker's.
    import app.pool.preload  # noqa: F401
    from app.heap import freeze_startup_heap

    freeze_startup_heap()


class WarmUpPlugin(WorkerPlugin):
    """Warms every worker up when it joins: those there at registration and every one that starts
    later, a worker the nanny restarts after a crash or a time-limit kill included.

    The worker awaits ``setup`` before it takes tasks, so the first task finds the numerics imported
    and compiled; the import runs in a thread so that the worker's event loop keeps answering.
    """

    name = "ecoplan-warm-up"

    async def setup(self, worker: Any) -> None:
        import asyncio

        t0 = time.perf_counter()
        await asyncio.to_thread(_warm)
        log.info("Dask worker %s warmed up in %.1f s", getattr(worker, "address", "?"), time.perf_counter() - t0)


def run_on_worker(kind: str, payload: dict[str, Any], task_id: str) -> tuple[bool, dict[str, Any]]:
    """The function Dask runs: one task, with progress events and a pollable cancel flag."""
    from distributed import Event, get_worker

    from app.pool.tasks import run_task_safely

    _warm()  # normally done by the plugin; a worker without it warms up here, before the clock starts
    worker = get_worker()
    # The time limit runs from this event: it measures the planner, not imports or compilation.
    worker.log_event(TOPIC, {"task_id": task_id, "event": "start"})
    flag = Event(_cancel_event_name(task_id))  # type: ignore[no-untyped-call]
    last = {"progress": 0.0, "cancel": 0.0, "cancelled": 0.0}

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last["progress"] >= PROGRESS_MIN_INTERVAL_S or fraction >= 1.0:
            last["progress"] = now
            worker.log_event(TOPIC, {"task_id": task_id, "event": "progress", "progress": float(fraction)})

    def cancel() -> bool:
        now = time.monotonic()
        if last["cancelled"]:
            return True
        if now - last["cancel"] >= CANCEL_POLL_INTERVAL_S:
            last["cancel"] = now
            if flag.is_set():  # type: ignore[no-untyped-call]
                last["cancelled"] = 1.0
        return bool(last["cancelled"])

    return run_task_safely(kind, payload, progress, cancel)


@dataclass(eq=False)
class _Entry(Task):
    dfut: Any = None


def _has_class_resources(workers: dict[str, Any]) -> bool:
    """Whether the cluster's workers declare the cost-class resources: some worker takes slow work
    and some fast work (else a class would never run)."""
    declared = [info.get("resources") or {} for info in workers.values()]
    return all(any(cls in res for res in declared) for cls in CLASSES)


class DaskExecutor(Executor):
    """Sends tasks to the Dask scheduler at ``address`` (``tcp://host:port``)."""

    task_type = _Entry

    def __init__(self, address: str, *, queue_size: int = 64, time_limit_s: float = 600.0,
                 cancel_grace_s: float = 2.0, fast_max_s: float = 0.25) -> None:
        super().__init__(queue_size=queue_size, time_limit_s=time_limit_s, cancel_grace_s=cancel_grace_s,
                         fast_max_s=fast_max_s)
        self.address = address
        self.client: Any = None
        self._entries: dict[str, _Entry] = {}
        self._watchdog: threading.Thread | None = None
        self.class_resources = False  # the workers declare fast/slow resources (checked every few s)
        self._resources_checked = 0.0

    def start(self) -> None:
        from distributed import Client

        classes.warm_up()  # here, not on the event loop at the first request
        self.client = Client(self.address, timeout=30, set_as_default=False)  # type: ignore[no-untyped-call]
        self.client.subscribe_topic(TOPIC, self._on_event)
        try:
            # Every worker, present and future (restarted), imports and compiles the numerics before
            # its first task (registering waits for the workers there now).
            self.client.register_plugin(WarmUpPlugin(), name=WarmUpPlugin.name)
        except Exception:  # a worker that cannot warm up fails its first task visibly instead
            log.warning("warming up the Dask workers failed", exc_info=True)
        if not self.check_resources():
            log.info("the Dask workers declare no fast/slow resources: tasks are sent without cost classes")
        self._watchdog = threading.Thread(target=self._watch, name="ecoplan-dask-watchdog", daemon=True)
        self._watchdog.start()

    def close(self) -> None:
        self._stop.set()
        if self._watchdog is not None:
            self._watchdog.join(timeout=5)
        with self._lock:
            entries = list(self._entries.values())
            self._entries.clear()
        for e in entries:
            e.settle(self._shutting_down())
        if self.client is not None:
            try:
                if entries:
                    self.client.cancel([e.dfut for e in entries])
                self.client.close(timeout=10)
            except Exception:
                log.warning("closing the Dask client failed", exc_info=True)

    def _enqueue(self, task: Task, *, force: bool) -> None:
        assert isinstance(task, _Entry)
        with self._lock:
            if not force and self._waiting() >= self.queue_size:
                raise QueueFullError(max(1, min(60, self._waiting() // 2)))
            extra: dict[str, Any] = {}
            if self.class_resources and task.cost_class in CLASSES:
                extra["resources"] = {task.cost_class: 1}
                extra["priority"] = FAST_PRIORITY if task.cost_class == FAST else 0
            task.dfut = self.client.submit(run_on_worker, task.kind, task.payload, task.task_id,
                                           key=f"ecoplan-{task.task_id}", pure=False, **extra)
            self._entries[task.task_id] = task
        task.dfut.add_done_callback(lambda d, e=task: self._done(e))

    def check_resources(self) -> bool:
        """Look at the workers' declared resources again; returns :attr:`class_resources`."""
        try:
            self.class_resources = _has_class_resources(self.client.scheduler_info()["workers"])
        except Exception:
            log.warning("could not read the Dask workers' resources", exc_info=True)
        self._resources_checked = time.monotonic()
        return self.class_resources

    def cancel(self, task_id: str) -> bool:
        from distributed import Event

        with self._lock:
            entry = self._entries.get(task_id)
        if entry is None:
            return False
        if entry.started_at is None:
            self.client.cancel(entry.dfut)
            self._settle(entry, self._cancelled_before_start())
            return True
        Event(_cancel_event_name(task_id), client=self.client).set()  # type: ignore[no-untyped-call]
        entry.cancel_at = time.monotonic()
        return True

    def pending(self) -> int:
        with self._lock:
            return self._waiting()

    def running(self) -> int:
        with self._lock:
            return sum(1 for e in self._entries.values() if e.started_at is not None)

    def healthy(self) -> bool:
        return self.client is not None and self.client.status == "running" and not self._stop.is_set()

    # --- internals ---------------------------------------------------------------------------

    def _waiting(self) -> int:
        return sum(1 for e in self._entries.values() if e.started_at is None)

    def _on_event(self, event: tuple[float, dict[str, Any]]) -> None:
        msg = event[1]
        with self._lock:
            entry = self._entries.get(str(msg.get("task_id")))
        if entry is None:
            return
        if msg.get("event") == "start":
            if entry.started_at is None:
                entry.started_at = time.monotonic()
                if entry.on_start is not None:
                    entry.on_start(entry.task_id)
        elif msg.get("event") == "progress" and entry.on_progress is not None:
            entry.on_progress(entry.task_id, float(msg.get("progress", 0.0)))

    def _settle(self, entry: _Entry, outcome: dict[str, Any] | TaskFailedError) -> None:
        with self._lock:
            self._entries.pop(entry.task_id, None)
        if entry.future.done():
            return
        entry.settle(outcome)
        try:
            from distributed import Event

            Event(_cancel_event_name(entry.task_id), client=self.client).clear()  # type: ignore[no-untyped-call]
        except Exception:
            pass

    def _done(self, entry: _Entry) -> None:
        from distributed.scheduler import KilledWorker

        d = entry.dfut
        if entry.future.done():
            return
        if d.status == "finished":
            ok, body = d.result()
            self._settle(entry, body if ok else TaskFailedError(body))
            return
        if d.status == "cancelled":
            self._settle(entry, TaskFailedError(problem("planner-cancelled", "the Dask task was cancelled")))
            return
        exc = d.exception()
        # No exception text in the problem (a 5xx body): it names workers and hosts; the log has it.
        if isinstance(exc, KilledWorker):
            log.warning("Dask task %s: its worker died: %s", entry.task_id, exc)
            self._settle(entry, TaskFailedError(problem(
                "worker-crashed", "the Dask workers running this task died (distributed.scheduler.allowed-failures "
                "says how often it is run again first; 1 is recommended)")))
        else:
            log.error("Dask task %s failed", entry.task_id, exc_info=exc)
            self._settle(entry, TaskFailedError(problem("internal", "the Dask task failed; the server log has the "
                                                        "details")))

    def _restart_worker_of(self, entry: _Entry) -> None:
        """Cancel the task and restart the worker running it (its thread cannot be stopped otherwise)."""
        try:
            processing = self.client.processing()
            key = entry.dfut.key
            workers = [w for w, keys in processing.items() if key in keys]
            self.client.cancel(entry.dfut)
            if workers:
                self.client.restart_workers(workers, raise_for_error=False)
                self.restarts += 1
        except Exception:
            log.warning("could not restart the Dask worker of %s", entry.task_id, exc_info=True)

    def _watch(self) -> None:
        while not self._stop.wait(0.1):
            now = time.monotonic()
            if now - self._resources_checked > RESOURCES_CHECK_S:
                self.check_resources()
            with self._lock:
                entries = list(self._entries.values())
            for e in entries:
                if e.started_at is None or e.future.done():
                    continue
                if now - e.started_at > self.time_limit_s:
                    self._settle(e, self._time_limit_failure())
                    self._restart_worker_of(e)
                elif e.cancel_at is not None and now - e.cancel_at > self.cancel_grace_s:
                    self._settle(e, self._cancel_grace_failure("its Dask worker was restarted"))
                    self._restart_worker_of(e)
