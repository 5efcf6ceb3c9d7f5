"""The shipped test routes (solvers/tracks.py): the 118 km hilly route."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solvers.tracks import load_hilly_route
from tests.conftest import KMH


def test_hilly_route_data_is_reproducible() -> None:
    from bench.bench_mpc_long_horizon import ROUTE_PATH, make_hilly_route_data

    stored = json.loads(ROUTE_PATH.read_text())
    assert stored == json.loads(json.dumps(make_hilly_route_data()))
    route = load_hilly_route()
    assert route.length_m == pytest.approx(118_000.0)
    grade_pct = 100 * np.tan(route.grade_rad)
    assert np.abs(grade_pct).max() == pytest.approx(4.5, abs=0.01)
    assert route.initial_speed_mps == pytest.approx(80 * KMH)


def _limited_mean_speed_kmh(route: object, accel_mps2: float = 3.0, step_m: float = 0.5) -> float:
    """Lap mean (km/h) of eq. (10) (a_y,max 3 m/s^2) braked and accelerated at ``accel_mps2``,
    sampled every ``step_m`` (a straight is one segment: its middle runs faster than its ends)."""
    from solvers.route import Route

    assert isinstance(route, Route)
    s = np.append(np.arange(0.0, route.length_m, step_m), route.length_m)
    seg = route.segment_at(np.minimum(0.5 * (s[1:] + s[:-1]), route.length_m))
    lengths = np.diff(s)
    v = np.minimum(route.speed_limit_mps[seg], np.sqrt(3.0 / np.maximum(np.abs(route.curvature_1pm[seg]), 1e-12)))
    nodes = np.minimum(np.r_[v, v[-1]], np.r_[v[0], v])
    nodes[0], nodes[-1] = min(nodes[0], route.initial_speed_mps), min(nodes[-1], route.final_speed_mps)
    for i in range(lengths.size):
        nodes[i + 1] = min(nodes[i + 1], np.sqrt(nodes[i] ** 2 + 2 * accel_mps2 * lengths[i]))
    for i in range(lengths.size - 1, -1, -1):
        nodes[i] = min(nodes[i], np.sqrt(nodes[i + 1] ** 2 + 2 * accel_mps2 * lengths[i]))
    return float(3.6 * lengths.sum() / np.sum(2 * lengths / (nodes[1:] + nodes[:-1])))


def test_circuit_closes_with_corners_of_increasing_curvature() -> None:
    from solvers.tracks import TRACK_NAMES, named_track

    assert TRACK_NAMES == ("rocha_open", "rocha_circuit")
    t = named_track("rocha_circuit")
    assert t.x_m[-1] == pytest.approx(0.0, abs=1e-6) and t.y_m[-1] == pytest.approx(0.0, abs=1e-6)
    assert t.heading_rad[-1] == pytest.approx(2 * np.pi, abs=1e-9)
    assert t.route.length_m == pytest.approx(525.9, abs=0.5)
    assert np.all(t.route.half_width_m == 3.5)  # constant width
    # Arc curvatures in driving order rise corner by corner.
    k = np.abs(t.route.curvature_1pm)
    arcs = [float(k[i]) for i in range(1, k.size - 1) if k[i] > 0 and k[i] >= k[i - 1] and k[i] >= k[i + 1]]
    assert arcs == sorted(arcs) and len(arcs) == 5
    assert arcs[-1] == pytest.approx(1 / 15)
    # The {0, 0} lap's target: 40-50 km/h under |a| <= 3 m/s^2 against 70 km/h (the paper: 44-45).
    assert 40.0 <= _limited_mean_speed_kmh(t.route) <= 50.0
    assert _limited_mean_speed_kmh(named_track("rocha_open").route) > 60.0  # the open track barely binds
    assert named_track("rocha_open").route.length_m == pytest.approx(1503.6, abs=1.0)


def test_circuit_refuses_layouts_that_do_not_close() -> None:
    import math

    from solvers.errors import ProblemError
    from solvers.tracks import Corner, build_circuit_track, named_track

    with pytest.raises(ProblemError, match="360"):
        build_circuit_track([Corner(50.0, math.radians(90), True)])
    with pytest.raises(ProblemError, match="parallel"):
        build_circuit_track(closing_straights=(0, 5))
    with pytest.raises(ProblemError, match="unknown track"):
        named_track("monza")
