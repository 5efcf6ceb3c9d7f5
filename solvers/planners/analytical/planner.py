"""``plan``: closed-form PMP eco-driving (Wulf Ribelles et al., ECC 2021); the package docstring
lists the steps, ``docs/analytical.md`` has the derivations."""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from solvers.baselines import baseline
from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation, evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners.analytical.cycle import mode_report
from solvers.planners.analytical.fit import mean_speed_from_time_weight_mps
from solvers.planners.analytical.options import AnalyticalOptions
from solvers.planners.analytical.runner import CancelledError, CycleRunner, Profile
from solvers.planners.analytical.signals import Crossings, choose_crossings, plan_legs
from solvers.planners.analytical.tuning import TimeWeightChoice, choose_time_weight
from solvers.planners.options import parse_options
from solvers.planners.outcome import finish, stopped
from solvers.planners.trip_time import GoalQueue, TripTimeGoal, trip_time_goal
from solvers.problem import PlanningProblem
from solvers.signals import longest_red_s
from solvers.status import Status

__all__ = ["NAME", "OPTIMALITY", "plan", "plan_goals"]

_DEFAULTS = AnalyticalOptions()  # what parse_options gives for no options (it reads the type hints: 0.2 ms)

NAME = "analytical"
# Widenings of a default trip-time goal the signal legs cannot meet (one red each).
_SIGNAL_TRIES = 4
OPTIMALITY = (
    "each sub-trip is the closed-form PMP optimum of the simplified model fitted to the vehicle (Wulf Ribelles "
    "et al.), joined at the eq. (20) boundary speeds; not proven optimal for the evaluation model or across "
    "sub-trips"
)
"""What the plan is optimal for (``solver.extras["optimality"]``): the status claimed is ``feasible``."""


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | AnalyticalOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan ``problem`` with the closed-form eco-driving solutions (:mod:`solvers.planners.analytical`).

    ``options``: :class:`AnalyticalOptions` (or a mapping of its fields). The status is
    ``feasible`` when the evaluation model finds no violated constraint (``infeasible`` with the
    violations otherwise), ``cancelled`` when ``cancel()`` returned True; the baseline is attached
    on every branch. ``solver.iterations`` counts the eco-cycle solves.
    """
    opts = _DEFAULTS if options is None or (isinstance(options, Mapping) and not options) else \
        parse_options(AnalyticalOptions, options)
    if problem.route.signals:
        return _plan_signals(problem, opts)
    t_start = time.perf_counter()
    base = baseline(problem)
    if progress:
        progress(0.05)
    run = CycleRunner.build(problem, opts, cancel)
    return _plan_goal(run, base, trip_time_goal(problem, base), t_start, progress)


def plan_goals(
    problem: PlanningProblem,
    goals: Sequence[TripTimeGoal],
    options: Mapping[str, Any] | AnalyticalOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
    then: Callable[[list[Plan | InfeasibleRouteError]], Sequence[TripTimeGoal]] | None = None,
) -> list[Plan | InfeasibleRouteError]:
    """One plan of ``problem`` per goal (a trade-off's points) from one baseline and one fit of the
    simplified model (the fit and the sub-trips do not depend on the time weight). A goal out of
    reach is its :class:`InfeasibleRouteError` in the list; ``progress`` gets the share of goals
    done. ``solver.solve_time_ms`` of the first plan includes the fit. ``then(plans)``, when given,
    is called once the goals are planned and returns more goals to plan from the same fit."""
    opts = parse_options(AnalyticalOptions, options)
    t_start = time.perf_counter()
    base = baseline(problem)
    run = CycleRunner.build(problem, opts, cancel)
    out: list[Plan | InfeasibleRouteError] = []
    queue = GoalQueue(goals, then, out)
    for i, goal in queue:
        solves = run.solves
        try:
            out.append(_plan_goal(run, base, goal, t_start, None, solves))
        except InfeasibleRouteError as err:
            out.append(err.with_traceback(None))
        t_start = time.perf_counter()
        if progress:
            progress(queue.share_done(i))
    return out


def _plan_goal(run: CycleRunner, base: Evaluation, goal: TripTimeGoal, t_start: float,
               progress: ProgressCallback | None, solves_before: int = 0) -> Plan:
    problem = run.problem
    try:
        choice = choose_time_weight(run, goal)
    except CancelledError:
        stats = SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, run.solves - solves_before,
                            {"optimality": OPTIMALITY})
        return stopped(NAME, Status.CANCELLED, stats, baseline=base, detail="cancelled by the caller")
    if progress:
        progress(0.8)
    prof = run.profile(choice.cycle)
    pref = problem.preferences
    ev = evaluate(
        problem.vehicle, problem.route, prof.s_m, prof.speed_mps,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )
    warnings = [choice.warning] if choice.warning is not None else []
    if pref.max_jerk_mps3 is not None:
        warnings.append("the analytical planner does not bound jerk; max_jerk_mps3 is only checked")
    stats = SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, run.solves - solves_before,
                        _extras(run, choice, prof))
    if progress:
        progress(1.0)
    return finish(NAME, ev, stats, baseline=base, claim=Status.FEASIBLE, goal=choice.goal, warnings=warnings)


def _plan_signals(problem: PlanningProblem, opts: AnalyticalOptions) -> Plan:
    """A route with traffic signals (:mod:`~solvers.planners.analytical.signals`): the crossing times
    chosen over the green windows, then each leg by the closed forms at its fixed time."""
    t_start = time.perf_counter()
    base = baseline(problem)
    goal = trip_time_goal(problem, base)
    warnings = []
    end = goal.trip_time_s
    if end is None:
        end = base.summary.trip_time_s
        warnings.append("with traffic signals the analytical planner plans at the baseline's trip time; "
                        "time_weight_w is not used")
    # A default goal the legs cannot meet through the windows: the nearest later end time, in steps
    # of 0.25 % up to 10 %, then of one red.
    red = longest_red_s(problem.route.signals)
    ends = [end] if goal.user_given else [end * (1 + 0.0025 * k) for k in range(41)] + [
        end * 1.1 + red * k for k in range(1, _SIGNAL_TRIES)]
    crossings = None
    floors = np.full(len(problem.route.signals) + 1, np.nan)
    for i, end_i in enumerate(ends):
        try:
            crossings, s, v, counts = _crossings_and_legs(problem, opts, end_i, floors)
            break
        except InfeasibleRouteError as err:
            if goal.user_given and goal.trip_time_s is not None:
                raise InfeasibleRouteError(f"{goal.source}={end_i:g} s: {err.msg}", s_m=err.s_m,
                                           constraint=err.constraint, needed=err.needed, limit=err.limit,
                                           loc=("preferences", goal.source)) from None
            if i == len(ends) - 1:
                raise
    assert crossings is not None
    pref = problem.preferences
    ev = evaluate(
        problem.vehicle, problem.route, s, v, initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
        signal_margin_s=pref.signal_margin_s,
    )
    extras: dict[str, Any] = {
        "optimality": OPTIMALITY + "; through signals: crossing times chosen by a DP over the green windows on the "
        "cruise energy of each leg's mean speed, each leg then at its fixed time",
        "crossing_times_s": crossings.times_s.tolist(), "crossing_speeds_mps": crossings.speeds_mps.tolist(),
        "legs": counts["legs"],
    }
    stats = SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, counts["solves"], extras)
    return finish(NAME, ev, stats, baseline=base, claim=Status.FEASIBLE,
                  goal=goal if goal.trip_time_s is not None else None, warnings=warnings)


def _crossings_and_legs(
    problem: PlanningProblem, opts: AnalyticalOptions, end_s: float, floors: Any
) -> tuple[Crossings, Any, Any, dict[str, int]]:
    """The crossing times for an end time, then the legs; a leg the closed forms cannot drive that
    fast raises its floor (``floors``, updated in place) and the crossings are chosen again."""
    whole = CycleRunner.build(dataclasses.replace(problem, route=dataclasses.replace(problem.route, signals=())),
                              opts)
    fitted = (whole.model, whole.table)
    for _ in range(2 * floors.size):
        crossings = choose_crossings(problem, end_s, floors)
        counts = {"legs": 0, "solves": 0}
        try:
            s, v = plan_legs(problem, crossings, functools.partial(_leg, opts=opts, counts=counts, fitted=fitted))
        except InfeasibleRouteError as err:
            if err.constraint != "leg_time" or err.limit is None:
                raise
            leg = int(err.details["leg"])
            floors[leg] = err.limit * (1 + 1e-3) + 0.05
            continue
        return crossings, s, v, counts
    raise InfeasibleRouteError(f"no crossing times let the closed-form legs reach the end by {end_s:.1f} s",
                               s_m=problem.route.length_m, constraint="trip_time", limit=end_s)


def _leg(sub: PlanningProblem, opts: AnalyticalOptions, counts: dict[str, int],
         fitted: tuple[Any, Any] | None = None) -> tuple[Any, Any, float]:
    """One leg between signals at its fixed time (``sub.preferences.target_trip_time_s``): the
    closed forms with beta tuned to it (no baseline: the goal is the leg's time; ``fitted``: the
    whole route's simplified model and cruise table)."""
    run = CycleRunner.build(sub, opts, None, fitted)
    target = sub.preferences.target_trip_time_s
    choice = choose_time_weight(run, TripTimeGoal("exact", "target_trip_time_s", trip_time_s=target))
    prof = run.profile(choice.cycle)
    counts["legs"] += 1
    counts["solves"] += run.solves
    return prof.s_m, prof.speed_mps, run.sampled_trip_time_s(choice.cycle)


def _extras(run: CycleRunner, choice: TimeWeightChoice, prof: Profile) -> dict[str, Any]:
    """``solver.extras`` of a plan (SI units)."""
    model, cycle = run.model, choice.cycle
    betas = cycle.time_weight_w
    extras: dict[str, Any] = {
        **choice.extras,
        "optimality": OPTIMALITY,
        "fit_rmse_w": model.rmse_w,
        "model": {
            "c0_mps2": model.c0_mps2, "b1": model.b1, "b2": model.b2, "b3": model.b3,
            "speed_range_mps": list(model.speed_range_mps), "accel_range_mps2": list(model.accel_range_mps2),
            "points": model.points,
        },
        "time_weight_source": choice.source,
        "time_weight_w": betas[0] if len(set(betas)) == 1 else list(betas),
        "cruise_speed_mps": cycle.cruise_speed_mps,
        "closed_form_trip_time_s": cycle.trip_time_s,
        "subtrips": len(cycle.legs),
        "tuning_rounds": choice.rounds,
        "mode_sequences": mode_report(cycle),
        "braking": run.opts.braking,
    }
    if run.opts.braking == "dehkordi" or not run.problem.vehicle.is_electric:  # engine: coast-brake (fuel_model)
        extras["decelerations"] = prof.decelerations
    if choice.source == "reference_cycle" and "fastest_fallback" not in extras:
        v_ref = extras["reference_mean_speed_mps"]
        extras["epsilon_mps"] = mean_speed_from_time_weight_mps(run.problem.vehicle, betas[0]) - v_ref
    return extras
