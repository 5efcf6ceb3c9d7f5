"""The one mapping of errors and non-success planner statuses to RFC 9457 problems.

``solvers.errors`` classes, the non-success :class:`~solvers.status.Status` values, the worker
pool's failures and the service's own refusals (queue full, not found, ...) all become a
problem here; routes raise :class:`ApiProblem` or let a ``solvers`` error through and never
build error bodies. :func:`problem_from_exception` is pure (worker processes use it too);
:func:`install` registers the handlers on the app once.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from app.convert.locations import api_error
from app.schemas.common import UNION_TAGS
from solvers.errors import (
    EcoplanError,
    InfeasibleRouteError,
    PlannerError,
    ProblemError,
    TraceMissError,
    UnknownPlannerError,
)
from solvers.status import Status

__all__ = [
    "PROBLEM_MEDIA_TYPE",
    "ApiProblem",
    "database_problem",
    "install",
    "is_database_error",
    "problem",
    "problem_from_exception",
    "status_problem",
]

PROBLEM_MEDIA_TYPE = "application/problem+json"
_INFEASIBLE_MEMBERS = ("s_m", "segment_index", "constraint", "needed", "limit")
_TYPE_PREFIX = "urn:ecoplan:problem:"
log = logging.getLogger("ecoplan.problems")

# slug -> (HTTP status, title): the one table of problem types.
PROBLEM_TYPES: dict[str, tuple[int, str]] = {
    "validation": (422, "The request is invalid"),
    "bad-request": (400, "The request cannot be read"),
    "infeasible-route": (422, "No profile satisfies the route"),
    "trace-miss": (422, "The powertrain cannot follow the trace"),
    "unknown-planner": (422, "Unknown or unavailable planner"),
    "planner-status": (422, "The planner found no usable plan"),
    "planner-cancelled": (409, "The run was cancelled"),
    "planner-failed": (500, "The planner failed"),
    "worker-crashed": (500, "The worker process died"),
    "time-limit": (504, "The planner ran past its time limit"),
    "sync-timeout": (504, "Still running: follow the job"),
    "timeout-cancelled": (504, "Not done in time: cancelled"),
    "queue-full": (429, "Too much work queued"),
    "too-large": (413, "The request is too large"),
    "unauthorized": (401, "Missing or wrong API key"),
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "not-finished": (409, "The job has not finished"),
    "idempotency-mismatch": (422, "The Idempotency-Key was used with a different body"),
    "unavailable": (503, "The service is not ready"),
    "internal": (500, "Internal error"),
    "unsupported-media-type": (415, "The body must be JSON"),
    "request-timeout": (408, "The request did not arrive in time"),
    "headers-too-large": (431, "The request headers are too large"),
    "job-failed": (409, "The job ended without a result"),
    "limit-exceeded": (422, "The request exceeds a server limit"),
    "result-not-stored": (500, "The result could not be stored"),
}

INTERNAL_DETAIL = "an internal error occurred; the server log has the details (quote the request_id)"
DATABASE_RETRY_AFTER_S = 5
"""Retry-After (s) of a 503 for a database that does not answer."""


def _clean(value: Any) -> Any:
    """JSON-safe numbers: NaN and inf become None (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # NumPy scalars
        return _clean(value.item())
    return value


def problem(
    slug: str,
    detail: str = "",
    *,
    errors: Iterable[tuple[Sequence[str | int], str]] = (),
    status: int | None = None,
    **extensions: Any,
) -> dict[str, Any]:
    """A problem body of type ``slug`` (a key of :data:`PROBLEM_TYPES`)."""
    code, title = PROBLEM_TYPES[slug]
    body: dict[str, Any] = {
        "type": _TYPE_PREFIX + slug,
        "title": title,
        "status": status or code,
        "detail": detail,
    }
    errs = [{"loc": list(loc), "msg": msg} for loc, msg in errors]
    if errs:
        body["errors"] = errs
    body.update({k: _clean(v) for k, v in extensions.items()})
    return body


class ApiProblem(Exception):  # noqa: N818 - it is the problem to answer with
    """Raise to answer with a problem; ``headers`` are added to the response (``Retry-After``)."""

    def __init__(self, body: dict[str, Any], headers: Mapping[str, str] | None = None) -> None:
        super().__init__(body.get("detail") or body.get("title"))
        self.body = body
        self.headers = dict(headers or {})

    @classmethod
    def of(cls, slug: str, detail: str = "", headers: Mapping[str, str] | None = None, **kw: Any) -> ApiProblem:
        return cls(problem(slug, detail, **kw), headers)

    @property
    def status(self) -> int:
        return int(self.body["status"])


def problem_from_exception(exc: BaseException, loc_prefix: Sequence[str | int] = ("body",)) -> dict[str, Any]:
    """The problem for an exception, most specific class first; unknown exceptions are ``internal``."""
    pre = tuple(loc_prefix)
    exc = api_error(exc)  # solvers' SI field names -> the API's (app/convert/locations.py)
    if isinstance(exc, ApiProblem):
        return exc.body
    if isinstance(exc, InfeasibleRouteError):
        return problem(
            "infeasible-route",
            exc.msg,
            errors=[((*pre, *loc), m) for loc, m in exc.errors],
            s_m=exc.s_m,
            segment_index=exc.segment_index,
            constraint=exc.constraint,
            needed=exc.needed,
            limit=exc.limit,
            **{k: v for k, v in exc.details.items() if k not in _INFEASIBLE_MEMBERS},
        )
    if isinstance(exc, TraceMissError):
        return problem("trace-miss", exc.msg, errors=[((*pre, *loc), m) for loc, m in exc.errors], **exc.details)
    if isinstance(exc, ProblemError):
        return problem("validation", str(exc), errors=[((*pre, *loc), m) for loc, m in exc.errors], **exc.details)
    if isinstance(exc, UnknownPlannerError):
        return problem("unknown-planner", str(exc), errors=[((*pre, *exc.loc), str(exc))], valid=exc.valid)
    if isinstance(exc, PlannerError):
        return problem("planner-failed", _own_text(exc))
    if is_database_error(exc):
        return database_problem(exc)
    # No exception text in a 5xx body (it can name hosts, paths, databases): the log has it.
    log.error("internal error", exc_info=exc)
    return problem("internal", INTERNAL_DETAIL)


def _own_text(exc: BaseException) -> str:
    """A planner error's own message, without the text of the backend error it wraps
    (``"the QP solver failed: <backend text>"`` keeps ``"the QP solver failed"``)."""
    text = str(exc)
    if exc.__cause__ is not None or exc.__context__ is not None:
        log.warning("planner error: %s", text, exc_info=exc)
        text = text.split(": ", 1)[0]
    return text[:1000]


def is_database_error(exc: BaseException) -> bool:
    """Raised by SQLAlchemy or a database driver."""
    from sqlalchemy.exc import SQLAlchemyError

    return isinstance(exc, SQLAlchemyError)


def database_problem(exc: BaseException) -> dict[str, Any]:
    """503 (retry later) for a database that does not answer, else a generic 500; neither names the
    database (its host, port and name stay in the log)."""
    from app.store.errors import is_transient

    if is_transient(exc):
        log.warning("database unavailable: %s", type(exc).__name__, exc_info=exc)
        return problem("unavailable", f"the job database is not answering; retry in {DATABASE_RETRY_AFTER_S} s",
                       retry_after_s=DATABASE_RETRY_AFTER_S)
    log.error("database error", exc_info=exc)
    return problem("internal", INTERNAL_DETAIL)


def status_problem(status: Status, planner: str, detail: str = "", **numbers: Any) -> dict[str, Any]:
    """The problem for a planner run that ended without a usable plan."""
    text = f"planner {planner!r}: {status.message} {detail}".strip()
    if status is Status.CANCELLED:
        return problem("planner-cancelled", text, planner=planner, planner_status=status.value)
    if status is Status.NUMERICAL_ERROR:
        return problem("planner-failed", text, planner=planner, planner_status=status.value, **numbers)
    return problem("planner-status", text, planner=planner, planner_status=status.value, **numbers)


def install(app: Any) -> None:
    """Register the exception handlers on a FastAPI app (once, in ``app/main.py``)."""
    from fastapi import Request
    from fastapi.exceptions import RequestValidationError
    from starlette.exceptions import HTTPException as StarletteHTTPException
    from starlette.responses import JSONResponse

    def respond(request: Request, body: dict[str, Any], headers: Mapping[str, str] | None = None) -> JSONResponse:
        body = dict(body)
        body.setdefault("instance", request.url.path)
        rid = getattr(request.state, "request_id", None)
        if rid:
            body["request_id"] = rid
        return JSONResponse(body, status_code=int(body["status"]), headers=dict(headers or {}),
                            media_type=PROBLEM_MEDIA_TYPE)

    async def on_api_problem(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ApiProblem)
        return respond(request, exc.body, exc.headers)

    def retry_headers(body: dict[str, Any]) -> dict[str, str]:
        return {"Retry-After": str(body["retry_after_s"])} if body.get("retry_after_s") else {}

    async def on_ecoplan(request: Request, exc: Exception) -> JSONResponse:
        return respond(request, problem_from_exception(exc))

    async def on_database(request: Request, exc: Exception) -> JSONResponse:
        body = database_problem(exc)
        return respond(request, body, retry_headers(body))

    async def on_validation(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        errors = []
        for e in exc.errors():
            loc = [x for x in e.get("loc", ()) if not (isinstance(x, str) and (x in UNION_TAGS or "[" in x))]
            msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
            errors.append((loc, msg))
        detail = "; ".join(f"{'.'.join(map(str, loc))}: {m}" for loc, m in errors[:5])
        return respond(request, problem("validation", detail, errors=errors))

    async def on_http(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        slug = {400: "bad-request", 401: "unauthorized", 404: "not-found", 405: "method-not-allowed",
                413: "too-large", 415: "unsupported-media-type"}.get(
            exc.status_code, "internal"
        )
        body = problem(slug, str(exc.detail) if exc.status_code < 500 else INTERNAL_DETAIL, status=exc.status_code)
        if slug == "internal":
            body["title"] = "HTTP error"
        return respond(request, body, getattr(exc, "headers", None))

    async def on_other(request: Request, exc: Exception) -> JSONResponse:
        if is_database_error(exc):
            return await on_database(request, exc)
        log.error("unhandled error on %s", request.url.path, exc_info=exc,
                  extra={"request_id": getattr(request.state, "request_id", None)})
        return respond(request, problem("internal", INTERNAL_DETAIL))

    from sqlalchemy.exc import SQLAlchemyError

    app.add_exception_handler(ApiProblem, on_api_problem)
    app.add_exception_handler(SQLAlchemyError, on_database)
    app.add_exception_handler(EcoplanError, on_ecoplan)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    app.add_exception_handler(Exception, on_other)
