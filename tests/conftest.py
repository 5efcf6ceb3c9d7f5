"""Shared fixtures (presets and small routes), unit constants and tolerances.

Tests import the constants from here (``from tests.conftest import KMH, TRIP_TIME_RTOL``), so a
tolerance is defined once, with the reason for its size.
"""

from __future__ import annotations

import pytest

from solvers import PlanningProblem, Route, Segment, Stop, Vehicle, load_preset
from solvers.evaluate import LIMIT_ATOL, LIMIT_RTOL
from solvers.planners.trip_time import TRIP_TIME_RTOL

# Units: multiply a value in the named unit to get SI.
KMH = 1 / 3.6  # km/h -> m/s
KWH = 3.6e6  # kWh -> J
PCT = 0.01  # % -> fraction

# Tolerances shared by several test modules.
EXACT_RTOL = 1e-12  # closed-form arithmetic: only rounding may differ
SAME_MODEL_RTOL = 1e-9  # one model computed two ways (fused kernel vs reference, DP stage cost vs evaluate)
BALANCE_RTOL = 1e-9  # vehicle-model.md: the energy balance holds by construction, to rounding
CONVERGENCE_RTOL = 1e-3  # vehicle-model.md: ds = 2 m -> 1 m changes energy by less than 0.1 %
DOMAIN_RTOL = 1e-3  # vehicle-model.md: distance profile vs time trace agree within 0.1 %
DP_GRID_RTOL = 0.005  # a DP optimum on its grid is within 0.5 % of a finer grid's / another planner's optimum
EQUAL_TIME_RTOL = DP_GRID_RTOL + 2 * TRIP_TIME_RTOL  # two plans each matched to one trip time within 0.2 %

__all__ = [
    "BALANCE_RTOL",
    "CONVERGENCE_RTOL",
    "DOMAIN_RTOL",
    "DP_GRID_RTOL",
    "EQUAL_TIME_RTOL",
    "EXACT_RTOL",
    "KMH",
    "KWH",
    "LIMIT_ATOL",
    "LIMIT_RTOL",
    "PCT",
    "SAME_MODEL_RTOL",
    "TRIP_TIME_RTOL",
]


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


@pytest.fixture(scope="session")
def diesel_truck() -> Vehicle:
    return load_preset("diesel-truck-40t")
