"""``app/convert.py``: GeoJSON routes (coordinate order checked), units, output resampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.convert import EARTH_RADIUS_M, route_from_spec
from app.schemas.route import RouteSpec
from solvers import ProblemError

# Haversine on a sphere of the mean radius: a degree of latitude is R * pi / 180.
M_PER_DEG_LAT = EARTH_RADIUS_M * math.pi / 180


def _feature(coords: list[list[float]], limit: float | list[float] = 50.0) -> dict[str, object]:
    return {"geojson": {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                        "properties": {"speed_limit_kmh": limit}}, "resample_step_m": 25}


def test_geojson_length_grade_and_limits() -> None:
    # Due north along a meridian: 0.01 deg of latitude, then 0.01 deg more; climbing 10 m over the second.
    coords = [[11.0, 48.0, 500.0], [11.0, 48.01, 500.0], [11.0, 48.02, 510.0]]
    route, cycle = route_from_spec(RouteSpec.model_validate(_feature(coords, [30.0, 70.0])))
    assert cycle is None
    leg = 0.01 * M_PER_DEG_LAT
    assert route.length_m == pytest.approx(leg + math.hypot(leg, 10.0), rel=1e-9)
    # Resampled every <= 25 m; each piece takes the lowest limit it overlaps, never faster than allowed.
    assert np.diff(route.breaks_m).max() <= 25.0 + 1e-9
    lim_kmh = route.speed_limit_mps * 3.6
    assert lim_kmh[0] == pytest.approx(30.0) and lim_kmh[-1] == pytest.approx(70.0)
    mid = route.segment_at(np.array([leg - 1.0]))[0]
    assert lim_kmh[mid] == pytest.approx(30.0)
    rise = float(route.elevation_m(route.length_m) - route.elevation_m(0.0))
    assert rise == pytest.approx(10.0, abs=1e-6)


def test_geojson_swapped_coordinates_are_named() -> None:
    with pytest.raises(ProblemError) as info:
        route_from_spec(RouteSpec.model_validate(_feature([[48.0, 181.0, 0.0], [48.1, 181.0, 0.0]])))
    assert "[lon, lat]" in str(info.value) or "longitude" in str(info.value)
    with pytest.raises(ProblemError) as info:
        route_from_spec(RouteSpec.model_validate(_feature([[11.0, 95.0, 0.0], [11.0, 95.1, 0.0]])))
    assert "looks like [lat, lon]" in str(info.value)
    assert info.value.errors[0][0][:4] == ("route", "geojson", "geometry", "coordinates")


def test_geojson_needs_elevation_and_distance() -> None:
    with pytest.raises(ProblemError, match="longitude_deg, latitude_deg, elevation_m"):
        route_from_spec(RouteSpec.model_validate(_feature([[11.0, 48.0], [11.0, 48.1]])))
    with pytest.raises(ProblemError, match="same point"):
        route_from_spec(RouteSpec.model_validate(_feature([[11.0, 48.0, 0.0], [11.0, 48.0, 0.0]])))


def test_segment_grade_percent_and_units() -> None:
    route, _ = route_from_spec(RouteSpec.model_validate(
        {"segments": [{"length_m": 100, "speed_limit_kmh": 36, "grade_pct": 5}]}))
    assert route.speed_limit_mps[0] == pytest.approx(10.0, rel=1e-12)
    assert math.tan(route.grade_rad[0]) == pytest.approx(0.05, rel=1e-12)
    with pytest.raises(ProblemError) as info:
        route_from_spec(RouteSpec.model_validate({"segments": [{"length_m": 100, "speed_limit_kmh": 36,
                                                                "grade_pct": 45}]}))
    assert info.value.errors[0][0] == ("route", "segments", 0, "grade_pct")


def test_cycle_route_refuses_stops() -> None:
    with pytest.raises(ProblemError) as info:
        route_from_spec(RouteSpec.model_validate({"cycle": "nedc", "stops": [{"s_m": 10}]}))
    assert info.value.errors[0][0] == ("route", "stops")
