"""Operations: liveness, readiness, metrics (not under ``/v1``, no API key)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse

from app.problems import ApiProblem

router = APIRouter(tags=["ops"])


@router.get("/healthz", operation_id="healthz")
def healthz() -> dict[str, str]:
    """The process is up."""
    return {"status": "ok"}


@router.get("/readyz", operation_id="readyz", responses={503: {"description": "Database or pool not ready"}})
def readyz(request: Request) -> dict[str, Any]:
    """The database answers and the executor is serving."""
    state = request.app.state
    checks: dict[str, str] = {}
    try:
        checks["database"] = "ok" if state.store.ping() else "failed"
    except Exception as exc:
        checks["database"] = f"failed: {type(exc).__name__}"
    checks["executor"] = "ok" if state.executor.healthy() else "failed"
    if any(v != "ok" for v in checks.values()):
        raise ApiProblem.of("unavailable", "; ".join(f"{k}: {v}" for k, v in checks.items()), checks=checks)
    return {"status": "ok", "checks": checks, "executor": state.settings.executor}


@router.get("/metrics", operation_id="metrics", response_class=PlainTextResponse,
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}})
def metrics(request: Request) -> PlainTextResponse:
    """Prometheus metrics: request latency by route, jobs by status, queue depth, planner duration."""
    return PlainTextResponse(request.app.state.metrics.render(), media_type="text/plain; version=0.0.4")
