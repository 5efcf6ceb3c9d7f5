"""Catalogue endpoints: what ships, in the API's units."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from solvers import cycle_names, load_cycle, load_preset, vehicle_from_spec


def test_vehicles(client: TestClient) -> None:
    rows = client.get("/v1/vehicles").json()
    assert {r["id"] for r in rows} == {"compact-ev", "sports-ev-4wd", "ev-truck-40t"}
    spec = client.get("/v1/vehicles/ev-truck-40t").json()
    # The full parameters rebuild the same vehicle.
    assert vehicle_from_spec(spec) == load_preset("ev-truck-40t")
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


def test_planners_list_marks_what_is_built(client: TestClient) -> None:
    rows = {r["name"]: r for r in client.get("/v1/planners").json()}
    assert {"analytical", "dp", "mpc", "probe"} <= set(rows)
    from solvers import available_planners

    for name in ("analytical", "dp", "mpc"):
        assert rows[name]["available"] == (name in available_planners())
