"""Traffic signals through HTTP: route.signals, signal_margin_s, summary.signals, signal_state, 422s."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from solvers.signals import Signal

SIGNALS: list[dict[str, Any]] = [
    {"s_m": 350, "cycle_s": 80, "green_s": 35, "offset_s": 50},
    {"s_m": 800, "green_windows_s": [[0, 20], [75, 120]]},
]
ROUTE: dict[str, Any] = {"segments": [{"length_m": 1200, "speed_limit_kmh": 50}], "signals": SIGNALS}


def _solver_signals() -> list[Signal]:
    return [Signal(350, 80, 35, 50), Signal(800, green_windows_s=((0, 20), (75, 120)))]


@pytest.mark.parametrize(("planner", "status", "vehicle"), [
    ("dp", "optimal", "compact-ev"), ("analytical", "feasible", "compact-ev"), ("mpc", "feasible", "compact-ev"),
    ("mpc", "feasible", "diesel-truck-40t"),
])
def test_plans_through_signals_report_each_crossing(client: TestClient, planner: str, status: str,
                                                    vehicle: str) -> None:
    r = client.post("/v1/plans", json={"vehicle": vehicle, "route": ROUTE, "planner": planner,
                                       "output_step_m": 25, "preferences": {"signal_margin_s": 1.5}})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] == status
    passages = plan["summary"]["signals"]
    assert [p["s_m"] for p in passages] == [350, 800]
    assert set(passages[0]) == {"s_m", "arrival_s", "departure_s", "stopped", "wait_s"}
    prof = plan["profile"]
    s, t, state = np.array(prof["s_m"]), np.array(prof["t_s"]), prof["signal_state"]
    for sig, p in zip(_solver_signals(), passages, strict=True):
        rows = np.flatnonzero(np.abs(s - sig.s_m) < 1e-6)
        assert rows.size >= 1
        # The crossing (the last row at the line) inside a green window shrunk by the margin.
        assert sig.is_green(float(t[rows[-1]]), 1.5 - 1e-6)
        assert t[rows[-1]] == pytest.approx(p["departure_s"], abs=1e-6)
        assert state[rows[-1]] == "green"
    assert all(x is None for i, x in enumerate(state) if not np.any(np.abs(s[i] - 350) < 1e-6)
               and not np.any(np.abs(s[i] - 800) < 1e-6))
    base = plan["summary"]["baseline"]
    assert base is not None and plan["summary"]["energy_kwh"] < base["energy_kwh"]


@pytest.mark.parametrize("mode", ["path_following"])
def test_planners_without_signal_support_refuse_with_a_422(client: TestClient, mode: str) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": ROUTE, "planner": "mpc",
                                       "options": {"mode": mode}})
    assert r.status_code == 422, r.text
    body = r.json()
    assert "does not plan through traffic signals" in body["detail"]
    assert "signals" in r.text


@pytest.mark.parametrize(
    ("signal", "field", "text"),
    [
        ({"s_m": 1500, "cycle_s": 60, "green_s": 20}, "s_m", "inside the route"),
        ({"s_m": 500, "cycle_s": 60, "green_s": 70}, "green_s", "shorter than the cycle"),
        ({"s_m": 500, "green_windows_s": [[30, 40], [10, 20]]}, "green_windows_s", "time order"),
        ({"s_m": 500, "green_windows_s": [[0, 20], [10, 30]]}, "green_windows_s", "disjoint"),
        ({"s_m": 500, "cycle_s": 60}, "green_s", "needs cycle_s and green_s"),
        ({"s_m": 500, "cycle_s": 60, "green_s": 20, "green_windows_s": [[0, 5]]}, None, "not both"),
        ({"s_m": 500, "cycle_s": 60, "green_s": 1.5}, "green_s", "signal_margin_s"),
    ],
)
def test_bad_signals_are_422s_naming_the_field(client: TestClient, signal: dict[str, Any], field: str | None,
                                               text: str) -> None:
    route = {"segments": [{"length_m": 1200, "speed_limit_kmh": 50}], "signals": [signal]}
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": route, "planner": "dp"})
    assert r.status_code == 422, r.text
    assert text in r.text
    assert "signals" in r.text and (field is None or field in r.text)


def test_signals_on_a_cycle_route_are_refused(client: TestClient) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "planner": "dp",
                                       "route": {"cycle": "ece15", "signals": [{"s_m": 100, "cycle_s": 60,
                                                                                "green_s": 30}]}})
    assert r.status_code == 422 and "segments, points, geojson or named" in r.text


def test_simulate_a_profile_standing_at_a_red_waits_with_the_margin(client: TestClient) -> None:
    route = {"segments": [{"length_m": 200, "speed_limit_kmh": 50}],
             "signals": [{"s_m": 100, "cycle_s": 60, "green_s": 20, "offset_s": 30}]}
    profile = {"s_m": [0, 50, 100, 150, 200], "speed_kmh": [0, 36, 0, 36, 0]}
    r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": route, "profile": profile,
                                          "preferences": {"signal_margin_s": 2}})
    assert r.status_code == 200, r.text
    (p,) = r.json()["summary"]["signals"]
    assert p["stopped"] and p["arrival_s"] == pytest.approx(20.0) and p["departure_s"] == pytest.approx(32.0)
