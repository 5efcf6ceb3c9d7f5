"""``warm_up()`` of the analytical family: one tiny plan of each kind a request takes; and the
tiny problem every family's ``warm_up`` plans (:class:`~solvers.plan.PlannerFamily`)."""

from __future__ import annotations

from solvers.planners.analytical.planner import plan
from solvers.problem import PlanningProblem, Preferences
from solvers.route import Route, Segment, Stop
from solvers.vehicle_spec import load_preset

__all__ = ["tiny_problem", "warm_up"]

_KMH = 1 / 3.6


def tiny_problem(preferences: Preferences | None = None) -> PlanningProblem:
    """500 m for the compact EV: 300 m at 40 km/h, a stop, 200 m at 30 km/h on a 1 % climb."""
    route = Route.from_segments([Segment(300.0, 40 * _KMH), Segment(200.0, 30 * _KMH, grade_rad=0.01)],
                                [Stop(300.0, 5.0)])
    return PlanningProblem(load_preset("compact-ev"), route, preferences or Preferences())


def warm_up() -> None:
    """Load every compiled kernel an analytical request uses (Numba's caches: the closed forms,
    the sampling, the heuristic driver, the evaluation model on distance and on time): a plan on
    two segments matched to the heuristic's trip time, with Dehkordi braking, and the ECE-15 from
    its cycle matched to the cycle's duration (about 25 ms once loaded)."""
    plan(tiny_problem())
    plan(tiny_problem(), {"braking": "dehkordi"})
    plan(PlanningProblem.from_cycle("ece15", load_preset("compact-ev")))
