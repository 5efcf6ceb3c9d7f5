"""``POST /v1/tradeoff`` through HTTP: the front, its order, its plot, the job form and the cost bound."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from solvers.planners.trip_time import TRIP_TIME_RTOL
from solvers.tradeoff import points_rtol
from tests.app.conftest import probe_request, wait_for

ROUTE: dict[str, Any] = {
    "segments": [{"length_m": 900, "speed_limit_kmh": 50}, {"length_m": 1200, "speed_limit_kmh": 80, "grade_pct": 1}],
    "stops": [{"s_m": 900, "dwell_s": 10}],
}
DP = {"ds_m": 10, "dv_mps": 0.1, "grid_error": False}


def _request(planner: str = "analytical", **more: Any) -> dict[str, Any]:
    return {"vehicle": "compact-ev", "route": ROUTE, "planner": planner, "options": DP if planner == "dp" else {},
            **more}


@pytest.mark.parametrize("planner", ["analytical", "dp"])
def test_front_from_the_fastest_never_rises(client: TestClient, planner: str) -> None:
    r = client.post("/v1/tradeoff", json=_request(planner, points=5, max_slowdown_pct=20))
    assert r.status_code == 200, r.text
    front = r.json()
    pts = front["points"]
    assert len(pts) == 5 and front["planner"] == planner
    assert pts[0]["fastest"] and pts[0]["trip_time_s"] == pytest.approx(front["fastest_trip_time_s"])
    times = [p["trip_time_s"] for p in pts]
    assert times == sorted(times)
    # Evenly spaced points are met within a quarter of the spacing (5 %), at most 1 %.
    band = points_rtol(5, 0.2)
    assert band == 0.01
    assert times[-1] == pytest.approx(1.2 * times[0], rel=band * 1.0001)
    for p in pts[1:]:  # each point meets its target and is a full summary against the baseline
        assert p["trip_time_s"] == pytest.approx(p["target_trip_time_s"], rel=band * 1.0001)
        assert p["status"] in ("optimal", "feasible") and p["time_weight_w"] > 0
        assert p["savings_pct"] == pytest.approx(p["baseline"]["savings_pct"])
        assert p["savings_pct"] == pytest.approx(
            100 * (1 - p["energy_kwh"] / front["baseline"]["energy_kwh"]), rel=1e-9)
        assert {"energy_wh_per_km", "mean_speed_kmh", "regen_kwh"} <= set(p)
    # The front never rises with time; a point that would is flagged.
    energies = [p["energy_kwh"] for p in pts if not p["rises"]]
    assert all(b <= a * (1 + 1e-6) for a, b in itertools.pairwise(energies))
    # More time bought less energy, and the time weight falls along the front.
    assert pts[-1]["energy_kwh"] < pts[0]["energy_kwh"]
    betas = [p["time_weight_w"] for p in pts]
    assert betas == sorted(betas, reverse=True)


def test_given_trip_times_and_a_time_faster_than_possible(client: TestClient) -> None:
    r = client.post("/v1/tradeoff", json=_request(trip_times_s=[30.0, 200.0, 230.0]))
    assert r.status_code == 200, r.text
    pts = r.json()["points"]
    planned = [p for p in pts if p["status"] != "failed"]
    assert [round(p["target_trip_time_s"] or 0) for p in planned] == [0, 200, 230]
    for p in planned[1:]:  # given trip times are met as any request's: within 0.2 %
        assert p["trip_time_s"] == pytest.approx(p["target_trip_time_s"], rel=TRIP_TIME_RTOL * 1.0001)
    failed = [p for p in pts if p["status"] == "failed"]
    assert len(failed) == 1 and failed[0]["target_trip_time_s"] == 30.0
    assert "cannot be met" in failed[0]["error"]["detail"]


def test_points_and_trip_times_together_name_both(client: TestClient) -> None:
    r = client.post("/v1/tradeoff", json=_request(points=4, trip_times_s=[200.0]))
    assert r.status_code == 422
    assert {tuple(e["loc"]) for e in r.json()["errors"]} == {("body", "points"), ("body", "trip_times_s")}


def test_plot_svg_marks_the_baseline(client: TestClient) -> None:
    r = client.post("/v1/tradeoff/plot.svg", json=_request(points=3))
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in r.content and b"baseline" in r.content


def test_job_form_result_and_plot(client: TestClient) -> None:
    r = client.post("/v1/tradeoff?as_job=true", json=_request(points=3))
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["Location"] == f"/v1/jobs/{job['id']}" and job["kind"] == "tradeoff"
    assert wait_for(client, job["id"])["status"] == "succeeded"
    front = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert len(front["points"]) == 3 and front["fastest_trip_time_s"] > 0
    svg = client.get(f"/v1/jobs/{job['id']}/plot.svg")
    assert svg.status_code == 200 and b"trip time" in svg.content


def test_cost_is_bounded_before_work(make_client: Callable[..., TestClient]) -> None:
    c = make_client(max_tradeoff_seconds=0.001)
    r = c.post("/v1/tradeoff", json=_request("dp", points=10))
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["type"].endswith("limit-exceeded") and "ECOPLAN_MAX_TRADEOFF_SECONDS" in body["detail"]
    assert body["errors"][0]["loc"] == ["body", "points"]


def test_any_registered_planner_through_the_registry(client: TestClient) -> None:
    # The probe planner (tests/app/probe_planner.py) shares nothing: one registry call per point.
    r = client.post("/v1/tradeoff", json={**probe_request(), "points": 3})
    assert r.status_code == 200, r.text
    front = r.json()
    assert front["solver"]["shared_work"] is False and len(front["points"]) == 3
    assert all(p["status"] == "feasible" for p in front["points"])


def test_cancelling_a_tradeoff_job(client: TestClient) -> None:
    r = client.post("/v1/tradeoff?as_job=true", json={**probe_request(sleep_s=3.0), "points": 4})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    wait_for(client, job_id, ("running",))
    assert client.delete(f"/v1/jobs/{job_id}").status_code == 200
    assert wait_for(client, job_id)["status"] == "cancelled"
    assert client.get(f"/v1/jobs/{job_id}/result").status_code == 409


def test_the_queued_job_is_a_job_response(client: TestClient) -> None:
    from datetime import datetime

    r = client.post("/v1/tradeoff?as_job=true", json=_request(points=2))
    assert r.status_code == 202
    job = r.json()
    assert job["status"] in ("queued", "running", "succeeded") and job["kind"] == "tradeoff"
    datetime.fromisoformat(job["created_at"])
    assert "T" in job["created_at"]  # RFC 3339, as every other job answer
    wait_for(client, job["id"])
