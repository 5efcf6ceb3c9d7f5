"""Planner ``dp``: distance-based dynamic programming, the global benchmark every planner is measured against.

The state is the speed on a grid, stage by stage along the route's distance grid
(:meth:`~solvers.route.Route.discretise`; segment ends and stops are nodes, a stop admits only
``v = 0``). The stage cost is exactly the evaluation model's battery energy for the interval
(:func:`~solvers.evaluate.interval_response`, the same constant-acceleration discretisation), plus
``beta * dt`` and an optional comfort term, so the DP optimum is the evaluation model's optimum over
profiles on that grid (Dehkordi et al., Sec. IV, use DP with 5 m steps as the benchmark; Wulf
Ribelles et al., Sec. VII, use ds = 4 m, dv = 0.02 m/s). ``optimal`` means exactly that; the
solver block says so (``optimality``) and estimates the grid's error (``grid_error_estimate_j``,
:mod:`~solvers.planners.dp.grid_error`).

Constraints: speed limits (times ``1 - speed_reduction``), stops with their dwell, the comfort
acceleration and deceleration limits (``v1^2 - v0^2 = 2 a ds``, which also keeps each stage's band
of transitions small) and the torque envelope (a transition the motors cannot give is forbidden;
braking beyond regeneration goes to the friction brake, as the model says). The time weight is
``time_weight_w`` or tuned to ``target_trip_time_s`` / ``max_trip_time_s``; with none given, to the
baseline's trip time (equal-time comparison; :mod:`solvers.planners.trip_time`). Jerk is not in the
state: ``max_jerk_mps3`` and ``jerk_weight`` are not honoured (a warning says so).

Modules: :mod:`~.options` (:class:`DPOptions`), :mod:`~.grid` (stages, caps, speed grid, admitted
speeds), :mod:`~.feasibility` (what no profile can do, dead ends), :mod:`~.kernel` (Numba: tables,
backward pass, rollout, envelopes, memory accounting), :mod:`~.solve` (one pass on a grid),
:mod:`~.tuning` (the time weight on a ladder of coarse grids), :mod:`~.grid_error`, :mod:`~.shift`
(an engine's gear as a state with a shift cost),
:mod:`~.planner` (:func:`plan`), :mod:`~.cost` (:func:`estimate`), :mod:`~.warm` (``warm_up``).
"""

from __future__ import annotations

from solvers.plan import PlannerFamily
from solvers.planners.dp.cost import estimate
from solvers.planners.dp.options import DPOptions
from solvers.planners.dp.planner import NAME, plan
from solvers.planners.dp.warm import warm_up

__all__ = ["NAME", "PLANNER", "DPOptions", "estimate", "plan", "warm_up"]

PLANNER = PlannerFamily(name=NAME, options=DPOptions, plan=plan, estimate=estimate, warm_up=warm_up)
"""The dp family for the registry (:mod:`solvers.planners`)."""
