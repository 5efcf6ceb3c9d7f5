"""``plan``: closed-form PMP eco-driving (Wulf Ribelles et al., ECC 2021); the package docstring
lists the steps, ``docs/analytical.md`` has the derivations."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from solvers.baselines import baseline
from solvers.evaluate import evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners.analytical.cycle import mode_report
from solvers.planners.analytical.fit import mean_speed_from_time_weight_mps
from solvers.planners.analytical.options import AnalyticalOptions
from solvers.planners.analytical.runner import CancelledError, CycleRunner, Profile
from solvers.planners.analytical.tuning import TimeWeightChoice, choose_time_weight
from solvers.planners.options import parse_options
from solvers.planners.outcome import finish, stopped
from solvers.planners.trip_time import trip_time_goal
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["NAME", "OPTIMALITY", "plan"]

NAME = "analytical"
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
    opts = parse_options(AnalyticalOptions, options)
    t_start = time.perf_counter()
    base = baseline(problem)
    if progress:
        progress(0.05)
    run = CycleRunner.build(problem, opts, cancel)
    goal = trip_time_goal(problem, base)
    try:
        choice = choose_time_weight(run, goal)
    except CancelledError:
        stats = SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, run.solves, {"optimality": OPTIMALITY})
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
    stats = SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, run.solves, _extras(run, choice, prof))
    if progress:
        progress(1.0)
    return finish(NAME, ev, stats, baseline=base, claim=Status.FEASIBLE, goal=choice.goal, warnings=warnings)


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
