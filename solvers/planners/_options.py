"""Planner options from a mapping: unknown names are an error listing the valid ones."""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from solvers.errors import ProblemError, UnknownPlannerError

T = TypeVar("T")


def parse_options(cls: type[T], options: Mapping[str, Any] | T | None, planner: str) -> T:
    """An options dataclass instance from ``options`` (a mapping, an instance, or None).

    Unknown keys raise :class:`UnknownPlannerError` naming ``options.<key>`` and the valid keys;
    a value the dataclass rejects (``ValueError``) becomes a :class:`ProblemError` at that key.
    """
    if options is None:
        return cls()
    if isinstance(options, cls):
        return options
    if not isinstance(options, Mapping):
        raise ProblemError(f"must be an object of {planner} options", ("options",))
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise UnknownPlannerError(
            f"unknown option(s) {unknown} for planner {planner!r}; valid: {sorted(names)}",
            valid=sorted(names),
            loc=("options", unknown[0]),
        )
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, value in options.items():
        hint = hints.get(key)
        # JSON has no tuples; accept lists for tuple-typed options.
        if isinstance(value, list) and typing.get_origin(hint) is tuple:
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except ProblemError as err:
        raise err.prefixed("options") from None
    except (TypeError, ValueError) as err:
        raise ProblemError(str(err), ("options",)) from None
