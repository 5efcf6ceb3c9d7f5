"""No 500 for a client's mistake, no exception text in a 5xx, bodies read off the event loop,
metrics labels from allow-lists."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

import app.routes.body as body_module
from app.store.jobs import JobStore
from tests.app.conftest import SMALL_ROUTE, probe_request

JSON = {"content-type": "application/json"}


def _raw(client: TestClient, path: str, text: str, headers: dict[str, str] | None = None) -> Any:
    return client.post(path, content=text.encode(), headers=JSON if headers is None else headers)


@pytest.mark.parametrize("path", ["/v1/plans", "/v1/simulate", "/v1/compare", "/v1/jobs"])
def test_a_body_not_sent_as_json_says_so(client: TestClient, path: str) -> None:
    body = json.dumps(probe_request())
    for headers in ({}, {"content-type": "text/plain"}, {"content-type": "application/x-www-form-urlencoded"}):
        r = client.post(path, content=body.encode(), headers=headers)
        assert r.status_code == 415, (headers, r.text)
        p = r.json()
        assert p["type"].endswith("unsupported-media-type") and "application/json" in p["detail"]
    r = _raw(client, path, '{"vehicle": ')
    assert r.status_code == 400 and r.json()["type"].endswith("bad-request") and "position" in r.json()["detail"]
    r = _raw(client, path, "")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body"]
    # A JSON subtype is JSON.
    r = client.post(path, content=body.encode(), headers={"content-type": "application/merge-patch+json"})
    assert r.status_code not in (400, 415)


@pytest.mark.parametrize(("field", "text"), [
    (["output_step_m"], "1e-300"), (["output_step_m"], "5e-324"), (["output_step_m"], "1" + "0" * 400),
    (["output_step_m"], "1e400"), (["preferences", "target_trip_time_s"], "1e308"),
    (["preferences", "max_trip_time_s"], "1e308"), (["preferences", "max_accel_mps2"], "1e-9"),
    (["initial_speed_kmh"], "-1"), (["route", "segments", 0, "length_m"], "1e400"),
    (["vehicle", "mass_kg"], "1" + "0" * 400),
])
def test_numbers_out_of_range_name_the_field(client: TestClient, field: list[Any], text: str) -> None:
    req: dict[str, Any] = probe_request()
    req["route"] = json.loads(json.dumps(SMALL_ROUTE))
    if field[0] == "vehicle":
        req["vehicle"] = client.get("/v1/vehicles/compact-ev").json()
    marker = "__NUMBER__"
    target: Any = req
    for key in field[:-1]:
        target = target.setdefault(key, {}) if isinstance(key, str) else target[key]
    target[field[-1]] = marker
    body = json.dumps(req).replace(f'"{marker}"', text)
    for path in ("/v1/plans", "/v1/jobs"):
        r = _raw(client, path, body)
        assert r.status_code == 422, (path, r.status_code, r.text)
        assert r.json()["errors"][0]["loc"] == ["body", *field], r.text


def test_option_overflow_names_the_option(client: TestClient) -> None:
    for text in ("1" + "0" * 400, "1e400"):
        body = json.dumps(probe_request(sleep_s="__N__")).replace('"__N__"', text)
        for path in ("/v1/plans", "/v1/jobs"):
            r = _raw(client, path, body)
            assert r.status_code == 422, (path, r.text)
            assert r.json()["errors"][0]["loc"] == ["body", "options", "sleep_s"], r.text


def test_a_ragged_loss_map_names_the_table(client: TestClient) -> None:
    vehicle = client.get("/v1/vehicles/compact-ev").json()
    vehicle["motor"]["loss"] = {"type": "map", "speed_radps": [0, 500, 1000], "torque_nm": [-200, 0, 200],
                                "loss_w": [[10, 20, 30], [10, 20], [10, 20, 30]]}
    for path in ("/v1/simulate", "/v1/jobs"):
        req = {"vehicle": vehicle, "route": {"cycle": "ece15"}}
        if path == "/v1/jobs":
            req = {**probe_request(), "vehicle": vehicle}
        r = client.post(path, json=req)
        assert r.status_code == 422, r.text
        err = r.json()["errors"][0]
        assert err["loc"] == ["body", "vehicle", "motor", "loss", "loss_w"] and "row 1" in err["msg"], r.text


def test_schema_states_the_bounds(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    prefs = schemas["PreferencesSpec"]["properties"]
    assert prefs["max_accel_mps2"]["minimum"] > 0 and prefs["max_accel_mps2"]["maximum"] == 10
    assert prefs["speed_reduction"]["exclusiveMaximum"] == 1
    step = schemas["PlanRequest"]["properties"]["output_step_m"]
    assert step["minimum"] > 0 and step["maximum"] > step["minimum"]
    seg = schemas["SegmentSpec"]["properties"]
    assert seg["length_m"]["exclusiveMinimum"] == 0 and seg["speed_limit_kmh"]["maximum"] == 300
    assert schemas["VehicleSpec"]["properties"]["mass_kg"]["minimum"] == 50
    trace = schemas["TraceSpec"]["properties"]["speed_kmh"]
    assert trace["items"]["minimum"] == 0 and trace["items"]["maximum"] == 300
    # Every number of every request schema is bounded both ways.
    unbounded = []
    for name, schema in schemas.items():
        if not name.endswith(("Spec", "Request")):
            continue
        for prop, spec in schema.get("properties", {}).items():
            for leaf in _numbers(spec):
                if not ({"minimum", "exclusiveMinimum"} & set(leaf) and {"maximum", "exclusiveMaximum"} & set(leaf)):
                    unbounded.append(f"{name}.{prop}")
    assert not unbounded, unbounded


def _numbers(spec: Any) -> list[dict[str, Any]]:
    """The number schemas inside a property's schema (through anyOf and array items)."""
    if not isinstance(spec, dict):
        return []
    if spec.get("type") in ("number", "integer"):
        return [spec]
    out: list[dict[str, Any]] = []
    for key in ("anyOf", "oneOf", "allOf"):
        for sub in spec.get(key, []):
            out += _numbers(sub)
    if "items" in spec:
        out += _numbers(spec["items"])
    return out


def test_no_exception_text_in_a_5xx(make_client: Callable[..., TestClient], monkeypatch: pytest.MonkeyPatch) -> None:
    c = make_client(workers=1)
    job = c.post("/v1/jobs", json=probe_request()).json()

    def broken(self: JobStore, **kw: Any) -> Any:
        raise RuntimeError("password=hunter2 at /srv/ecoplan/secret.db")

    monkeypatch.setattr(JobStore, "view", broken)
    # A TestClient re-raises server errors unless told not to: this one answers as a server does.
    r = TestClient(c.app, raise_server_exceptions=False).get(f"/v1/jobs/{job['id']}")
    assert r.status_code == 500 and r.json()["type"].endswith("internal")
    assert "hunter2" not in r.text and "secret" not in r.text and "RuntimeError" not in r.text
    assert r.json()["request_id"] == r.headers["x-request-id"]  # what to quote to the operator


def test_large_bodies_are_validated_off_the_event_loop(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    real = body_module.run_in_threadpool

    async def counting(fn: Callable[..., Any], *args: Any) -> Any:
        calls.append(len(args[0]))
        return await real(fn, *args)

    monkeypatch.setattr(body_module, "run_in_threadpool", counting)
    n = 20_000
    req = {"vehicle": "compact-ev", "route": {"trace": {"time_s": list(range(n)), "speed_kmh": [30.0] * n}}}
    r = client.post("/v1/simulate", json=req)
    assert r.status_code == 200, r.text
    assert calls and calls[0] > body_module.INLINE_BYTES
    calls.clear()
    assert client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "ece15"}}).status_code == 200
    assert not calls  # a small body is parsed in place (a thread hop would cost more)


def test_metrics_labels_come_from_allow_lists(client: TestClient) -> None:
    for name in ("analitical", "x" * 90):
        req = probe_request()
        req["planner"] = name
        assert client.post("/v1/plans", json=req).status_code == 422
    client.request("FROBNICATE", "/v1/cycles")
    assert client.post("/v1/plans", json=probe_request()).status_code == 200
    text = client.get("/metrics").text
    assert "analitical" not in text and "x" * 90 not in text and "FROBNICATE" not in text
    assert 'method="other"' in text
    assert 'planner="probe"' in text  # a planner the server has keeps its name
    # An unknown planner is refused before a task exists (no series at all); a name that reached a
    # task some other way would still be counted as "other".
    assert client.app.state.manager._label("analitical") == "other"


def test_a_small_requests_check_runs_on_the_loop_a_large_ones_on_a_check_thread(
        client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    import threading

    from app.jobs import JobManager

    threads: list[str] = []
    real = JobManager.check_request

    def recording(self: JobManager, kind: str, req: Any) -> Any:
        threads.append(threading.current_thread().name)
        return real(self, kind, req)

    monkeypatch.setattr(JobManager, "check_request", recording)
    small = {"vehicle": "compact-ev", "route": {"cycle": "ece15"}}
    n = 20_000
    large = {"vehicle": "compact-ev", "route": {"trace": {"time_s": list(range(n)), "speed_kmh": [30.0] * n}}}
    for req in (small, large):
        r = client.post("/v1/simulate", json=req)
        assert r.status_code == 200, r.text
    loop_thread = client.portal.call(lambda: threading.current_thread().name)  # type: ignore[union-attr]
    assert threads == [loop_thread, threads[1]] and threads[1].startswith("ecoplan-check"), (threads, loop_thread)
