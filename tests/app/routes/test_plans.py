"""``POST /v1/plans`` and ``/v1/compare`` through HTTP."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from solvers import available_planners
from solvers.planners import BUILTIN_PLANNERS
from tests.app.conftest import SMALL_ROUTE, probe_request, wait_for

# A short flat route keeps real planners fast in tests.
SHORT_ROUTE: dict[str, Any] = {"segments": [{"length_m": 600, "speed_limit_kmh": 50}]}


def test_probe_plan_shape(client: TestClient) -> None:
    r = client.post("/v1/plans", json=probe_request())
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] == "feasible"
    assert plan["solver"]["name"] == "probe" and plan["solver"]["probe"] is True
    prof = plan["profile"]
    assert prof["s_m"][0] == 0 and prof["s_m"][-1] == pytest.approx(1800.0, rel=1e-12)
    assert prof["energy_kwh"][-1] == pytest.approx(plan["summary"]["energy_kwh"], rel=1e-9)
    base = plan["baseline_profile"]
    assert base["s_m"][-1] == pytest.approx(1800.0, rel=1e-12)
    assert plan["summary"]["energy_cost"] == pytest.approx(plan["summary"]["energy_kwh"] * 0.18, rel=1e-12)


def test_drivability_cost_prices_the_time_term(client: TestClient) -> None:
    req = probe_request()
    req["preferences"] = {"time_weight_w": 1000.0, "energy_price_per_kwh": 0.5}
    s = client.post("/v1/plans", json=req).json()["summary"]
    # beta * T in J, to kWh, at the price.
    assert s["drivability_cost"] == pytest.approx(1000.0 * s["trip_time_s"] / 3.6e6 * 0.5, rel=1e-9)


def test_unknown_planner_is_a_clear_problem(client: TestClient) -> None:
    req = probe_request()
    req["planner"] = "simulated-annealing"
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 422
    body = r.json()
    assert body["type"].endswith("unknown-planner") and body["errors"][0]["loc"] == ["body", "planner"]
    # The one registry: the built-in families and the planners this deployment adds.
    assert set(body["valid"]) == {*BUILTIN_PLANNERS, "probe"}


def test_unknown_option_names_it(client: TestClient) -> None:
    req = probe_request(speed=3)
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "options", "speed"]


def test_sync_timeout_continues_as_job(make_client: Callable[..., TestClient]) -> None:
    c = make_client(sync_timeout_s=0.5)
    r = c.post("/v1/plans", json=probe_request(sleep_s=2.0))
    assert r.status_code == 504, r.text
    body = r.json()
    assert body["type"].endswith("sync-timeout") and r.headers["location"] == body["job_url"]
    done = wait_for(c, body["job_id"], timeout_s=30)
    assert done["status"] == "succeeded"
    assert c.get(f"/v1/jobs/{body['job_id']}/result").json()["planner"] == "probe"


def test_a_compare_past_the_sync_timeout_continues_as_a_job(make_client: Callable[..., TestClient]) -> None:
    # It was cancelled and answered "Still running: follow the job" with no job to follow.
    c = make_client(sync_timeout_s=0.5)
    req = {**probe_request(sleep_s=2.0), "planners": ["probe"]}
    r = c.post("/v1/compare", json=req)
    assert r.status_code == 504, r.text
    body = r.json()
    assert body["type"].endswith("sync-timeout") and r.headers["location"] == body["job_url"]
    done = wait_for(c, body["job_id"], timeout_s=30)
    assert done["status"] == "succeeded" and done["kind"] == "compare"
    rows = c.get(f"/v1/jobs/{body['job_id']}/result").json()["rows"]
    assert [row["planner"] for row in rows] == ["probe"] and rows[0]["status"] != "failed"
    plot = c.get(f"/v1/jobs/{body['job_id']}/plot.svg")
    assert plot.status_code == 404 and "comparison" in plot.json()["detail"], plot.text


@pytest.mark.parametrize(("status", "code", "slug"), [
    ("iteration_limit", 422, "planner-status"), ("infeasible", 422, "planner-status"),
    ("cancelled", 409, "planner-cancelled"), ("numerical_error", 500, "planner-failed"),
])
def test_non_success_status_is_a_problem(client: TestClient, status: str, code: int, slug: str) -> None:
    r = client.post("/v1/plans", json=probe_request(end_status=status))
    assert r.status_code == code, r.text
    body = r.json()
    assert body["type"].endswith(slug) and body["planner_status"] == status and body["planner"] == "probe"


@pytest.mark.skipif("analytical" not in available_planners(), reason="the analytical planner is not built yet")
def test_analytical_plan_over_http(client: TestClient) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": SHORT_ROUTE, "planner": "analytical",
                                       "output_step_m": 20})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] in ("optimal", "feasible")
    assert plan["summary"]["distance_m"] == pytest.approx(600.0, rel=1e-9)
    assert plan["summary"]["baseline"] is not None
    assert "fit_rmse_kw" in plan["solver"]
    assert max(v - lim for v, lim in zip(plan["profile"]["speed_kmh"], plan["profile"]["speed_limit_kmh"],
                                         strict=True)) <= 1e-6


def test_compare_rows_share_one_baseline(client: TestClient) -> None:
    planners = ["probe", *(["analytical"] if "analytical" in available_planners() else []), "no-such"]
    req = {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planners": planners, "output_step_m": 50}
    r = client.post("/v1/compare", json=req)
    assert r.status_code == 200, r.text
    body = r.json()
    rows = {row["planner"]: row for row in body["rows"]}
    assert rows["no-such"]["status"] == "failed" and rows["no-such"]["error"]["type"].endswith("unknown-planner")
    for name in planners[:-1]:
        assert rows[name]["summary"]["baseline"]["energy_kwh"] == pytest.approx(body["baseline"]["energy_kwh"],
                                                                               rel=1e-12)
    assert rows["probe"]["summary"]["baseline"]["savings_pct"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.skipif("dp" not in available_planners(), reason="the dp planner is not built yet")
def test_dp_job_on_a_coarse_grid(client: TestClient) -> None:
    req = {"vehicle": "compact-ev", "route": SHORT_ROUTE, "planner": "dp", "options": {"ds_m": 10, "dv_mps": 0.5},
           "output_step_m": 20}
    job = client.post("/v1/jobs", json=req).json()
    done = wait_for(client, job["id"], timeout_s=120)
    assert done["status"] == "succeeded", done
    plan = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert plan["planner"] == "dp" and plan["status"] in ("optimal", "feasible")
    assert plan["solver"]["grid"]["ds_m"] == pytest.approx(10.0)
    assert plan["summary"]["distance_m"] == pytest.approx(600.0, rel=1e-9)
    assert 'ecoplan_planner_duration_seconds_count{planner="dp",outcome="succeeded"}' in client.get("/metrics").text


@pytest.mark.parametrize("planner", ["analytical", "dp", "mpc"])
def test_an_unmeetable_max_trip_time_is_named_as_such(client: TestClient, planner: str) -> None:
    # Once reported at target_trip_time_s: the error names the field the client sent.
    req = {"vehicle": "compact-ev", "route": SHORT_ROUTE, "planner": planner, "preferences": {"max_trip_time_s": 5},
           "options": {"ds_m": 10.0, "dv_mps": 0.2} if planner == "dp" else {}}
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 422, r.text[:300]
    p = r.json()
    assert p["errors"][0]["loc"] == ["body", "preferences", "max_trip_time_s"], p
    assert "target_trip_time_s" not in p["detail"] and "target_trip_time_s" not in p["errors"][0]["msg"]
