"""Operations: health, readiness, metrics, request ids, offline docs, body limits."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

from fastapi.testclient import TestClient


def test_health_and_ready(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    deadline = time.monotonic() + 60  # ready once a worker process has imported the numerics
    while (r := client.get("/readyz")).status_code != 200 and time.monotonic() < deadline:
        assert r.status_code == 503 and r.json()["checks"]["database"] == "ok"
        time.sleep(0.1)
    assert r.json()["checks"] == {"database": "ok", "executor": "ok"}


def test_request_id_is_echoed_or_made(client: TestClient) -> None:
    r = client.get("/healthz", headers={"X-Request-ID": "abc-123"})
    assert r.headers["x-request-id"] == "abc-123"
    made = client.get("/healthz").headers["x-request-id"]
    assert len(made) == 32
    r = client.get("/v1/vehicles/nope", headers={"X-Request-ID": "rid-9"})
    assert r.json()["request_id"] == "rid-9"


def test_metrics_series(client: TestClient) -> None:
    client.get("/v1/cycles")
    text = client.get("/metrics").text
    assert 'ecoplan_http_request_duration_seconds_count{method="GET",route="list_cycles",status="200"}' in text
    for name in ("ecoplan_jobs{status=\"queued\"}", "ecoplan_queue_depth", "ecoplan_planner_duration_seconds"):
        assert name in text


def test_docs_need_no_internet(client: TestClient) -> None:
    for page in ("/docs", "/redoc"):
        html = client.get(page).text
        assert "cdn.jsdelivr.net" not in html and "unpkg.com" not in html
        assets = [part.split('"')[0] for part in html.split('src="')[1:]]
        assert assets, page
        for a in assets:
            assert client.get(a).status_code == 200, a


def test_body_too_large_is_413(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_body_bytes=2000, workers=1)
    r = c.post("/v1/simulate", content=b'{"vehicle": "' + b"x" * 3000 + b'"}',
               headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.json()["type"].endswith("too-large")

    def chunked() -> Iterator[bytes]:  # no Content-Length: the limit is enforced while reading
        yield b'{"vehicle": "'
        yield from (b"x" * 500 for _ in range(6))
        yield b'"}'

    r = c.post("/v1/simulate", content=chunked(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.json()["type"].endswith("too-large")
    r = c.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"trace": {
        "time_s": list(range(20)), "speed_kmh": [0.0] * 20}}})
    assert r.status_code != 413


def test_route_points_limit_is_413(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_route_points=10, workers=1)
    r = c.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"trace": {
        "time_s": list(range(20)), "speed_kmh": [10.0] * 20}}})
    assert r.status_code == 413, r.text
    assert r.json()["errors"][0]["loc"] == ["body", "route", "trace"]
