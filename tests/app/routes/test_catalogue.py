"""Catalogue endpoints: what ships, in the API's units."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.convert import describe_planner, jsonable
from solvers import cycle_names, get_planner, load_cycle, load_preset, vehicle_from_spec
from solvers.planners import BUILTIN_PLANNERS


def test_vehicles(client: TestClient) -> None:
    rows = client.get("/v1/vehicles").json()
    assert {r["id"] for r in rows} == {"compact-ev", "sports-ev-4wd", "ev-truck-40t", "diesel-truck-40t"}
    for vid in ("ev-truck-40t", "diesel-truck-40t"):
        spec = client.get(f"/v1/vehicles/{vid}").json()
        # The full parameters rebuild the same vehicle.
        assert vehicle_from_spec(spec) == load_preset(vid)
    assert client.get("/v1/vehicles/nope").status_code == 404


def test_cycles(client: TestClient) -> None:
    rows = client.get("/v1/cycles").json()
    assert [r["id"] for r in rows] == cycle_names()
    one = client.get("/v1/cycles/wltc_class3b").json()
    cyc = load_cycle("wltc_class3b")
    assert one["facts"]["distance_m"] == pytest.approx(float(cyc.distance_m[-1]), rel=1e-12)
    assert one["facts"]["max_speed_kmh"] == pytest.approx(131.3, abs=0.05)  # WLTC class 3b peak, km/h
    assert len(one["time_s"]) == len(one["speed_kmh"]) == cyc.time_s.size
    assert client.get("/v1/cycles/nope").status_code == 404


def test_planners_list_every_planner_with_its_options(client: TestClient) -> None:
    rows = {r["name"]: r for r in client.get("/v1/planners").json()}
    # The one registry: the built-in families, then the deployment's (the probe, from its module).
    assert list(rows)[:3] == ["analytical", "dp", "mpc"] and "probe" in rows
    assert rows["probe"]["module"] == "tests.app.probe_planner" and rows["analytical"]["module"] is None
    opts = {o["name"]: o for o in rows["probe"]["options"]}
    assert opts["sleep_s"] == {"name": "sleep_s", "type": "number", "nullable": False, "unit": "s", "default": 0.0,
                               "description": "Seconds of fake work, in 20 steps.", "minimum": 0, "maximum": 3600,
                               "exclusive_minimum": False, "exclusive_maximum": False, "choices": None,
                               "schema": None}
    assert opts["fail"]["choices"] == ["", "raise", "exit", "exit-first", "hang"]
    # Every family's rows come from its options dataclass (solvers.planners.options), modes included.
    for name in BUILTIN_PLANNERS:
        planner = get_planner(name)
        assert rows[name]["options"] == jsonable(describe_planner(planner)["options"])
        assert (rows[name]["modes"] is not None) == bool(planner.modes)


def test_shipped_routes_are_listed_and_plannable_by_name(client: TestClient) -> None:
    rows = client.get("/v1/routes").json()
    by_id = {r["id"]: r for r in rows}
    assert {"hilly_118km", "rocha_open", "rocha_circuit"} <= set(by_id)
    hilly = by_id["hilly_118km"]
    assert hilly["length_m"] == pytest.approx(118_000, rel=0.01) and hilly["max_speed_limit_kmh"] == pytest.approx(90)
    full = client.get("/v1/routes/hilly_118km").json()
    assert len(full["breaks_m"]) == full["segments"] + 1 == len(full["elevation_m"])
    assert client.get("/v1/routes/nowhere").status_code == 404
    # Named wherever a route is: simulate drives the heuristic baseline on it.
    r = client.post("/v1/simulate", json={"vehicle": "ev-truck-40t", "route": {"name": "hilly_118km"},
                                          "output_step_m": 1000})
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["distance_m"] == pytest.approx(hilly["length_m"], rel=1e-9)


def test_unknown_route_name_names_the_field(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"name": "atlantis"}})
    assert r.status_code == 422
    body = r.json()
    assert body["errors"][0]["loc"] == ["body", "route", "name"] and "hilly_118km" in body["detail"]
