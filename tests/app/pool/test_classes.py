"""Cost classes (``app.pool.classes``): a request is fast when its planner's estimate is small."""

from __future__ import annotations

from typing import Any

from app.pool.classes import FAST, SLOW, cost_class, estimated_seconds
from tests.app.conftest import PROBE, SMALL_ROUTE

WLTC = {"cycle": "wltc_class3b"}


def _payload(request: dict[str, Any], **extra: Any) -> dict[str, Any]:
    return {"request": request, "limits": {}, "planner_modules": {}, **extra}


def _plan(planner: str, route: dict[str, Any] = WLTC, **options: Any) -> dict[str, Any]:
    return _payload({"vehicle": "compact-ev", "route": route, "planner": planner, "options": options})


def test_analytical_and_simulate_are_fast_dp_and_mpc_slow() -> None:
    assert cost_class("plan", _plan("analytical"), 0.25) == FAST
    assert cost_class("simulate", _payload({"vehicle": "compact-ev", "route": WLTC}), 0.25) == FAST
    assert cost_class("plan", _plan("dp"), 0.25) == SLOW
    assert cost_class("plan", _plan("mpc"), 0.25) == SLOW
    # The class follows the estimate: a DP on a short route at a coarse grid is cheap.
    coarse = _plan("dp", SMALL_ROUTE, ds_m=25.0, dv_mps=0.5)
    seconds = estimated_seconds("plan", coarse)
    assert seconds is not None and cost_class("plan", coarse, seconds) == FAST
    assert cost_class("plan", coarse, seconds * 0.99) == SLOW


def test_compare_is_classed_by_the_sum_of_its_planners() -> None:
    def compare(*planners: str) -> dict[str, Any]:
        return _payload({"vehicle": "compact-ev", "route": WLTC, "planners": list(planners)})

    assert cost_class("compare", compare("analytical"), 0.25) == FAST
    assert cost_class("compare", compare("analytical", "dp"), 0.25) == SLOW
    both = estimated_seconds("compare", compare("analytical", "dp"))
    one = estimated_seconds("plan", _plan("dp"))
    assert both is not None and one is not None and both > one
    # A planner of the comparison that does not exist fails at once in the worker: it adds nothing.
    assert estimated_seconds("compare", compare("analytical", "no-such")) == estimated_seconds(
        "compare", compare("analytical"))


def test_invalid_requests_are_fast_and_planners_without_estimate_slow(registry: None) -> None:
    bad = _payload({"vehicle": "compact-ev", "route": {"cycle": "no-such-cycle"}, "planner": "dp"})
    assert estimated_seconds("plan", bad) == 0.0 and cost_class("plan", bad, 0.25) == FAST
    modules = {"plain": "tests.app.pool.plain_planner", "probe": PROBE.split("=", 1)[1]}
    plain = _payload({"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "plain"}, planner_modules=modules)
    assert estimated_seconds("plan", plain) is None and cost_class("plan", plain, 1e9) == SLOW
    probe = {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "probe"}
    assert cost_class("plan", _payload(probe, planner_modules=modules), 0.25) == FAST
    slow_probe = {**probe, "options": {"sleep_s": 1.0}}
    assert cost_class("plan", _payload(slow_probe, planner_modules=modules), 0.25) == SLOW


def test_a_payload_with_the_servers_cost_is_classed_by_it_without_a_second_estimate() -> None:
    from app.convert import Limits, problem_from_request
    from app.convert.limits import request_cost
    from app.schemas.plan import PlanRequest
    from solvers.planners import get_planner

    for planner in ("analytical", "dp"):
        payload = _plan(planner)
        req = PlanRequest.model_validate(payload["request"])
        cost = request_cost("plan", req, problem_from_request(req, Limits()), Limits(), get_planner).as_payload()
        assert cost["unestimated"] == 0.0
        # The same class as the pool's own estimate, from the figure the server's check made.
        assert cost_class("plan", {**payload, "cost": cost}, 0.25) == cost_class("plan", payload, 0.25)
    # The cost is what is read: a request the pool could not even convert is classed by it.
    unreadable = _payload({"route": "not a route"})
    assert cost_class("plan", unreadable, 0.25) == FAST  # no cost: not converted, so fast (fails at once)
    assert cost_class("plan", {**unreadable, "cost": {"seconds": 3.0}}, 0.25) == SLOW
    assert cost_class("plan", {**unreadable, "cost": {"seconds": 0.1}}, 0.25) == FAST
    # A planner without an estimate stays slow: its seconds (0) are unknown, not small.
    assert cost_class("plan", {**unreadable, "cost": {"seconds": 0.0, "unestimated": 1.0}}, 0.25) == SLOW
