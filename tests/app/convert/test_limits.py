"""``app/convert/limits.py``: every request's cost estimated from its inputs and refused before any
work when it is over an operator limit (``ECOPLAN_*``), the same on every endpoint and in the worker."""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.convert import problem_from_request
from app.convert.limits import BYTES_PER_MB, DEFAULT_LIMITS, Limits, request_cost
from app.pool.tasks import run_task_safely
from app.schemas.plan import PlanRequest
from solvers import cycle_names, list_presets
from solvers.planners import get_planner
from tests.app.conftest import SMALL_ROUTE, probe_request

LONG_ROUTE = {"segments": [{"length_m": 50_000, "speed_limit_kmh": 100}, {"length_m": 50_000, "speed_limit_kmh": 80}]}
FINE_DP = {"vehicle": "compact-ev", "route": LONG_ROUTE, "planner": "dp", "options": {"ds_m": 0.01, "dv_mps": 0.001},
           "output_step_m": 100}


class Submitted(list[tuple[str, dict[str, Any]]]):
    """The tasks an app handed to its executor (the spy refuses them: nothing runs)."""


@pytest.fixture()
def spied(make_client: Callable[..., TestClient]) -> Iterator[tuple[TestClient, Submitted]]:
    """An app whose executor records every submitted task and runs none (``RuntimeError``)."""
    c = make_client(workers=1)
    seen = Submitted()
    executor = c.app.state.executor  # type: ignore[attr-defined]

    def submit(kind: str, payload: dict[str, Any], **kw: Any) -> Any:
        seen.append((kind, payload))
        raise RuntimeError("the spy runs nothing")

    executor.submit = submit
    yield TestClient(c.app, raise_server_exceptions=False), seen


def _locs(body: dict[str, Any]) -> list[list[Any]]:
    return [e["loc"] for e in body.get("errors", [])]


def test_a_fine_dp_grid_on_100_km_is_refused_before_any_work(spied: tuple[TestClient, Submitted]) -> None:
    # ds 0.01 m / dv 0.001 m/s on 100 km: the estimate is ~700 GB and hours; once it took 24 s and 2.7 GB
    # in a worker before the planner refused it.
    c, seen = spied
    compare = {**FINE_DP, "planners": ["analytical", "dp"], "options_by_planner": {"dp": FINE_DP["options"]}}
    batch = {"requests": [probe_request(), FINE_DP]}
    for path, body, prefix in (("/v1/plans", FINE_DP, ["body", "options"]), ("/v1/jobs", FINE_DP, ["body", "options"]),
                               ("/v1/jobs", batch, ["body", "requests", 1, "options"]),
                               ("/v1/compare", compare, ["body", "options_by_planner", "dp"])):
        t0 = time.perf_counter()
        r = c.post(path, json=body)
        elapsed = time.perf_counter() - t0
        assert r.status_code == 422, (path, r.status_code, r.text[:300])
        p = r.json()
        assert p["type"].endswith("limit-exceeded"), p
        assert p["setting"] == "ECOPLAN_MAX_MEMORY_MB" and p["limit"] == 2048 and p["given"] > 1e5
        assert "ECOPLAN_MAX_MEMORY_MB" in p["detail"] and "ECOPLAN_MAX_WORK_SECONDS" in p["detail"]
        assert [*prefix, "ds_m"] in _locs(p) and [*prefix, "dv_mps"] in _locs(p), p["errors"]
        assert p["estimate"]["cells"] > 1e11  # the grid's counts behind the figures
        # Refused from the estimate (milliseconds), not after the planner's 24 s: a wide bound, as the
        # suite may share the machine.
        assert elapsed < 5.0, (path, elapsed)
    assert seen == []  # no task reached a worker: no planner was called


def test_mpc_intervals_20000_is_refused_by_its_estimated_time(spied: tuple[TestClient, Submitted]) -> None:
    c, seen = spied
    req = {"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}, "planner": "mpc",
           "options": {"mode": "long_horizon", "intervals": 20_000}}
    for path in ("/v1/plans", "/v1/jobs"):
        r = c.post(path, json=req)
        assert r.status_code == 422, r.text[:300]
        p = r.json()
        assert p["type"].endswith("limit-exceeded") and p["setting"] == "ECOPLAN_MAX_WORK_SECONDS"
        assert _locs(p) == [["body", "options", "intervals"]] and p["limit"] == 300 and p["given"] > 300
        assert p["estimate"]["updates"] >= 20_000
    assert seen == []


def test_a_slow_lead_with_a_long_simulated_time_is_refused(spied: tuple[TestClient, Submitted]) -> None:
    # The run follows the lead until max_time_s: the estimate counts that, not the route's time at its limits.
    c, seen = spied
    lead = {"initial_gap_m": 30, "speed_kmh": 0.5}
    req = {"vehicle": "compact-ev", "route": {"segments": [{"length_m": 30_000, "speed_limit_kmh": 80}]},
           "planner": "mpc", "output_step_m": 50,
           "options": {"mode": "car_following", "lead_vehicle": lead, "max_time_s": 1e6}}
    r = c.post("/v1/plans", json=req)
    assert r.status_code == 422 and r.json()["setting"] == "ECOPLAN_MAX_WORK_SECONDS", r.text[:300]
    assert ["body", "options", "max_time_s"] in _locs(r.json())
    assert seen == []


def test_a_costly_route_is_blamed_when_no_option_is(spied: tuple[TestClient, Submitted]) -> None:
    c, seen = spied
    route = {"segments": [{"length_m": 1_000_000, "speed_limit_kmh": 100}]}
    r = c.post("/v1/plans", json={"vehicle": "compact-ev", "route": route, "planner": "mpc",
                                  "options": {"mode": "path_following"}, "output_step_m": 100})
    assert r.status_code == 422 and r.json()["type"].endswith("limit-exceeded"), r.text[:300]
    assert _locs(r.json()) == [["body", "route"]] and "1000000 m" in r.json()["errors"][0]["msg"]
    assert seen == []


def test_limits_are_the_operators_and_no_option_raises_them(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_work_seconds=0.5, max_memory_mb=64)
    # A setting lowers the limit for everyone...
    r = c.post("/v1/plans", json=probe_request(sleep_s=1.0))
    assert r.status_code == 422 and r.json()["setting"] == "ECOPLAN_MAX_WORK_SECONDS", r.text
    assert _locs(r.json()) == [["body", "options", "sleep_s"]] and r.json()["limit"] == 0.5
    big = probe_request(pad_bytes=100 * BYTES_PER_MB)
    r = c.post("/v1/jobs", json=big)
    assert r.status_code == 422 and r.json()["setting"] == "ECOPLAN_MAX_MEMORY_MB", r.text
    assert c.post("/v1/plans", json=probe_request(sleep_s=0.1)).status_code == 200
    # ... and no client option can raise one: no planner has an option for memory or wall time.
    limit_like = re.compile(r"memory|_mb$|_bytes$|timeout|time_limit|wall|cpu")
    rows = [(p["name"], o["name"]) for p in c.get("/v1/planners").json()
            for o in [*p["options"], *(x for mode in (p.get("modes") or {}).values() for x in mode)]]
    assert len(rows) > 60  # every family's and every mode's options
    names = [f"{planner}.{name}" for planner, name in rows if limit_like.search(name)]
    assert names == ["probe.pad_bytes"]  # the test planner's result padding (costed above), nothing else
    r = c.post("/v1/plans", json={"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "dp",
                                  "options": {"memory_limit_mb": 1e6}})
    assert r.status_code == 422 and _locs(r.json()) == [["body", "options", "memory_limit_mb"]]


def test_the_shipped_benchmarks_fit_the_default_limits() -> None:
    # DP on every shipped cycle at the paper grid (ds 4 m, dv 0.02 m/s), every preset: allowed.
    worst = 0.0
    for vehicle in [p["id"] for p in list_presets()]:
        for cycle in cycle_names():
            req = PlanRequest.model_validate({"vehicle": vehicle, "route": {"cycle": cycle}, "planner": "dp",
                                              "options": {"ds_m": 4, "dv_mps": 0.02}})
            cost = request_cost("plan", req, problem_from_request(req), DEFAULT_LIMITS, get_planner)
            worst = max(worst, cost.seconds / DEFAULT_LIMITS.max_work_seconds,
                        cost.memory_bytes / BYTES_PER_MB / DEFAULT_LIMITS.max_memory_mb)
    assert 0 < worst < 0.1  # an order of magnitude of room


def test_a_batch_is_limited_by_the_sum_of_its_items(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_batch_work_seconds=2.0)
    ok = c.post("/v1/jobs", json={"requests": [probe_request(sleep_s=0.5)] * 3})
    assert ok.status_code == 202, ok.text
    r = c.post("/v1/jobs", json={"requests": [probe_request(sleep_s=0.5)] * 3 + [probe_request(sleep_s=1.0)]})
    assert r.status_code == 422 and r.json()["type"].endswith("limit-exceeded"), r.text
    p = r.json()
    assert p["setting"] == "ECOPLAN_MAX_BATCH_WORK_SECONDS" and _locs(p) == [["body", "requests"]]
    assert p["given"] == pytest.approx(2.54) and "request 3" in p["detail"]


def test_a_compare_sums_its_planners(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_work_seconds=1.0)
    body = {**probe_request(sleep_s=0.6), "planners": ["probe", "probe"]}
    r = c.post("/v1/compare", json=body)
    assert r.status_code == 422 and r.json()["setting"] == "ECOPLAN_MAX_WORK_SECONDS", r.text
    assert _locs(r.json()) == [["body", "planners"]] and r.json()["given"] == pytest.approx(1.22)
    assert c.post("/v1/compare", json={**body, "planners": ["probe"]}).status_code == 200


def test_a_simulated_trace_is_limited_by_its_samples(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_work_seconds=0.05)
    n = 5000
    trace = {"vehicle": "compact-ev", "route": {"trace": {"time_s": list(range(n)), "speed_kmh": [30.0] * n}}}
    r = c.post("/v1/simulate", json=trace)
    assert r.status_code == 422 and r.json()["type"].endswith("limit-exceeded"), r.text[:300]
    assert _locs(r.json()) == [["body", "route"]] and f"{n} points" in r.json()["errors"][0]["msg"]
    assert c.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "ece15"}}).status_code == 200


def test_the_worker_checks_too_and_the_payload_carries_the_cost(spied: tuple[TestClient, Submitted]) -> None:
    # The worker refuses on its own (the CLI, a job resumed under lower limits): before the planner runs.
    req = {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "dp", "output_step_m": 50}
    t0 = time.thread_time()
    ok, body = run_task_safely("plan", {"request": req, "limits": {"max_memory_mb": 1.0}})
    assert not ok and body["type"].endswith("limit-exceeded") and body["setting"] == "ECOPLAN_MAX_MEMORY_MB"
    assert time.thread_time() - t0 < 1.0
    compare = {"request": {**req, "planners": ["dp"]}, "limits": {"max_work_seconds": 1e-3}}
    ok, body = run_task_safely("compare", compare)
    assert not ok and body["setting"] == "ECOPLAN_MAX_WORK_SECONDS"
    assert Limits(max_memory_mb=1.0).max_work_seconds == DEFAULT_LIMITS.max_work_seconds
    # What a worker pool may schedule by: the estimate made before the task was queued.
    c, seen = spied
    c.post("/v1/plans", json=probe_request(sleep_s=0.25))
    c.post("/v1/jobs", json={"requests": [probe_request(sleep_s=0.5)]})
    costs = [payload["cost"] for _, payload in seen]
    assert [x["seconds"] for x in costs] == [pytest.approx(0.26), pytest.approx(0.51)]
    assert all(x["memory_bytes"] > 0 and x["output_nodes"] > 0 for x in costs)
