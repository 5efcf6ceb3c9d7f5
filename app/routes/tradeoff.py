"""``POST /v1/tradeoff``: energy against trip time (api.md, Additions); its plot."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Response
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from app.convert.limits import Limits
from app.convert.tradeoff import check_tradeoff_cost
from app.deps import JobManagerDep, PlotsDep, SettingsDep, TenantDep
from app.jobs import worker_limits
from app.pool.tasks import register_planner_modules
from app.problems import ApiProblem
from app.routes.body import JSONBodyRoute
from app.routes.jobs import job_body
from app.schemas.common import problem_responses
from app.schemas.jobs import JobResponse
from app.schemas.tradeoff import TradeoffRequest, TradeoffResponse
from app.settings import Settings

router = APIRouter(tags=["plans"], route_class=JSONBodyRoute,
                   responses=problem_responses(400, 401, 408, 409, 413, 415, 422, 429, 500, 503, 504))

_AS_JOB_DOC = ("Queue the trade-off as a job (`202`, `Location: /v1/jobs/{id}`) instead of waiting; a request "
               "estimated to take longer than `sync_timeout_s` is queued anyway.")


def _cost_s(body: TradeoffRequest, settings: Settings) -> float:
    register_planner_modules(settings.planner_module_map)  # the deployment's planners estimate here too
    return check_tradeoff_cost(body, max_seconds=settings.max_tradeoff_seconds, max_memory_mb=settings.max_memory_mb,
                               limits=Limits(**worker_limits(settings))).seconds


async def _checked(body: TradeoffRequest, settings: Settings) -> float:
    seconds: float = await run_in_threadpool(_cost_s, body, settings)
    return seconds


async def _front(body: TradeoffRequest, manager: Any, tenant: str) -> bytes:
    data: bytes = await manager.run_now("tradeoff", body.model_dump(mode="json"), tenant=tenant, planner=body.planner,
                                        keep_as_job=True, job_kind="tradeoff")
    return data


@router.post("/tradeoff", response_model=TradeoffResponse, operation_id="create_tradeoff",
             responses={202: {"model": JobResponse, "description": "Queued as a job: poll `Location`"}})
async def create_tradeoff(
    body: TradeoffRequest, manager: JobManagerDep, settings: SettingsDep, tenant: TenantDep,
    as_job: Annotated[bool, Query(description=_AS_JOB_DOC)] = False,
) -> Response:
    """The energy-optimal plan for each of `points` trip times from the planner's fastest feasible trip
    time up to `max_slowdown_pct` more (or for the given `trip_times_s`): every point a plan summary
    (status, energy, trip time, time weight, saving against the baseline), sorted by trip time. A
    point whose energy is above a faster point's is flagged `rises`. The request's cost (the
    planner's estimate for every point) is bounded by `ECOPLAN_MAX_TRADEOFF_SECONDS` before any
    work; a large one is a job (`202`; its result is this response, its `plot.svg` the curve)."""
    seconds = await _checked(body, settings)
    if as_job or seconds > settings.sync_timeout_s:
        row, _ = await manager.create_job(tenant=tenant, body=body, idempotency_key=None)
        body_ = jsonable_encoder(JobResponse.model_validate(job_body(row, manager.progress(row))))
        return JSONResponse(body_, status_code=202, headers={"Location": f"/v1/jobs/{row.id}"})
    return Response(await _front(body, manager, tenant), media_type="application/json")


@router.post("/tradeoff/plot.svg", operation_id="plot_tradeoff",
             responses={200: {"content": {"image/svg+xml": {}}, "description": "Energy against trip time"}})
async def plot_tradeoff(body: TradeoffRequest, manager: JobManagerDep, plots: PlotsDep, settings: SettingsDep,
                        tenant: TenantDep) -> Response:
    """The trade-off of the request drawn: energy against trip time, the baseline marked (the same
    figure as `GET /v1/jobs/{id}/plot.svg` of a trade-off job)."""
    await _checked(body, settings)
    # Decoded and drawn in the plot process (app.render), not on this process's threads.
    svg = await plots.svg("tradeoff", await _front(body, manager, tenant))
    if svg is None:
        raise ApiProblem.of("internal", "the trade-off could not be drawn")
    return Response(svg, media_type="image/svg+xml")
