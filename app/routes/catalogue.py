"""What ships: vehicles, reference cycles, planners."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from fastapi import APIRouter

from app.convert import describe_planner
from app.convert.route import SHIPPED_ROUTES, shipped_route
from app.convert.units import KMH_PER_MPS, PCT_PER_FRACTION
from app.deps import SettingsDep
from app.pool.tasks import register_planner_modules
from app.problems import ApiProblem
from app.schemas.catalogue import (
    CycleResponse,
    CycleSummaryResponse,
    PlannerResponse,
    RouteResponse,
    RouteSummaryResponse,
    VehicleSummaryResponse,
)
from app.schemas.common import PROBLEM_RESPONSES
from solvers import available_planners, cycle_names, get_planner, list_presets, load_cycle, preset_spec

router = APIRouter(tags=["catalogue"], responses={404: PROBLEM_RESPONSES[422] | {"description": "Unknown id"}})


@cache
def _facts(cycle_id: str) -> dict[str, float]:
    f = load_cycle(cycle_id).facts()
    return {
        "duration_s": f["duration_s"],
        "distance_m": f["distance_m"],
        "max_speed_kmh": f["max_speed_mps"] * KMH_PER_MPS,
        "mean_speed_kmh": f["mean_speed_mps"] * KMH_PER_MPS,
        "running_mean_speed_kmh": f["running_mean_speed_mps"] * KMH_PER_MPS,
        "idle_share": f["idle_share"],
        "max_accel_mps2": f["max_accel_mps2"],
        "min_accel_mps2": f["min_accel_mps2"],
    }


@router.get("/vehicles", response_model=list[VehicleSummaryResponse], operation_id="list_vehicles")
def list_vehicles() -> Any:
    """The shipped vehicle presets (id, name, source, the fields that are assumed)."""
    return list_presets()


@router.get("/vehicles/{vehicle_id}", operation_id="get_vehicle")
def get_vehicle(vehicle_id: str) -> dict[str, Any]:
    """A preset's full parameters, in the inline Vehicle shape (with source notes)."""
    if vehicle_id not in {p["id"] for p in list_presets()}:
        raise ApiProblem.of("not-found", f"no vehicle preset {vehicle_id!r}; see /v1/vehicles")
    return preset_spec(vehicle_id)


@router.get("/cycles", response_model=list[CycleSummaryResponse], operation_id="list_cycles")
def list_cycles() -> Any:
    """The shipped reference cycles with their facts."""
    return [{"id": c, "facts": _facts(c)} for c in cycle_names()]


@router.get("/cycles/{cycle_id}", response_model=CycleResponse, operation_id="get_cycle")
def get_cycle(cycle_id: str) -> Any:
    """A reference cycle's trace (time, speed) and facts."""
    if cycle_id not in cycle_names():
        raise ApiProblem.of("not-found", f"no cycle {cycle_id!r}; see /v1/cycles")
    c = load_cycle(cycle_id)
    return {"id": cycle_id, "facts": _facts(cycle_id), "time_s": c.time_s.tolist(),
            "speed_kmh": (c.speed_mps * KMH_PER_MPS).tolist()}


@cache
def _route_body(route_id: str) -> dict[str, Any]:
    r = shipped_route(route_id)
    meta = SHIPPED_ROUTES[route_id]
    elevation = r.elevation_m(r.breaks_m)
    grade = np.tan(r.grade_rad) * PCT_PER_FRACTION
    return {
        "id": route_id, "title": meta.title, "description": meta.description, "length_m": r.length_m,
        "segments": int(r.speed_limit_mps.size),
        "min_speed_limit_kmh": float(r.speed_limit_mps.min() * KMH_PER_MPS),
        "max_speed_limit_kmh": float(r.speed_limit_mps.max() * KMH_PER_MPS),
        "max_grade_pct": float(np.abs(grade).max()), "climb_m": float(np.clip(np.diff(elevation), 0, None).sum()),
        "initial_speed_kmh": r.initial_speed_mps * KMH_PER_MPS, "final_speed_kmh": r.final_speed_mps * KMH_PER_MPS,
        "breaks_m": r.breaks_m.tolist(), "elevation_m": np.asarray(elevation, dtype=float).tolist(),
        "speed_limit_kmh": (r.speed_limit_mps * KMH_PER_MPS).tolist(), "grade_pct": grade.tolist(),
        "curvature_1pm": r.curvature_1pm.tolist(),
    }


_PROFILE_KEYS = ("breaks_m", "elevation_m", "speed_limit_kmh", "grade_pct", "curvature_1pm")


@router.get("/routes", response_model=list[RouteSummaryResponse], operation_id="list_routes")
def list_routes() -> Any:
    """The routes the package ships, with their facts; plan on one with `"route": {"name": id}`."""
    return [{k: v for k, v in _route_body(i).items() if k not in _PROFILE_KEYS} for i in SHIPPED_ROUTES]


@router.get("/routes/{route_id}", response_model=RouteResponse, operation_id="get_route")
def get_route(route_id: str) -> Any:
    """A shipped route's facts and profile (segment ends, elevation, limits, grades)."""
    if route_id not in SHIPPED_ROUTES:
        raise ApiProblem.of("not-found", f"no route {route_id[:100]!r}; see /v1/routes")
    return _route_body(route_id)


@router.get("/planners", response_model=list[PlannerResponse], operation_id="list_planners")
def list_planners(settings: SettingsDep) -> Any:
    """Every planner of this deployment (the built-in families, then those it adds) with its options:
    name, type, unit, default, description, bounds and choices; for `mpc` the `mode` option and each
    mode's options."""
    modules = settings.planner_module_map
    failed = register_planner_modules(modules)
    rows = []
    for name in available_planners():
        row = describe_planner(get_planner(name))
        if name in modules:
            row["module"] = modules[name]
        rows.append(row)
    rows += [{"name": n, "available": False, "options": [], "module": modules[n], "error": why}
             for n, why in failed.items()]
    return rows
