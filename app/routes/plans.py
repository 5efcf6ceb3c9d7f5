"""``POST /v1/plans``: plan now, wait up to ``sync_timeout_s``."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.deps import JobManagerDep, TenantDep
from app.routes.body import JSONBodyRoute
from app.schemas.common import problem_responses
from app.schemas.plan import PlanRequest, PlanResponse

router = APIRouter(tags=["plans"], route_class=JSONBodyRoute,
                   responses=problem_responses(400, 401, 408, 409, 413, 415, 422, 429, 500, 503, 504))


@router.post("/plans", response_model=PlanResponse, operation_id="create_plan")
async def create_plan(body: PlanRequest, manager: JobManagerDep, tenant: TenantDep) -> Response:
    """Plan and return the plan. Past `sync_timeout_s` the answer is 504 with `job_id`/`Location`
    pointing to the job the work continues as."""
    # The worker already serialised the result (shape: the response model above); pass the bytes on.
    data = await manager.run_now("plan", body.model_dump(mode="json"), tenant=tenant, planner=body.planner,
                                 keep_as_job=True, request=body)
    return Response(data, media_type="application/json")
