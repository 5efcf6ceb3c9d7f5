"""Vehicles, cycles and planners that ship."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict


class VehicleSummaryResponse(BaseModel):
    id: str
    name: str
    source: str
    assumed: list[str]


class CycleFactsResponse(BaseModel):
    duration_s: float
    distance_m: float
    max_speed_kmh: float
    mean_speed_kmh: float
    running_mean_speed_kmh: float
    idle_share: float
    max_accel_mps2: float
    min_accel_mps2: float


class CycleSummaryResponse(BaseModel):
    id: str
    facts: CycleFactsResponse


class CycleResponse(CycleSummaryResponse):
    time_s: list[float]
    speed_kmh: list[float]


class PlannerResponse(BaseModel):
    """A planner and its options (name, default, description with unit)."""

    model_config = ConfigDict(extra="allow")

    name: str
    available: bool
    options: list[dict[str, Any]]
