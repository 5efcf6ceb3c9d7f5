"""Cost classes: each task is ``fast`` or ``slow`` by its estimated cost, before it is queued.

A plan is classed by its planner's own estimate (``estimate(problem, options).seconds``, the
figure the operator limits are checked against), a trade-off by one plan per point, a comparison
by the sum of its planners' estimates, a simulation (one evaluation of a cycle or trace) is always
fast. ``fast`` means at most ``fast_max_s`` (``ECOPLAN_FAST_MAX_S``). Both pools keep
``fast_workers`` workers for the fast class (``ECOPLAN_FAST_WORKERS``), so an analytical plan
never waits behind a DP or MPC run.

A task whose payload carries the request's ``cost`` (the server estimated it when it checked the
request: :meth:`app.convert.limits.RequestCost.as_payload`) is classed by it, without a second
estimate. A request that cannot be converted is fast: its worker fails it at the same point, at once. A
planner module without an estimate (``details["unestimated"]``) is slow: its cost is unknown.
Estimates of small requests (up to 16 kB of JSON) are cached: a repeated request is classed once.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import orjson

__all__ = ["CLASSES", "FAST", "SLOW", "cost_class", "estimated_seconds", "payload_cost", "warm_up"]

log = logging.getLogger("ecoplan.pool")
FAST = "fast"
SLOW = "slow"
CLASSES = (FAST, SLOW)
_CACHE_SIZE = 4096
_CACHE_MAX_KEY_BYTES = 16_384  # a longer request (a long trace) is estimated anew each time
_CACHE: OrderedDict[bytes, float | None] = OrderedDict()
_LOCK = threading.Lock()


def payload_cost(payload: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The server's estimate in a task ``payload`` (its ``cost``: :meth:`app.jobs.JobManager.payload`),
    made when it checked the request against the payload's limits; None when it carries none."""
    cost = payload.get("cost")
    return cost if isinstance(cost, Mapping) and isinstance(cost.get("seconds"), int | float) else None


def cost_class(kind: str, payload: Mapping[str, Any], fast_max_s: float) -> str:
    """``"fast"`` or ``"slow"``: the class of a task of ``kind`` with this worker ``payload``."""
    if kind == "simulate":
        return FAST
    cost = payload_cost(payload)
    if cost is not None:
        # Estimated already, when the server checked the request: not again, on the event loop (a
        # WLTC plan's conversion and estimate took 3 ms there for each new request).
        seconds = None if cost.get("unestimated") else float(cost["seconds"])
    else:
        seconds = estimated_seconds(kind, payload)
    return FAST if seconds is not None and seconds <= fast_max_s else SLOW


def estimated_seconds(kind: str, payload: Mapping[str, Any]) -> float | None:
    """The estimated run time (s) of a ``plan``, ``compare`` or ``tradeoff`` task; None when a
    planner gives no estimate; 0.0 for a request its worker will refuse (it cannot be converted)."""
    try:
        key = orjson.dumps([kind, payload.get("request"), payload.get("limits", {}),
                            payload.get("planner_modules", {})], option=orjson.OPT_SORT_KEYS)
    except TypeError:  # not plain JSON data: estimate without the cache
        return _estimate(kind, payload)
    if len(key) > _CACHE_MAX_KEY_BYTES:
        return _estimate(kind, payload)
    # Kept by a 16-byte digest, not the request itself: 4096 requests of up to 16 kB held as keys
    # grew the API process by about 100 MB (measured), the soak's server RSS goal.
    digest = hashlib.blake2b(key, digest_size=16).digest()
    with _LOCK:
        if digest in _CACHE:
            _CACHE.move_to_end(digest)
            return _CACHE[digest]
    value = _estimate(kind, payload)
    with _LOCK:
        _CACHE[digest] = value
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return value


def _estimate(kind: str, payload: Mapping[str, Any]) -> float | None:
    from app.convert import Limits, options_to_si, problem_from_request
    from app.pool.tasks import register_planner_modules
    from app.schemas.plan import CompareRequest, PlanRequest
    from app.schemas.tradeoff import DEFAULT_POINTS, TradeoffRequest
    from solvers.planners import get_planner

    req: PlanRequest | CompareRequest
    try:
        register_planner_modules(payload.get("planner_modules", {}))
        if kind == "plan":
            req = PlanRequest.model_validate(payload["request"])
            runs = [(req.planner, req.options)]
        elif kind == "tradeoff":  # a plan per point (each point costs about one plan)
            treq = TradeoffRequest.model_validate(payload["request"])
            req = treq
            n = len(treq.trip_times_s) if treq.trip_times_s else (treq.points or DEFAULT_POINTS)
            runs = [(treq.planner, treq.options)] * n
        elif kind == "compare":
            req = CompareRequest.model_validate(payload["request"])
            runs = [(name, req.options_by_planner.get(name, req.options)) for name in req.planners]
        else:
            return 0.0
        prob = problem_from_request(req, Limits(**payload.get("limits", {})))
    except Exception as exc:  # the worker answers the problem (the same conversion), at once
        log.debug("cost class of a %s task: not converted (%s); fast", kind, type(exc).__name__)
        return 0.0
    total = 0.0
    for name, options in runs:
        try:
            est = get_planner(name).estimate(prob, options_to_si(options) or None)
        except Exception:  # this planner fails at once in the worker (a comparison runs the others)
            continue
        if est.details.get("unestimated"):
            return None
        total += float(est.seconds)
    return total


def warm_up() -> None:
    """Class one small request of each built-in planner: the server's first real request then
    does not pay the imports and the cycle tables on the event loop (about 0.2 s CPU, measured)."""
    from solvers.planners import REGISTRY

    for name in [n for n in ("analytical", "dp", "mpc") if n in REGISTRY]:
        request = {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "planner": name}
        _estimate("plan", {"request": request, "limits": {}, "planner_modules": {}})
