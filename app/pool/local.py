"""Local worker processes: a fixed number of long-lived processes fed by one dispatcher thread.

Unlike ``concurrent.futures.ProcessPoolExecutor`` (one dead worker breaks the whole pool), each
worker here is watched on its own: a worker that dies (``os._exit``, SIGKILL, a segfault) has its
task run once more on another worker (:data:`CRASH_RETRIES`: a worker killed from outside, by the
OOM killer or an operator, costs no request; planning is deterministic, so a rerun gives the same
plan) and, dying again, fails it with a ``worker-crashed`` problem; one running past the time
limit is killed and its task fails with ``time-limit``; either way a fresh worker takes its place. Progress and the
cancel flag cross the process boundary through the worker's pipe and a shared integer.

Two queues, one per cost class (:mod:`app.pool.classes`). The first ``fast_workers`` workers take
fast work only (with ``fast_workers_take_slow``, slow work too when no fast work waits); the others
take the oldest waiting task of either class. Every worker runs each planner family's ``warm_up``
before its first task (:mod:`app.pool.preload`) and reports how that went in its ``ready`` message
(:meth:`LocalPool.warm_states`). A worker runs slow tasks on a thread of lowered OS priority
(``slow_nice``, ``ECOPLAN_SLOW_NICE``), so that on a small machine a DP or MPC run takes the CPU
the fast class, the event loop and the clients leave, not a share of it.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.heap import freeze_startup_heap
from app.pool import Executor, QueueFullError, Task, TaskFailedError, classes
from app.pool.classes import FAST, SLOW
from app.problems import problem

__all__ = ["LocalPool"]

log = logging.getLogger("ecoplan.pool")
PROGRESS_MIN_INTERVAL_S = 0.05  # do not flood the pipe: planners may report every stage
RESPAWN_BACKOFF_S = 1.0
CRASH_RETRIES = 1  # a task whose worker died is run this many times more before it fails


class _LowPriorityRunner:
    """Runs slow-class tasks on a thread of the worker whose OS priority is lowered by ``nice``
    (Linux keeps a nice value per thread), so that on a machine with few cores the slow class's CPU
    yields to the fast class, the server's event loop and the clients (issue 14: the analytical p99
    while DP and MPC run). Only this thread is lowered: a fast task on the same worker runs at the
    worker's own priority (an unprivileged process cannot raise a priority again once lowered).
    Without per-thread nice values (not Linux) slow tasks run at the worker's priority."""

    def __init__(self, nice: int) -> None:
        self.nice = nice
        self._jobs: queue.SimpleQueue[Callable[[], tuple[bool, dict[str, Any]]]] = queue.SimpleQueue()
        self._done: queue.SimpleQueue[tuple[bool, dict[str, Any]]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    def run(self, fn: Callable[[], tuple[bool, dict[str, Any]]]) -> tuple[bool, dict[str, Any]]:
        """``fn()`` on the low-priority thread (started on first use); the caller waits for it."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="ecoplan-slow", daemon=True)
            self._thread.start()
        self._jobs.put(fn)
        return self._done.get()

    def _loop(self) -> None:
        if sys.platform.startswith("linux"):
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + self.nice))
            except OSError as exc:  # a sandbox may refuse it: the task still runs
                log.warning("could not lower the slow tasks' priority: %s", exc)
        while True:
            fn = self._jobs.get()
            try:
                out = fn()
            except BaseException as exc:  # the worker's loop waits for an answer: always give one
                out = (False, problem("planner-failed", f"the planner stopped: {type(exc).__name__}"))
            self._done.put(out)


def _worker_main(conn: mpc.Connection, cancel_seq: Any, slow_nice: int = 0, freeze_heap: bool = True) -> None:
    """A worker's loop: receive ``("run", seq, kind, payload, cost_class)``, send progress and the
    outcome. Slow-class tasks run at ``slow_nice`` lower priority (:class:`_LowPriorityRunner`)."""
    # Imported in the child: a no-op under the forkserver, which ran the warm-up before forking it;
    # with another start method the warm-up runs here, before the worker says it is ready.
    from app.pool import preload
    from app.pool.tasks import run_task_safely

    low = _LowPriorityRunner(slow_nice) if slow_nice > 0 else None
    # After the warm-up: no task pays for a full pass of the collector over the numerics (app.heap).
    frozen = freeze_startup_heap() if freeze_heap else 0
    conn.send(("ready", -1, {**preload.warm_state(), "frozen_objects": frozen}))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "stop":
            return
        _, seq, kind, payload, cls = msg
        # The first report goes out PROGRESS_MIN_INTERVAL_S after the start, and none at 1.0 (the
        # outcome says it): a short task sends no progress at all, one message less per plan.
        last = [time.monotonic()]

        def progress(fraction: float, seq: int = seq, last: list[float] = last) -> None:
            now = time.monotonic()
            if now - last[0] >= PROGRESS_MIN_INTERVAL_S and fraction < 1.0:
                last[0] = now
                conn.send(("progress", seq, float(min(max(fraction, 0.0), 1.0))))

        def cancel(seq: int = seq) -> bool:
            return bool(cancel_seq.value == seq)

        def task(kind: str = kind, payload: Any = payload) -> tuple[bool, dict[str, Any]]:
            return run_task_safely(kind, payload, progress, cancel)

        ok, body = low.run(task) if low is not None and cls == SLOW else task()
        conn.send(("done" if ok else "error", seq, body))


@dataclass(eq=False)
class _Task(Task):
    seq: int = 0
    crashes: int = 0
    arrival: int = 0  # submission order: the general workers take the oldest of either class


@dataclass(eq=False)
class _Worker:
    process: Any
    conn: mpc.Connection
    cancel_seq: Any
    task: _Task | None = None
    born_at: float = field(default_factory=time.monotonic)
    ready: bool = False
    fast_only: bool = False  # one of the fast_workers
    warm: dict[str, Any] | None = None  # the warm-up state it reported when ready


class LocalPool(Executor):
    """``size`` worker processes, bounded FIFO queues (one per cost class) of ``queue_size`` waiting
    tasks in all.

    ``time_limit_s`` bounds each run; a cancelled run that has not stopped after
    ``cancel_grace_s`` is killed. Slow tasks run ``slow_nice`` steps below the workers' OS
    priority (0: at it; :class:`_LowPriorityRunner`). ``fast_workers`` of the workers take only fast tasks (tasks
    estimated at most ``fast_max_s``); with ``fast_workers_take_slow`` they take slow ones too
    while no fast task waits. With ``freeze_heap`` each worker freezes its heap after its warm-up
    (:mod:`app.heap`; its ready state says how many objects).
    """

    task_type = _Task

    def __init__(
        self,
        size: int,
        *,
        queue_size: int = 64,
        time_limit_s: float = 600.0,
        cancel_grace_s: float = 2.0,
        start_method: str = "forkserver",
        fast_workers: int = 0,
        fast_workers_take_slow: bool = False,
        fast_max_s: float = 0.25,
        slow_nice: int = 0,
        freeze_heap: bool = True,
    ) -> None:
        super().__init__(queue_size=queue_size, time_limit_s=time_limit_s, cancel_grace_s=cancel_grace_s,
                         fast_max_s=fast_max_s)
        self.size = size
        # At least one worker takes slow work, or it would never run.
        self.fast_workers = max(0, min(fast_workers, size - 1))
        self.fast_workers_take_slow = fast_workers_take_slow
        self.slow_nice = max(0, min(19, slow_nice))
        self.freeze_heap = freeze_heap
        self._ctx: Any = mp.get_context(start_method)
        if start_method == "forkserver":
            # Workers fork from a server that has the numerics imported and every family warmed up
            # (app.pool.preload): a replacement starts warm, in ms.
            self._ctx.set_forkserver_preload(["app.pool.preload"])
        self._queues: dict[str, deque[_Task]] = {FAST: deque(), SLOW: deque()}
        self._by_id: dict[str, _Task] = {}
        self._workers: list[_Worker] = []
        self._wake_r, self._wake_w = mp.Pipe(duplex=False)
        self._seq = 0
        self._arrivals = 0
        self._thread: threading.Thread | None = None

    # --- lifecycle ---------------------------------------------------------------------------

    def _spawn(self, i: int) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        cancel_seq = self._ctx.Value("q", -1, lock=False)
        proc = self._ctx.Process(target=_worker_main, args=(child, cancel_seq, self.slow_nice, self.freeze_heap),
                                 daemon=True, name="ecoplan-worker")
        proc.start()
        child.close()
        return _Worker(process=proc, conn=parent, cancel_seq=cancel_seq, fast_only=i < self.fast_workers)

    def start(self) -> None:
        """Start the workers and the dispatcher thread."""
        if self._thread is not None:
            return
        classes.warm_up()  # here, not on the event loop at the first request
        self._workers = [self._spawn(i) for i in range(self.size)]
        self._thread = threading.Thread(target=self._run, name="ecoplan-dispatcher", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the dispatcher and the workers; unfinished futures fail (their jobs resume on restart)."""
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for w in self._workers:
            with contextlib.suppress(OSError):
                w.conn.send(("stop",))
        deadline = time.monotonic() + 2
        for w in self._workers:
            w.process.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join(timeout=1)
        with self._lock:
            pending = list(self._by_id.values())
            self._by_id.clear()
            for q in self._queues.values():
                q.clear()
        for t in pending:
            t.settle(self._shutting_down())

    # --- the interface -----------------------------------------------------------------------

    def _enqueue(self, task: Task, *, force: bool) -> None:
        assert isinstance(task, _Task)
        with self._lock:
            idle = sum(1 for w in self._workers if w.task is None)
            if not force and self._waiting() - idle >= self.queue_size:
                raise QueueFullError(self._retry_after())
            self._arrivals += 1
            task.arrival = self._arrivals
            self._by_id[task.task_id] = task
            # With nothing of its class waiting and a worker idle that takes it, hand the task over
            # here: the dispatcher thread (which watches every worker's pipe for the outcome) need not
            # wake up just to pass it on.
            worker = None if self._queues[task.cost_class] or self._stop.is_set() else self._idle_worker_for(task)
            if worker is None:
                # No wake-up: every worker that takes it is busy or starting, and the dispatcher
                # assigns queued work whenever one reports (an outcome, "ready" or its death).
                self._queues[task.cost_class].append(task)
            else:
                self._hand_over(worker, task)
        if worker is not None and task.on_start is not None:
            task.on_start(task.task_id)

    def cancel(self, task_id: str) -> bool:
        """Cancel a waiting task (it fails with ``planner-cancelled``) or ask a running one to stop."""
        with self._lock:
            task = self._by_id.get(task_id)
            if task is None:
                return False
            if task.started_at is None:
                self._queues[task.cost_class].remove(task)
                del self._by_id[task_id]
                task.settle(self._cancelled_before_start())
                return True
            for w in self._workers:
                if w.task is task:
                    w.cancel_seq.value = task.seq
            task.cancel_at = time.monotonic()
        self._wake()
        return True

    def pending(self) -> int:
        with self._lock:
            return self._waiting()

    def pending_by_class(self) -> dict[str, int]:
        """Tasks waiting, per cost class."""
        with self._lock:
            return {cls: len(q) for cls, q in self._queues.items()}

    def running(self) -> int:
        with self._lock:
            return sum(1 for w in self._workers if w.task is not None)

    def healthy(self) -> bool:
        """The dispatcher runs and at least one worker has started (imported the numerics)."""
        alive = self._thread is not None and self._thread.is_alive() and not self._stop.is_set()
        return alive and any(w.ready for w in self._workers)

    def warm_states(self) -> list[dict[str, Any] | None]:
        """Per worker, the warm-up state it reported when it became ready (None: not ready yet):
        ``{"families": {name: {"ok": bool, "seconds": float, ...}}, "pid": int, "frozen_objects": int}``
        (:mod:`app.pool.preload`, :mod:`app.heap`)."""
        with self._lock:
            return [w.warm if w.ready else None for w in self._workers]

    # --- the dispatcher ----------------------------------------------------------------------

    def _waiting(self) -> int:
        return sum(len(q) for q in self._queues.values())

    def _retry_after(self) -> int:
        # A rough wait: the queue drains at one task per worker per second or so.
        return max(1, min(60, (self._waiting() + self.size) // max(1, self.size)))

    def _takes(self, w: _Worker, cls: str) -> bool:
        """Whether ``w`` may run a task of class ``cls`` now (a fast worker lends itself to slow work
        only with ``fast_workers_take_slow`` and while no fast task waits)."""
        if not w.fast_only or cls == FAST:
            return True
        return self.fast_workers_take_slow and not self._queues[FAST]

    def _idle_worker_for(self, task: _Task) -> _Worker | None:
        """An idle, ready worker that takes ``task``: a fast worker first for fast work (the others
        stay free for slow work)."""
        idle = [w for w in self._workers if w.task is None and w.ready and self._takes(w, task.cost_class)]
        idle.sort(key=lambda w: not w.fast_only)
        return idle[0] if idle else None

    def _next_for(self, w: _Worker) -> _Task | None:
        """The task ``w`` takes next (called with the lock held): a fast worker the head of the fast
        queue (then, if it lends itself, of the slow one); another worker the older head of the two."""
        heads = [q[0] for cls, q in self._queues.items() if q and self._takes(w, cls)]
        if not heads:
            return None
        if w.fast_only:
            return next((t for t in heads if t.cost_class == FAST), heads[0])
        # A task put back after its worker died keeps its arrival, so it stays at the front.
        return min(heads, key=lambda t: t.arrival)

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send_bytes(b"x")

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._step()
            except Exception:  # the dispatcher must outlive any single failure
                log.exception("dispatcher step failed")
                time.sleep(0.1)

    def _step(self) -> None:
        watch: list[Any] = [self._wake_r]
        for w in self._workers:
            watch += [w.conn, w.process.sentinel]
        ready = mpc.wait(watch, timeout=0.1)
        if self._wake_r in ready:
            while self._wake_r.poll():
                self._wake_r.recv_bytes()
        for w in list(self._workers):
            if w.conn in ready:
                self._drain(w)
        now = time.monotonic()
        for i, w in enumerate(list(self._workers)):
            t = w.task
            if not w.process.is_alive():
                self._retire(w)
                self._drain(w)  # a result sent just before exiting still counts
                code = w.process.exitcode
                if w.task is not None and w.task.cancel_at is None and w.task.crashes < CRASH_RETRIES:
                    self._retry(w, code)
                elif w.task is not None:
                    tries = f", on {w.task.crashes + 1} workers" if w.task.crashes else ""
                    self._finish(w, TaskFailedError(problem(
                        "worker-crashed", f"the worker process running this task died (exit code {code}{tries})",
                        exit_code=code)))
                self._replace(i, w, f"died with exit code {code}")
                continue
            if t is None or t.started_at is None:
                continue
            if now - t.started_at > self.time_limit_s:
                self._kill(w)
                self._finish(w, self._time_limit_failure())
                self._replace(i, w, "killed at the time limit")
            elif t.cancel_at is not None and now - t.cancel_at > self.cancel_grace_s:
                self._kill(w)
                self._finish(w, self._cancel_grace_failure("its worker was replaced"))
                self._replace(i, w, "killed after a cancel")
        self._assign()

    def _drain(self, w: _Worker) -> None:
        while True:
            try:
                if not w.conn.poll():
                    return
                msg = w.conn.recv()
            except (EOFError, OSError):
                return
            if msg[0] == "ready":
                with self._lock:
                    w.warm = msg[2] if len(msg) > 2 else None
                    w.ready = True
                continue
            t = w.task
            if t is None or msg[1] != t.seq:
                continue  # a late message of a task already settled
            if msg[0] == "progress":
                if t.on_progress is not None:
                    t.on_progress(t.task_id, msg[2])
            elif msg[0] == "done":
                self._finish(w, msg[2])
            elif msg[0] == "error":
                self._finish(w, TaskFailedError(msg[2]))

    def _finish(self, w: _Worker, outcome: dict[str, Any] | TaskFailedError) -> None:
        t = w.task
        if t is None:
            return
        with self._lock:
            w.task = None
            self._by_id.pop(t.task_id, None)
        t.settle(outcome)

    def _retry(self, w: _Worker, code: int | None) -> None:
        """Put the task of a worker that died back at the head of its queue (once: see CRASH_RETRIES)."""
        with self._lock:
            t = w.task
            w.task = None
            if t is None or t.future.done():
                return
            t.crashes += 1
            t.started_at = None
            self._queues[t.cost_class].appendleft(t)
        log.warning("the worker running task %s died (exit code %s); running it again", t.task_id, code)

    def _retire(self, w: _Worker) -> None:
        # From now on ``submit`` hands nothing to this worker (it is about to be replaced).
        with self._lock:
            w.ready = False

    def _kill(self, w: _Worker) -> None:
        self._retire(w)
        try:
            w.process.kill()
            w.process.join(timeout=2)
        except (OSError, ValueError):
            pass

    def _replace(self, i: int, w: _Worker, why: str) -> None:
        log.warning("worker pid %s %s; starting a replacement", w.process.pid, why)
        with contextlib.suppress(OSError):
            w.conn.close()
        self.restarts += 1
        if time.monotonic() - w.born_at < RESPAWN_BACKOFF_S:
            # A worker that dies right after starting would otherwise be restarted in a tight loop.
            self._stop.wait(RESPAWN_BACKOFF_S)
        if not self._stop.is_set():
            self._workers[i] = self._spawn(i)

    def _assign(self) -> None:
        for w in self._workers:
            if w.task is not None or not w.ready or not w.process.is_alive():
                continue  # a worker still starting up gets work once it says it is ready
            with self._lock:
                if w.task is not None or not w.ready:
                    continue  # ``submit`` handed it a task since the check above
                t = self._next_for(w)
                if t is None:
                    continue
                self._queues[t.cost_class].popleft()
                self._hand_over(w, t)
            if t.on_start is not None:
                t.on_start(t.task_id)

    def _hand_over(self, w: _Worker, t: _Task) -> None:
        """Start ``t`` on the idle worker ``w`` (called with the lock held, so sends never interleave)."""
        assert w.task is None, "a worker runs one task at a time"
        self._seq += 1
        t.seq = self._seq
        t.started_at = time.monotonic()
        w.task = t
        # A dead worker's OSError is left to the next dispatcher step, which fails the task.
        with contextlib.suppress(OSError):
            w.conn.send(("run", t.seq, t.kind, t.payload, t.cost_class))


def default_size() -> int:
    """One worker per core."""
    return os.cpu_count() or 1

