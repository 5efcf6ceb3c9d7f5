"""One router per resource, gathered once (:data:`v1`) and mounted under ``/v1``."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.deps import get_tenant
from app.routes import catalogue, compare, jobs, plans, simulate, tradeoff
from app.schemas.common import problem_responses

# Every /v1 operation asks for the API key (when keys are configured): 401 documented once here.
v1 = APIRouter(prefix="/v1", dependencies=[Depends(get_tenant)], responses=problem_responses(401))
for module in (plans, simulate, compare, tradeoff, jobs, catalogue):
    v1.include_router(module.router)
