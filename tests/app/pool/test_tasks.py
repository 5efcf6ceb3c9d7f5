"""``app/pool/tasks.py``: one planner registry (the deployment's planners registered into it), typed
responses encoded as before, option typos answered at the option."""

from __future__ import annotations

import orjson
import pytest

from app.pool.tasks import encode, register_planner_modules, run_task, run_task_safely
from app.schemas.plan import PlanResponse
from solvers.planners import REGISTRY, get_planner
from tests.app import probe_planner
from tests.app.conftest import probe_request


def test_extra_planners_join_the_one_registry(registry: None) -> None:
    register_planner_modules({"probe": "tests.app.probe_planner", "probe2": "tests.app.probe_planner",
                              "plain": "tests.app.pool.plain_planner"})
    assert get_planner("probe") is probe_planner.PLANNER
    # Registered under the deployment's name, with the module's options.
    assert get_planner("probe2").name == "probe2" and get_planner("probe2").options is probe_planner.ProbeOptions
    plain = get_planner("plain")
    assert plain.name == "plain" and plain.options is object and plain.estimate.__name__ == "_unestimated"
    n = len(REGISTRY)
    register_planner_modules({"probe": "tests.app.probe_planner"})  # once per process
    assert len(REGISTRY) == n


def test_a_module_that_cannot_load_is_reported_not_raised(registry: None) -> None:
    failed = register_planner_modules({"ghost": "tests.app.pool.no_such_module", "probe": "tests.app.probe_planner"})
    assert set(failed) == {"ghost"} and "no_such_module" in failed["ghost"] and "probe" in REGISTRY
    ok, body = run_task_safely("plan", {"request": {**probe_request(), "planner": "ghost"},
                                        "planner_modules": {"ghost": "tests.app.pool.no_such_module"}})
    assert not ok and body["type"].endswith("unknown-planner") and "cannot be loaded" in body["detail"]


def test_task_runs_a_registered_planner_and_returns_the_typed_response(registry: None) -> None:
    payload = {"request": probe_request(), "planner_modules": {"probe": "tests.app.probe_planner"}}
    result = run_task("plan", payload)
    assert isinstance(result, PlanResponse) and result.planner == "probe"
    ok, plain = run_task_safely("plan", payload)
    assert ok and plain["summary"]["energy_kwh"] == pytest.approx(result.summary.energy_kwh, rel=1e-12)
    ok, encoded = run_task_safely("plan", {**payload, "encode": True})
    again = orjson.loads(encoded["json"])
    assert ok and again["summary"] == plain["summary"] and again["profile"] == plain["profile"]


def test_option_typo_is_answered_at_the_option(registry: None) -> None:
    ok, body = run_task_safely("plan", {"request": probe_request(sleepy=1),
                                        "planner_modules": {"probe": "tests.app.probe_planner"}})
    assert not ok and body["type"].endswith(":validation") and body["status"] == 422
    assert body["errors"][0]["loc"] == ["body", "options", "sleepy"] and "sleep_s" in body["errors"][0]["msg"]


def test_encode_falls_back_for_what_orjson_refuses() -> None:
    big = {"n": 2**70, "x": float("nan")}
    assert orjson.loads(encode(big)) == {"n": 2**70, "x": None}
