"""``POST /v1/simulate`` through HTTP: numbers equal the evaluation model's, problems name the field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from solvers import (
    PlanningProblem,
    evaluate,
    evaluate_trace,
    heuristic_baseline,
    load_cycle,
    load_preset,
    route_from_cycle,
)
from solvers.route import Route, Segment, Stop
from tests.app.conftest import SMALL_ROUTE

# The service only converts units (J -> kWh, m/s -> km/h): results agree to rounding.
REL_TOL = 1e-9
KMH = 1 / 3.6


def test_cycle_is_driven_as_recorded(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 200, r.text
    body = r.json()
    cyc = load_cycle("wltc_class3b")
    ev = evaluate_trace(load_preset("compact-ev"), cyc.time_s, cyc.speed_mps, route=route_from_cycle(cyc),
                        max_accel_mps2=1.5, max_decel_mps2=2.5)
    assert body["summary"]["energy_kwh"] == pytest.approx(ev.summary.energy_j / 3.6e6, rel=REL_TOL)
    assert body["summary"]["trip_time_s"] == pytest.approx(1800.0, rel=REL_TOL)
    assert body["summary"]["distance_m"] == pytest.approx(float(cyc.distance_m[-1]), rel=REL_TOL)
    assert body["trace_miss"] is False and body["trace_misses"] == []
    prof = body["profile"]
    # The cumulative energy of the profile ends at the summary's total.
    assert prof["energy_kwh"][-1] == pytest.approx(body["summary"]["energy_kwh"], rel=REL_TOL)
    assert prof["t_s"][-1] == pytest.approx(1800.0, rel=REL_TOL)
    assert all(len(v) == len(prof["s_m"]) for v in prof.values())
    assert np.all(np.diff(prof["s_m"]) >= 0) and np.all(np.diff(prof["t_s"]) >= -1e-9)


def test_segments_without_profile_get_the_heuristic_driver(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": SMALL_ROUTE, "output_step_m": 20})
    assert r.status_code == 200, r.text
    body = r.json()
    route = Route.from_segments([Segment(800, 50 * KMH), Segment(1000, 70 * KMH, math.atan(0.02))], [Stop(1200, 20)])
    ev = heuristic_baseline(PlanningProblem(load_preset("compact-ev"), route))
    assert body["summary"]["energy_kwh"] == pytest.approx(ev.summary.energy_j / 3.6e6, rel=REL_TOL)
    prof = body["profile"]
    # The stop at 1200 m appears twice (arrival, departure), 20 s apart, standing still.
    at = [i for i, s in enumerate(prof["s_m"]) if s == 1200.0]
    assert len(at) == 2
    assert prof["t_s"][at[1]] - prof["t_s"][at[0]] == pytest.approx(20.0, rel=REL_TOL)
    assert prof["speed_kmh"][at[0]] == 0.0 and prof["speed_kmh"][at[1]] == 0.0
    assert max(prof["speed_kmh"][i] - prof["speed_limit_kmh"][i] for i in range(len(at))) <= 1e-6
    assert prof["grade_pct"][-1] == pytest.approx(2.0, rel=1e-12)


def test_profile_is_driven_on_the_route(client: TestClient) -> None:
    s = np.linspace(0, 1000, 101)
    v_kmh = 40 * np.sin(np.pi * s / 1000) ** 0.5
    req: dict[str, Any] = {"vehicle": "compact-ev", "route": {"segments": [{"length_m": 1000, "speed_limit_kmh": 50}]},
                           "profile": {"s_m": s.tolist(), "speed_kmh": v_kmh.tolist()}}
    r = client.post("/v1/simulate", json=req)
    assert r.status_code == 200, r.text
    route = Route.from_segments([Segment(1000, 50 * KMH)])
    ev = evaluate(load_preset("compact-ev"), route, s, v_kmh * KMH, max_accel_mps2=1.5, max_decel_mps2=2.5)
    assert r.json()["summary"]["energy_kwh"] == pytest.approx(ev.summary.energy_j / 3.6e6, rel=REL_TOL)
    assert r.json()["summary"]["trip_time_s"] == pytest.approx(ev.summary.trip_time_s, rel=REL_TOL)


def test_truck_on_motorway_cycle_is_flagged_not_clipped(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "ev-truck-40t", "route": {"cycle": "artemis_motorway_150"}})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["trace_miss"] is True
    miss = body["trace_misses"][0]
    assert miss["constraint"] == "torque_envelope" and miss["value"] > miss["limit"]


def test_validation_names_the_field(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {
        "segments": [{"length_m": -5, "speed_limit_kmh": 50}]}})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["errors"][0]["loc"] == ["body", "route", "segments", 0, "length_m"]
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}, "extra": 1})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "extra"]
    r = client.post("/v1/simulate", json={"vehicle": "no-such-car", "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "vehicle"]
    spec = client.get("/v1/vehicles/compact-ev").json()
    spec["mass_kg"] = -3
    r = client.post("/v1/simulate", json={"vehicle": spec, "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "vehicle", "mass_kg"]
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "nope"}})
    assert r.json()["errors"][0]["loc"] == ["body", "route", "cycle"]


def test_inline_vehicle_equals_its_preset(client: TestClient) -> None:
    spec = client.get("/v1/vehicles/compact-ev").json()
    a = client.post("/v1/simulate", json={"vehicle": spec, "route": {"cycle": "nedc"}}).json()
    b = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "nedc"}}).json()
    assert a["summary"]["energy_kwh"] == pytest.approx(b["summary"]["energy_kwh"], rel=REL_TOL)


def test_infeasible_route_problem_carries_place_and_numbers(client: TestClient) -> None:
    # 40 t up a 25 % ramp: the motors cannot hold the grade, so no driver exists.
    r = client.post("/v1/simulate", json={"vehicle": "ev-truck-40t", "route": {"segments": [
        {"length_m": 300, "speed_limit_kmh": 50}, {"length_m": 300, "speed_limit_kmh": 50, "grade_pct": 25}]}})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["type"].endswith("infeasible-route")
    assert body["constraint"] == "traction_force"
    assert body["segment_index"] == 1
    assert 300 <= body["s_m"] <= 600
    assert body["needed"] > body["limit"] > 0


def test_trace_route(client: TestClient) -> None:
    t = list(range(0, 61))
    v = [0.0] * 5 + [min(40.0, 4.0 * i) for i in range(1, 51)] + [0.0] * 6
    v[54] = 20.0
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"trace": {"time_s": t, "speed_kmh": v}}})
    assert r.status_code == 200, r.text
    ev = evaluate_trace(load_preset("compact-ev"), np.array(t, float), np.array(v) * KMH)
    assert r.json()["summary"]["energy_kwh"] == pytest.approx(ev.summary.energy_j / 3.6e6, rel=REL_TOL)


def test_geojson_route_over_http(client: TestClient) -> None:
    feature = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [
        [11.0, 48.0, 500.0], [11.0, 48.005, 502.0], [11.0, 48.01, 505.0]]}, "properties": {"speed_limit_kmh": 50}}
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"geojson": feature}})
    assert r.status_code == 200, r.text
    # Two legs of 0.005 deg of latitude along a meridian (mean Earth radius), climbing 2 m and 3 m.
    leg = 0.005 * 6_371_008.8 * math.pi / 180
    assert r.json()["summary"]["distance_m"] == pytest.approx(math.hypot(leg, 2) + math.hypot(leg, 3), rel=1e-9)
    swapped = {**feature, "geometry": {"type": "LineString", "coordinates": [[48.0, 95.0, 0.0], [48.0, 95.1, 0.0]]}}
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"geojson": swapped}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"][:5] == ["body", "route", "geojson", "geometry",
                                                                          "coordinates"]
