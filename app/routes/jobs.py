"""Jobs: long work and batches, persisted; cursor pagination, idempotency, cancel, plot.

Status and list calls read a job's state columns only (never its request or result); results are
the JSON bytes the workers encoded, passed through (a batch streamed item by item), so no route
here decodes or re-encodes a plan (a plot's plan is decoded and drawn in the plot process:
:mod:`app.render`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Header, Query, Response
from fastapi.responses import StreamingResponse
from pydantic import Discriminator, Tag

from app.deps import JobManagerDep, JobStoreDep, PlotsDep, SettingsDep, TenantDep
from app.pool.tasks import encode
from app.problems import ApiProblem
from app.routes.body import JSONBodyRoute
from app.schemas.common import key_tag, problem_responses
from app.schemas.jobs import BatchRequest, JobListResponse, JobResponse
from app.schemas.plan import PlanRequest
from app.store.jobs import JobStore, JobView, decode_cursor, encode_cursor

router = APIRouter(prefix="/jobs", tags=["jobs"], route_class=JSONBodyRoute)

_RESULT_SCHEMA = {"anyOf": [
    {"$ref": "#/components/schemas/PlanResponse"},
    {"$ref": "#/components/schemas/TradeoffResponse"},
    {"type": "array", "items": {"anyOf": [{"$ref": "#/components/schemas/PlanResponse"}, {"type": "null"}]}},
]}


def job_body(row: Any, progress: float) -> dict[str, Any]:
    """The ``JobResponse`` shape of a stored job."""
    finished = row.status in ("succeeded", "failed", "cancelled")
    return {
        "id": row.id,
        "status": row.status,
        "kind": row.kind,
        "planner": row.planner,
        "progress": 1.0 if row.status == "succeeded" else max(0.0, min(1.0, progress)),
        "created_at": row.created_at,
        "started_at": row.started_at,
        "finished_at": row.finished_at,
        "error": row.error if row.status in ("failed", "cancelled") else None,
        "items": row.items,
        "attempts": row.attempts,
        "result_url": f"/v1/jobs/{row.id}/result" if finished else None,
    }


def _get(store: JobStore, job_id: str, tenant: str) -> JobView:
    row = store.view(job_id=job_id, tenant=tenant)
    if row is None:  # another tenant's job is as absent as a job that never was
        raise ApiProblem.of("not-found", f"no job {job_id[:100]!r}")
    return row


def _no_result(row: JobView, what: str) -> ApiProblem:
    """409 for a job that has no result (yet): not finished, or failed/cancelled with its problem."""
    if row.status in ("queued", "running"):
        return ApiProblem.of("not-finished", f"job {row.id} is {row.status}", job_status=row.status)
    err = dict(row.error or {})
    verb = "was cancelled" if row.status == "cancelled" else "failed"
    return ApiProblem.of("job-failed", f"job {row.id} {verb}, so it has no {what}: {err.get('detail', '')}".strip(),
                         job_id=row.id, job_status=row.status, error=err)


@router.post("", status_code=202, response_model=JobResponse, operation_id="create_job",
             responses={200: {"model": JobResponse, "description": "The job this Idempotency-Key created before"},
                        **problem_responses(400, 401, 408, 413, 415, 422, 429, 503)})
async def create_job(
    body: Annotated[
        Annotated[PlanRequest, Tag("plan")] | Annotated[BatchRequest, Tag("batch")],
        Discriminator(key_tag("requests", "batch", "plan")),
        Body(),
    ],
    manager: JobManagerDep,
    settings: SettingsDep,
    tenant: TenantDep,
    response: Response,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> Any:
    """Queue a plan, or a batch `{"requests": [...]}`; `202` with `Location: /v1/jobs/{id}`.

    Every request is checked first (its planning problem, planner, options and output size): an
    invalid one is a `422` and nothing is queued. A batch larger than the queue is fed to it as
    room frees. The same `Idempotency-Key` with the same body returns the same job (`200`); with
    another body, `422`.
    """
    if isinstance(body, BatchRequest) and len(body.requests) > settings.max_batch_size:
        raise ApiProblem.of(
            "too-large", f"the batch has {len(body.requests)} requests; the limit is {settings.max_batch_size}",
            errors=[(("body", "requests"), f"at most {settings.max_batch_size} requests")],
        )
    row, created = await manager.create_job(tenant=tenant, body=body, idempotency_key=idempotency_key)
    response.headers["Location"] = f"/v1/jobs/{row.id}"
    if not created:
        response.status_code = 200
    return job_body(row, manager.progress(row))


@router.get("", response_model=JobListResponse, operation_id="list_jobs",
            responses=problem_responses(401, 422, 503))
def list_jobs(
    store: JobStoreDep,
    manager: JobManagerDep,
    tenant: TenantDep,
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"] | None = None,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    cursor: Annotated[str | None, Query(max_length=40)] = None,
) -> Any:
    """This tenant's jobs, newest first; `next_cursor` continues the list."""
    before = None
    if cursor:
        before = decode_cursor(cursor)
        if before is None:
            raise ApiProblem.of("validation", "not a cursor from this API", errors=[(("query", "cursor"), "invalid")])
    rows = store.page(tenant=tenant, status=status, limit=limit + 1, before_seq=before)
    more = len(rows) > limit
    rows = rows[:limit]
    return {"items": [job_body(r, manager.progress(r)) for r in rows],
            "next_cursor": encode_cursor(rows[-1].seq) if more and rows else None}


@router.get("/{job_id}", response_model=JobResponse, operation_id="get_job",
            responses=problem_responses(401, 404, 503, d404="Unknown job"))
def get_job(job_id: str, store: JobStoreDep, manager: JobManagerDep, tenant: TenantDep) -> Any:
    """A job's status, progress (0..1), timestamps and, if it failed, its problem."""
    row = _get(store, job_id, tenant)
    return job_body(row, manager.progress(row))


@router.get("/{job_id}/result", operation_id="get_job_result",
            responses={200: {"description": "The Plan, or for a batch a list of Plans (null for failed items)",
                             "content": {"application/json": {"schema": _RESULT_SCHEMA}}},
                       **problem_responses(401, 404, 409, 503, d404="Unknown job",
                                           d409="Not finished, or the job failed or was cancelled (`error`)")})
def get_job_result(job_id: str, store: JobStoreDep, tenant: TenantDep) -> Response:
    """The Plan (a list of Plans for a batch, `null` for failed items); `409` while queued or running,
    and for a job that failed or was cancelled (its problem in `error`)."""
    row = _get(store, job_id, tenant)
    if row.status != "succeeded" and not (row.kind == "batch" and row.status == "failed" and row.items):
        raise _no_result(row, "result")
    parts, legacy = store.result_parts(job_id=row.id)
    if not parts:  # a job finished before results had a table of their own
        return Response(encode(legacy), media_type="application/json")
    if row.kind != "batch":  # a plan, a trade-off's front or a comparison
        return Response(parts[0] or b"null", media_type="application/json")
    n = row.n_items
    parts += [None] * (n - len(parts))

    def stream() -> Iterator[bytes]:
        # Item by item: a batch of large plans is never joined into one buffer.
        yield b"["
        for i, part in enumerate(parts[:n]):
            yield (b"," if i else b"") + (part or b"null")
            parts[i] = None
        yield b"]"

    return StreamingResponse(stream(), media_type="application/json")


@router.delete("/{job_id}", response_model=JobResponse, operation_id="cancel_job",
               responses=problem_responses(401, 404, 503, d404="Unknown job"))
async def cancel_job(job_id: str, manager: JobManagerDep, tenant: TenantDep) -> Any:
    """Cancel a queued or running job; a finished job is returned unchanged."""
    row = await manager.db(_get, manager.store, job_id, tenant)
    row = await manager.cancel(row)
    return job_body(row, manager.progress(row))


@router.get("/{job_id}/plot.svg", operation_id="get_job_plot",
            responses={200: {"content": {"image/svg+xml": {}}, "description": "Speed, power and SOC along the route"},
                       **problem_responses(401, 404, 409, 422, 500, 503, d404="Unknown job, or no such batch item",
                                           d409="Not finished, or the job (batch item) failed: `error` says why",
                                           d500="The process drawing the plot died twice")})
async def get_job_plot(job_id: str, manager: JobManagerDep, plots: PlotsDep, tenant: TenantDep,
                       index: Annotated[int, Query(ge=0, le=100_000)] = 0) -> Response:
    """An SVG of the plan: speed vs distance with the limit and the baseline, battery power, SOC
    (`index` picks the plan of a batch)."""
    kind, data, request = await manager.db(_plot_input, manager.store, job_id, tenant, index)
    job = job_id[:100]
    if data is None:
        raise ApiProblem.of("not-found", f"job {job!r} has no stored plan")
    # Decoded and drawn in the plot process: the stored bytes go there as they are.
    svg = await plots.svg(kind, data, request)
    if svg is None:
        raise ApiProblem.of("not-found", f"job {job!r} has no stored plan")
    return Response(svg, media_type="image/svg+xml")


def _plot_input(store: JobStore, job_id: str, tenant: str, index: int
                ) -> tuple[Literal["plan", "tradeoff"], bytes | Any, dict[str, Any] | None]:
    """What the plot of a job (of batch item ``index``) is drawn from: the kind of figure, the stored
    plan or front (JSON bytes, or the decoded value of a job stored before results had a table of
    their own; None when there is none) and, for a plan, its request (for the title); the problem
    when there is no plot."""
    row = _get(store, job_id, tenant)
    if row.kind == "compare":
        raise ApiProblem.of("not-found", f"job {row.id!r} is a comparison, which has no plot: draw each planner's "
                            "plan with POST /v1/plans/plot.svg")
    if row.status != "succeeded" and not (row.kind == "batch" and row.status == "failed" and row.items):
        raise _no_result(row, "plot")
    parts, legacy = store.result_parts(job_id=row.id)
    data: bytes | Any
    if row.kind == "batch":
        items: list[Any] = list(row.items or [])
        if index >= len(items):
            raise ApiProblem.of("not-found", f"the batch has {len(items)} items; there is no item {index}")
        item = items[index] or {}
        if item.get("status") != "succeeded":
            err = dict(item.get("error") or {})
            raise ApiProblem.of("job-failed", f"batch item {index} {item.get('status', 'failed')}, so it has no "
                                f"plot: {err.get('detail', '')}".strip(), job_id=row.id, index=index,
                                item_status=item.get("status"), error=err)
        part = parts[index] if index < len(parts) else None
        data = part or (legacy[index] if isinstance(legacy, list) and index < len(legacy) else None)
    else:
        data = (parts[0] if parts else None) or legacy
    if not data:
        return "plan", None, None
    if row.kind == "tradeoff":
        return "tradeoff", data, None
    request = store.request_of(job_id=row.id)
    if row.kind == "batch" and isinstance(request, dict):
        reqs = request.get("requests") or []
        request = reqs[index] if index < len(reqs) else None
    return "plan", data, request if isinstance(request, dict) else None
