"""``POST /v1/tradeoff``: energy against trip time, the request and the front (api.md, Additions)."""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.plan import MAX_TRIP_TIME_S, BaselineResponse, PlanRequest, SolverResponse, SummaryResponse
from app.schemas.route import ROUTE_EXAMPLES

MAX_POINTS = 100  # solvers.tradeoff.MAX_POINTS: the schema answers first
DEFAULT_POINTS = 12

_EXAMPLE: dict[str, Any] = {
    "vehicle": "compact-ev",
    "route": ROUTE_EXAMPLES[1],
    "planner": "analytical",
    "points": 8,
    "max_slowdown_pct": 30,
}


class TradeoffRequest(PlanRequest):
    """A PlanRequest plus the trip times of the front: ``points`` from the fastest feasible trip time up
    to ``max_slowdown_pct`` more, or the given ``trip_times_s`` (not both). The request's own
    trip-time preference is not used: each point sets its own."""

    model_config = ConfigDict(json_schema_extra={"examples": [_EXAMPLE]})
    JOB_KIND: ClassVar[str] = "tradeoff"

    points: int | None = Field(None, ge=2, le=MAX_POINTS,
                               description=f"Points of the front, the fastest included (default {DEFAULT_POINTS}).")
    trip_times_s: list[Annotated[float, Field(gt=0, le=MAX_TRIP_TIME_S)]] | None = Field(
        None, min_length=1, max_length=MAX_POINTS,
        description="Trip times to plan for (s), instead of `points`; the fastest plan is added.")
    max_slowdown_pct: float = Field(30.0, gt=0, le=1000,
                                    description="The slowest point: the fastest trip time plus this share (%).")


class TradeoffPoint(BaseModel):
    """One point: the plan's summary fields, its status and the time weight it used; ``rises`` flags a
    point whose energy is above a faster point's (a planner's resolution: the front never rises)."""

    model_config = ConfigDict(extra="allow")

    trip_time_s: float | None
    energy_kwh: float | None
    status: str
    time_weight_w: float | None = Field(description="beta of the plan (W); the fastest plan's is fixed; null when the "
                                        "planner reports none (MPC tunes a time costate instead).")
    target_trip_time_s: float | None = Field(description="The trip time aimed at (s); null for the fastest plan.")
    fastest: bool
    rises: bool
    savings_pct: float | None = Field(description="Against the baseline (%), as `baseline.savings_pct`.")
    extra_time_pct: float | None = Field(description="Trip time against the baseline's (%): + is slower.")
    baseline: BaselineResponse | None = None
    solver: SolverResponse | None = None
    warnings: list[str] = Field(default_factory=list)
    error: dict[str, Any] | None = Field(None, description="The problem of a point that could not be planned.")


class TradeoffResponse(BaseModel):
    """The front of one planner, sorted by trip time (points not planned last)."""

    planner: str
    points: list[TradeoffPoint]
    fastest_trip_time_s: float
    baseline: BaselineResponse
    warnings: list[str]
    solver: dict[str, Any] = Field(description="`solve_time_ms` of the whole sweep and `shared_work` (whether the "
                                   "planner reused its tables or fit across points).")


__all__ = ["DEFAULT_POINTS", "MAX_POINTS", "SummaryResponse", "TradeoffPoint", "TradeoffRequest", "TradeoffResponse"]
