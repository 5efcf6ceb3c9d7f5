"""Options of the DP planner, described once (:func:`~solvers.planners.options.option`)."""

from __future__ import annotations

from dataclasses import dataclass

from solvers.planners.dp.gears import GEAR_SEARCHES, GearSearch
from solvers.planners.options import option

__all__ = ["REFINE_MEMORY_BYTES", "DPOptions"]

REFINE_MEMORY_BYTES = 64 * 2**20
"""The planner refines its speed grid by itself (``refine_speed_grid``) only to grids needing at
most this much: a refinement quadruples the tables, and the cost the service checked before the
work started is the requested grid's (a larger finer grid is the client's to ask for, as
``dv_mps``, so it is estimated and checked like any other)."""


@dataclass(frozen=True, slots=True)
class DPOptions:
    """Options of the dp planner: the grid (distance and speed steps), a comfort weight, how far it
    refines its speed grid by itself, whether it estimates its grid's error, how an engine's gear
    is searched per transition, and whether the gear is a state with a shift cost.

    There is no memory limit among them: limits are the operator's, never the client's. The
    service compares :func:`~solvers.planners.dp.estimate` (memory, seconds) of a request with its
    own settings and refuses the request before any work starts (an option would let a client
    raise the limit).
    """

    ds_m: float = option(
        4.0,
        "Distance step: the route's nodes are at most this far apart (segment ends and stops are always nodes). "
        "Wulf Ribelles et al. use 4 m, Dehkordi et al. 5 m.",
        unit="m", ge=0.01, le=1000.0,
    )
    dv_mps: float = option(
        0.05,
        "Speed grid step; every speed limit and both boundary speeds are on the grid exactly. "
        "0.02 reproduces Wulf Ribelles et al.",
        unit="m/s", ge=1e-3, le=5.0,
    )
    accel_weight: float = option(
        0.0,
        "Comfort term: accel_weight * a^2 * dt is added to each stage cost (J per (m/s^2)^2 per second); "
        "0 plans for energy and time only.",
        unit="J s^3/m^2", ge=0.0, le=1e7,
    )
    refine_speed_grid: int = option(
        3,
        "When the speed grid alone leaves no path (a band of feasible speeds narrower than a few grid steps, "
        "e.g. a stop close to the shortest braking distance), halve dv_mps and solve again, at most this many "
        f"times and while the finer grid needs at most {REFINE_MEMORY_BYTES // 2**20} MiB (a warning names the step "
        "used); 0 reports the dead end.",
        ge=0, le=6,
    )
    fastest_profile: bool = option(
        True,
        "Also run along the fastest profile (the most the comfort limits and the powertrain give, braking in time "
        "for every limit; its speeds are off the speed grid) as one more state per node: the fastest plan is no "
        "slower than the heuristic driver's, and a full-power climb or a limit between grid speeds costs no time. "
        "false: the speed grid's paths only.",
    )
    grid_error: bool = option(
        True,
        "Estimate the grid's error: one more backward pass at the plan's time weight on a speed grid of "
        "2 dv_mps (about a quarter of a pass; solver.grid_error_estimate_j); false skips it.",
    )
    time_step_s: float = option(
        1.0,
        "Routes with traffic signals: the time bin of the time-expanded state (each bin keeps the cheapest path "
        "into it with its exact time; window checks use the exact time).",
        unit="s", ge=0.01, le=60.0,
    )
    signal_ds_m: float = option(
        10.0,
        "Routes with traffic signals: the distance step (time in the state multiplies the work; ds_m applies to "
        "routes without signals).",
        unit="m", ge=0.5, le=1000.0,
    )
    signal_dv_mps: float = option(
        0.25,
        "Routes with traffic signals: the speed grid step (dv_mps applies to routes without signals).",
        unit="m/s", ge=0.01, le=5.0,
    )
    gear_search: GearSearch = option(
        "table",
        "Conventional (engine) vehicles: how each transition's gear is found. 'table': the evaluation model's "
        "optimal-gear fuel rate tabulated exactly once per distinct mean speed of the grid (at a fixed speed it is "
        "piecewise linear in wheel force: the fuel map is linear on its triangles), one lookup per transition; equal "
        "to the rule to rounding, about 15x faster; 'exhaustive': the evaluation model's rule over every gear per "
        "transition. Ignored for electric vehicles.",
        choices=GEAR_SEARCHES,
    )
    shift_penalty_g: float | None = option(
        None,
        "Conventional (engine) vehicles: the gear becomes a state of the DP and each change of gear costs this much "
        "fuel (as fuel energy, grams times the fuel's lower heating value); null: the optimal-gear rule per "
        "transition (any number of shifts). The pass takes about gear-count times as long; the fastest profile's "
        "state and the grid-error estimate are off with it. Refused for electric vehicles and routes with signals.",
        unit="g", ge=0.0, le=1000.0,
    )
