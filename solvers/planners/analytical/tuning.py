"""The time weight beta of an analytical plan (docs/analytical.md Sec. 5, item 4).

The trip-time goal is the shared rule (:func:`solvers.planners.trip_time.trip_time_goal`); what is
particular to this planner:

- on a route from a reference cycle, beta is eq. (21b) at the cycle's mean speed plus epsilon:
  a fixed ``epsilon_mps`` option is one solve; otherwise epsilon is tuned to the goal (beta(v) is
  monotone, so tuning beta *is* tuning epsilon, and ``epsilon_mps`` is reported);
- with ``speed_reduction`` tau alone (default goal, no reference), Dehkordi et al.'s eq. (17)
  psi per sub-trip for the preferred speed ``(1 - tau) V``: no tuning;
- tuning runs on the closed-form trip time; the sampled profile's trip time is then checked and
  the aim corrected (:data:`RETUNE_ROUNDS` at most) so the evaluated trip time meets the goal;
  a corrected aim is tuned from the last beta along the local slope of the solves so far, to
  :data:`RETUNE_RTOL_SHARE` of the tolerance (a solve or two a round).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solvers.errors import InfeasibleRouteError, PlannerError
from solvers.planners.analytical.cycle import EcoCycle
from solvers.planners.analytical.fit import time_weight_from_mean_speed_w
from solvers.planners.analytical.runner import CycleRunner
from solvers.planners.trip_time import TRIP_TIME_RTOL, TripTimeGoal, tune_time_weight
from solvers.problem import PlanningProblem

__all__ = [
    "RETUNE_ROUNDS", "RETUNE_RTOL_SHARE", "RETUNE_SHARE", "TimeWeightChoice", "choose_time_weight",
    "reference_mean_speed_mps",
]

# After tuning on the closed-form trip time, the evaluated (sampled) trip time is checked; a
# second pass corrects the target when they differ by more than this share of the tolerance.
RETUNE_SHARE = 0.5
# Corrections of that kind at most; Dehkordi braking (time-blind, psi = 0) moves the sampled time
# furthest from the closed form's, and takes up to about four.
RETUNE_ROUNDS = 6
# A corrected aim is tuned to this share of the goal's tolerance (the first aim to all of it): a
# retune stopping anywhere in the full band around the corrected aim could land outside the check
# again (a signal leg went round six times between +0.18 % and -0.2 %).
RETUNE_RTOL_SHARE = 0.25
# Names of the goal's source in ``solver.extras["time_weight_source"]``.
_SOURCE_NAMES = {"baseline": "baseline_trip_time"}


@dataclass(frozen=True, slots=True, eq=False)
class TimeWeightChoice:
    """The eco-cycle chosen, where its beta came from (``source``), the goal the plan is held to
    (None when it aims at no trip time), a warning when a default goal was out of reach, the
    tuning rounds run and the extras that explain the choice."""

    cycle: EcoCycle
    source: str
    goal: TripTimeGoal | None
    warning: str | None = None
    rounds: int = 0
    extras: dict[str, Any] = field(default_factory=dict)


def reference_mean_speed_mps(problem: PlanningProblem) -> float:
    """Mean speed (m/s) of the problem's reference cycle (trapezoidal distance over duration)."""
    ref_t, ref_v = problem.reference_arrays()
    duration = float(ref_t[-1] - ref_t[0])
    return float(np.sum(0.5 * (ref_v[1:] + ref_v[:-1]) * np.diff(ref_t))) / duration


def choose_time_weight(run: CycleRunner, goal: TripTimeGoal) -> TimeWeightChoice:
    """The eco-cycle for ``goal`` (module docstring); solves through ``run``."""
    problem = run.problem
    if goal.time_weight_w is not None:
        return TimeWeightChoice(run.solve(goal.time_weight_w), "time_weight_w", None)
    if goal.source == "reference_cycle":
        v_ref = reference_mean_speed_mps(problem)
        extras: dict[str, Any] = {"reference_mean_speed_mps": v_ref}
        if run.opts.epsilon_mps is not None:
            beta = time_weight_from_mean_speed_w(problem.vehicle, v_ref + run.opts.epsilon_mps)
            return TimeWeightChoice(run.solve(beta), "reference_cycle", None, extras=extras)
        return _tuned(run, goal, extras)
    if goal.source == "baseline" and problem.preferences.speed_reduction > 0:
        return TimeWeightChoice(run.solve_preferred_speeds(), "speed_reduction", None)
    return _tuned(run, goal, {})


def _beta_guess_w(run: CycleRunner, target_s: float) -> float:
    """Eq. (21b) at the mean moving speed the target implies (W): the middle of the first bracket."""
    problem = run.problem
    route = problem.route
    moving_s = target_s - route.initial_dwell_s - sum(leg.dwell_s for leg in run.legs)
    return max(time_weight_from_mean_speed_w(problem.vehicle, route.length_m / max(moving_s, 1.0)), 10.0)


def _tuned(run: CycleRunner, goal: TripTimeGoal, extras: dict[str, Any]) -> TimeWeightChoice:
    """Tune beta to ``goal`` on the closed-form trip time, then correct the aim until the sampled
    profile's trip time is within :data:`RETUNE_SHARE` of the tolerance."""
    target = goal.trip_time_s
    if target is None:
        raise ValueError("a goal without a trip time needs no tuning")
    source = _SOURCE_NAMES.get(goal.source, goal.source)
    beta_guess = _beta_guess_w(run, target)
    solved: dict[float, EcoCycle] = {}  # every solve of the request: a retune revisits betas

    def solve(beta: float) -> tuple[float, EcoCycle]:
        if beta not in solved:
            solved[beta] = run.solve(beta)
        return solved[beta].trip_time_s, solved[beta]

    aim_s, cycle, rounds = target, None, 0
    beta_prev: float | None = None
    for _ in range(RETUNE_ROUNDS):
        aim_goal = dataclasses.replace(goal, trip_time_s=aim_s)
        try:
            if beta_prev is None:
                tuned = tune_time_weight(solve, aim_goal, beta_lo_w=beta_guess / 3.0, beta_hi_w=beta_guess * 3.0)
            else:
                # A corrected aim: from the last beta along the local slope of the solves so far (a
                # solve or two), and well inside the band, so the next check does not overshoot.
                tuned = tune_time_weight(solve, aim_goal, nearest_on_miss=False, beta_start_w=beta_prev,
                                         log_slope=_log_slope(solved, beta_prev), rtol=RETUNE_RTOL_SHARE * goal.rtol)
        except InfeasibleRouteError:
            if cycle is None:
                raise
            if beta_prev is not None and _crests_shift_time(run):
                cycle = _tuned_on_profile(run, goal, solve, solved, beta_prev) or cycle
            break  # a corrected aim just out of reach: keep the last plan
        rounds += 1
        cycle = tuned.result
        beta_prev = tuned.time_weight_w
        if tuned.warning is not None:  # a default goal out of reach: the nearest plan, said so
            fastest = tuned.trip_time_s > target
            # The note states the sampled profile's time (what the plan reports), not the closed
            # form's: coasting decelerations (an engine) can add minutes to it.
            note = _nearest_note(goal, run.sampled_trip_time_s(cycle), fastest)
            return TimeWeightChoice(cycle, source, None, note, rounds, {**extras, "fastest_fallback": fastest})
        t_eval = run.sampled_trip_time_s(cycle)
        err = t_eval / target - 1.0
        if abs(err) <= RETUNE_SHARE * TRIP_TIME_RTOL and (not goal.at_most or err <= 0):
            break
        aim_s = aim_s * target / t_eval * (1.0 - (0.25 * TRIP_TIME_RTOL if goal.at_most else 0.0))
    if cycle is None:
        raise PlannerError("the analytical planner produced no plan")
    return TimeWeightChoice(cycle, source, goal, None, rounds, extras)


def _crests_shift_time(run: CycleRunner) -> bool:
    """Whether the sampled profile's trip time moves with beta beyond the closed form's: an engine's
    crest coasts (``fuel_model.coast_over_crests``), which only a route with a descent has."""
    return not run.problem.vehicle.is_electric and bool((run.problem.route.grade_rad < 0).any())


def _tuned_on_profile(run: CycleRunner, goal: TripTimeGoal, solve: Any, solved: dict[float, EcoCycle],
                      beta_w: float) -> EcoCycle | None:
    """Beta tuned on the sampled profile's trip time itself (None when that misses too). For an
    engine the closed form saturates once every cap is at its limit, while the profile's crest
    coasts (``fuel_model.coast_over_crests``) still shorten as beta grows: on the 50 km climb route
    the closed form reaches no less than 2611 s, the profile 2604 s."""
    def sampled(beta: float) -> tuple[float, EcoCycle]:
        cycle = solve(beta)[1]
        return run.sampled_trip_time_s(cycle), cycle

    try:
        tuned = tune_time_weight(sampled, goal, nearest_on_miss=False, beta_start_w=beta_w,
                                 log_slope=_log_slope(solved, beta_w))
    except InfeasibleRouteError:
        return None
    return tuned.result


def _log_slope(solved: dict[float, EcoCycle], beta_w: float) -> float | None:
    """``d ln T / d ln beta`` at ``beta_w`` from the two solves nearest it in ln beta (None when
    there are fewer, or the secant does not fall)."""
    near = sorted(solved, key=lambda b: abs(math.log(b / beta_w)))[:2]
    if len(near) < 2:
        return None
    (b1, b2), (t1, t2) = near, (solved[near[0]].trip_time_s, solved[near[1]].trip_time_s)
    slope = math.log(t2 / t1) / math.log(b2 / b1) if b1 != b2 and t1 > 0 and t2 > 0 else math.nan
    return slope if math.isfinite(slope) and slope < 0 else None


def _nearest_note(goal: TripTimeGoal, trip_time_s: float, fastest: bool) -> str:
    """The warning of a default goal out of reach, at the plan's own (sampled) trip time ``trip_time_s`` (s)."""
    if fastest:
        why = ("the default target cannot be met with one acceleration limit per sub-trip (the closed forms' "
               "simplification), so the fastest analytical plan is used")
    else:
        why = "the default target is slower than the most economical analytical plan, which is used"
    miss = goal.miss_warning(trip_time_s) or f"the plan takes {trip_time_s:.1f} s"
    return f"{miss}: the nearest trip time this planner reaches; {why}"
