"""The work a worker runs: plan, compare, simulate. Pure functions of JSON payloads.

Imported by worker processes (local or Dask); never touches the database or the event loop.
Errors become RFC 9457 problems here (:func:`run_task_safely`), so a worker only ever ships
JSON-able data back. Planners come from the one registry, ``solvers.planners.REGISTRY``; the
deployment's extra planners (``ECOPLAN_PLANNER_MODULES``, in the payload's ``planner_modules``)
are registered into it once per process (:func:`register_planner_modules`).
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import orjson
from pydantic import BaseModel

from app.convert import (
    Limits,
    compare_response,
    compare_row,
    failed_row,
    json_default,
    jsonable,
    options_to_si,
    plan_response,
    prices_from_request,
    problem_from_request,
    simulate_response,
)
from app.convert.limits import request_cost
from app.convert.response import JSON_OPTIONS
from app.pool.classes import payload_cost
from app.problems import ApiProblem, _clean, problem, problem_from_exception
from app.schemas.plan import CompareRequest, PlanRequest, SimulateRequest
from solvers import PlanningProblem, UnknownPlannerError, baseline
from solvers import plan as solvers_plan
from solvers.plan import CancelCheck, Plan, Planner, PlannerFamily, ProgressCallback, WorkEstimate
from solvers.planners import REGISTRY, get_planner, register

__all__ = ["ENCODED", "KINDS", "decode", "encode", "register_planner_modules", "run_task", "run_task_safely"]

ENCODED = "json"


def encode(result: Any) -> bytes:
    """Compact JSON bytes of a response model (or plain data); NaN and inf become null.

    orjson (about 20x faster than ``json`` + :func:`app.problems._clean` on a plan) writes non-finite
    floats as null by itself and models through :func:`~app.convert.response.json_default`;
    anything it cannot serialise goes the slow, general way.
    """
    try:
        return orjson.dumps(result, default=json_default, option=JSON_OPTIONS)
    except TypeError:  # orjson.JSONEncodeError: a type or an integer orjson does not take
        return json.dumps(_clean(_plain(result)), separators=(",", ":"), allow_nan=False).encode()


def _plain(value: Any) -> Any:
    """Response models and NumPy values as plain data, all the way down (the slow path of :func:`encode`)."""
    if isinstance(value, BaseModel | np.ndarray | np.generic):
        return _plain(json_default(value))
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def decode(result: dict[str, Any]) -> dict[str, Any]:
    """The result as a dict, whether or not the worker encoded it."""
    if set(result) == {ENCODED} and isinstance(result[ENCODED], bytes):
        out: dict[str, Any] = orjson.loads(result[ENCODED])
        return out
    return result


def _limits(payload: Mapping[str, Any]) -> Limits:
    return Limits(**payload.get("limits", {}))


# name -> module path of the extra planners registered in this process; those that failed: why
_REGISTERED: dict[str, str] = {}
_FAILED: dict[str, str] = {}


def _unestimated(problem: PlanningProblem, options: Mapping[str, Any] | None = None) -> WorkEstimate:
    """The estimate of a planner module that gives none: nothing known (zeros, flagged)."""
    return WorkEstimate(0, 0.0, 0.0, 0, {"unestimated": 1.0})


def _planner_of(name: str, module_path: str) -> Planner:
    """The planner a module provides: its ``PLANNER`` (renamed to ``name``), else its ``plan`` wrapped."""
    mod: Any = importlib.import_module(module_path)
    family = getattr(mod, "PLANNER", None)
    if family is not None:
        if family.name == name:
            return family  # type: ignore[no-any-return]
        return PlannerFamily(name, family.options, family.plan, family.estimate, family.modes)
    return PlannerFamily(name, object, mod.plan, getattr(mod, "estimate", _unestimated))


def register_planner_modules(modules: Mapping[str, str]) -> dict[str, str]:
    """Register the deployment's extra planners (``{name: module path}``) into the one registry,
    once per process (worker processes get the map with every task). Returns, for each module
    that cannot be loaded, why (the others are registered)."""
    for name, path in modules.items():
        if _REGISTERED.get(name) != path or name not in REGISTRY:
            try:
                planner = _planner_of(name, path)
            except Exception as exc:  # an operator's module: report it, keep the service up
                _FAILED[name] = f"module {path!r} cannot be loaded: {type(exc).__name__}: {exc}"
                continue
            register(planner)
            _REGISTERED[name] = path
            _FAILED.pop(name, None)
    return {name: why for name, why in _FAILED.items() if name in modules}


def _registered(name: str) -> Planner:
    """The planner ``name`` of the registry (an unknown one, or a module that failed to load, raises)."""
    if name in _FAILED and name not in REGISTRY:
        raise UnknownPlannerError(f"planner {name!r}: {_FAILED[name]}", valid=list(REGISTRY), loc=("planner",))
    return get_planner(name)


def _run_planner(
    problem_: PlanningProblem,
    name: str,
    options: Mapping[str, Any],
    progress: ProgressCallback | None,
    cancel: CancelCheck | None,
) -> Plan:
    _registered(name)
    return solvers_plan(problem_, name, options_to_si(options) or None, progress=progress, cancel=cancel)


def _checked(payload: Mapping[str, Any]) -> bool:
    """Whether the server estimated this request against the payload's limits before queueing it;
    then the worker does not estimate it again (0.7 ms of an analytical WLTC plan's 9 ms)."""
    return payload_cost(payload) is not None


def _plan(payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None) -> Any:
    req = PlanRequest.model_validate(payload["request"])
    prob = problem_from_request(req, _limits(payload))
    if not _checked(payload):  # over a limit: refused before the planner runs
        request_cost("plan", req, prob, _limits(payload), _registered)
    result = _run_planner(prob, req.planner, req.options, progress, cancel)
    return plan_response(result, prob, req.output_step_m, prices_from_request(req))


def _compare(payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None) -> Any:
    req = CompareRequest.model_validate(payload["request"])
    prob = problem_from_request(req, _limits(payload))
    if not _checked(payload):
        request_cost("compare", req, prob, _limits(payload), _registered)
    prices = prices_from_request(req)
    base = baseline(prob)
    rows = []
    n = len(req.planners)
    for i, name in enumerate(req.planners):
        def sub_progress(f: float, i: int = i) -> None:
            if progress is not None:
                progress((i + min(max(f, 0.0), 1.0)) / n)

        options = req.options_by_planner.get(name, req.options)
        try:
            result = _run_planner(prob, name, options, sub_progress, cancel)
            # Every row against the one baseline computed above (planners compute the same one).
            rows.append(compare_row(result, prob, base, prices))
        except Exception as exc:
            rows.append(failed_row(name, problem_from_exception(exc)))
    return compare_response(base, rows)


def _simulate(payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None) -> Any:
    return simulate_response(SimulateRequest.model_validate(payload["request"]), _limits(payload))


def _tradeoff(payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None) -> Any:
    from app.convert.tradeoff import run_tradeoff
    from app.schemas.tradeoff import TradeoffRequest

    req = TradeoffRequest.model_validate(payload["request"])
    if req.planner in _FAILED and req.planner not in REGISTRY:
        raise UnknownPlannerError(f"planner {req.planner!r}: {_FAILED[req.planner]}", valid=list(REGISTRY),
                                  loc=("planner",))
    return run_tradeoff(req, _limits(payload), progress, cancel)


KINDS: dict[str, Callable[[Mapping[str, Any], ProgressCallback | None, CancelCheck | None], Any]] = {
    "plan": _plan,
    "compare": _compare,
    "simulate": _simulate,
    "tradeoff": _tradeoff,
}


def run_task(
    kind: str, payload: Mapping[str, Any], progress: ProgressCallback | None = None, cancel: CancelCheck | None = None
) -> Any:
    """Run one task: its response model; raises on failure (see :func:`run_task_safely`)."""
    if kind not in KINDS:
        raise ApiProblem.of("internal", f"unknown task kind {kind!r}")
    register_planner_modules(payload.get("planner_modules", {}))
    return KINDS[kind](payload, progress, cancel)


def run_task_safely(
    kind: str, payload: Mapping[str, Any], progress: ProgressCallback | None = None, cancel: CancelCheck | None = None
) -> tuple[bool, dict[str, Any]]:
    """``(True, result)`` or ``(False, problem)``: nothing but JSON-able data leaves a worker.

    With ``payload["encode"]`` the result is ``{"json": <bytes>}``, serialised here in the worker
    so that the server's event loop only passes bytes on; otherwise it is plain JSON data.
    """
    try:
        result = run_task(kind, payload, progress, cancel)
        if payload.get("encode"):
            return True, {ENCODED: encode(result)}
        out: dict[str, Any] = jsonable(result)
        return True, out
    except MemoryError:
        return False, problem("planner-failed", "the planner ran out of memory")
    except Exception as exc:
        return False, problem_from_exception(exc)
