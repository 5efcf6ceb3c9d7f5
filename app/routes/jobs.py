"""Jobs: long work and batches, persisted; cursor pagination, idempotency, cancel, plot."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Header, Query, Response
from fastapi.responses import JSONResponse
from pydantic import Discriminator, Tag

from app.deps import JobManagerDep, JobStoreDep, SettingsDep, TenantDep
from app.problems import ApiProblem
from app.schemas.common import PROBLEM_RESPONSES, key_tag
from app.schemas.jobs import BatchRequest, JobListResponse, JobResponse
from app.schemas.plan import PlanRequest
from app.store.jobs import JobStore, decode_cursor, encode_cursor
from app.store.models import JobRow

router = APIRouter(prefix="/jobs", tags=["jobs"], responses=PROBLEM_RESPONSES)


def job_body(row: JobRow, progress: float) -> dict[str, Any]:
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


def _get(store: JobStore, job_id: str, tenant: str) -> JobRow:
    row = store.get(job_id=job_id, tenant=tenant)
    if row is None:  # another tenant's job is as absent as a job that never was
        raise ApiProblem.of("not-found", f"no job {job_id!r}")
    return row


@router.post("", status_code=202, response_model=JobResponse, operation_id="create_job",
             responses={200: {"model": JobResponse, "description": "The job this Idempotency-Key created before"}})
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

    The same `Idempotency-Key` with the same body returns the same job (`200`); with another body, `422`.
    """
    if isinstance(body, BatchRequest) and len(body.requests) > settings.max_batch_size:
        raise ApiProblem.of(
            "too-large", f"the batch has {len(body.requests)} requests; the limit is {settings.max_batch_size}",
            errors=[(("body", "requests"), f"at most {settings.max_batch_size} requests")],
        )
    row, created = manager.create_job(tenant=tenant, body=body.model_dump(mode="json"),
                                      idempotency_key=idempotency_key)
    response.headers["Location"] = f"/v1/jobs/{row.id}"
    if not created:
        response.status_code = 200
    return job_body(row, manager.progress(row))


@router.get("", response_model=JobListResponse, operation_id="list_jobs")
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


@router.get("/{job_id}", response_model=JobResponse, operation_id="get_job")
def get_job(job_id: str, store: JobStoreDep, manager: JobManagerDep, tenant: TenantDep) -> Any:
    """A job's status, progress (0..1), timestamps and, if it failed, its problem."""
    row = _get(store, job_id, tenant)
    return job_body(row, manager.progress(row))


@router.get("/{job_id}/result", operation_id="get_job_result",
            responses={200: {"description": "The Plan, or for a batch a list of Plans (null for failed items)"},
                       409: PROBLEM_RESPONSES[422] | {"description": "Not finished"}})
def get_job_result(job_id: str, store: JobStoreDep, tenant: TenantDep) -> Any:
    """The Plan (a list of Plans for a batch); `409` while queued or running; the job's problem if it failed."""
    row = _get(store, job_id, tenant)
    if row.status in ("queued", "running"):
        raise ApiProblem.of("not-finished", f"job {job_id} is {row.status}", job_status=row.status)
    if row.status in ("failed", "cancelled") and row.kind == "plan":
        raise ApiProblem(dict(row.error or {}) | {"job_id": row.id, "job_status": row.status})
    return JSONResponse(row.result)


@router.delete("/{job_id}", response_model=JobResponse, operation_id="cancel_job")
def cancel_job(job_id: str, store: JobStoreDep, manager: JobManagerDep, tenant: TenantDep) -> Any:
    """Cancel a queued or running job; a finished job is returned unchanged."""
    row = _get(store, job_id, tenant)
    row = manager.cancel(row)
    return job_body(row, manager.progress(row))


@router.get("/{job_id}/plot.svg", operation_id="get_job_plot",
            responses={200: {"content": {"image/svg+xml": {}}, "description": "Speed, power and SOC along the route"}})
def get_job_plot(job_id: str, store: JobStoreDep, tenant: TenantDep,
                 index: Annotated[int, Query(ge=0, le=100_000)] = 0) -> Response:
    """An SVG of the plan: speed vs distance with the limit and the baseline, battery power, SOC
    (`index` picks the plan of a batch)."""
    from app.plot import plan_svg  # matplotlib loads only when someone asks for a plot

    row = _get(store, job_id, tenant)
    if row.status != "succeeded":
        raise ApiProblem.of("not-finished", f"job {job_id} is {row.status}; only a succeeded job has a plot",
                            job_status=row.status)
    result: Any = row.result
    if row.kind == "batch":
        items: list[Any] = list(result or [])
        if index >= len(items) or items[index] is None:
            raise ApiProblem.of("not-found", f"batch item {index} has no plan")
        result = items[index]
    return Response(plan_svg(dict(result)), media_type="image/svg+xml")
