"""Vehicles, cycles and planners that ship, and the planners' options as the OpenAPI document states them."""

from __future__ import annotations

import functools
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, GetJsonSchemaHandler
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema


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


class RouteSummaryResponse(BaseModel):
    """A route the package ships (`{"route": {"name": id}}` in any request)."""

    id: str
    title: str
    description: str
    length_m: float
    segments: int
    min_speed_limit_kmh: float
    max_speed_limit_kmh: float
    max_grade_pct: float = Field(description="Steepest segment (%, climbing or descending).")
    climb_m: float = Field(description="Sum of the elevation gained (m).")
    initial_speed_kmh: float
    final_speed_kmh: float


class RouteResponse(RouteSummaryResponse):
    """A shipped route with its profile: segment ends (m), elevation there (m), limit and grade per segment."""

    breaks_m: list[float]
    elevation_m: list[float]
    speed_limit_kmh: list[float]
    grade_pct: list[float]
    curvature_1pm: list[float]


class OptionResponse(BaseModel):
    """One planner option, in the API's names and units."""

    name: str
    type: str = Field(description="`number`, `integer`, `boolean`, `string`, `array` or `object`.")
    nullable: bool = Field(description="Whether `null` is a value (for example: no limit).")
    unit: str = Field(description="Unit of the value (empty when it has none).")
    default: Any = Field(description="The value when the option is not given.")
    description: str
    minimum: float | None = Field(None, description="Lower bound (exclusive when `exclusive_minimum`).")
    maximum: float | None = Field(None, description="Upper bound (exclusive when `exclusive_maximum`).")
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    choices: list[str] | None = Field(None, description="The allowed values of a string option.")
    option_schema: dict[str, Any] | None = Field(
        None, alias="schema", description="JSON schema of an object option (its fields, in the API's units)."
    )

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class PlannerResponse(BaseModel):
    """A planner and its options; a planner with modes (`mpc`) lists its `mode` option and, under
    `modes`, each mode's own options (given beside `mode` in the same `options` object)."""

    model_config = ConfigDict(extra="allow")

    name: str
    available: bool
    options: list[OptionResponse]
    modes: dict[str, list[OptionResponse]] | None = None
    module: str | None = Field(None, description="The module of a planner this deployment adds.")
    error: str | None = Field(None, description="Why a planner this deployment adds is not available.")


@functools.cache
def _option_models() -> tuple[type[BaseModel], ...]:
    """One model per built-in planner's options object, whose JSON schema is the planner's own."""
    from app.convert.options import planner_option_schemas  # at schema time: the planners are imported then

    def model(title: str, schema: dict[str, Any]) -> type[BaseModel]:
        def replace(s: dict[str, Any]) -> None:
            s.clear()
            s.update(schema)

        cfg = ConfigDict(title=title, json_schema_extra=replace)
        attrs = {"model_config": cfg, "__module__": __name__, "__doc__": schema.get("description")}
        return type(title, (BaseModel,), attrs)

    return tuple(model(title, schema) for title, schema in planner_option_schemas().items())


class _PlannerOptionsSchema:
    """The JSON schema of ``options``: any of the built-in planners' options objects (components)."""

    def __get_pydantic_json_schema__(self, core_schema: CoreSchema, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        text = ("The options of the planner named in `planner` (`GET /v1/planners` lists them with units, bounds "
                "and defaults); unknown names are refused.")
        models = _option_models()
        if not models:
            return {"type": "object", "description": text}
        # generate_inner registers each model under components and returns its $ref.
        gen = getattr(handler, "generate_json_schema", None)
        refs = [gen.generate_inner(m.__pydantic_core_schema__) if gen else handler(m.__pydantic_core_schema__)
                for m in models]
        # First a free mapping: a deployment may add planners (ECOPLAN_PLANNER_MODULES) the document cannot
        # know, and generated clients that try the alternatives in order then keep every option given.
        free = {"type": "object", "additionalProperties": True, "title": "AnyPlannerOptions",
                "description": "The options of any planner, as a mapping (the service validates them)."}
        return {"anyOf": [free, *refs], "description": text}


PlannerOptions = Annotated[dict[str, Any], _PlannerOptionsSchema()]
"""A request's ``options``: a free mapping at run time (the planner validates it), described in
the OpenAPI document as any of the built-in planners' options objects."""
