"""``app/convert/route.py``: units of every route kind, errors under ``route``, unit-slip warnings."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.convert.route import SLIP_GRADE_PCT, SLIP_SPEED_KMH, route_from_spec, unit_slip_warnings
from app.schemas.route import RouteSpec
from solvers import ProblemError
from tests.conftest import EXACT_RTOL, KMH, PCT


def _route(spec: dict[str, Any]) -> Any:
    return route_from_spec(RouteSpec.model_validate(spec))[0]


def test_segment_grade_percent_and_units() -> None:
    route = _route({"segments": [{"length_m": 100, "speed_limit_kmh": 36, "grade_pct": 5}]})
    assert route.speed_limit_mps[0] == pytest.approx(36 * KMH, rel=EXACT_RTOL)
    assert math.tan(route.grade_rad[0]) == pytest.approx(5 * PCT, rel=EXACT_RTOL)
    with pytest.raises(ProblemError) as info:
        _route({"segments": [{"length_m": 100, "speed_limit_kmh": 36, "grade_pct": 45}]})
    # solvers names the SI field (grade_rad); the route converter puts it under route.
    assert info.value.errors[0][0] == ("route", "segments", 0, "grade_rad")


def test_cycle_route_refuses_stops() -> None:
    with pytest.raises(ProblemError) as info:
        _route({"cycle": "nedc", "stops": [{"s_m": 10}]})
    assert info.value.errors[0][0] == ("route", "stops")


def test_unit_slip_rules() -> None:
    assert unit_slip_warnings([50, 70], [0, 2]) == []
    assert unit_slip_warnings([13.9, 19.4]) and "m/s" in unit_slip_warnings([13.9, 19.4])[0]
    assert unit_slip_warnings([SLIP_SPEED_KMH]) == []  # the bound itself is a plausible limit
    (grade,) = unit_slip_warnings([50], [0.0, 0.02, -0.03])
    assert "fraction" in grade and "0.03 %" in grade
    assert unit_slip_warnings([50], [0.0, 0.0]) == []  # a flat road is no slip
    assert unit_slip_warnings([50], [SLIP_GRADE_PCT]) == []


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ({"segments": [{"length_m": 500, "speed_limit_kmh": 13.9}, {"length_m": 500, "speed_limit_kmh": 19.4}]},
         "sent in m/s"),
        ({"segments": [{"length_m": 500, "speed_limit_kmh": 50, "grade_pct": 0.02},
                       {"length_m": 500, "speed_limit_kmh": 50, "grade_pct": -0.03}]}, "fractions"),
        ({"points": {"s_m": [0, 500, 1000], "elevation_m": [0, 1, 0], "speed_limit_kmh": 10}}, "sent in m/s"),
        ({"trace": {"time_s": [0, 10, 20], "speed_kmh": [0, 30, 0]}, "speed_limit_steps_kmh": [0, 10, 14]},
         "sent in m/s"),
    ],
)
def test_unit_slips_warn_on_the_route(spec: dict[str, Any], words: str) -> None:
    route = _route(spec)
    assert any(words in w for w in route.warnings), route.warnings


def test_plausible_routes_do_not_warn() -> None:
    for spec in ({"segments": [{"length_m": 500, "speed_limit_kmh": 50, "grade_pct": 2}]},
                 {"cycle": "ece15"},
                 {"points": {"s_m": [0, 500], "elevation_m": [0, 5], "speed_limit_kmh": 50}}):
        assert _route(spec).warnings == ()


def test_unit_slip_warning_reaches_the_response(client: TestClient) -> None:
    slow = {"segments": [{"length_m": 400, "speed_limit_kmh": 13.9}]}
    sim = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": slow})
    assert sim.status_code == 200 and any("m/s" in w for w in sim.json()["warnings"])
    plan = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": slow, "planner": "probe"})
    assert plan.status_code == 200 and any("m/s" in w for w in plan.json()["warnings"])


def test_centerline_route_through_simulate(client: TestClient) -> None:
    # A circle of radius 100 m: the route's curvature must come out as 1/100 1/m.
    th = np.linspace(0.0, np.pi, 200)
    body = {
        "vehicle": "compact-ev",
        "route": {"centerline": {"x_m": (100 * np.sin(th)).tolist(), "y_m": (100 - 100 * np.cos(th)).tolist(),
                                 "speed_limit_kmh": 50, "half_width_m": 3.5}},
    }
    r = client.post("/v1/simulate", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["distance_m"] == pytest.approx(100 * np.pi, rel=1e-3)
    bad = client.post("/v1/simulate", json={**body, "route": {"centerline": {"x_m": [0, 1], "y_m": [0, 1],
                                                                             "speed_limit_kmh": 50}}})
    assert bad.status_code == 422
    assert any("centerline" in ".".join(map(str, e["loc"])) for e in bad.json()["errors"])


def test_named_tracks_are_the_solvers_and_reach_simulate(client: TestClient) -> None:
    from app.schemas.route import TRACK_IDS
    from solvers.tracks import TRACK_NAMES, named_track

    assert TRACK_IDS == TRACK_NAMES
    route, _ = route_from_spec(RouteSpec(track="rocha_circuit"))
    assert route.length_m == pytest.approx(named_track("rocha_circuit").route.length_m)
    r = client.post("/v1/simulate", json={"vehicle": "sports-ev-4wd", "route": {"track": "rocha_open"}})
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["distance_m"] == pytest.approx(named_track("rocha_open").route.length_m, rel=1e-6)
    bad = client.post("/v1/simulate", json={"vehicle": "sports-ev-4wd", "route": {"track": "monza"}})
    assert bad.status_code == 422 and any("track" in ".".join(map(str, e["loc"])) for e in bad.json()["errors"])
    stops = client.post("/v1/simulate", json={"vehicle": "sports-ev-4wd",
                                              "route": {"track": "rocha_open", "stops": [{"s_m": 10}]}})
    assert stops.status_code == 422


def test_a_shipped_cycles_route_is_built_once_and_cannot_be_changed() -> None:
    from app.convert.route import _shipped_cycle_route
    from solvers import load_cycle, route_from_cycle

    first, cycle = route_from_spec(RouteSpec.model_validate({"cycle": "wltc_class3b"}))
    hits = _shipped_cycle_route.cache_info().hits
    again, _ = route_from_spec(RouteSpec.model_validate({"cycle": "wltc_class3b"}))
    assert _shipped_cycle_route.cache_info().hits == hits + 1  # built once: no second conversion
    fresh = route_from_cycle(load_cycle("wltc_class3b"))
    np.testing.assert_array_equal(first.breaks_m, fresh.breaks_m)
    np.testing.assert_array_equal(first.speed_limit_mps, fresh.speed_limit_mps)
    assert first.stops == fresh.stops
    # No request can change what the next one gets: each gets its own, writable arrays (a read-only
    # array is another type to Numba: a second compiled specialisation on a warm worker's first request).
    assert first.speed_limit_mps.flags.writeable and cycle.speed_mps.flags.writeable
    first.speed_limit_mps[0] = 1.0
    cycle.speed_mps[0] = 1.0
    third, cycle3 = route_from_spec(RouteSpec.model_validate({"cycle": "wltc_class3b"}))
    np.testing.assert_array_equal(third.speed_limit_mps, fresh.speed_limit_mps)
    np.testing.assert_array_equal(cycle3.speed_mps, load_cycle("wltc_class3b").speed_mps)
    assert again.speed_limit_mps[0] == fresh.speed_limit_mps[0]
    # Other limit steps: another route (and an error is not cached as a route).
    steps, _ = route_from_spec(RouteSpec.model_validate({"cycle": "wltc_class3b", "speed_limit_steps_kmh": [50, 130]}))
    assert steps is not first and set(np.round(steps.speed_limit_mps * 3.6)) <= {50.0, 130.0}
