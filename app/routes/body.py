"""Request bodies read, parsed and validated off the event loop, with clear problems for bad ones.

FastAPI parses a JSON body and validates it with Pydantic on the event loop before the endpoint
runs: for a body of megabytes (a long trace, a batch) that is tens to hundreds of milliseconds in
which the process answers nothing, ``/healthz`` included. :class:`JSONBodyRoute` keeps FastAPI's
OpenAPI description of the body (the endpoint still declares ``body: PlanRequest``) but does the
work itself, in a worker thread once the body is larger than :data:`INLINE_BYTES`, with FastAPI's
own validator for the body field (the same errors, the same locations). It also answers:

- no JSON ``Content-Type``: 415 ``unsupported-media-type`` saying what to send;
- a body that is not JSON: 400 ``bad-request`` with the parser's position;
- a missing body: 422 ``validation`` at ``["body"]``.
"""

from __future__ import annotations

import dataclasses
import email.message
import json
from collections.abc import Callable, Coroutine
from typing import Any

import fastapi.routing
import orjson
from fastapi.dependencies.models import Dependant
from fastapi.dependencies.utils import get_dependant
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute, get_request_handler
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from app.inline import INLINE_BYTES, body_is_small, note_body_bytes
from app.problems import ApiProblem

__all__ = ["INLINE_BYTES", "JSONBodyRoute", "parse_json"]
_STATE_KEY = "ecoplan_body"


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_json(raw: bytes) -> Any:
    """The JSON value of ``raw``; :class:`ApiProblem` ``bad-request`` when it is not JSON.

    orjson first (fast); the standard library for what orjson refuses but JSON allows (numbers
    beyond a double, such as ``1e400``: they reach validation, which names the field).
    """
    try:
        return orjson.loads(raw)
    except orjson.JSONDecodeError:
        pass
    try:
        return json.loads(raw, parse_constant=_reject_constant)
    except (ValueError, UnicodeDecodeError, RecursionError) as err:
        where = f" at position {err.pos}" if isinstance(err, json.JSONDecodeError) else ""
        why = err.msg if isinstance(err, json.JSONDecodeError) else str(err)
        raise ApiProblem.of("bad-request", f"the body is not valid JSON{where}: {why}"[:500]) from None


def _is_json(content_type: str) -> bool:
    message = email.message.Message()
    message["content-type"] = content_type
    sub = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (sub == "json" or sub.endswith("+json"))


async def _body_from_state(request: Request) -> Any:
    return request.state.ecoplan_body


class JSONBodyRoute(APIRoute):
    """An API route whose JSON body is parsed and validated here (off the loop when large)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        # FastAPI builds a handler per inclusion (prefix, router dependencies) with the effective
        # route in a context variable; use it as APIRoute.get_route_handler does.
        route: Any = self
        var = getattr(fastapi.routing, "_effective_route_context_var", None)
        context = var.get() if var is not None else None
        if context is not None and getattr(context, "original_route", None) is self:
            route = context
        field = route.body_field
        if field is None:
            return super().get_route_handler()
        body_param = route.dependant.body_params[0].name
        # The endpoint gets the validated body from a dependency instead of FastAPI's body reader.
        sub = get_dependant(path=route.path_format, call=_body_from_state, name=body_param)
        dependant: Dependant = dataclasses.replace(
            route.dependant, body_params=[], dependencies=[*route.dependant.dependencies, sub])
        inner = get_request_handler(
            dependant=dependant,
            body_field=None,
            status_code=route.status_code,
            response_class=route.response_class,
            response_field=route.response_field,
            response_model_include=route.response_model_include,
            response_model_exclude=route.response_model_exclude,
            response_model_by_alias=route.response_model_by_alias,
            response_model_exclude_unset=route.response_model_exclude_unset,
            response_model_exclude_defaults=route.response_model_exclude_defaults,
            response_model_exclude_none=route.response_model_exclude_none,
            dependency_overrides_provider=route.dependency_overrides_provider,
        )

        def validate(raw: bytes) -> Any:
            value, errors = field.validate(parse_json(raw), {}, loc=("body",))
            if errors:
                raise RequestValidationError(errors)
            return value

        async def handler(request: Request) -> Response:
            raw = await request.body()
            content_type = request.headers.get("content-type", "")
            if raw and not _is_json(content_type):
                shown = f"got {content_type[:100]!r}" if content_type else "got none"
                raise ApiProblem.of("unsupported-media-type",
                                    f"send the body as JSON with 'Content-Type: application/json'; {shown}")
            if not raw:
                raise RequestValidationError([{"type": "missing", "loc": ("body",), "msg": "Field required",
                                               "input": None}])
            note_body_bytes(len(raw))
            value = validate(raw) if body_is_small() else await run_in_threadpool(validate, raw)
            setattr(request.state, _STATE_KEY, value)
            return await inner(request)

        return handler
