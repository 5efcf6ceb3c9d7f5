"""Planner options described once: a frozen dataclass per planner, each field made with :func:`option`.

A field's metadata says what a client needs to know (one-line doc, SI unit, bounds, choices);
from it come the validation (:func:`parse_options`), the JSON schema of the options object
(:func:`options_schema`, used for the OpenAPI document) and the rows ``GET /v1/planners`` lists
(:func:`describe_options`). Cross-field checks stay in the dataclass's ``__post_init__``.

Supported field types: ``bool``, ``int``, ``float``, ``str`` (with ``choices``), any of those or
``None`` (``float | None``), ``tuple[float, ...]``, a nested options dataclass, and ``Mapping``
(a free-form object; give its ``schema``).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar, Union

from solvers.errors import ProblemError

__all__ = ["OptionInfo", "describe_options", "option", "options_schema", "parse_options"]

T = TypeVar("T")
Loc = tuple[str | int, ...]

# Integers beyond this are refused as option values (a 400-digit number is a typo or an attack,
# and float() of it overflows).
_MAX_ABS_INT = 2**53


@dataclass(frozen=True, slots=True)
class OptionInfo:
    """What a client needs to know about one option (the metadata of :func:`option`)."""

    doc: str
    unit: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] | None = None
    schema: Mapping[str, Any] | None = None  # JSON schema of a free-form (Mapping) option

    def bounds_text(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.lt is not None:
            parts.append(f"< {self.lt:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        return " and ".join(parts)


def option(
    default: Any,
    doc: str,
    *,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Sequence[str] | None = None,
    schema: Mapping[str, Any] | None = None,
) -> Any:
    """A dataclass field for a planner option: default, one-line ``doc``, SI ``unit``, bounds, choices."""
    info = OptionInfo(doc, unit, ge, gt, le, lt, tuple(choices) if choices is not None else None, schema)
    return dataclasses.field(default=default, metadata={"option": info})


def _info(f: dataclasses.Field[Any]) -> OptionInfo:
    info = f.metadata.get("option")
    if not isinstance(info, OptionInfo):
        raise TypeError(f"option {f.name!r} is not declared with solvers.planners.options.option()")
    return info


def _fields(cls: type) -> list[dataclasses.Field[Any]]:
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    return [f for f in dataclasses.fields(cls) if f.init]


_HINTS: dict[type, dict[str, Any]] = {}


def _type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints(cls)``, once per options class: it evaluates every annotation's
    string (~0.1 ms for the analytical options), and every request's estimate and plan parse the
    options (read only: the dict is shared)."""
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = typing.get_type_hints(cls)
    return hints


def _split_optional(hint: Any) -> tuple[Any, bool]:
    """``(X, True)`` for ``X | None``, else ``(hint, False)``."""
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        nullable = len(args) < len(typing.get_args(hint))
        if len(args) == 1:
            return args[0], nullable
        return Union[tuple(args)], nullable  # noqa: UP007 - a runtime union of the remaining types
    return hint, False


def _kind(hint: Any) -> str:
    """One of bool, int, float, str, tuple, mapping, dataclass."""
    if hint is bool:
        return "bool"
    if hint is int:
        return "int"
    if hint is float:
        return "float"
    if hint is str or typing.get_origin(hint) is typing.Literal:
        return "str"
    if typing.get_origin(hint) is tuple:
        return "tuple"
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return "dataclass"
    if hint is Mapping or typing.get_origin(hint) in (Mapping, dict, typing.Mapping):
        return "mapping"
    raise TypeError(f"unsupported option type {hint!r}")


def _number(value: Any, loc: Loc, *, integer: bool) -> float | int:
    what = "a whole number" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProblemError(f"must be {what}; got {_show(value)}", loc)
    if isinstance(value, int) and abs(value) > _MAX_ABS_INT:
        raise ProblemError(f"must be {what} of magnitude at most 2^53; got one with {len(str(abs(value)))} digits",
                           loc)
    if isinstance(value, float) and not math.isfinite(value):
        raise ProblemError(f"must be a finite number; got {value!r}", loc)
    if integer:
        if isinstance(value, float):
            if not value.is_integer():
                raise ProblemError(f"must be a whole number; got {value!r}", loc)
            return int(value)
        return value
    return float(value)


def _check_bounds(x: float, info: OptionInfo, loc: Loc) -> None:
    ok = (
        (info.ge is None or x >= info.ge)
        and (info.gt is None or x > info.gt)
        and (info.le is None or x <= info.le)
        and (info.lt is None or x < info.lt)
    )
    if not ok:
        unit = f" {info.unit}" if info.unit else ""
        raise ProblemError(f"must be {info.bounds_text()}{unit}; got {x:g}", loc)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _value(hint: Any, info: OptionInfo, value: Any, loc: Loc) -> Any:
    base, nullable = _split_optional(hint)
    if value is None:
        if nullable:
            return None
        raise ProblemError("must not be null", loc)
    kind = _kind(base)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ProblemError(f"must be true or false; got {_show(value)}", loc)
        return value
    if kind in ("int", "float"):
        x = _number(value, loc, integer=kind == "int")
        _check_bounds(x, info, loc)
        return x
    if kind == "str":
        choices = info.choices or (typing.get_args(base) if typing.get_origin(base) is typing.Literal else None)
        if not isinstance(value, str):
            raise ProblemError(f"must be a string; got {_show(value)}", loc)
        if choices is not None and value not in choices:
            raise ProblemError(f"must be one of {list(choices)}; got {_show(value)}", loc)
        return value
    if kind == "tuple":
        if not isinstance(value, list | tuple):
            raise ProblemError(f"must be a list of numbers; got {_show(value)}", loc)
        out = []
        for i, item in enumerate(value):
            x = _number(item, (*loc, i), integer=False)
            _check_bounds(x, info, (*loc, i))
            out.append(x)
        return tuple(out)
    if kind == "dataclass":
        return parse_options(base, value, loc=loc)
    if not isinstance(value, Mapping):
        raise ProblemError(f"must be an object; got {_show(value)}", loc)
    return value


def parse_options(cls: type[T], options: Mapping[str, Any] | T | None, *, loc: Loc = ("options",)) -> T:
    """An options dataclass from ``options`` (a mapping, an instance, or None for the defaults).

    Every value is checked against its field's type and bounds; an unknown name, a wrong type, a
    non-finite or out-of-range number is a :class:`ProblemError` located at ``loc + (name,)``.
    A ``ProblemError`` raised by the class's own ``__post_init__`` is located under ``loc``.
    """
    if options is None:
        options = {}
    if isinstance(options, cls):
        return options
    if not isinstance(options, Mapping):
        raise ProblemError(f"must be an object of options; got {_show(options)}", loc)
    fields = _fields(cls)
    names = [f.name for f in fields]
    unknown = [k for k in options if k not in names]
    if unknown:
        raise ProblemError(
            f"unknown option {unknown[0]!r}; valid: {sorted(names)}", (*loc, str(unknown[0])), valid=sorted(names)
        )
    hints = _type_hints(cls)
    kwargs = {f.name: _value(hints[f.name], _info(f), options[f.name], (*loc, f.name))
              for f in fields if f.name in options}
    try:
        return cls(**kwargs)
    except ProblemError as err:
        raise err.prefixed(*loc) from None


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return None
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _type_schema(hint: Any, info: OptionInfo) -> dict[str, Any]:
    base, nullable = _split_optional(hint)
    kind = _kind(base)
    out: dict[str, Any]
    if kind == "bool":
        out = {"type": "boolean"}
    elif kind in ("int", "float"):
        out = {"type": "integer" if kind == "int" else "number"}
        for key, name in (("ge", "minimum"), ("le", "maximum"), ("gt", "exclusiveMinimum"), ("lt", "exclusiveMaximum")):
            bound = getattr(info, key)
            if bound is not None:
                out[name] = bound
    elif kind == "str":
        out = {"type": "string"}
        choices = info.choices or (typing.get_args(base) if typing.get_origin(base) is typing.Literal else None)
        if choices is not None:
            out["enum"] = list(choices)
    elif kind == "tuple":
        item: dict[str, Any] = {"type": "number"}
        for key, name in (("ge", "minimum"), ("le", "maximum"), ("gt", "exclusiveMinimum"), ("lt", "exclusiveMaximum")):
            bound = getattr(info, key)
            if bound is not None:
                item[name] = bound
        out = {"type": "array", "items": item}
    elif kind == "dataclass":
        out = options_schema(base)
    else:
        out = dict(info.schema) if info.schema is not None else {"type": "object"}
    if nullable:
        out = {"anyOf": [out, {"type": "null"}]}
    return out


def options_schema(cls: type) -> dict[str, Any]:
    """The JSON schema (draft 2020-12 / OpenAPI 3.1) of an options object of ``cls``."""
    hints = _type_hints(cls)
    props: dict[str, Any] = {}
    for f in _fields(cls):
        info = _info(f)
        prop = _type_schema(hints[f.name], info)
        unit = f" Unit: {info.unit}." if info.unit else ""
        prop["description"] = info.doc + unit
        default = _default(f)
        if default is not None or f.default is None:
            prop["default"] = default
        props[f.name] = prop
    doc = (cls.__doc__ or "").strip().splitlines()
    return {"type": "object", "title": cls.__name__, "description": doc[0] if doc else "", "properties": props,
            "additionalProperties": False}


def describe_options(cls: type) -> list[dict[str, Any]]:
    """One row per option: name, type, unit, default, doc, bounds and choices (``GET /v1/planners``)."""
    hints = _type_hints(cls)
    rows = []
    for f in _fields(cls):
        info = _info(f)
        base, nullable = _split_optional(hints[f.name])
        kind = _kind(base)
        choices = info.choices or (typing.get_args(base) if typing.get_origin(base) is typing.Literal else None)
        rows.append({
            "name": f.name,
            "type": {"dataclass": "object", "mapping": "object", "tuple": "array"}.get(kind, kind),
            "nullable": nullable,
            "unit": info.unit,
            "default": _default(f),
            "description": info.doc,
            "minimum": info.ge if info.ge is not None else info.gt,
            "maximum": info.le if info.le is not None else info.lt,
            "exclusive_minimum": info.gt is not None,
            "exclusive_maximum": info.lt is not None,
            "choices": list(choices) if choices is not None else None,
        })
    return rows
