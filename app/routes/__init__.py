"""One router per resource, gathered once (:data:`v1`) and mounted under ``/v1``."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.deps import get_tenant
from app.routes import catalogue, compare, jobs, plans, simulate

v1 = APIRouter(prefix="/v1", dependencies=[Depends(get_tenant)])
for module in (plans, simulate, compare, jobs, catalogue):
    v1.include_router(module.router)
