"""The FastAPI application: routers mounted once, problems registered once, lifespan wiring.

``create_app(settings)`` builds an app (tests pass their own settings); ``app`` is the one
``uvicorn app.main:app`` serves. ``/docs`` and ``/redoc`` use bundled assets (fastapi-offline).
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable, MutableMapping
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute
from fastapi_offline import FastAPIOffline

from app import problems
from app.heap import freeze_startup_heap
from app.jobs import JobManager
from app.logs import configure as configure_logs
from app.metrics import Metrics
from app.pool import Executor
from app.render import PlotRenderer
from app.routes import ops, playground, v1
from app.schemas.common import finish_openapi
from app.settings import Settings, SettingsError, get_settings
from app.store.jobs import JobStore

__all__ = ["create_app", "make_executor"]  # and ``app``, built on first access

log = logging.getLogger("ecoplan.access")
VERSION = "0.1.0"
Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
ASGIApp = Callable[[Scope, Callable[[], Awaitable[Message]], Callable[[Message], Awaitable[None]]], Awaitable[None]]


def make_executor(settings: Settings) -> Executor:
    """The local process pool, or a Dask client when ``executor`` names a scheduler."""
    if settings.dask_address is not None:
        from app.pool.dask import DaskExecutor

        return DaskExecutor(settings.dask_address, queue_size=settings.queue_size,
                            time_limit_s=settings.job_time_limit_s, cancel_grace_s=settings.cancel_grace_s,
                            fast_max_s=settings.fast_max_s)
    from app.pool.local import LocalPool

    return LocalPool(settings.workers, queue_size=settings.queue_size, time_limit_s=settings.job_time_limit_s,
                     cancel_grace_s=settings.cancel_grace_s, fast_workers=settings.resolved_fast_workers,
                     fast_workers_take_slow=settings.fast_workers_take_slow, fast_max_s=settings.fast_max_s,
                     slow_nice=settings.slow_nice, freeze_heap=settings.freeze_heap)


class EdgeMiddleware:
    """Request id (``X-Request-ID`` echoed or made), body-size limit (413), body read timeout (408),
    latency metric, access log."""

    def __init__(self, app: ASGIApp, *, max_body_bytes: int, metrics: Metrics, read_timeout_s: float = 10.0) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.metrics = metrics
        self.read_timeout_s = read_timeout_s

    async def __call__(self, scope: Scope, receive: Callable[[], Awaitable[Message]],
                       send: Callable[[Message], Awaitable[None]]) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        rid = headers.get("x-request-id", "")
        if not (0 < len(rid) <= 128 and rid.isprintable()):
            rid = uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = rid
        t0 = time.perf_counter()
        status = [500]
        started = [False]

        async def send_wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                started[0] = True
                status[0] = int(message["status"])
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"x-request-id", rid.encode("latin-1"))]
            await send(message)

        declared = headers.get("content-length")
        too_big = declared is not None and declared.isdigit() and int(declared) > self.max_body_bytes
        try:
            if too_big:
                raise _BodyTooLargeError
            # Read the body here, bounded, so a chunked upload past the limit is a 413 too (FastAPI
            # would turn an error raised while it reads into a 400).
            chunks: list[bytes] = []
            size = 0
            more = scope.get("method") in ("POST", "PUT", "PATCH")
            while more:
                try:
                    # A client that stops sending mid-body is cut off, not waited for forever.
                    async with asyncio.timeout(self.read_timeout_s):
                        message = await receive()
                except TimeoutError:
                    raise _BodyTimeoutError from None
                if message["type"] != "http.request":
                    break
                chunk = message.get("body", b"")
                size += len(chunk)
                if size > self.max_body_bytes:
                    raise _BodyTooLargeError
                chunks.append(chunk)
                more = bool(message.get("more_body", False))
            body = b"".join(chunks)
            replayed = [False]

            async def replay() -> Message:
                if not replayed[0]:
                    replayed[0] = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            await self.app(scope, replay if scope.get("method") in ("POST", "PUT", "PATCH") else receive,
                           send_wrapped)
        except _BodyTooLargeError:
            await self._refuse(scope, send_wrapped, problems.problem(
                "too-large", f"the body exceeds {self.max_body_bytes} bytes", limit_bytes=self.max_body_bytes), 413)
        except _BodyTimeoutError:
            await self._refuse(scope, send_wrapped, problems.problem(
                "request-timeout", f"no body data for {self.read_timeout_s:g} s; the connection is closed"), 408)
        except Exception as exc:
            # An error no handler answered: a problem here, inside this layer, so that it carries the
            # request id like every other answer; its text goes to the log, never into the body.
            if started[0]:
                raise
            if problems.is_database_error(exc):
                answer = problems.database_problem(exc)
            else:
                log.error("unhandled error", exc_info=exc, extra={"request_id": rid, "path": scope.get("path")})
                answer = problems.problem("internal", problems.INTERNAL_DETAIL)
            await self._refuse(scope, send_wrapped, answer, int(answer["status"]), keep_alive=True)
        finally:
            # The operation (endpoint name) labels the route: stable and bounded, unlike raw paths.
            path = getattr(scope.get("endpoint"), "__name__", None) or "unmatched"
            elapsed = time.perf_counter() - t0
            self.metrics.observe_request(elapsed, str(scope.get("method", "")), path, status[0])
            log.info("request", extra={"request_id": rid, "method": scope.get("method"), "path": scope.get("path"),
                                       "route": path, "status": status[0], "duration_ms": round(elapsed * 1e3, 2)})

    async def _refuse(self, scope: Scope, send: Callable[[Message], Awaitable[None]], body: dict[str, Any],
                      status: int, *, keep_alive: bool = False) -> None:
        import json

        body = {**body, "instance": scope.get("path"), "request_id": scope.get("state", {}).get("request_id")}
        data = json.dumps(body).encode()
        headers = [(b"content-type", problems.PROBLEM_MEDIA_TYPE.encode()),
                   (b"content-length", str(len(data)).encode())]
        if body.get("retry_after_s"):
            headers.append((b"retry-after", str(body["retry_after_s"]).encode()))
        if not keep_alive:
            headers.append((b"connection", b"close"))  # the rest of the body is not read
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": data})


class _BodyTooLargeError(Exception):
    pass


class _BodyTimeoutError(Exception):
    pass


def _operation_id(route: APIRoute) -> str:
    # Stable ids (the function names): the committed OpenAPI document and clients do not churn.
    return route.name


def create_app(settings: Settings | None = None) -> FastAPI:
    """A configured app; the lifespan opens the database (migrated), starts the executor, resumes jobs."""
    settings = settings or get_settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = JobStore(settings.resolved_database_url, schema=settings.database_schema,
                         timeout_s=settings.database_timeout_s,
                         application_name=f"ecoplan {settings.resolved_instance_id}")
        store.migrate()
        executor = make_executor(settings)
        executor.start()
        manager = JobManager(store=store, executor=executor, settings=settings, metrics=metrics)
        # SVGs are drawn in a process of their own (matplotlib holds the GIL for ~0.3 s a plot).
        plots = PlotRenderer(nice=settings.slow_nice)
        app.state.store, app.state.executor, app.state.manager, app.state.plots = store, executor, manager, plots
        metrics.jobs_by_status = store.count_by_status
        metrics.queue_depth = executor.pending
        metrics.running = executor.running
        metrics.worker_restarts = lambda: int(getattr(executor, "restarts", 0))
        resumed = await manager.start()
        # The check path's imports and first-call caches, then the heap frozen (app.heap): a user's
        # first request does not pay for the imports, no request for a full pass over them.
        await asyncio.to_thread(manager.warm_checks)
        frozen = freeze_startup_heap() if settings.freeze_heap else 0
        logging.getLogger("ecoplan").info("started", extra={"executor": settings.executor, "resumed_jobs": resumed,
                                                            "frozen_objects": frozen})
        try:
            yield
        finally:
            await manager.stop()
            plots.close()
            executor.close()
            store.close()

    app = FastAPIOffline(
        title="ecoplan",
        version=VERSION,
        summary="Energy-optimal speed profiles for electric vehicles.",
        description="Plans, simulations and jobs. SI units inside, units in every field name; errors are RFC 9457 "
        "problems (`application/problem#json`). See docs/service.md.".replace("#", "+"),
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
        # FastAPI's own OpenTelemetry layer: off (logs and Prometheus metrics are ours, above); it
        # otherwise checks the providers and wraps every request and route in middleware.
        telemetry={"tracing": False, "metrics": False, "logs": False, "operation_spans": False},
    )
    app.state.settings = settings
    app.state.metrics = metrics
    app.state.api_keys = settings.api_key_map
    problems.install(app)
    app.include_router(ops.router)
    app.include_router(playground.router)
    app.include_router(v1)
    app.add_middleware(EdgeMiddleware, max_body_bytes=settings.max_body_bytes, metrics=metrics,
                       read_timeout_s=settings.read_timeout_s)
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = finish_openapi(generate())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app


def _default_app() -> FastAPI:
    try:
        settings = get_settings()
    except SettingsError as err:
        # A clean message and exit; no traceback (and no setting's value: it may hold a key).
        print(f"ecoplan: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    configure_logs(settings.log_level)
    return create_app(settings)


def __getattr__(name: str) -> Any:
    # ``app.main:app`` is built on first access, so importing this module reads no environment.
    if name == "app":
        built = _default_app()
        globals()["app"] = built
        return built
    raise AttributeError(name)
