"""What an analytical plan will cost, from its inputs alone (:class:`~solvers.plan.WorkEstimate`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

from solvers.plan import WorkEstimate
from solvers.planners.analytical.climbs import split_at_climbs
from solvers.planners.analytical.options import AnalyticalOptions
from solvers.planners.analytical.tuning import RETUNE_ROUNDS
from solvers.planners.options import parse_options
from solvers.problem import PlanningProblem, Preferences
from solvers.route import SubTrip

__all__ = ["estimate"]

# Calibration: CPU seconds per item, measured on the reference machine (estimate's docstring).
# fit, cruise table, leg envelopes (memoised), evaluation set-up, Python overhead (WLTC: 5.2 ms
# estimated, 4.8-6.8 ms CPU measured)
_FIXED_S = 1.6e-3
_HEURISTIC_NODE_S = 0.3e-6  # the heuristic baseline (profile and its evaluation), per node of its grid
_TRACE_SAMPLE_S = 0.25e-6  # the cycle baseline (the reference driven as recorded), per sample
_SUBTRIP_S = 5e-6  # cutting the legs (climb detection, caps, Leg objects), per sub-trip
_SOLVE_S = 30e-6  # one eco-cycle solve: eq. (22), boundary speeds, one compiled pass ...
_SUBTRIP_SOLVE_S = 0.7e-6  # ... and per sub-trip (compiled boundary pass and closed forms on the legs' arrays)
_CLIMB_SUBTRIP_SOLVE_S = 6e-6  # ... per sub-trip on a route with climb legs (the boundary pass in Python)
_PROFILE_NODE_S = 10e-9  # sampling and the sampled trip time, per node and profile
_EVAL_NODE_S = 85e-9  # the final evaluation, per node
_CLIMB_M_S = 30e-9  # a full-power climb arc (compiled RK4), per metre of climb and ds_m of 1 m, per solve
_DECEL_S = 3e-3  # one Dehkordi deceleration: ~1 ms regen only, 4 to 40 ms the blended grid search
_COAST_S = 0.6e-3  # one coast-then-brake deceleration of an engine (fuel_model.py), per profile
_ENGINE_NODE_FACTOR = 5.0  # an engine's evaluation (gear rule, fuel map) per node against the compiled EV pass
_ENGINE_ROUNDS = 4  # tuning rounds with an engine's coasting (measured 1 to 5)
_DECEL_NODES = 800  # nodes of one Dehkordi deceleration (a 200-node entry line and 600 speed nodes)
# Bytes: the evaluation's node and interval arrays of the plan and the baseline (tracemalloc peak
# of plan() ~ 0.5 MB + 190 B per node of both; compiled temporaries on top).
_FIXED_BYTES = 1_000_000
_NODE_BYTES = 220
_TUNED_SOLVES = 6  # eco-cycle solves of the first tuning round: the bracket (2) and Brent's steps (measured 4 to 6)
_RETUNE_SOLVES = 2  # per later round: from the last beta along the local slope (measured 1 to 3)
_ROUNDS = {"closed_form": 1, "dehkordi": 2}  # tuning rounds: the first, and the sampled-time corrections


def _tuned(problem: PlanningProblem, opts: AnalyticalOptions) -> bool:
    """Whether beta is tuned to a trip time (else one solve: a given beta, a fixed epsilon, psi)."""
    pref = problem.preferences
    if pref.time_weight_w is not None:
        return False
    if pref.target_trip_time_s is not None or pref.max_trip_time_s is not None or pref.extra_time is not None:
        return True
    if problem.reference_time_s is not None:
        return opts.epsilon_mps is None
    return pref.speed_reduction <= 0


def _decelerations(subs: Sequence[SubTrip], accel_mps2: float, decel_mps2: float) -> int:
    """Sub-trips whose end Dehkordi braking would replace: those that slow down at their end and
    either have room to cruise at their limit first or start faster than they end."""
    n = 0
    for sub in subs:
        v, v0, vf = sub.speed_limit_mps, sub.initial_speed_mps, sub.final_speed_mps
        room_m = (v * v - v0 * v0) / (2 * accel_mps2) + (v * v - vf * vf) / (2 * decel_mps2)
        if vf < v - 1e-9 and (sub.length_m >= room_m or v0 > vf):
            n += 1
    return n


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | AnalyticalOptions | None = None) -> WorkEstimate:
    """The cost of ``plan(problem, options)`` from its inputs (~0.1 ms); validates ``options`` as
    ``plan`` does.

    Counts (``details``): the route's ``subtrips`` (cut at the climbs the vehicle cannot hold at
    the limit, as the planner cuts them; ``climb_m`` their length); ``baseline_nodes`` (the reference cycle's
    samples, or the heuristic driver's 1 m grid); ``tuning_rounds`` (0 for a given beta, a fixed
    epsilon or psi; 1 expected when beta is tuned, 2 with Dehkordi braking, whose sampled trip
    time needs more corrections) and ``expected_solves`` (1, or 6 eco-cycle solves per round:
    measured 4 to 6); ``profiles`` sampled (one per round, at least one); ``decelerations``
    Dehkordi braking replaces (sub-trips that slow down at their end with room to cruise first,
    or that start faster than they end; a slight over-count on NEDC and WLTC) times the profiles.
    ``nodes``: one per ``ds_m`` of the route, up to five arc ends per sub-trip, a repeated node
    per stop, 800 per Dehkordi deceleration. ``work``: sub-trip solves plus sampled nodes.

    ``seconds`` is linear in those counts, the coefficients (module constants) measured per stage
    as single-thread CPU time (``time.process_time``, median of 5 to 9 runs, compiled code
    cached) on the 2-core reference machine, and checked against whole plans: WLTC class 3b with
    its reference (compact-ev; measured 5.4 ms, estimated 5.1 ms), a 6 km four-segment route
    with a stop (3.9 / 3.5 ms), a 50 km hilly route (ev-truck-40t, 26 / 21 ms), NEDC with
    Dehkordi braking (125 / 137 ms) and a 100 km route with 40 stops (49 / 42 ms): within a
    factor 1.5. Recalibrated after the solves moved onto the legs' arrays (issue 14, 2026-12-17;
    CPU minimum of 5 at load 6 to 15, so the measured side is inflated): WLTC 4.1 to 7.4 / 4.4 ms,
    EUDC 3.9 / 1.9, the 6 km route 4.7 to 7.3 / 3.4, NEDC with Dehkordi braking 133 / 137, 100 km
    with 40 stops 28 / 41, WLTC with diesel-truck-40t at 2400 s 120 / 147, the signal corridor
    23 / 38 (diesel 59 / 72); the 50 km hilly route with ev-truck-40t 48 to 53 / 23 (as before
    these changes: its heuristic baseline and evaluation at 1 m under the load). One exception is
    known: a Dehkordi deceleration whose blended-braking grid search runs through all its entry
    points takes up to ~40 ms instead of 3 (100 -> 0 km/h in 187 m alone: 42 ms, estimated 4).
    ``memory_bytes``: the evaluation arrays of the plan and the baseline (``tracemalloc`` peak
    of ``plan``: ~0.5 MB + 190 B per node of both).
    """
    opts = parse_options(AnalyticalOptions, options)
    if problem.route.signals:
        return _signals_estimate(problem, opts)
    route, pref = problem.route, problem.preferences
    subs = route.subtrips()
    pieces = split_at_climbs(problem, subs, opts.traction_margin)  # the legs: sub-trips cut at climbs
    n_sub = len(pieces)
    climb_m = sum(p[1] - p[0] for p in pieces if p[3] is not None)
    engine = not problem.vehicle.is_electric
    per_profile = _decelerations(subs, pref.max_accel_mps2, pref.max_decel_mps2) if opts.braking == "dehkordi" else 0
    coasts = _decelerations(subs, pref.max_accel_mps2, pref.max_decel_mps2) if engine else 0
    nodes = math.ceil(route.length_m / opts.ds_m) + 5 * n_sub + len(route.stops) + 1 + _DECEL_NODES * per_profile
    if problem.reference_time_s is not None:
        base_nodes, base_node_s = len(problem.reference_time_s), _TRACE_SAMPLE_S
    else:  # the heuristic driver's grid: 1 m, at most 200 000 steps
        base_nodes, base_node_s = math.ceil(route.length_m / max(1.0, route.length_m / 200_000)) + 1, _HEURISTIC_NODE_S
    # An engine's coasting moves the sampled trip time off the closed form's, as Dehkordi braking does.
    rounds = min(_ENGINE_ROUNDS if engine else _ROUNDS[opts.braking], RETUNE_ROUNDS) if _tuned(problem, opts) else 0
    node_factor = _ENGINE_NODE_FACTOR if engine else 1.0
    solves = _TUNED_SOLVES + _RETUNE_SOLVES * (rounds - 1) if rounds else 1
    per_subtrip_solve = _CLIMB_SUBTRIP_SOLVE_S if climb_m > 0 else _SUBTRIP_SOLVE_S
    profiles = max(rounds, 1)  # one sampling per round; the final evaluation re-uses the last
    decels = per_profile * profiles
    seconds = (
        _FIXED_S + node_factor * base_node_s * base_nodes + _SUBTRIP_S * n_sub
        + solves * (_SOLVE_S + per_subtrip_solve * n_sub + _CLIMB_M_S * climb_m / opts.ds_m)
        + _PROFILE_NODE_S * profiles * nodes + node_factor * _EVAL_NODE_S * nodes + _DECEL_S * decels
        + _COAST_S * coasts * profiles
    )
    return WorkEstimate(
        memory_bytes=int(_FIXED_BYTES + _NODE_BYTES * (nodes + base_nodes)),
        work=float(n_sub * solves + nodes * profiles),
        seconds=seconds,
        nodes=nodes,
        details={"subtrips": n_sub, "climb_m": climb_m, "expected_solves": solves, "tuning_rounds": rounds,
                 "profiles": profiles, "baseline_nodes": base_nodes, "decelerations": decels},
    )


# A leg's plan costs more than its estimate says (its own route, problem and legs; the window DP):
# measured 23 ms CPU for the 5 km signal corridor (bench/bench_signals.py, 9 legs, load ~6) against
# 21 ms estimated without this term.
_SIGNAL_LEG_S = 1.5e-3


def _signals_estimate(problem: PlanningProblem, opts: AnalyticalOptions) -> WorkEstimate:
    """A route with signals: one tuned plan per leg between signals (each with its own fit and
    baseline) plus the baseline of the whole route (``details["legs"]``)."""
    from solvers.planners.analytical.signals import leg_route

    route, pref = problem.route, problem.preferences
    bounds = [0.0, *(sg.s_m for sg in route.signals), route.length_m]
    leg_pref = Preferences(target_trip_time_s=1.0, max_accel_mps2=pref.max_accel_mps2,
                           max_decel_mps2=pref.max_decel_mps2, speed_reduction=pref.speed_reduction)
    legs = [estimate(PlanningProblem(problem.vehicle, leg_route(route, a, b), leg_pref), opts)
            for a, b in itertools.pairwise(bounds)]
    # The stop-at-red driver: one pass more per signal it stops at (at most all of them).
    base_nodes = (math.ceil(route.length_m / max(1.0, route.length_m / 200_000)) + 1) * (1 + len(route.signals))
    nodes = sum(x.nodes for x in legs)
    seconds = (sum(x.seconds for x in legs) + _SIGNAL_LEG_S * len(legs) + _HEURISTIC_NODE_S * base_nodes
               + _EVAL_NODE_S * nodes)
    return WorkEstimate(
        memory_bytes=max(x.memory_bytes for x in legs) + int(_NODE_BYTES * (nodes + base_nodes)),
        work=float(sum(x.work for x in legs)), seconds=seconds, nodes=nodes,
        details={"legs": float(len(legs)), "subtrips": float(sum(x.details["subtrips"] for x in legs)),
                 "baseline_nodes": float(base_nodes)},
    )
