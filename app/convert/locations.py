"""The one table of fields whose API name differs from the ``solvers`` name (a unit in the name).

Each row says where the field sits (its parent path in the request, ``"*"`` for any list index),
its API name and unit, its SI name, and the factor from the API unit to SI. The table serves
both directions, once:

- SI -> API: :func:`api_error` renames the locations of an error raised inside ``solvers``
  (``initial_speed_mps`` -> ``initial_speed_kmh``); ``app.problems.problem_from_exception`` calls
  it, the one place errors become problems.
- API -> SI: :func:`si_options` converts a planner's ``options`` (car following's lead and cut-in
  speeds), and :func:`api_schema` renames the options' JSON schema for the OpenAPI document.

Vehicle fields are absent: the vehicle file format (``solvers.vehicle_spec``) is the API's vehicle
shape and reports errors in its own keys (``motor.max_power_kw``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from app.convert.units import KMH_PER_MPS
from solvers.errors import ProblemError, UnknownPlannerError

__all__ = ["FIELDS", "UnitField", "api_error", "api_loc", "api_schema", "si_options"]

Loc = tuple[str | int, ...]


@dataclass(frozen=True, slots=True)
class UnitField:
    """A field named with a non-SI unit in the API: ``parent`` path, API name, SI name, the factor
    API value -> SI value (None: not a plain factor, e.g. a grade in % against rad; the route
    converter converts it, the table renames it) and both units (for documentation text)."""

    parent: tuple[str, ...]
    api: str
    si: str
    to_si: float | None
    api_unit: str
    si_unit: str


FIELDS: tuple[UnitField, ...] = (
    UnitField((), "initial_speed_kmh", "initial_speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField((), "final_speed_kmh", "final_speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("route", "segments", "*"), "speed_limit_kmh", "speed_limit_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("route", "segments", "*"), "grade_pct", "grade_rad", None, "%", "rad"),
    UnitField(("route", "trace"), "speed_kmh", "speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("route",), "speed_limit_steps_kmh", "speed_limit_steps_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("preferences",), "extra_time_pct", "extra_time", 0.01, "%", "fraction"),
    UnitField(("profile",), "speed_kmh", "speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    # Car following (api.md): the lead's speed, its recorded trace, a cut-in's speed.
    UnitField(("options", "lead_vehicle"), "speed_kmh", "speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("options", "lead_vehicle", "trace"), "speed_kmh", "speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
    UnitField(("options", "cut_in"), "speed_kmh", "speed_mps", 1 / KMH_PER_MPS, "km/h", "m/s"),
)


def _matches(parent: tuple[str, ...], path: Sequence[str | int]) -> bool:
    if len(parent) != len(path):
        return False
    return all((p == "*" and isinstance(x, int)) or p == x for p, x in zip(parent, path, strict=True))


def api_loc(loc: Sequence[str | int]) -> Loc:
    """An error location with the SI names of :data:`FIELDS` renamed to the API's."""
    out = list(loc)
    for k, name in enumerate(out):
        if isinstance(name, str):
            for f in FIELDS:
                if f.si == name and _matches(f.parent, out[:k]):
                    out[k] = f.api
                    break
    return tuple(out)


def api_error(exc: BaseException) -> BaseException:
    """``exc`` with its locations in API names (a copy; ``exc`` itself when nothing is renamed)."""
    if isinstance(exc, ProblemError):
        errors = [(api_loc(loc), msg) for loc, msg in exc.errors]
        if errors == exc.errors and api_loc(exc.loc) == exc.loc:
            return exc
        out = exc.prefixed()  # a copy of the same class, with the same numbers
        out.loc, out.errors = api_loc(exc.loc), errors
        return out
    if isinstance(exc, UnknownPlannerError) and api_loc(exc.loc) != exc.loc:
        renamed = UnknownPlannerError(str(exc), valid=exc.valid, loc=api_loc(exc.loc))
        return renamed
    return exc


def _under(path: tuple[str, ...]) -> list[UnitField]:
    return [f for f in FIELDS if f.parent == path]


def _scaled(value: Any, factor: float) -> Any:
    """Numbers (and lists of numbers) times ``factor``; anything else as it is, for the planner to refuse."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        return value * factor
    if isinstance(value, list | tuple) and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value):
        return [x * factor for x in value]
    return value


def _to_si(obj: Any, path: tuple[str, ...]) -> Any:
    if not isinstance(obj, Mapping):
        return obj
    fields = {f.api: f for f in _under(path)}
    by_si = {f.si: f for f in fields.values()}
    out: dict[str, Any] = {}
    for key, value in obj.items():
        if key in by_si:
            raise ProblemError(f"unknown field {key!r}: the API gives this value as {by_si[key].api!r}", (*path, key))
        f = fields.get(key)
        if f is not None and f.to_si is not None:
            out[f.si] = _scaled(value, f.to_si)
        else:
            out[key] = _to_si(value, (*path, key))
    return out


def si_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """A planner's ``options`` as the planner reads them (SI names and values; see :data:`FIELDS`)."""
    out: dict[str, Any] = _to_si(options, ("options",))
    return out


_SCALED_KEYWORDS = ("default", "minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "const")


def _schema_to_api(schema: Any, path: tuple[str, ...]) -> None:
    """Rename, in place, the properties of ``schema`` (at request ``path``) found in :data:`FIELDS`."""
    if not isinstance(schema, dict):
        return
    for key in ("anyOf", "oneOf", "allOf"):
        for sub in schema.get(key, []):
            _schema_to_api(sub, path)
    props = schema.get("properties")
    if not isinstance(props, dict):
        return
    by_si = {f.si: f for f in _under(path)}
    for name in list(props):
        f = by_si.get(name)
        prop = props.pop(name)
        if f is None:
            _schema_to_api(prop, (*path, name))
            props[name] = prop
            continue
        if f.to_si is not None:
            _scale_schema(prop, 1 / f.to_si)
        if isinstance(prop.get("description"), str):
            prop["description"] = prop["description"].replace(f"({f.si_unit})", f"({f.api_unit})").replace(
                f"Unit: {f.si_unit}.", f"Unit: {f.api_unit}.")
        props[f.api] = prop
        if isinstance(schema.get("required"), list):
            schema["required"] = [f.api if r == name else r for r in schema["required"]]


def _scale_schema(prop: dict[str, Any], factor: float) -> None:
    for key in _SCALED_KEYWORDS:
        if isinstance(prop.get(key), int | float) and not isinstance(prop.get(key), bool):
            prop[key] = prop[key] * factor
    for key in ("items", "anyOf", "oneOf"):
        sub = prop.get(key)
        for s in sub if isinstance(sub, list) else [sub]:
            if isinstance(s, dict):
                _scale_schema(s, factor)


def api_schema(schema: Mapping[str, Any], path: tuple[str, ...] = ("options",)) -> dict[str, Any]:
    """A copy of the JSON schema of a planner's options with the API's names and units (:data:`FIELDS`)."""
    out: dict[str, Any] = copy.deepcopy(dict(schema))
    _schema_to_api(out, path)
    return out
