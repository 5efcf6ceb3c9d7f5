"""Jobs: long work and batches."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import StrictModel
from app.schemas.plan import PlanRequest

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class BatchRequest(StrictModel):
    """Several plans in one job; each item gets its own status."""

    requests: list[PlanRequest] = Field(min_length=1)


class JobItemResponse(BaseModel):
    """One request of a batch."""

    index: int
    status: JobStatus
    error: dict[str, Any] | None = None


class JobResponse(BaseModel):
    """A job's state. ``error`` is a problem (RFC 9457) when the job failed."""

    model_config = ConfigDict(extra="allow")

    id: str
    status: JobStatus
    kind: Literal["plan", "batch", "tradeoff", "compare"]
    planner: str | None = None
    progress: float = Field(ge=0, le=1)
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    error: dict[str, Any] | None = None
    items: list[JobItemResponse] | None = None
    attempts: int = Field(0, description="Times a worker started this job (a restart resumes it).")
    result_url: str | None = None


class JobListResponse(BaseModel):
    """A page of jobs, newest first; pass ``next_cursor`` as ``cursor`` for the next page."""

    items: list[JobResponse]
    next_cursor: str | None = None
