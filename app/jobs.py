"""The job layer: persisted jobs on top of an executor (local pool or Dask).

- ``POST /v1/plans`` runs a task and waits up to ``sync_timeout_s``; past it, the running task
  becomes a job (persisted as ``running``) and the answer points to it.
- ``POST /v1/jobs`` persists the job first (``queued``), then queues its task(s); an accepted
  job is never dropped: on start-up every queued or interrupted running job is queued again.
- A full queue refuses new work with ``429`` and ``Retry-After`` before anything is stored.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import logging
import time
import uuid
from concurrent.futures import Future
from typing import Any

from app.metrics import Metrics
from app.pool import Executor, QueueFullError, TaskFailedError
from app.pool.tasks import ENCODED, decode, encode
from app.problems import ApiProblem, problem
from app.settings import Settings
from app.store.jobs import JobStore
from app.store.models import JobRow

__all__ = ["JobManager", "request_hash"]

log = logging.getLogger("ecoplan.jobs")
RETENTION_CHECK_S = 3600.0


def request_hash(body: Any) -> str:
    """SHA-256 of the canonical JSON of a (validated, defaults filled) request."""
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


class JobManager:
    """Owns the running tasks of this process and their persisted jobs."""

    def __init__(self, *, store: JobStore, executor: Executor, settings: Settings, metrics: Metrics) -> None:
        self.store = store
        self.executor = executor
        self.settings = settings
        self.metrics = metrics
        self._progress: dict[str, float] = {}
        self._started: dict[str, float] = {}
        self._sync: set[str] = set()  # ids of the synchronous tasks in flight
        self.owner = settings.resolved_instance_id
        self._owned: dict[str, list[str]] = {}  # job id -> its task ids, for the jobs this server runs
        self._leases: asyncio.Task[None] | None = None
        self._runners: set[asyncio.Task[None]] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._janitor: asyncio.Task[None] | None = None

    # --- lifecycle ----------------------------------------------------------------------------

    async def start(self) -> int:
        """Resume unfinished jobs (oldest first) and start the retention janitor and the lease
        keeper; returns how many jobs were resumed.

        Resumed are this server's own jobs (its previous life: same instance id) and jobs whose
        lease has lapsed or that have none; each is claimed atomically, so of several servers
        starting at once, each job goes to exactly one.
        """
        self._loop = asyncio.get_running_loop()
        self.store.purge_finished(older_than_s=self.settings.retention_s)
        resumed = sum(self._take(row, own=True) for row in self.store.claimable(own=self.owner))
        self._janitor = asyncio.create_task(self._retention_loop())
        self._leases = asyncio.create_task(self._lease_loop())
        return resumed

    async def stop(self) -> None:
        for t in [*self._runners, *(x for x in (self._janitor, self._leases) if x is not None)]:
            t.cancel()
        for t in list(self._runners):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        # An orderly stop hands the unfinished jobs over at once instead of after a lease.
        with contextlib.suppress(Exception):
            self.store.release_leases(owner=self.owner)

    def _take(self, row: JobRow, *, own: bool) -> bool:
        """Claim an unfinished job for this server and queue it; False if another server was first."""
        if row.id in self._owned:
            return False  # running here already (its lease lapsed only because a renewal was late)
        if not self.store.claim(job_id=row.id, owner=self.owner, lease_s=self.settings.job_lease_s, own=own):
            return False
        log.info("resuming job %s (was %s, owner %s)", row.id, row.status, row.owner)
        self._launch(row)
        return True

    async def _lease_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.job_lease_s / 3)
            try:
                self.keep_leases()
            except Exception:
                log.exception("lease renewal failed")

    def keep_leases(self) -> None:
        """Renew the leases of the jobs running here, drop those lost, take over lapsed ones.

        The live progress of single-plan jobs is stored too, for the other servers to show.
        A job is lost when it finished elsewhere (cancelled through another server) or another
        server took it over (this one could not renew in time): its tasks here are cancelled and
        whatever they produce is not written (every write names this server as the owner).
        """
        self.store.renew_leases(owner=self.owner, lease_s=self.settings.job_lease_s)
        if self._owned:
            held = self.store.held(owner=self.owner, job_ids=list(self._owned))
            for job_id in [j for j in self._owned if j not in held]:
                log.warning("job %s is no longer this server's (%s); stopping its tasks", job_id, self.owner)
                for tid in self._owned.pop(job_id, []):
                    self.executor.cancel(tid)
        # Progress lives in this process; stored each tick so that the other servers show it too.
        for job_id in list(self._owned):
            if job_id in self._progress:
                self.store.update(job_id=job_id, owner=self.owner, progress=self._progress[job_id])
        for row in self.store.claimable():
            self._take(row, own=False)

    async def _retention_loop(self) -> None:
        while True:
            await asyncio.sleep(RETENTION_CHECK_S)
            try:
                n = self.store.purge_finished(older_than_s=self.settings.retention_s)
                if n:
                    log.info("deleted %d finished jobs past retention", n)
            except Exception:
                log.exception("retention check failed")

    # --- helpers ------------------------------------------------------------------------------

    def payload(self, request_json: Any, *, encode: bool = False) -> dict[str, Any]:
        """What a worker gets: the request, the size limits and the extra planner modules."""
        return {
            "encode": encode,
            "request": request_json,
            "limits": {"max_route_points": self.settings.max_route_points,
                       "max_route_length_m": self.settings.max_route_length_m},
            "planner_modules": self.settings.planner_module_map,
        }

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
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._mark_running, job_id)

    def _mark_running(self, job_id: str) -> None:
        try:
            row = self.store.get(job_id=job_id)
            if row is not None and row.status == "queued":
                self.store.mark_running(job_id=job_id, owner=self.owner)
        except Exception:
            log.exception("could not mark job %s running", job_id)

    def _observe(self, task_id: str, planner: str | None, outcome: str) -> None:
        t0 = self._started.pop(task_id, None)
        self._progress.pop(task_id, None)
        if t0 is not None:
            self.metrics.planner_duration.observe(time.monotonic() - t0, planner or "-", outcome)

    def _submit(self, kind: str, request_json: Any, task_id: str, *, force: bool,
                encode: bool = False) -> Future[dict[str, Any]]:
        try:
            return self.executor.submit(kind, self.payload(request_json, encode=encode), task_id=task_id,
                                        on_progress=self._on_progress, on_start=self._on_start, force=force)
        except QueueFullError as exc:
            raise self._queue_full(exc.retry_after_s) from None

    def progress(self, row: JobRow) -> float:
        """Live progress of a job this process runs, else the stored value (0..1)."""
        if row.status == "succeeded":
            return 1.0
        if row.kind != "batch":
            return float(self._progress.get(row.id, row.progress))
        n = len(row.request.get("requests", [])) if isinstance(row.request, dict) else 0
        if not n or row.status != "running":
            return float(row.progress)
        items = row.items or [{} for _ in range(n)]
        # Finished items count whole; running ones by what their planner reported.
        total = sum(1.0 if it.get("status") in ("succeeded", "failed") else self._progress.get(f"{row.id}#{i}", 0.0)
                    for i, it in enumerate(items[:n]))
        return min(1.0, total / n)

    # --- synchronous work (plans, compare, simulate) -------------------------------------------

    async def run_now(self, kind: str, request_json: Any, *, tenant: str, planner: str | None,
                      keep_as_job: bool) -> bytes:
        """Run a task and wait up to ``sync_timeout_s``; past it, 504 pointing to the job it becomes.

        Returns the result as JSON bytes (serialised in the worker). Without ``keep_as_job``
        (simulate, compare), a timeout cancels the task instead.
        """
        task_id = str(uuid.uuid4())
        self._sync.add(task_id)
        try:
            fut = self._submit(kind, request_json, task_id, force=False, encode=True)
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
                raise ApiProblem.of("sync-timeout", f"not done within {self.settings.sync_timeout_s:g} s") from None
            row, _ = self.store.create(tenant=tenant, kind="plan", planner=planner, request=request_json,
                                       request_hash=request_hash(request_json), status="running", job_id=task_id,
                                       owner=self.owner, lease_s=self.settings.job_lease_s)
            self._owned[task_id] = [task_id]
            self._track(self._settle_plan(task_id, planner, wrapped))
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
            raise
        self._sync.discard(task_id)
        self._observe(task_id, planner, "succeeded")
        data = result.get(ENCODED)
        return data if isinstance(data, bytes) else encode(decode(result))

    # --- jobs ---------------------------------------------------------------------------------

    def create_job(self, *, tenant: str, body: Any, idempotency_key: str | None) -> tuple[JobRow, bool]:
        """Persist and queue a job (a PlanRequest or a batch); returns the row and whether it is new."""
        digest = request_hash(body)
        if idempotency_key is not None:
            old = self.store.by_idempotency_key(tenant=tenant, key=idempotency_key)
            if old is not None:
                return self._same_body(old, digest), False
        batch = isinstance(body, dict) and "requests" in body
        n = len(body["requests"]) if batch else 1
        self._check_capacity(n)
        planner = None if batch else body.get("planner")
        if batch:
            names = {r.get("planner") for r in body["requests"]}
            planner = names.pop() if len(names) == 1 else None
        items = [{"index": i, "status": "queued", "error": None} for i in range(n)] if batch else None
        row, created = self.store.create(tenant=tenant, kind="batch" if batch else "plan", planner=planner,
                                         request=body, request_hash=digest, idempotency_key=idempotency_key,
                                         items=items, owner=self.owner, lease_s=self.settings.job_lease_s)
        if not created:
            return self._same_body(row, digest), False
        self._launch(row)
        return row, True

    def _same_body(self, row: JobRow, digest: str) -> JobRow:
        if row.request_hash != digest:
            raise ApiProblem.of(
                "idempotency-mismatch",
                f"Idempotency-Key {row.idempotency_key!r} was used for job {row.id} with a different body; "
                "use a new key for a new request",
                job_id=row.id,
            )
        return row

    def _track(self, coro: Any) -> None:
        task = asyncio.ensure_future(coro)
        self._runners.add(task)
        task.add_done_callback(self._runners.discard)

    def _launch(self, row: JobRow) -> None:
        if row.kind == "batch":
            n = len(row.request["requests"])
            self._owned[row.id] = [f"{row.id}#{i}" for i in range(n)]
            futs = [self._submit("plan", r, f"{row.id}#{i}", force=True) for i, r in enumerate(row.request["requests"])]
            self._track(self._settle_batch(row.id, row.planner, [asyncio.wrap_future(f) for f in futs]))
        else:
            self._owned[row.id] = [row.id]
            fut = self._submit("plan", row.request, row.id, force=True)
            self._track(self._settle_plan(row.id, row.planner, asyncio.wrap_future(fut)))

    async def _settle_plan(self, job_id: str, planner: str | None, fut: asyncio.Future[dict[str, Any]]) -> None:
        try:
            result = decode(await fut)
        except TaskFailedError as exc:
            self._observe(job_id, planner, "failed")
            cancelled = exc.problem.get("type", "").endswith("planner-cancelled")
            self.store.finish(job_id=job_id, status="cancelled" if cancelled else "failed", error=exc.problem,
                              owner=self.owner)
            self._owned.pop(job_id, None)
            return
        self._observe(job_id, planner, "succeeded")
        self.store.finish(job_id=job_id, status="succeeded", result=result, owner=self.owner)
        self._owned.pop(job_id, None)

    async def _settle_batch(self, job_id: str, planner: str | None, futs: list[asyncio.Future[dict[str, Any]]]) -> None:
        results: list[dict[str, Any] | None] = [None] * len(futs)
        items: list[dict[str, Any]] = [{"index": i, "status": "queued", "error": None} for i in range(len(futs))]
        pending = {f: i for i, f in enumerate(futs)}
        while pending:
            done, _ = await asyncio.wait(list(pending), return_when=asyncio.FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                tid = f"{job_id}#{i}"
                try:
                    results[i] = f.result()
                    items[i] = {"index": i, "status": "succeeded", "error": None}
                    self._observe(tid, planner, "succeeded")
                except TaskFailedError as exc:
                    items[i] = {"index": i, "status": "failed", "error": exc.problem}
                    self._observe(tid, planner, "failed")
            for i, it in enumerate(items):
                if it["status"] == "queued" and f"{job_id}#{i}" in self._started:
                    it["status"] = "running"
            self.store.update(job_id=job_id, items=items, owner=self.owner,
                              progress=sum(1 for it in items if it["status"] in ("succeeded", "failed")) / len(items))
        if all(it["status"] == "failed" for it in items):
            self.store.finish(job_id=job_id, status="failed", items=items, result=results, owner=self.owner,
                              error=problem("planner-failed", "every request of the batch failed; see items"))
        else:
            self.store.finish(job_id=job_id, status="succeeded", items=items, result=results, owner=self.owner)
        self._owned.pop(job_id, None)

    def cancel(self, row: JobRow) -> JobRow:
        """Cancel a queued or running job (a finished one is left as it is)."""
        if row.status in ("queued", "running"):
            self.store.finish(job_id=row.id, status="cancelled",
                              error=problem("planner-cancelled", "cancelled by the client"))
            n = len(row.request.get("requests", [])) if row.kind == "batch" else 0
            for tid in [f"{row.id}#{i}" for i in range(n)] if n else [row.id]:
                self.executor.cancel(tid)
        updated = self.store.get(job_id=row.id)
        return updated or row
