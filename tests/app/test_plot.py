"""Plots (app/plot.py): a plan's four panels with stops and a title; ``POST /v1/plans/plot.svg``."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.plot import describe_request
from tests.app.conftest import SMALL_ROUTE, probe_request


def test_describe_request_names_vehicle_and_route() -> None:
    assert describe_request({"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}}) == \
        "compact-ev on cycle wltc_class3b"
    assert describe_request({"vehicle": {"name": "van"}, "route": SMALL_ROUTE}) == "van on 2 segments, 1.80 km"
    assert describe_request({"vehicle": "ev-truck-40t", "route": {"name": "hilly_118km"}}) == \
        "ev-truck-40t on route hilly_118km"


def test_sync_plan_plot_has_every_panel_the_stop_and_the_title(client: TestClient) -> None:
    r = client.post("/v1/plans/plot.svg", json={**probe_request(), "planner": "analytical"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    svg = r.content.decode()
    for text in ("compact-ev on 2 segments, 1.80 km", "elevation (m)", "grade (%)", "battery power (kW)",
                 "SOC (%)", "stop", "baseline"):
        assert text in svg, text


def test_a_bad_request_is_a_problem_not_a_plot(client: TestClient) -> None:
    req = {**probe_request(), "planner": "analytical"}
    req["route"] = {"segments": [{"length_m": 800, "speed_limit_kmh": -5}]}
    r = client.post("/v1/plans/plot.svg", json=req)
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
