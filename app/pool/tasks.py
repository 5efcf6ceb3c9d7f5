"""The work a worker runs: plan, compare, simulate. Pure functions of JSON payloads.

Imported by worker processes (local or Dask); never touches the database or the event loop.
Errors become RFC 9457 problems here (:func:`run_task_safely`), so a worker only ever ships
JSON-able data back.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Mapping
from typing import Any

import orjson

from app.convert import Limits, evaluation_summary, plan_response, problem_from_request, simulate_response
from app.problems import ApiProblem, _clean, problem, problem_from_exception
from app.schemas.plan import CompareRequest, PlanRequest, SimulateRequest
from solvers import Plan, PlanningProblem, baseline
from solvers import plan as solvers_plan
from solvers.plan import CancelCheck, ProgressCallback

__all__ = ["ENCODED", "KINDS", "decode", "encode", "run_task", "run_task_safely"]

ENCODED = "json"


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def encode(result: Any) -> bytes:
    """Compact JSON bytes; NaN and inf become null (JSON has neither).

    orjson (about 20x faster than ``json`` + :func:`app.problems._clean` on a plan) writes non-finite
    floats as null by itself; anything it cannot serialise goes the slow, general way.
    """
    try:
        return orjson.dumps(result, option=_ORJSON_OPTIONS)
    except TypeError:  # orjson.JSONEncodeError: a type orjson does not know
        return json.dumps(_clean(result), separators=(",", ":"), allow_nan=False).encode()


def decode(result: dict[str, Any]) -> dict[str, Any]:
    """The result as a dict, whether or not the worker encoded it."""
    if set(result) == {ENCODED} and isinstance(result[ENCODED], bytes):
        out: dict[str, Any] = orjson.loads(result[ENCODED])
        return out
    return result


def _limits(payload: Mapping[str, Any]) -> Limits:
    return Limits(**payload.get("limits", {}))


def _run_planner(
    problem_: PlanningProblem,
    name: str,
    options: Mapping[str, Any],
    modules: Mapping[str, str],
    progress: ProgressCallback | None,
    cancel: CancelCheck | None,
) -> Plan:
    """``solvers.plan``, or a planner module named in the settings (``ECOPLAN_PLANNER_MODULES``)."""
    if name in modules:
        mod = importlib.import_module(modules[name])
        result: Plan = mod.plan(problem_, options or None, progress=progress, cancel=cancel)
        return result
    return solvers_plan(problem_, name, options or None, progress=progress, cancel=cancel)


def _plan(
    payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None
) -> dict[str, Any]:
    req = PlanRequest.model_validate(payload["request"])
    prob = problem_from_request(req, _limits(payload))
    result = _run_planner(prob, req.planner, req.options, payload.get("planner_modules", {}), progress, cancel)
    return plan_response(result, prob, req.output_step_m)


def _compare(
    payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None
) -> dict[str, Any]:
    req = CompareRequest.model_validate(payload["request"])
    prob = problem_from_request(req, _limits(payload))
    base = baseline(prob)
    rows: list[dict[str, Any]] = []
    n = len(req.planners)
    for i, name in enumerate(req.planners):
        def sub_progress(f: float, i: int = i) -> None:
            if progress is not None:
                progress((i + min(max(f, 0.0), 1.0)) / n)

        options = req.options_by_planner.get(name, req.options)
        try:
            result = _run_planner(prob, name, options, payload.get("planner_modules", {}), sub_progress, cancel)
            body = plan_response(result, prob, req.output_step_m)
            # Every row against the one baseline computed above (planners compute the same one).
            body["summary"] = evaluation_summary(result.evaluation, prob.preferences, base)  # type: ignore[arg-type]
            rows.append({"planner": name, "status": body["status"], "summary": body["summary"],
                         "solver": body["solver"], "error": None})
        except Exception as exc:
            err = problem_from_exception(exc)
            rows.append({"planner": name, "status": "failed", "summary": None, "solver": None, "error": err})
    base_summary = evaluation_summary(base, prob.preferences)
    return {
        "baseline": {"energy_kwh": base_summary["energy_kwh"], "trip_time_s": base_summary["trip_time_s"],
                     "savings_pct": 0.0},
        "rows": rows,
    }


def _simulate(
    payload: Mapping[str, Any], progress: ProgressCallback | None, cancel: CancelCheck | None
) -> dict[str, Any]:
    return simulate_response(SimulateRequest.model_validate(payload["request"]), _limits(payload))


KINDS: dict[str, Callable[[Mapping[str, Any], ProgressCallback | None, CancelCheck | None], dict[str, Any]]] = {
    "plan": _plan,
    "compare": _compare,
    "simulate": _simulate,
}


def run_task(
    kind: str, payload: Mapping[str, Any], progress: ProgressCallback | None = None, cancel: CancelCheck | None = None
) -> dict[str, Any]:
    """Run one task; raises on failure (see :func:`run_task_safely`)."""
    if kind not in KINDS:
        raise ApiProblem.of("internal", f"unknown task kind {kind!r}")
    return KINDS[kind](payload, progress, cancel)


def run_task_safely(
    kind: str, payload: Mapping[str, Any], progress: ProgressCallback | None = None, cancel: CancelCheck | None = None
) -> tuple[bool, dict[str, Any]]:
    """``(True, result)`` or ``(False, problem)``: nothing but JSON-able data leaves a worker.

    With ``payload["encode"]`` the result is ``{"json": <bytes>}``, serialised here in the worker
    so that the server's event loop only passes bytes on.
    """
    try:
        result = run_task(kind, payload, progress, cancel)
        if payload.get("encode"):
            return True, {ENCODED: encode(result)}
        return True, result
    except MemoryError:
        return False, problem("planner-failed", "the planner ran out of memory")
    except Exception as exc:
        return False, problem_from_exception(exc)
