"""The job layer: persisted jobs on top of an executor (local pool or Dask).

- ``POST /v1/plans`` runs a task and waits up to ``sync_timeout_s``; past it, the running task
  becomes a job (persisted as ``running``) and the answer points to it.
- Every request is checked before anything is queued (schema, conversion to a planning problem,
  planner and options, and its estimated cost against the operator limits:
  :mod:`app.convert.limits`); ``POST /v1/jobs`` does so before it answers, persists the job
  (``queued``), then queues its task(s). The estimate travels in the task payload's ``cost``.
  An accepted job always ends (``succeeded``, ``failed`` or ``cancelled``): a result that cannot be
  stored fails its job with the reason, a write the database does not take (an outage) is retried
  until it does, and a job whose run stops here for any reason stops being renewed, so its lease
  lapses and it is taken again (by this server or another) without a restart.
- A batch runs at most :meth:`JobManager.batch_window` items at a time and feeds the next as one
  ends, so a batch larger than the queue still runs; each item's outcome is stored as it finishes
  and a resumed batch runs only the items without one.
- A full queue refuses new work with ``429`` and ``Retry-After`` before anything is stored.
- The event loop never waits for the database: every store call runs on a small thread pool of
  its own (:meth:`JobManager.db`), and results travel as the JSON bytes the worker encoded.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import hashlib
import json
import logging
import queue
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import orjson

from app.convert.limits import Limits, RequestCost, check_batch, request_cost
from app.inline import body_is_small
from app.metrics import Metrics
from app.pool import Executor, QueueFullError, TaskFailedError
from app.pool.tasks import ENCODED, decode, encode, register_planner_modules
from app.problems import ApiProblem, problem, problem_from_exception
from app.settings import Settings
from app.store.errors import is_too_big, is_transient
from app.store.jobs import FINISHED, JobStore, JobView
from solvers.errors import UnknownPlannerError
from solvers.plan import Planner

__all__ = ["JobManager", "legacy_request_hash", "request_hash", "worker_limits"]

log = logging.getLogger("ecoplan.jobs")
T = TypeVar("T")
RETENTION_CHECK_S = 3600.0
DB_THREADS = 4
CHECK_THREADS = 2  # threads validating job requests (a conversion can take seconds; they never hold the DB's)
RETRY_FIRST_S = 0.2
RETRY_MAX_S = 5.0
PERMANENT_TRIES = 3  # a write refused for a reason other than an outage is tried this often


def request_hash(body: Any) -> str:
    """SHA-256 of the canonical JSON of a (validated, defaults filled) request: keys sorted, compact.

    orjson: a multi-megabyte batch takes ~15 ms, where ``json.dumps(sort_keys=True)`` took ~400 ms
    in one C call that holds the GIL (and so the event loop) throughout.
    """
    return hashlib.sha256(orjson.dumps(body, option=orjson.OPT_SORT_KEYS)).hexdigest()


def legacy_request_hash(body: Any) -> str:
    """The hash jobs stored before :func:`request_hash` used orjson (their idempotency keys still match)."""
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def worker_limits(settings: Settings) -> dict[str, Any]:
    """The operator limits a request is checked against (``app.convert.Limits``, the task payload's
    ``limits``): route points and length, profile points, a run's memory and seconds, a batch's seconds."""
    return {"max_route_points": settings.max_route_points, "max_route_length_m": settings.max_route_length_m,
            "max_output_nodes": settings.max_output_nodes, "max_memory_mb": settings.max_memory_mb,
            "max_work_seconds": settings.max_work_seconds, "max_batch_work_seconds": settings.max_batch_work_seconds}


class _DaemonThreads:
    """A few daemon threads working a queue: for work that may not end soon (checking a request whose
    conversion takes minutes), so that it never keeps the process from stopping, as the non-daemon
    threads of a ``ThreadPoolExecutor`` would (they are joined at exit)."""

    def __init__(self, n: int, name: str) -> None:
        self._jobs: queue.SimpleQueue[tuple[Future[Any], Callable[[], Any]] | None] = queue.SimpleQueue()
        self._threads = [threading.Thread(target=self._work, name=f"{name}-{i}", daemon=True) for i in range(n)]
        for t in self._threads:
            t.start()

    def _work(self) -> None:
        while (item := self._jobs.get()) is not None:
            fut, fn = item
            if fut.set_running_or_notify_cancel():
                try:
                    fut.set_result(fn())
                except BaseException as exc:  # handed to the waiting coroutine
                    fut.set_exception(exc)

    def submit(self, fn: Callable[..., T], /, *args: Any) -> Future[T]:
        fut: Future[T] = Future()
        self._jobs.put((fut, functools.partial(fn, *args)))
        return fut

    def shutdown(self) -> None:
        for _ in self._threads:
            self._jobs.put(None)


@dataclass(eq=False)
class _Run:
    """One job this server is working on now (its lease is renewed while this exists)."""

    job_id: str
    kind: str
    planner: str | None
    n: int = 1
    items: list[dict[str, Any]] = field(default_factory=list)
    tasks: set[str] = field(default_factory=set)  # executor task ids in flight
    stopped: bool = False
    task: asyncio.Task[None] | None = None


class JobManager:
    """Owns the running tasks of this process and their persisted jobs."""

    def __init__(self, *, store: JobStore, executor: Executor, settings: Settings, metrics: Metrics) -> None:
        self.store = store
        self.executor = executor
        self.settings = settings
        self.metrics = metrics
        self.owner = settings.resolved_instance_id
        self._progress: dict[str, float] = {}
        self._started: dict[str, float] = {}
        self._sync: set[str] = set()  # ids of the synchronous tasks in flight
        self._marked: set[str] = set()  # jobs marked running by this server
        self._runs: dict[str, _Run] = {}  # job id -> its run here
        self._runners: set[asyncio.Task[Any]] = set()
        self._loops: list[asyncio.Task[None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._db = ThreadPoolExecutor(max_workers=DB_THREADS, thread_name_prefix="ecoplan-db")
        self._checks = _DaemonThreads(CHECK_THREADS, "ecoplan-check")
        self._stopping = False
        self.planner_labels = self._planner_labels()

    # --- lifecycle ----------------------------------------------------------------------------

    async def start(self) -> int:
        """Resume unfinished jobs (oldest first) and start the retention janitor and the lease
        keeper; returns how many jobs were resumed.

        Resumed are this server's own jobs (its previous life: same instance id) and jobs whose
        lease has lapsed or that have none; each is claimed atomically, so of several servers
        starting at once, each job goes to exactly one.
        """
        self._loop = asyncio.get_running_loop()
        await self.db(self.store.purge_finished, older_than_s=self.settings.retention_s)
        resumed = 0
        for view in await self.db(self.store.claimable, own=self.owner):
            resumed += await self._take(view, own=True)
        self._loops = [asyncio.create_task(self._retention_loop()), asyncio.create_task(self._lease_loop())]
        return resumed

    async def stop(self) -> None:
        self._stopping = True
        for t in [*self._runners, *self._loops]:
            t.cancel()
        for t in [*self._runners, *self._loops]:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        # An orderly stop hands the unfinished jobs over at once instead of after a lease.
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.db(self.store.release_leases, owner=self.owner),
                                   timeout=self.settings.database_timeout_s)
        self._db.shutdown(wait=False, cancel_futures=True)
        self._checks.shutdown()

    async def db(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
        """Run a store call on the database threads (never on the event loop)."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._db, functools.partial(fn, *args, **kwargs))

    async def _take(self, view: JobView, *, own: bool) -> bool:
        """Claim an unfinished job for this server and run it; False if another server was first."""
        if view.id in self._runs:
            return False  # running here already (its lease lapsed only because a renewal was late)
        if not await self.db(self.store.claim, job_id=view.id, owner=self.owner, lease_s=self.settings.job_lease_s,
                             own=own):
            return False
        request = await self.db(self.store.request_of, job_id=view.id)
        done = await self.db(self.store.item_outcomes, job_id=view.id) if view.kind == "batch" else {}
        log.info("resuming job %s (was %s, owner %s; %d items stored)", view.id, view.status, view.owner, len(done))
        self._marked.discard(view.id)
        self._launch(view.id, view.kind, view.planner, request, items=view.items, done=done)
        return True

    async def _lease_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.job_lease_s / 3)
            try:
                await self.keep_leases()
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                log.warning("lease renewal failed (%s); retrying at the next tick", type(exc).__name__,
                            exc_info=not is_transient(exc))

    async def keep_leases(self) -> None:
        """Renew the leases of the jobs running here, drop those lost, take over lapsed ones.

        Only jobs with a live run here are renewed: a job whose run ended without a final write
        (the database refused it past every retry) lapses and is taken again. The live progress of
        single-plan jobs is stored too, for the other servers to show. A job is lost when it
        finished elsewhere (cancelled through another server) or another server took it over (this
        one could not renew in time): its run stops and writes nothing more (every write names
        this server as the owner).
        """
        ids = list(self._runs)
        await self.db(self.store.renew_leases, owner=self.owner, lease_s=self.settings.job_lease_s, job_ids=ids)
        if ids:
            held = await self.db(self.store.held, owner=self.owner, job_ids=ids)
            for job_id in [j for j in ids if j not in held]:
                run = self._runs.get(job_id)
                if run is not None:
                    log.warning("job %s is no longer this server's (%s); stopping its tasks", job_id, self.owner)
                    self._stop_run(run)
        for job_id in list(self._runs):
            if job_id in self._progress:
                await self.db(self.store.update, job_id=job_id, owner=self.owner, progress=self._progress[job_id])
        for view in await self.db(self.store.claimable):
            await self._take(view, own=False)

    async def _retention_loop(self) -> None:
        while True:
            await asyncio.sleep(RETENTION_CHECK_S)
            try:
                n = await self.db(self.store.purge_finished, older_than_s=self.settings.retention_s)
                if n:
                    log.info("deleted %d finished jobs past retention", n)
            except asyncio.CancelledError:
                raise
            except Exception:
                log.warning("retention check failed", exc_info=True)

    # --- helpers ------------------------------------------------------------------------------

    def _planner_labels(self) -> frozenset[str]:
        from solvers import available_planners

        return frozenset([*available_planners(), *self.settings.planner_module_map, "compare", "-"])

    def payload(self, request_json: Any, *, encode: bool = False, cost: RequestCost | None = None) -> dict[str, Any]:
        """What a worker gets: the request, the operator limits, the extra planner modules and, when it
        was estimated here, the request's ``cost`` (:meth:`RequestCost.as_payload`: seconds, memory
        bytes, work, output nodes; what a pool may schedule by, and the sign that the request was checked
        against these limits, so that its worker does not estimate it again)."""
        out = {
            "encode": encode,
            "request": request_json,
            "limits": worker_limits(self.settings),
            "planner_modules": self.settings.planner_module_map,
        }
        if cost is not None:
            out["cost"] = cost.as_payload()
        return out

    def batch_window(self) -> int:
        """Items of one batch in the executor at a time: enough to keep every worker busy, never more
        than the queue holds (so the room a batch waits for can come free)."""
        return max(1, min(self.settings.queue_size, 2 * self.settings.workers))

    def _queue_full(self, retry_after_s: int) -> ApiProblem:
        return ApiProblem.of(
            "queue-full", f"{self.executor.pending()} tasks are waiting; retry after {retry_after_s} s",
            headers={"Retry-After": str(retry_after_s)}, retry_after_s=retry_after_s,
        )

    def _check_capacity(self, n: int) -> None:
        waiting = self.executor.pending()
        if waiting + n > self.settings.queue_size + max(0, self.settings.workers - self.executor.running()):
            retry = max(1, min(60, (waiting + n) // max(1, self.settings.workers)))
            raise self._queue_full(retry)

    def _on_progress(self, task_id: str, fraction: float) -> None:
        self._progress[task_id] = fraction  # called from the executor's thread; a dict store is atomic

    def _on_start(self, task_id: str) -> None:
        self._started[task_id] = time.monotonic()
        if task_id in self._sync:
            return  # a synchronous task has no row (one is made, already running, only past the timeout)
        job_id = task_id.split("#", 1)[0]
        if job_id in self._marked:
            return
        self._marked.add(job_id)
        # From the executor's thread straight to a database thread: the loop is not involved.
        with contextlib.suppress(RuntimeError):  # shutting down
            self._db.submit(self._mark_running, job_id)

    def _mark_running(self, job_id: str) -> None:
        try:
            self.store.mark_running(job_id=job_id, owner=self.owner)
        except Exception as exc:
            self._marked.discard(job_id)  # the next item's start tries again
            log.warning("could not mark job %s running (%s)", job_id, type(exc).__name__)

    def _label(self, planner: str | None) -> str:
        # Labels come from an allow-list: a typo in a request must not become a new series.
        name = planner or "-"
        return name if name in self.planner_labels else "other"

    def _forget(self, task_id: str) -> None:
        """Drop what is kept of a task that ended without an outcome to observe (cancelled, abandoned)."""
        self._started.pop(task_id, None)
        self._progress.pop(task_id, None)

    def _observe(self, task_id: str, planner: str | None, outcome: str) -> None:
        t0 = self._started.pop(task_id, None)
        self._progress.pop(task_id, None)
        if t0 is not None:
            self.metrics.planner_duration.observe(time.monotonic() - t0, self._label(planner), outcome)

    def _submit(self, kind: str, request_json: Any, task_id: str, *, force: bool,
                encode: bool = False, cost: RequestCost | None = None) -> Future[dict[str, Any]]:
        try:
            return self.executor.submit(kind, self.payload(request_json, encode=encode, cost=cost), task_id=task_id,
                                        on_progress=self._on_progress, on_start=self._on_start, force=force)
        except QueueFullError as exc:
            raise self._queue_full(exc.retry_after_s) from None

    def progress(self, row: Any) -> float:
        """Live progress of a job this process runs, else the stored value (0..1)."""
        if row.status == "succeeded":
            return 1.0
        if row.kind != "batch":
            return float(self._progress.get(row.id, row.progress))
        run = self._runs.get(row.id)
        items = run.items if run is not None else (row.items or [])
        if not items or row.status != "running":
            return float(row.progress)
        # Finished items count whole; running ones by what their planner reported.
        total = sum(1.0 if it.get("status") in ("succeeded", "failed") else self._progress.get(f"{row.id}#{i}", 0.0)
                    for i, it in enumerate(items))
        return min(1.0, total / len(items))

    # --- validation before a job is accepted -----------------------------------------------------

    def limits(self) -> Limits:
        """The operator limits of this server's settings."""
        return Limits(**worker_limits(self.settings))

    def _planner_of(self, name: str) -> Planner:
        """The planner named ``name`` from the one registry, the deployment's modules registered into it
        (as a worker does: the same planner, the same problem when it cannot be loaded)."""
        from solvers.planners import REGISTRY, get_planner

        failed = register_planner_modules(self.settings.planner_module_map)
        if name in failed and name not in REGISTRY:
            raise UnknownPlannerError(f"planner {name!r}: {failed[name]}", valid=list(REGISTRY), loc=("planner",))
        return get_planner(name)

    def check_request(self, kind: str, req: Any) -> RequestCost:
        """The cost of a ``plan``, ``compare`` or ``simulate`` request model, or the problem a worker
        would answer for it, before any work: conversion to a planning problem (with the size
        limits, the returned profile's included), the planner and its options (the planner's
        ``estimate`` validates them like ``plan``), and the estimate against the operator limits
        (:func:`app.convert.limits.request_cost`)."""
        from app.convert import problem_from_request

        limits = self.limits()
        prob = problem_from_request(req, limits)
        return request_cost(kind, req, prob, limits, self._planner_of)

    def warm_checks(self) -> None:
        """Check a tiny plan for every registered planner once, ignoring the outcome: the imports
        and first-call caches of :meth:`check_request` are then paid at start-up, not by the first
        user of each planner."""
        from app.schemas.plan import PlanRequest
        from solvers.planners import REGISTRY

        route = {"segments": [{"length_m": 300, "speed_limit_kmh": 40}]}
        for name in list(REGISTRY):
            with contextlib.suppress(Exception):  # a planner that cannot check fails its own requests
                req = PlanRequest.model_validate({"vehicle": "compact-ev", "route": route, "planner": name})
                self.check_request("plan", req)

    def check_plan(self, req: Any) -> RequestCost:
        """:meth:`check_request` of a PlanRequest."""
        return self.check_request("plan", req)

    def validate_job(self, body: Any) -> tuple[dict[str, Any], str, list[RequestCost]]:
        """The request as JSON, its hash and each plan's cost, after :meth:`check_plan` on each plan of
        it (and, for a batch, the sum of their seconds against ``max_batch_work_seconds``); one problem
        naming every invalid request otherwise (locations under ``body.requests.<i>`` for a batch)."""
        reqs = body.requests if hasattr(body, "requests") else [body]
        batch = hasattr(body, "requests")
        found: list[tuple[int, dict[str, Any]]] = []
        costs: list[RequestCost] = []
        for i, req in enumerate(reqs):
            try:
                costs.append(self.check_plan(req))
            except Exception as exc:  # every error becomes the problem a worker would have answered
                found.append((i, problem_from_exception(exc)))
        if found:
            raise ApiProblem(self._validation_problem(found, batch, len(reqs)))
        if batch:
            check_batch(costs, self.limits())
        data = body.model_dump(mode="json")
        return data, request_hash(data), costs

    @staticmethod
    def _validation_problem(found: list[tuple[int, dict[str, Any]]], batch: bool, n: int) -> dict[str, Any]:
        if not batch:
            return found[0][1]

        def under(i: int, loc: list[Any]) -> list[Any]:
            rest = loc[1:] if loc[:1] == ["body"] else loc
            return ["body", "requests", i, *rest]

        errors = [(under(i, e["loc"]), e["msg"]) for i, p in found
                  for e in (p.get("errors") or [{"loc": ["body"], "msg": p.get("detail", "")}])]
        if len(found) == 1:
            i, p = found[0]
            out = dict(p)
            out["errors"] = [{"loc": loc, "msg": msg} for loc, msg in errors]
            out["detail"] = f"request {i} of the batch: {p.get('detail', '')}"
            return out
        first = ", ".join(str(i) for i, _ in found[:10])
        return problem("validation", f"{len(found)} of the {n} requests are invalid (requests {first}"
                       f"{', ...' if len(found) > 10 else ''}); nothing was queued", errors=errors)

    # --- synchronous work (plans, compare, simulate) -------------------------------------------

    async def run_now(self, kind: str, request_json: Any, *, tenant: str, planner: str | None,
                      keep_as_job: bool, request: Any = None, job_kind: str = "plan") -> bytes:
        """Run a task and wait up to ``sync_timeout_s``; past it, 504 pointing to the job it becomes.

        With ``request`` (the validated request model), it is checked first (:meth:`check_request`,
        on the check threads): an invalid or too costly request is answered without queueing
        anything. Returns the result as JSON bytes (serialised in the worker). Without
        ``keep_as_job`` (simulate: bounded, cheap work), a timeout cancels the task instead.
        """
        cost = None
        if request is not None and body_is_small():
            # A small request's check (conversion and estimate: 0.1-1 ms) on the loop: the hop to a
            # check thread cost as much, and under load its GIL hand-offs more (16 clients of fast
            # plans: p99 82-102 -> 58-70 ms with the 1 ms switch interval of `ecoplan serve`).
            cost = self.check_request(kind, request)
        elif request is not None:
            cost = await asyncio.wrap_future(self._checks.submit(self.check_request, kind, request))
        task_id = str(uuid.uuid4())
        self._sync.add(task_id)
        try:
            fut = self._submit(kind, request_json, task_id, force=False, encode=True, cost=cost)
        except BaseException:
            self._sync.discard(task_id)
            raise
        wrapped = asyncio.wrap_future(fut)
        try:
            result = await asyncio.wait_for(asyncio.shield(wrapped), timeout=self.settings.sync_timeout_s)
        except TimeoutError:
            self._sync.discard(task_id)
            if not keep_as_job:
                self.executor.cancel(task_id)
                self._forget(task_id)
                raise ApiProblem.of(
                    "timeout-cancelled", f"not done within sync_timeout_s={self.settings.sync_timeout_s:g} s, so it "
                    "was cancelled (it does not continue as a job)") from None
            try:
                row, _ = await self.db(
                    self.store.create, tenant=tenant, kind=job_kind, planner=planner, request=request_json,
                    request_hash=request_hash(request_json), status="running", job_id=task_id, owner=self.owner,
                    lease_s=self.settings.job_lease_s)
            except BaseException:
                self.executor.cancel(task_id)  # no row to report it in: nobody could read its result
                self._forget(task_id)
                raise
            self._marked.add(task_id)
            run = _Run(task_id, job_kind, planner, tasks={task_id})
            self._start_run(run, self._settle_plan(run, wrapped))
            raise ApiProblem.of(
                "sync-timeout",
                f"the plan is not done after sync_timeout_s={self.settings.sync_timeout_s:g} s; it continues as job "
                f"{row.id}: poll /v1/jobs/{row.id}",
                headers={"Location": f"/v1/jobs/{row.id}"},
                job_id=row.id, job_url=f"/v1/jobs/{row.id}",
            ) from None
        except TaskFailedError as exc:
            self._sync.discard(task_id)
            self._observe(task_id, planner, "failed")
            raise ApiProblem(exc.problem) from None
        except asyncio.CancelledError:
            # The client went away: nothing will read this result.
            self._sync.discard(task_id)
            self.executor.cancel(task_id)
            self._forget(task_id)
            raise
        self._sync.discard(task_id)
        self._observe(task_id, planner, "succeeded")
        data = result.get(ENCODED)
        return data if isinstance(data, bytes) else encode(decode(result))

    # --- jobs ---------------------------------------------------------------------------------

    async def create_job(self, *, tenant: str, body: Any, idempotency_key: str | None) -> tuple[Any, bool]:
        """Validate, persist and queue a job (a PlanRequest or a BatchRequest model); returns the
        row and whether it is new. Nothing is stored for a request that would fail validation."""
        batch = hasattr(body, "requests")
        # Conversion and hashing take milliseconds (a batch: a hundred times that; a pathological trace
        # far longer): on threads of their own, never on the loop or the database's threads.
        data, digest, costs = await asyncio.wrap_future(self._checks.submit(self.validate_job, body))
        if idempotency_key is not None:
            old = await self.db(self.store.by_idempotency_key, tenant=tenant, key=idempotency_key)
            if old is not None:
                return self._same_body(old, digest, data), False
        n = len(data["requests"]) if batch else 1
        self._check_capacity(min(n, self.batch_window()))
        planner = None if batch else data.get("planner")
        if batch:
            names = {r.get("planner") for r in data["requests"]}
            planner = names.pop() if len(names) == 1 else None
        items = [{"index": i, "status": "queued", "error": None} for i in range(n)] if batch else None
        row, created = await self.db(
            self.store.create, tenant=tenant, kind="batch" if batch else getattr(type(body), "JOB_KIND", "plan"),
            planner=planner, request=data,
            request_hash=digest, idempotency_key=idempotency_key, items=items, owner=self.owner,
            lease_s=self.settings.job_lease_s)
        if not created:
            return self._same_body(row, digest, data), False
        self._launch(row.id, row.kind, row.planner, data, items=items, done={}, costs=costs)
        return row, True

    def _same_body(self, row: Any, digest: str, data: Any) -> Any:
        if row.request_hash != digest and row.request_hash != legacy_request_hash(data):
            raise ApiProblem.of(
                "idempotency-mismatch",
                f"Idempotency-Key {row.idempotency_key!r} was used for job {row.id} with a different body; "
                "use a new key for a new request",
                job_id=row.id,
            )
        return row

    def _start_run(self, run: _Run, coro: Any) -> None:
        self._runs[run.job_id] = run
        task = asyncio.ensure_future(coro)
        run.task = task
        self._runners.add(task)

        def done(t: asyncio.Task[None], run: _Run = run) -> None:
            self._runners.discard(t)
            if self._runs.get(run.job_id) is run:
                del self._runs[run.job_id]  # no more renewals: if the job is not final, it lapses and is retaken
            self._marked.discard(run.job_id)
            if not t.cancelled() and t.exception() is not None:
                log.error("the run of job %s ended with an error", run.job_id, exc_info=t.exception())

        task.add_done_callback(done)

    def _launch(self, job_id: str, kind: str, planner: str | None, request: Any, *, items: Any,
                done: Mapping[int, str], costs: list[RequestCost] | None = None) -> None:
        if kind == "batch":
            n = len(request["requests"])
            stored = list(items) if isinstance(items, list) and len(items) == n else []
            its = [stored[i] if i in done and stored else {"index": i, "status": done.get(i, "queued"), "error": None}
                   for i in range(n)]
            run = _Run(job_id, kind, planner, n=n, items=its)
            self._start_run(run, self._run_batch(run, request["requests"], done, costs or []))
        else:
            run = _Run(job_id, kind, planner, tasks={job_id})
            fut = self._submit(kind, request, job_id, force=True, encode=True,  # plan or tradeoff
                               cost=costs[0] if costs else None)
            self._start_run(run, self._settle_plan(run, asyncio.wrap_future(fut)))

    def _stop_run(self, run: _Run) -> None:
        """Stop working on a job here (cancelled, or lost to another server): its tasks are cancelled
        and nothing more of it is written."""
        run.stopped = True
        for tid in list(run.tasks):
            self.executor.cancel(tid)

    def _outcome(self, task_id: str, planner: str | None, fut: asyncio.Future[dict[str, Any]]
                 ) -> tuple[str, bytes | None, dict[str, Any] | None]:
        """``(status, result bytes, problem)`` of a finished task; a result past ``max_result_bytes``
        fails (it would not be stored, or would be too large to send back)."""
        try:
            out = fut.result()
        except TaskFailedError as exc:
            self._observe(task_id, planner, "failed")
            cancelled = str(exc.problem.get("type", "")).endswith("planner-cancelled")
            return ("cancelled" if cancelled else "failed"), None, exc.problem
        self._observe(task_id, planner, "succeeded")
        data = out.get(ENCODED)
        data = data if isinstance(data, bytes) else encode(decode(out))
        limit = self.settings.max_result_bytes
        if len(data) > limit:
            return "failed", None, problem(
                "too-large", f"the result is {len(data)} bytes; the server stores at most {limit} "
                "(ECOPLAN_MAX_RESULT_BYTES): raise output_step_m or shorten the route",
                errors=[(("body", "output_step_m"), "gives a result too large to store")],
                limit_bytes=limit, given_bytes=len(data))
        return "succeeded", data, None

    def _not_stored(self, what: str) -> dict[str, Any]:
        return problem("result-not-stored", f"the database did not take the {what}; the server log has the reason")

    async def _write(self, run: _Run, write: Callable[[], bool], fallback: Callable[[], bool] | None = None,
                     ) -> bool | None:
        """Run a store write for a job until it is done: an outage is waited out (retried with
        backoff), any other refusal is tried :data:`PERMANENT_TRIES` times and then ``fallback``
        (the job or item failed with the reason) is written instead.

        Returns the write's answer (False: the job is no longer this server's, or already final),
        or None when the database refuses even the fallback (the run then ends; the lease lapses
        and the job is taken again).
        """
        delay = RETRY_FIRST_S
        tries = 0
        outage_since: float | None = None
        while True:
            try:
                ok = await self.db(write)
                if outage_since is not None:
                    log.info("job %s: written after %.1f s of database outage", run.job_id,
                             time.monotonic() - outage_since)
                return ok
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                if is_transient(exc):
                    if outage_since is None:
                        outage_since = time.monotonic()
                        log.warning("job %s: the database does not answer (%s); retrying", run.job_id,
                                    type(exc).__name__)
                    await asyncio.sleep(delay)
                    delay = min(2 * delay, RETRY_MAX_S)
                    continue
                tries += 1
                log.error("job %s: the database refused a write (%s, try %d)%s", run.job_id, type(exc).__name__,
                          tries, " (too big)" if is_too_big(exc) else "", exc_info=exc)
                if tries < PERMANENT_TRIES and not is_too_big(exc):
                    await asyncio.sleep(delay)
                    continue
                if fallback is None:
                    return None
                write, fallback, tries = fallback, None, 0

    async def _settle_plan(self, run: _Run, fut: asyncio.Future[dict[str, Any]]) -> None:
        with contextlib.suppress(TaskFailedError):
            await fut
        run.tasks.discard(run.job_id)
        if run.stopped:
            self._forget(run.job_id)
            return
        status, data, error = self._outcome(run.job_id, run.planner, fut)
        finish = functools.partial(self.store.finish, job_id=run.job_id, status=status, result=data, error=error,
                                   owner=self.owner)
        failed = functools.partial(self.store.finish, job_id=run.job_id, status="failed",
                                   error=self._not_stored("result"), owner=self.owner)
        await self._write(run, finish, failed)

    async def _run_batch(self, run: _Run, requests: list[Any], done: Mapping[int, str],
                         costs: list[RequestCost]) -> None:
        """Feed the batch's items to the executor, at most :meth:`batch_window` at a time, and store
        each outcome as it arrives; end the job when every item has one."""
        todo = deque(i for i in range(run.n) if i not in done)
        inflight: dict[asyncio.Future[dict[str, Any]], int] = {}
        window = self.batch_window()
        try:
            while (todo or inflight) and not run.stopped:
                while todo and len(inflight) < window:
                    i = todo.popleft()
                    tid = f"{run.job_id}#{i}"
                    run.tasks.add(tid)
                    cost = costs[i] if i < len(costs) else None  # a resumed batch was estimated before
                    inflight[asyncio.wrap_future(self._submit("plan", requests[i], tid, force=True, encode=True,
                                                              cost=cost))] = i
                finished, _ = await asyncio.wait(list(inflight), return_when=asyncio.FIRST_COMPLETED)
                for f in finished:
                    i = inflight.pop(f)
                    tid = f"{run.job_id}#{i}"
                    run.tasks.discard(tid)
                    if run.stopped:
                        self._forget(tid)
                        continue
                    status, data, error = self._outcome(tid, run.planner, f)
                    status = "failed" if status == "cancelled" else status
                    run.items[i] = {"index": i, "status": status, "error": error}
                    ok = await self._store_item(run, i, status, data, error)
                    if not ok:
                        self._stop_run(run)  # cancelled or taken over: stop feeding it
                        break
            if run.stopped:
                return
            error = None
            if all(it["status"] == "failed" for it in run.items):
                error = problem("planner-failed", "every request of the batch failed; see items")
            finish = functools.partial(self.store.finish, job_id=run.job_id,
                                       status="failed" if error else "succeeded", error=error,
                                       items=self._items_now(run), owner=self.owner)
            await self._write(run, finish)
        finally:
            for f, i in inflight.items():
                f.cancel()
                self._forget(f"{run.job_id}#{i}")
            if run.stopped:
                self._stop_run(run)

    def _items_now(self, run: _Run) -> list[dict[str, Any]]:
        # Items a worker has started show as running (the stored list is what other servers see).
        return [{**it, "status": "running"} if it["status"] == "queued" and f"{run.job_id}#{i}" in self._started
                else it for i, it in enumerate(run.items)]

    async def _store_item(self, run: _Run, i: int, status: str, data: bytes | None,
                          error: dict[str, Any] | None) -> bool:
        def progress() -> float:
            return sum(1 for it in run.items if it["status"] in ("succeeded", "failed")) / run.n

        def write(status: str = status, data: bytes | None = data, error: dict[str, Any] | None = error) -> bool:
            return self.store.finish_item(job_id=run.job_id, owner=self.owner, index=i, status=status, result=data,
                                          error=error, items=self._items_now(run), progress=progress())

        def failed() -> bool:
            run.items[i] = {"index": i, "status": "failed", "error": self._not_stored("result of this item")}
            return write("failed", None, run.items[i]["error"])

        ok = await self._write(run, write, failed)
        return bool(ok)

    async def cancel(self, row: JobView) -> JobView:
        """Cancel a queued or running job (a finished one is left as it is)."""
        if row.status not in FINISHED:
            await self.db(self.store.finish, job_id=row.id, status="cancelled",
                          error=problem("planner-cancelled", "cancelled by the client"))
            run = self._runs.get(row.id)
            if run is not None:
                self._stop_run(run)
            # Owned by another server: it sees the cancel at its next lease tick and stops.
        updated = await self.db(self.store.view, job_id=row.id)
        return updated or row
