"""Shapes shared by every resource: the RFC 9457 problem and a strict base model."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class StrictModel(BaseModel):
    """Request parts: unknown fields are an error (a typo must not be ignored); no NaN or inf."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# Tags of the unions below; they appear in Pydantic's error locations and are removed from the
# problem's ``loc`` so that it names the field as the client wrote it.
UNION_TAGS = frozenset({"preset", "inline", "physical", "coast_down", "plan", "batch", "one", "per_piece", "float"})


def key_tag(present: str, yes: str, no: str) -> Any:
    """A discriminator: ``yes`` when the object has key ``present``, else ``no`` (non-objects: ``no``)."""

    def pick(value: Any) -> str:
        if isinstance(value, dict):
            return yes if present in value else no
        return yes if hasattr(value, present) and getattr(value, present, None) is not None else no

    return pick


class ValidationItem(BaseModel):
    """One invalid field: its location (``["body", "route", "segments", 0, "length_m"]``) and why."""

    loc: list[str | int]
    msg: str


class ProblemResponse(BaseModel):
    """An RFC 9457 problem (``application/problem+json``). Extension members depend on ``type``:
    infeasible routes add ``s_m``, ``segment_index``, ``constraint``, ``needed``, ``limit``."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(examples=["urn:ecoplan:problem:infeasible-route"])
    title: str
    status: int
    detail: str = ""
    instance: str | None = None
    errors: list[ValidationItem] = Field(default_factory=list)
    request_id: str | None = None


PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ProblemResponse, "content": {"application/problem+json": {}}, "description": text}
    for code, text in (
        (401, "Missing or wrong API key"),
        (413, "Body, route or batch too large"),
        (422, "Invalid or infeasible input"),
        (429, "Queue full; retry after `Retry-After` seconds"),
        (500, "Planner or worker failure"),
        (504, "Timed out"),
    )
}
