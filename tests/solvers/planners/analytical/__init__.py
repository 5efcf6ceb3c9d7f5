"""Tests of the analytical planner, one module per module of solvers/planners/analytical/."""

from __future__ import annotations

from solvers import PlanningProblem, Vehicle


def cycle_problem(vehicle: Vehicle, name: str) -> PlanningProblem:
    """The standard cycle ``name`` as a route, with the cycle itself as the reference."""
    return PlanningProblem.from_cycle(name, vehicle)
