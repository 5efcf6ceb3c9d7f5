"""``warm_up()`` of the dp family."""

from __future__ import annotations

from solvers.planners.analytical.warm import tiny_problem
from solvers.planners.dp.planner import plan
from solvers.problem import PlanningProblem, Preferences
from solvers.route import Route, Segment
from solvers.signals import Signal
from solvers.vehicle_spec import load_preset

__all__ = ["warm_up"]


def warm_up() -> None:
    """Load every compiled kernel a DP request uses (Numba's caches: envelopes, the compiled
    table fill, stage costs, the backward pass, rollout, the gather of the coarse grids, the
    heuristic driver and the evaluation model): a plan on two segments matched to the heuristic's
    trip time (the coarse ladder and the grid-error pass included), and one from the ECE-15 cycle
    at a coarse grid (the cycle's own baseline) — about 30 ms once loaded; a 300 m route with one
    signal (the time-expanded pass); and a 200 m diesel plan with the gear as a state."""
    plan(tiny_problem())
    plan(PlanningProblem.from_cycle("ece15", load_preset("compact-ev")), {"ds_m": 10.0, "dv_mps": 0.25})
    # The time-expanded pass of routes with traffic signals (solvers.planners.dp.timed).
    signal_route = Route.from_segments([Segment(300.0, 40 / 3.6)], signals=[Signal(150.0, 40.0, 20.0, 5.0)])
    plan(PlanningProblem(load_preset("compact-ev"), signal_route, Preferences(time_weight_w=1000.0)),
         {"signal_dv_mps": 0.5})
    # An engine's gear as a state (solvers.planners.dp.shift: the per-gear fill, the pass, the rollout).
    plan(PlanningProblem(load_preset("diesel-truck-40t"), Route.from_segments([Segment(200.0, 40 / 3.6)]),
                         Preferences(time_weight_w=1000.0)), {"ds_m": 20.0, "dv_mps": 0.5, "shift_penalty_g": 1.0})
