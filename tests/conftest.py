"""Shared fixtures: presets and small routes."""

from __future__ import annotations

import pytest

from solvers import PlanningProblem, Route, Segment, Stop, Vehicle, load_preset

KMH = 1 / 3.6


@pytest.fixture(scope="session")
def compact_ev() -> Vehicle:
    return load_preset("compact-ev")


@pytest.fixture(scope="session")
def truck() -> Vehicle:
    return load_preset("ev-truck-40t")


@pytest.fixture(scope="session")
def sports_ev() -> Vehicle:
    return load_preset("sports-ev-4wd")


@pytest.fixture()
def small_route() -> Route:
    """1.8 km: 50 km/h for 800 m, then 70 km/h on a 2 % climb; a stop at 1200 m for 20 s."""
    return Route.from_segments(
        [Segment(800.0, 50 * KMH), Segment(1000.0, 70 * KMH, grade_rad=0.02)],
        [Stop(1200.0, 20.0)],
    )


@pytest.fixture()
def small_problem(compact_ev: Vehicle, small_route: Route) -> PlanningProblem:
    return PlanningProblem(compact_ev, small_route)
