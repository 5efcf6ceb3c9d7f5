"""``preferences.extra_time_pct`` through HTTP: the baseline's trip time plus a share, for each planner."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from solvers.planners.trip_time import TRIP_TIME_RTOL

# Two limits and a stop: the heuristic baseline is not the most economical plan at its own time.
ROUTE: dict[str, Any] = {
    "segments": [{"length_m": 700, "speed_limit_kmh": 50}, {"length_m": 900, "speed_limit_kmh": 70, "grade_pct": 1}],
    "stops": [{"s_m": 700, "dwell_s": 5}],
}
OPTIONS: dict[str, dict[str, Any]] = {
    "analytical": {},
    "dp": {"ds_m": 20, "dv_mps": 0.5, "grid_error": False},
    "mpc": {"mode": "long_horizon"},
}


def _plan(client: TestClient, planner: str, **prefs: Any) -> dict[str, Any]:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": ROUTE, "planner": planner,
                                       "options": OPTIONS[planner], "preferences": prefs, "output_step_m": 50})
    assert r.status_code == 200, r.text
    return r.json()  # type: ignore[no-any-return]


@pytest.mark.parametrize("planner", ["analytical", "dp", "mpc"])
def test_extra_time_aims_at_the_baselines_time_plus_the_share(client: TestClient, planner: str) -> None:
    plan = _plan(client, planner, extra_time_pct=8)
    s = plan["summary"]
    target = s["baseline"]["trip_time_s"] * 1.08
    assert s["trip_time_s"] == pytest.approx(target, rel=TRIP_TIME_RTOL * 1.0001), plan["warnings"]
    # More time is worth energy: the plan saves against the baseline.
    assert s["baseline"]["savings_pct"] > 0


@pytest.mark.parametrize("other", ["time_weight_w", "target_trip_time_s", "max_trip_time_s"])
def test_extra_time_with_another_time_preference_names_both(client: TestClient, other: str) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": ROUTE, "planner": "analytical",
                                       "preferences": {"extra_time_pct": 3, other: 200.0}})
    assert r.status_code == 422, r.text
    body = r.json()
    locs = {tuple(e["loc"]) for e in body["errors"]}
    assert locs == {("body", "preferences", "extra_time_pct"), ("body", "preferences", other)}
    assert "extra_time_pct" in body["detail"] and other in body["detail"]


def test_extra_time_out_of_range_names_the_field(client: TestClient) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": ROUTE, "planner": "analytical",
                                       "preferences": {"extra_time_pct": -1}})
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "preferences", "extra_time_pct"]
