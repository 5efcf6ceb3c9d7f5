"""Analytical planner speed (issues 3 and 14): the WLTC request, a full eco-cycle, one sub-trip, DP;
the 40 t trucks against DP (issue 15: ``trucks``).

Goals: the request as a user sends it, ``solvers.plan(problem, "analytical")`` on the WLTC route
from its cycle with the default preferences (trip time matched to the cycle: the fit, the baseline,
the tuning, the evaluation), <= 5 ms ``solve_time_ms`` median (``request``); the inner loop, one
WLTC eco-cycle at the tuned weight (segmentation, closed forms, sampling, evaluation), <= 5 ms
median on one core; a single sub-trip <= 0.1 ms; at least 1000x faster than the DP planner in the
same run.

Every time is recorded as wall time and as CPU time of this process (``time.process_time``): the
machine is shared, so wall time carries other people's load and CPU time is the one-core figure.

The DP comparison (``docs/analytical.md`` Sec. 7): the paper's Table IV times computing *the
eco-cycle of a standard cycle*, i.e. a plan driving the cycle's distance in the cycle's time, with
DP at ds = 4 m, dv = 0.02 m/s. So the goal ratio is DP at that grid, tuned to the cycle's duration
(``target_trip_time_s``), against ``plan(problem, "analytical")`` with its own epsilon tuning to the
same duration (both complete plans: fit, baseline, tuning, evaluation). The ratio of one DP solve
at the analytical plan's beta to one eco-cycle pass at that beta (no tuning on either side) is
recorded too.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from solvers import PlanningProblem, Preferences, Route, Segment, load_cycle, load_preset, plan, route_from_cycle
from solvers.evaluate import evaluate
from solvers.planners import available_planners
from solvers.planners.analytical import (
    AnalyticalOptions,
    CruiseTable,
    fit_simplified_model,
    optimal_cruise_speed_mps,
    prepare_legs,
    sample_profile,
    solve_eco_cycle,
    solve_subtrip,
)

GOAL_CYCLE_MS = 5.0
GOAL_SUBTRIP_MS = 0.1
GOAL_DP_RATIO = 1000.0
KMH = 1 / 3.6
# The paper's DP grid (Wulf Ribelles et al., Sec. VII).
DP_PAPER_GRID = {"ds_m": 4.0, "dv_mps": 0.02}


def _median_ms(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Median wall and CPU time (ms) of ``fn`` over ``repeat`` calls, after one warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


def _once_ms(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3


def _pair(wall_cpu: tuple[float, float], digits: int = 3) -> dict[str, float]:
    return {"wall": round(wall_cpu[0], digits), "cpu": round(wall_cpu[1], digits)}


def run() -> dict[str, Any]:
    veh = load_preset("compact-ev")
    cyc = load_cycle("wltc_class3b")
    problem = PlanningProblem.from_cycle(cyc, veh)
    route = problem.route
    full = plan(problem, "analytical")
    extras = full.solver.extras
    beta = float(extras["time_weight_w"])
    pref = problem.preferences
    v_top = float(route.effective_speed_limit_mps.max())
    model = fit_simplified_model(veh, v_top, pref.max_accel_mps2, pref.max_decel_mps2)
    table = CruiseTable.build(veh, v_hi_mps=v_top)
    ds_default = AnalyticalOptions().ds_m

    def one_pass(ds_m: float) -> None:
        """Segmentation, eq. (22), closed forms, sampling at ds_m and the evaluation, at the tuned beta."""
        legs = prepare_legs(problem, model)
        vc = optimal_cruise_speed_mps(table, beta)
        cycle = solve_eco_cycle(problem, legs, model, beta, [min(leg.limit_mps, vc) for leg in legs], vc)
        s, v = sample_profile(cycle, ds_m)
        evaluate(veh, route, s, v, max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2)

    legs = prepare_legs(problem, model)
    vc = optimal_cruise_speed_mps(table, beta)
    caps = [min(leg.limit_mps, vc) for leg in legs]
    cycle = solve_eco_cycle(problem, legs, model, beta, caps, vc)
    s_nodes, v_nodes = sample_profile(cycle, 1.0)
    cycle_1m = _median_ms(lambda: one_pass(1.0), 41)
    cycle_default = _median_ms(lambda: one_pass(ds_default), 41)
    cycle_2m = _median_ms(lambda: one_pass(2.0), 41)

    def evaluation() -> None:
        evaluate(veh, route, s_nodes, v_nodes, max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2)

    parts = {
        "fit": _median_ms(lambda: fit_simplified_model(veh, 130 * KMH, pref.max_accel_mps2, pref.max_decel_mps2), 11),
        "segmentation": _median_ms(lambda: prepare_legs(problem, model), 41),
        "closed_forms": _median_ms(lambda: solve_eco_cycle(problem, legs, model, beta, caps, vc), 41),
        "sampling_1m": _median_ms(lambda: sample_profile(cycle, 1.0), 41),
        "evaluation_1m": _median_ms(evaluation, 41),
    }
    plan_ms = _median_ms(lambda: plan(problem, "analytical"), 7)
    plan(problem, "analytical")
    # Each plan dropped before the next, as a worker does: 41 plans kept alive (some 9 MB each) made
    # every new one fault in fresh pages, and its solve_time_ms read 4.9 ms for a 2.1 ms call.
    solve_times = []
    for _ in range(41):
        last = plan(problem, "analytical")
        solve_times.append(last.solver.solve_time_ms)
    solve_ms = statistics.median(solve_times)
    request_wall_cpu = _median_ms(lambda: plan(problem, "analytical"), 41)
    # One sub-trip: the WLTC's sub-trips on average, and the fully constrained Fig. 3 trip.
    per_subtrip = (parts["closed_forms"][0] / len(legs), parts["closed_forms"][1] / len(legs))
    k = beta / model.b3 + model.c0_mps2**2
    fig3 = _median_ms(lambda: [solve_subtrip(500.0, 0.0, 0.0, 50 * KMH, 1.3, 1.3, k) for _ in range(100)], 11)
    fig3 = (fig3[0] / 100, fig3[1] / 100)
    out: dict[str, Any] = {
        "what": "analytical planner on WLTC class 3b, compact-ev; times in ms as wall and CPU (process_time)",
        "subtrips": len(legs),
        "profile_nodes_1m": int(s_nodes.size),
        "default_ds_m": ds_default,
        "time_weight_w": round(beta, 2),
        "tuning_solves": full.solver.iterations,
        "request": {
            "solve_time_ms_median": round(solve_ms, 3),
            "call_median_ms": _pair(request_wall_cpu, 3),
            "solves": last.solver.iterations,
            "tuning_rounds": last.solver.extras["tuning_rounds"],
            "goal_solve_time_ms": GOAL_CYCLE_MS,
            "meets_goal": solve_ms <= GOAL_CYCLE_MS,
            "headroom": round(1 - solve_ms / GOAL_CYCLE_MS, 2),
        },
        "eco_cycle_1m_median_ms": _pair(cycle_1m),
        "eco_cycle_default_ds_median_ms": _pair(cycle_default),
        "eco_cycle_2m_median_ms": _pair(cycle_2m),
        "eco_cycle_parts_median_ms": {key: _pair(val) for key, val in parts.items()},
        "plan_with_tuning_median_ms": _pair(plan_ms, 2),
        "subtrip_mean_ms": _pair(per_subtrip, 4),
        "subtrip_fig3_ms": _pair(fig3, 4),
        "fit_rmse_kw": round(float(extras["fit_rmse_w"]) / 1e3, 4),  # the report keeps its kW figure
        "energy_kwh": round(full.evaluation.summary.energy_j / 3.6e6, 4) if full.evaluation else None,
        "trip_time_s": round(full.evaluation.summary.trip_time_s, 2) if full.evaluation else None,
        "baseline_energy_kwh": round(full.baseline.summary.energy_j / 3.6e6, 4) if full.baseline else None,
        "goal_cycle_ms": GOAL_CYCLE_MS,
        "goal_subtrip_ms": GOAL_SUBTRIP_MS,
        # The goal is one core's time: CPU time (wall time adds the other users' load).
        "meets_cycle_goal_1m_cpu": cycle_1m[1] <= GOAL_CYCLE_MS,
        "meets_cycle_goal_default_ds_cpu": cycle_default[1] <= GOAL_CYCLE_MS,
        "meets_cycle_goal_1m_wall": cycle_1m[0] <= GOAL_CYCLE_MS,
        "meets_subtrip_goal": max(per_subtrip[1], fig3[1]) <= GOAL_SUBTRIP_MS,
    }
    if "dp" in available_planners():
        # 1. The paper's comparison: DP at its grid tuned to the cycle's duration, against the
        # analytical plan tuned to the same duration (both complete plans, same route, same run).
        duration = float(cyc.time_s[-1] - cyc.time_s[0])
        dp_problem = PlanningProblem(veh, route, Preferences(target_trip_time_s=duration))
        dp, dp_wall, dp_cpu = _once_ms(lambda: plan(dp_problem, "dp", DP_PAPER_GRID))
        # 2. No tuning on either side: one DP solve at the analytical plan's beta, one eco-cycle pass.
        fixed = PlanningProblem(veh, route, Preferences(time_weight_w=beta))
        dp1, dp1_wall, dp1_cpu = _once_ms(lambda: plan(fixed, "dp", DP_PAPER_GRID))
        out["dp_paper_grid"] = DP_PAPER_GRID
        out["dp_tuned_to_cycle_time_ms"] = {"wall": round(dp_wall, 1), "cpu": round(dp_cpu, 1)}
        out["dp_tuned_solves"] = dp.solver.iterations
        out["dp_tuned_trip_time_s"] = round(dp.evaluation.summary.trip_time_s, 2) if dp.evaluation else None
        out["dp_tuned_energy_kwh"] = round(dp.evaluation.summary.energy_j / 3.6e6, 4) if dp.evaluation else None
        out["dp_one_solve_at_beta_ms"] = {"wall": round(dp1_wall, 1), "cpu": round(dp1_cpu, 1)}
        out["dp_one_solve_energy_kwh"] = round(dp1.evaluation.summary.energy_j / 3.6e6, 4) if dp1.evaluation else None
        ratio_cpu = dp_cpu / plan_ms[1]
        out["dp_tuned_over_plan_with_tuning"] = {"wall": round(dp_wall / plan_ms[0], 1), "cpu": round(ratio_cpu, 1)}
        out["dp_one_solve_over_eco_cycle_1m"] = {
            "wall": round(dp1_wall / cycle_1m[0], 1), "cpu": round(dp1_cpu / cycle_1m[1], 1)
        }
        out["dp_one_solve_over_eco_cycle_default_ds"] = {
            "wall": round(dp1_wall / cycle_default[0], 1), "cpu": round(dp1_cpu / cycle_default[1], 1)
        }
        out["goal_dp_ratio"] = GOAL_DP_RATIO
        out["meets_dp_ratio_goal_cpu"] = ratio_cpu >= GOAL_DP_RATIO
    out["trucks"] = truck_rows()
    return out


def climb_route(n: int = 10, seed: int = 1) -> Route:
    """~50 km at 80 km/h: 2 km flat, 1.5 km at +4..6 %, 1.5 km at -2..5 %, ``n`` times (the route
    of tests/solvers/planners/analytical/test_climbs.py, issue 15)."""
    rng = np.random.default_rng(seed)
    segs: list[Segment] = []
    for _ in range(n):
        segs += [Segment(2000.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=math.atan(rng.uniform(0.04, 0.06))),
                 Segment(1500.0, 80 * KMH, grade_rad=-math.atan(rng.uniform(0.02, 0.05)))]
    return Route.from_segments(segs)


# The truck rows (issue 15): route, vehicle, trip time (s) both planners are held to.
TRUCK_CASES = (
    ("wltc_3b", "diesel-truck-40t", 2400.0),
    ("climbs_50km", "diesel-truck-40t", 2700.0),
    ("climbs_50km", "diesel-truck-40t", 2800.0),
    ("climbs_50km", "ev-truck-40t", 2400.0),
)
GOAL_TRUCK_DP_GAP = 0.05  # issue 15: the analytical plan within 5 % of DP's fuel (energy)


def truck_rows() -> list[dict[str, Any]]:
    """The 40 t trucks: the analytical plan (CPU ms, median of 3) and DP (defaults, once) at the same
    target trip time; fuel (kg) for the diesel, energy (kWh) for the EV; the gap to DP."""
    rows = []
    for route_name, preset, target in TRUCK_CASES:
        veh = load_preset(preset)
        route = route_from_cycle(load_cycle("wltc_class3b")) if route_name == "wltc_3b" else climb_route()
        problem = PlanningProblem(veh, route, Preferences(target_trip_time_s=target))
        result = plan(problem, "analytical")
        ms = _median_ms(lambda problem=problem: plan(problem, "analytical"), 3)

        def cost(ev: Any) -> float:
            s = ev.summary
            return float(s.fuel_kg) if s.fuel_kg is not None else float(s.energy_j / 3.6e6)

        row: dict[str, Any] = {
            "route": route_name, "vehicle": preset, "target_trip_time_s": target,
            "unit": "kg" if not veh.is_electric else "kWh", "analytical_plan_ms": _pair(ms, 2),
            "analytical_status": result.status.value,
            "analytical_trip_time_s": round(result.evaluation.summary.trip_time_s, 1) if result.evaluation else None,
            "analytical": round(cost(result.evaluation), 4) if result.evaluation else None,
        }
        if "dp" in available_planners() and result.evaluation is not None:
            dp, _, dp_cpu = _once_ms(lambda problem=problem: plan(problem, "dp"))
            if dp.evaluation is not None:
                row["dp"] = round(cost(dp.evaluation), 4)
                row["dp_trip_time_s"] = round(dp.evaluation.summary.trip_time_s, 1)
                row["dp_cpu_ms"] = round(dp_cpu, 1)
                gap = cost(result.evaluation) / cost(dp.evaluation) - 1.0
                row["analytical_over_dp"] = round(gap, 4)
                row["meets_dp_gap_goal"] = gap <= GOAL_TRUCK_DP_GAP
        rows.append(row)
    return rows
