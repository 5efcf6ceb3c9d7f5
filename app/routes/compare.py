"""``POST /v1/compare``: one problem, several planners, one baseline."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.deps import JobManagerDep, TenantDep
from app.routes.body import JSONBodyRoute
from app.schemas.common import problem_responses
from app.schemas.plan import CompareRequest, CompareResponse

router = APIRouter(tags=["plans"], route_class=JSONBodyRoute,
                   responses=problem_responses(400, 401, 408, 413, 415, 422, 429, 500, 503, 504))


@router.post("/compare", response_model=CompareResponse, operation_id="compare_planners")
async def compare_planners(body: CompareRequest, manager: JobManagerDep, tenant: TenantDep) -> Response:
    """Run each planner of `planners` on the same problem: summaries side by side, each against the
    same baseline; a planner that fails has its problem in its row. Past `sync_timeout_s` the answer
    is 504 with `job_id`/`Location`: the comparison continues as a job of kind `compare`, whose
    result is this response."""
    # The worker already serialised the result (shape: the response model above); pass the bytes on.
    data = await manager.run_now("compare", body.model_dump(mode="json"), tenant=tenant, planner="compare",
                                 keep_as_job=True, request=body, job_kind="compare")
    return Response(data, media_type="application/json")
