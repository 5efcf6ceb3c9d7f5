"""``POST /v1/plans``: plan now, wait up to ``sync_timeout_s``."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.deps import JobManagerDep, PlotsDep, TenantDep
from app.problems import ApiProblem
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


@router.post("/plans/plot.svg", operation_id="plot_plan",
             responses={200: {"content": {"image/svg+xml": {}},
                              "description": "Speed, elevation and grade, power, SOC along the route"}})
async def plot_plan(body: PlanRequest, manager: JobManagerDep, plots: PlotsDep, tenant: TenantDep) -> Response:
    """Plan the request (as `POST /v1/plans`) and answer its plot: speed against distance with the
    limit and the baseline, elevation and grade, battery power (fuel rate), SOC (fuel used), stops and
    signals marked, vehicle and route in the title (the figure `GET /v1/jobs/{id}/plot.svg` draws)."""
    request = body.model_dump(mode="json")
    data = await manager.run_now("plan", request, tenant=tenant, planner=body.planner, keep_as_job=True)
    # Decoded and drawn in the plot process (app.render), not on this process's threads.
    svg = await plots.svg("plan", data, request)
    if svg is None:  # a worker's plan is always an object; kept so that a change there is not a blank 200
        raise ApiProblem.of("internal", "the plan could not be drawn")
    return Response(svg, media_type="image/svg+xml")
