"""Annotated dependency aliases: a route's signature says what it needs; tests override them."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.jobs import JobManager
from app.pool import Executor
from app.problems import ApiProblem
from app.render import PlotRenderer
from app.settings import Settings
from app.store.jobs import JobStore

__all__ = ["JobManagerDep", "JobStoreDep", "PlotsDep", "SettingsDep", "TenantDep", "WorkerPoolDep"]

# Every dependency is ``async def`` although none awaits: FastAPI runs a plain ``def`` dependency
# in a worker thread, a hand-off (and GIL switch) per dependency per request that cost more CPU than
# the dependency itself.

OPEN_TENANT = "public"


async def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


async def get_store(request: Request) -> JobStore:
    store: JobStore = request.app.state.store
    return store


async def get_pool(request: Request) -> Executor:
    pool: Executor = request.app.state.executor
    return pool


async def get_manager(request: Request) -> JobManager:
    manager: JobManager = request.app.state.manager
    return manager


async def get_plots(request: Request) -> PlotRenderer:
    plots: PlotRenderer = request.app.state.plots
    return plots


_bearer = HTTPBearer(auto_error=False, description="An API key, when the service has keys configured.")


async def get_tenant(request: Request, _creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> str:
    """The tenant of the request's API key (``Authorization: Bearer <key>``); open service: ``public``."""
    keys: dict[str, str] = request.app.state.api_keys
    if not keys:
        return OPEN_TENANT
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    token = token.strip()
    tenant: str | None = None
    if scheme.lower() == "bearer" and token:
        # Compare against every key, always: the time taken does not tell which key nearly matched.
        for key, name in keys.items():
            if hmac.compare_digest(key.encode(), token.encode()):
                tenant = name
    if tenant is None:
        raise ApiProblem.of(
            "unauthorized", "send 'Authorization: Bearer <key>' with a valid API key",
            headers={"WWW-Authenticate": 'Bearer realm="ecoplan"'},
        )
    request.state.tenant = tenant
    return tenant


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
JobStoreDep = Annotated[JobStore, Depends(get_store)]
WorkerPoolDep = Annotated[Executor, Depends(get_pool)]
JobManagerDep = Annotated[JobManager, Depends(get_manager)]
TenantDep = Annotated[str, Depends(get_tenant)]
PlotsDep = Annotated[PlotRenderer, Depends(get_plots)]
