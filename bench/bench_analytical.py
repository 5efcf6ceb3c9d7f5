"""Analytical planner speed (issue 3): a full WLTC eco-cycle, one sub-trip, and DP on the same cycle.

Goals: the WLTC eco-cycle (segmentation, closed forms, sampling, evaluation) <= 5 ms median on
one core; a single sub-trip <= 0.1 ms; at least 1000x faster than the DP planner in the same run.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

from solvers import PlanningProblem, Preferences, load_cycle, load_preset, plan, route_from_cycle
from solvers.evaluate import evaluate
from solvers.planners import available_planners
from solvers.planners._analytical_fit import CruiseTable, fit_simplified_model, optimal_cruise_speed_mps
from solvers.planners._analytical_modes import solve_subtrip
from solvers.planners.analytical import prepare_legs, sample_profile, solve_eco_cycle

GOAL_CYCLE_MS = 5.0
GOAL_SUBTRIP_MS = 0.1
GOAL_DP_RATIO = 1000.0
KMH = 1 / 3.6


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def run() -> dict[str, Any]:
    veh = load_preset("compact-ev")
    cyc = load_cycle("wltc_class3b")
    route = route_from_cycle(cyc)
    problem = PlanningProblem(
        veh, route, reference_time_s=tuple(cyc.time_s.tolist()), reference_speed_mps=tuple(cyc.speed_mps.tolist())
    )
    full = plan(problem, "analytical")
    extras = full.solver.extras
    beta = float(extras["time_weight_w"])
    pref = problem.preferences
    v_top = float(route.effective_speed_limit_mps.max())
    model = fit_simplified_model(veh, v_top, pref.max_accel_mps2, pref.max_decel_mps2)
    table = CruiseTable.build(veh, v_hi_mps=v_top)

    def one_pass() -> None:
        """Segmentation, eq. (22), closed forms, sampling at 1 m and the evaluation, at the tuned beta."""
        legs = prepare_legs(problem, model)
        vc = optimal_cruise_speed_mps(table, beta)
        cycle = solve_eco_cycle(problem, legs, model, beta, [min(leg.limit_mps, vc) for leg in legs], vc)
        s, v = sample_profile(cycle, 1.0)
        evaluate(veh, route, s, v, max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2)

    legs = prepare_legs(problem, model)
    vc = optimal_cruise_speed_mps(table, beta)
    caps = [min(leg.limit_mps, vc) for leg in legs]
    cycle = solve_eco_cycle(problem, legs, model, beta, caps, vc)
    s_nodes, v_nodes = sample_profile(cycle, 1.0)
    cycle_ms = _median_ms(one_pass, 21)
    parts = {
        "fit_ms": _median_ms(
            lambda: fit_simplified_model(veh, 130 * KMH, pref.max_accel_mps2, pref.max_decel_mps2), 11
        ),
        "segmentation_ms": _median_ms(lambda: prepare_legs(problem, model), 21),
        "closed_forms_ms": _median_ms(lambda: solve_eco_cycle(problem, legs, model, beta, caps, vc), 21),
        "sampling_ms": _median_ms(lambda: sample_profile(cycle, 1.0), 21),
        "evaluation_ms": _median_ms(lambda: evaluate(veh, route, s_nodes, v_nodes), 21),
    }
    plan_ms = _median_ms(lambda: plan(problem, "analytical"), 5)
    # One sub-trip: the WLTC's sub-trips on average, and the fully constrained Fig. 3 trip.
    per_subtrip_ms = parts["closed_forms_ms"] / len(legs)
    k = beta / model.b3 + model.c0_mps2**2
    fig3_ms = _median_ms(lambda: [solve_subtrip(500.0, 0.0, 0.0, 50 * KMH, 1.3, 1.3, k) for _ in range(100)], 11) / 100
    out: dict[str, Any] = {
        "what": "analytical planner on WLTC class 3b, compact-ev, 1 m output grid",
        "subtrips": len(legs),
        "profile_nodes": int(s_nodes.size),
        "time_weight_w": round(beta, 2),
        "tuning_solves": full.solver.iterations,
        "eco_cycle_median_ms": round(cycle_ms, 3),
        "eco_cycle_parts_ms": {key: round(val, 3) for key, val in parts.items()},
        "plan_with_tuning_median_ms": round(plan_ms, 2),
        "subtrip_mean_ms": round(per_subtrip_ms, 4),
        "subtrip_fig3_ms": round(fig3_ms, 4),
        "fit_rmse_kw": round(float(extras["fit_rmse_kw"]), 4),
        "energy_kwh": round(full.evaluation.summary.energy_j / 3.6e6, 4) if full.evaluation else None,
        "baseline_energy_kwh": round(full.baseline.summary.energy_j / 3.6e6, 4) if full.baseline else None,
        "goal_cycle_ms": GOAL_CYCLE_MS,
        "goal_subtrip_ms": GOAL_SUBTRIP_MS,
        "meets_cycle_goal": cycle_ms <= GOAL_CYCLE_MS,
        "meets_subtrip_goal": max(per_subtrip_ms, fig3_ms) <= GOAL_SUBTRIP_MS,
    }
    if "dp" in available_planners():
        # DP at the same beta (one solve, no tuning), on the same route, in the same run.
        dp_problem = PlanningProblem(veh, route, Preferences(time_weight_w=beta))
        t0 = time.perf_counter()
        dp = plan(dp_problem, "dp")
        dp_ms = (time.perf_counter() - t0) * 1e3
        out["dp_ms"] = round(dp_ms, 1)
        out["dp_energy_kwh"] = round(dp.evaluation.summary.energy_j / 3.6e6, 4) if dp.evaluation else None
        out["dp_over_eco_cycle"] = round(dp_ms / cycle_ms, 1)
        out["dp_over_plan_with_tuning"] = round(dp_ms / plan_ms, 1)
        out["meets_dp_ratio_goal"] = dp_ms / cycle_ms >= GOAL_DP_RATIO
    return out
