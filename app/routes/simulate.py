"""``POST /v1/simulate``: drive a profile with the evaluation model, no optimisation."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.deps import JobManagerDep, TenantDep
from app.routes.body import JSONBodyRoute
from app.schemas.common import problem_responses
from app.schemas.plan import SimulateRequest, SimulateResponse

router = APIRouter(tags=["simulate"], route_class=JSONBodyRoute,
                   responses=problem_responses(400, 401, 408, 413, 415, 422, 429, 500, 503, 504))


@router.post("/simulate", response_model=SimulateResponse, operation_id="simulate")
async def simulate(body: SimulateRequest, manager: JobManagerDep, tenant: TenantDep) -> Response:
    """Evaluate a cycle, trace or profile on a route: the summary, the profile and any trace misses.

    With a cycle or trace route and no `profile`, the trace is driven as recorded; with segments and
    no profile, the heuristic driver (the baseline); with `profile`, that distance profile.
    """
    # The worker already serialised the result (shape: the response model above); pass the bytes on.
    data = await manager.run_now("simulate", body.model_dump(mode="json"), tenant=tenant, planner=None,
                                 keep_as_job=False, request=body)
    return Response(data, media_type="application/json")
