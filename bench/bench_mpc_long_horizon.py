"""Long-horizon MPC (Hamednia et al., EV and CV cases) on the 118 km hilly route.

Measures: the request as a user sends it (issue 14: EUDC and WLTC routes from their cycles,
compact-ev, default preferences, i.e. the trip time matched to the cycle; goals <= 2 s a request
and within 2x the sum of its QP updates), the median/max time per MPC update at N = 400 (goal:
median <= 3 ms), the QP solvers
CasADi offers on that QP, the computation time vs N table (their Fig. 17), the Table II
comparison (heuristic driver vs no jerk penalty vs jerk penalty), the SQP convergence (first
RTI iterate vs converged cost, their Fig. 16) and the arrival-time change (their Fig. 15); for the
diesel truck (Sec. V-A) the update times at N = 400 (``truck_update_times``), Table II's CV column
with Fig. 14's gear distribution (``table_ii_cv``) and the fuel against the DP (``truck_vs_dp``).

``make_hilly_route_data()`` regenerates ``solvers/data/routes/hilly_118km.json`` exactly
(``python -m bench.bench_mpc_long_horizon --write-route`` rewrites it).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from solvers import PlanningProblem, Preferences, evaluate, heuristic_profile, load_preset, plan
from solvers.planners import estimate
from solvers.planners.mpc import long_horizon as lh
from solvers.planners.mpc.long_horizon import reference as lh_reference
from solvers.planners.mpc.long_horizon.reference import initial_guess
from solvers.planners.mpc.long_horizon.rti_qp import QPBuilder
from solvers.tracks import load_hilly_route

GOAL_MEDIAN_MS = 3.0
GOAL_REQUEST_S = 2.0
GOAL_REQUEST_OVER_UPDATES = 2.0
REQUEST_REPEATS = 3
ROUTE_PATH = Path(__file__).resolve().parents[1] / "solvers" / "data" / "routes" / "hilly_118km.json"
J_PER_KWH = 3.6e6
PRICE_PER_KWH = 0.18  # EUR/kWh, Hamednia Table I


def make_hilly_route_data() -> dict[str, Any]:
    """The 118 km hilly route: sum of six sinusoids in elevation (wavelengths 1.3-23 km, seeded
    random phases), scaled so the steepest 100 m piece is 4.5 %; limit 90 km/h with a 70 km/h
    town passage at 52-56 km; starts and ends at 80 km/h (the paper's cruise speed)."""
    rng = np.random.default_rng(118)
    s = np.arange(0.0, 118_000.0 + 1, 100.0)
    wavelengths = np.array([23_000.0, 11_000.0, 6_500.0, 3_700.0, 2_100.0, 1_300.0])
    amps = np.array([40.0, 25.0, 14.0, 8.0, 4.5, 2.5])
    phases = rng.uniform(0, 2 * np.pi, wavelengths.size)
    z = sum(a * np.sin(2 * np.pi * s / w + p) for a, w, p in zip(amps, wavelengths, phases, strict=True))
    z = np.asarray(z) - float(np.asarray(z)[0])
    steep = float(np.abs(np.diff(z) / np.diff(s)).max())
    z = 60.0 + np.concatenate([[0.0], np.cumsum(np.diff(z) * min(1.0, 0.045 / steep))])
    lim = np.full(s.size - 1, 90.0)
    lim[(s[:-1] >= 52_000) & (s[:-1] < 56_000)] = 70.0
    return {
        "name": "hilly-118km",
        "description": make_hilly_route_data.__doc__.replace("\n    ", " ") if make_hilly_route_data.__doc__ else "",
        "generator": "bench/bench_mpc_long_horizon.py: make_hilly_route_data()",
        "s_m": s.tolist(),
        "elevation_m": np.round(z, 3).tolist(),
        "speed_limit_kmh": lim.tolist(),
        "initial_speed_kmh": 80.0,
        "final_speed_kmh": 80.0,
    }


def _problem(jerk_weight: float = 0.0) -> PlanningProblem:
    # Cruise at 80 km/h under a 90 km/h limit, as the paper's v_cru; comfort limits of a truck.
    pref = Preferences(speed_reduction=1 - 80 / 90, max_accel_mps2=0.5, max_decel_mps2=1.0, jerk_weight=jerk_weight)
    return PlanningProblem(load_preset("ev-truck-40t"), load_hilly_route(), pref)


def _row(ev: Any, jerk_weight: float) -> dict[str, Any]:
    su = ev.summary
    # Table II's ||F_brk + min(F, 0)||: all braking at the wheel, friction and regeneration.
    braking = np.maximum(-ev.intervals.wheel_force_n, 0.0)
    energy_cost = su.energy_j / J_PER_KWH * PRICE_PER_KWH
    jerk_cost = jerk_weight * float(np.sum(ev.jerk_mps3**2 * 0.5 * (ev.intervals.dt_s[1:] + ev.intervals.dt_s[:-1])))
    return {
        "energy_kwh": su.energy_j / J_PER_KWH,
        "energy_cost_eur": energy_cost,
        "drivability_cost_eur": jerk_cost / J_PER_KWH * PRICE_PER_KWH,
        "trip_time_s": su.trip_time_s,
        "rms_jerk_mps3": su.rms_jerk_mps3,
        "friction_brake_kwh": su.friction_brake_j / J_PER_KWH,
        "braking_norm_kn": float(np.linalg.norm(braking)) / 1e3,
    }


PAPER_EV_CASE2_RMS_JERK_MPS3 = 0.0022  # Hamednia et al., Table II, EV column (Case 1: 0.0037)


def table_ii() -> dict[str, Any]:
    """Heuristic vs Case 1 (no jerk penalty) vs Case 2 (jerk penalty), all at the heuristic's time."""
    pb = _problem()
    out: dict[str, Any] = {}
    p1 = plan(pb, "mpc", {"intervals": 400})
    m = lh.build_model(pb, lh.LongHorizonOptions(intervals=400))
    s_h, v_h = heuristic_profile(pb)
    v_grid = np.interp(m.grid.s_m, s_h, v_h)
    ev_h = evaluate(pb.vehicle, pb.route, m.grid.s_m, v_grid, initial_speed_mps=pb.v0, final_speed_mps=pb.vf)
    out["heuristic_on_mpc_grid"] = _row(ev_h, 0.0)
    out["heuristic_1m"] = _row(p1.baseline, 0.0) if p1.baseline else {}
    assert p1.evaluation is not None
    out["case1_no_jerk_penalty"] = _row(p1.evaluation, 0.0)
    # Case 2: the smallest jerk weight (decades) whose RMS jerk is at most the paper's EV Case 2 value
    # (0.0037 -> 0.0022 m/s^3; until 15238ed: 60 % of the heuristic's, docs/validation.md part 2).
    target = PAPER_EV_CASE2_RMS_JERK_MPS3
    case2: dict[str, Any] = {}
    sweep = []
    for w in (1e5, 1e6, 1e7, 1e8, 1e9):
        p2 = plan(_problem(w), "mpc", {"intervals": 400})
        assert p2.evaluation is not None
        row = _row(p2.evaluation, w)
        row["jerk_weight"] = w
        sweep.append(row)
        if not case2 and row["rms_jerk_mps3"] <= target:
            case2 = row
    out["jerk_weight_sweep"] = sweep
    out["case2_jerk_penalty"] = case2 or sweep[-1]
    base = out["heuristic_on_mpc_grid"]["energy_cost_eur"]
    for key in ("case1_no_jerk_penalty", "case2_jerk_penalty"):
        c = out[key]
        c["improvement_pct_vs_heuristic"] = 100 * (1 - (c["energy_cost_eur"] + c["drivability_cost_eur"]) / base)
    # The paper's accounting (its Table II EV rows: electricity 24.54 / 24.42 / 24.55 EUR, drivability
    # 1.22 / 0 / 0.41 EUR): the heuristic's total includes its jerk cost at Case 2's weight, Case 1's
    # none. Most of its 5.20 % / 3.11 % is that drivability term, not electricity (0.49 % / -0.04 %).
    w2 = float(out["case2_jerk_penalty"].get("jerk_weight", 0.0))
    h_w2 = _row(ev_h, w2)
    h_total = h_w2["energy_cost_eur"] + h_w2["drivability_cost_eur"]
    c1, c2 = out["case1_no_jerk_penalty"], out["case2_jerk_penalty"]
    out["paper_accounting"] = {
        "jerk_weight_case2": w2,
        "heuristic_drivability_cost_eur_at_case2_weight": h_w2["drivability_cost_eur"],
        "heuristic_total_cost_eur": h_total,
        "case1_improvement_pct": 100 * (1 - (c1["energy_cost_eur"] + c1["drivability_cost_eur"]) / h_total),
        "case2_improvement_pct": 100 * (1 - (c2["energy_cost_eur"] + c2["drivability_cost_eur"]) / h_total),
        "case1_energy_cost_improvement_pct": 100 * (1 - c1["energy_cost_eur"] / base),
        "case2_energy_cost_improvement_pct": 100 * (1 - c2["energy_cost_eur"] / base),
        "paper_ev": {"case1_improvement_pct": 5.20, "case2_improvement_pct": 3.10,
                     "case1_energy_cost_improvement_pct": 100 * (1 - 24.42 / 24.54),
                     "case2_energy_cost_improvement_pct": 100 * (1 - 24.55 / 24.54)},
    }
    return out


# --- the diesel truck (Hamednia et al., Sec. V-A; Table II's CV column, Fig. 14) -----------------

FUEL_PRICE_PER_L = 1.51  # EUR/l, Hamednia Table I
CV_PRESET = "diesel-truck-40t"
PAPER_CV = {"heuristic_fuel_cost_eur": 65.23, "case1_fuel_cost_eur": 57.44, "case2_fuel_cost_eur": 58.97,
            "heuristic_drivability_cost_eur": 2.92, "case2_drivability_cost_eur": 2.27,
            "case1_improvement_pct": 15.71, "case2_improvement_pct": 10.14, "most_frequent_gear": 14,
            "rms_jerk_mps3": {"heuristic": 0.0024, "case1": 0.0059, "case2": 0.0022},
            "braking_norm_kn": {"heuristic": 45.30, "case1": 24.90, "case2": 25.10}}


def _truck_problem(jerk_weight: float = 0.0) -> PlanningProblem:
    """The diesel truck on the 118 km route, as :func:`_problem` for the EV (cruise 80 km/h)."""
    pref = Preferences(speed_reduction=1 - 80 / 90, max_accel_mps2=0.5, max_decel_mps2=1.0, jerk_weight=jerk_weight)
    return PlanningProblem(load_preset(CV_PRESET), load_hilly_route(), pref)


def _fuel_eur_per_j(pb: PlanningProblem) -> float:
    """Price of one joule of fuel (EUR/J): the paper's 1.51 EUR/l over the fuel's density and LHV."""
    fuel = pb.vehicle.powertrain.fuel  # type: ignore[attr-defined]
    return float(FUEL_PRICE_PER_L / (fuel.density_kg_per_l * fuel.lower_heating_value_j_per_kg))


def _cv_row(ev: Any, jerk_weight: float, pb: PlanningProblem) -> dict[str, Any]:
    """One CV column of Table II from an evaluation: fuel and drivability cost (EUR), RMS jerk,
    ||F_brk|| (all braking at the wheel, kN) and its split, the share of distance per gear."""
    from solvers.planners.mpc.fuel_fit import braking_split, gear_distribution

    su, iv = ev.summary, ev.intervals
    jerk_cost_j = jerk_weight * float(np.sum(ev.jerk_mps3**2 * 0.5 * (iv.dt_s[1:] + iv.dt_s[:-1])))
    split = braking_split(iv.wheel_force_n, iv.brake_force_n, iv.ds_m)
    gears = pb.vehicle.powertrain.gear_count  # type: ignore[attr-defined]
    share = gear_distribution(iv.gear, iv.ds_m, gears)
    return {
        "fuel_l": su.fuel_l,
        "fuel_cost_eur": su.fuel_l * FUEL_PRICE_PER_L,
        "drivability_cost_eur": jerk_cost_j * _fuel_eur_per_j(pb),
        "trip_time_s": su.trip_time_s,
        "rms_jerk_mps3": su.rms_jerk_mps3,
        "braking_norm_kn": split.total_norm_n / 1e3,
        "service_brake_norm_kn": split.service_norm_n / 1e3,
        "engine_brake_mj": split.driveline_j / 1e6,
        "service_brake_mj": split.service_j / 1e6,
        "gear_distance_share": [round(float(x), 4) for x in share],
        "most_frequent_gear": int(np.argmax(share[1:]) + 1),
        "misses": int(np.sum(iv.miss)),
    }


def table_ii_cv(intervals: int = 400, weights: tuple[float, ...] = (1e7, 1e8, 1e9)) -> dict[str, Any]:
    """Table II, CV column, and Fig. 14: heuristic vs Case 1 (no jerk penalty) vs Case 2 (the
    smallest jerk weight of ``weights`` whose RMS jerk is at most the paper's Case 2 value,
    0.0022 m/s^3, else the largest), all at the heuristic's trip time; every number from the
    evaluation model. The heuristic (Case hg) is the plan's baseline, driven at 1 m (no interval
    above full load; sampled on the MPC's 300 m grid it would have some): its RMS jerk and its
    drivability cost are taken on the MPC's grid (at 1 m the profile's corners dominate them)."""
    pb = _truck_problem()
    out: dict[str, Any] = {"vehicle": CV_PRESET, "intervals": intervals, "fuel_price_eur_per_l": FUEL_PRICE_PER_L}
    c0 = time.process_time()
    p1 = plan(pb, "mpc", {"intervals": intervals})
    out["case1_cpu_s"] = time.process_time() - c0
    assert p1.evaluation is not None, p1.message
    m = lh.build_model(pb, lh.LongHorizonOptions(intervals=intervals))
    s_h, v_h = heuristic_profile(pb)
    v_grid = np.interp(m.grid.s_m, s_h, v_h)
    ev_h = evaluate(pb.vehicle, pb.route, m.grid.s_m, v_grid, initial_speed_mps=pb.v0, final_speed_mps=pb.vf)
    out["heuristic_on_mpc_grid"] = _cv_row(ev_h, 0.0, pb)
    assert p1.baseline is not None
    out["heuristic_1m"] = _cv_row(p1.baseline, 0.0, pb)
    out["case1_no_jerk_penalty"] = _cv_row(p1.evaluation, 0.0, pb)
    out["case1_extras"] = {k: p1.solver.extras[k] for k in ("power_fit", "force_limits", "time_costate",
                                                            "update_cpu_time_ms_median", "unconverged_steps")}
    target = PAPER_CV["rms_jerk_mps3"]["case2"]  # type: ignore[index]
    case2: dict[str, Any] = {}
    sweep = []
    for w in weights:
        p2 = plan(_truck_problem(w), "mpc", {"intervals": intervals})
        if p2.evaluation is None:
            sweep.append({"jerk_weight": w, "status": p2.status.value, "message": p2.message})
            continue
        row = _cv_row(p2.evaluation, w, pb)
        row["jerk_weight"] = w
        sweep.append(row)
        if row["rms_jerk_mps3"] <= target:
            case2 = row
            break
    out["jerk_weight_sweep"] = sweep
    out["case2_jerk_penalty"] = case2 or next((r for r in reversed(sweep) if "fuel_l" in r), {})
    h = out["heuristic_1m"]
    h["rms_jerk_mps3_on_mpc_grid"] = out["heuristic_on_mpc_grid"]["rms_jerk_mps3"]
    w2 = float(out["case2_jerk_penalty"].get("jerk_weight", 0.0))
    h_w2 = _cv_row(ev_h, w2, pb)
    h_total = h_w2["fuel_cost_eur"] + h_w2["drivability_cost_eur"]  # the paper's accounting (Table II)
    out["heuristic_drivability_cost_eur_at_case2_weight"] = h_w2["drivability_cost_eur"]
    for key in ("case1_no_jerk_penalty", "case2_jerk_penalty"):
        c = out[key]
        if "fuel_cost_eur" not in c:
            continue
        c["fuel_improvement_pct"] = 100 * (1 - c["fuel_cost_eur"] / h["fuel_cost_eur"])
        c["total_improvement_pct"] = 100 * (1 - (c["fuel_cost_eur"] + c["drivability_cost_eur"]) / h_total)
    out["paper_cv"] = PAPER_CV
    return out


def truck_update_times(intervals: int = 400) -> dict[str, Any]:
    """The truck row of the benchmark: per-update QP time of the closed loop (CPU and wall ms),
    the whole plan's CPU time, fuel and trip time (goal: median update <= 3 ms at N = 400)."""
    pb = _truck_problem()
    c0, t0 = time.process_time(), time.perf_counter()
    p = plan(pb, "mpc", {"intervals": intervals})
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    per = p.solver.extras["per_update"]
    ev = p.evaluation
    return {
        "vehicle": CV_PRESET,
        "intervals": intervals,
        "cpu_median_ms": float(np.median(per["qp_cpu_time_ms"])),
        "cpu_p90_ms": float(np.percentile(per["qp_cpu_time_ms"], 90)),
        "cpu_max_ms": float(np.max(per["qp_cpu_time_ms"])),
        "median_ms": float(np.median(per["qp_time_ms"])),
        "max_ms": float(np.max(per["qp_time_ms"])),
        "median_iterations": float(np.median(per["qp_iterations"])),
        "startup_qps": p.solver.extras["startup_qps"],
        "startup_wall_s": p.solver.extras["startup_time_ms"] / 1e3,
        "closed_loop_cpu_s": cpu,
        "closed_loop_s": wall,
        "fuel_l": ev.summary.fuel_l if ev else math.nan,
        "baseline_fuel_l": p.baseline.summary.fuel_l if p.baseline else math.nan,
        "trip_time_s": ev.summary.trip_time_s if ev else math.nan,
        "status": p.status.value,
        "goal_median_ms": GOAL_MEDIAN_MS,
        "goal_met_cpu": bool(np.median(per["qp_cpu_time_ms"]) <= GOAL_MEDIAN_MS),
    }


def truck_vs_dp(ds_m: float = 50.0, dv_mps: float = 0.05) -> dict[str, Any]:
    """Fuel of the truck's MPC plan (N = 400, Case 1) against the DP on the same problem (goal:
    within 2 %): the same route, the same speed limits, the same comfort limits and the MPC's trip
    time as the DP's target. The MPC's grid takes the route's limits (90 km/h, 70 in the town); the
    preferences' ``speed_reduction`` (cruise 80 km/h) only sets the heuristic's, hence the trip time.
    So the DP gets ``speed_reduction = 0``: with the MPC's 1 - 80/90 it was capped at 80 km/h where
    the MPC may drive 90, had no slack at the heuristic's time and burnt what the heuristic burns
    (38.14 l, until this bench's fix). The DP's stage cost is the evaluation model's with the gear
    chosen per interval by the optimal-gear rule (no gear state)."""
    pb = _truck_problem()
    c0 = time.process_time()
    p = plan(pb, "mpc", {"intervals": 400, "record_updates": False})
    mpc_cpu = time.process_time() - c0
    assert p.evaluation is not None, p.message
    t_mpc = p.evaluation.summary.trip_time_s
    pref = pb.preferences
    pt = PlanningProblem(pb.vehicle, pb.route, Preferences(speed_reduction=0.0, max_accel_mps2=pref.max_accel_mps2,
                                                           max_decel_mps2=pref.max_decel_mps2,
                                                           target_trip_time_s=t_mpc))
    c0 = time.process_time()
    dp = plan(pt, "dp", {"ds_m": ds_m, "dv_mps": dv_mps})
    cpu = time.process_time() - c0
    out: dict[str, Any] = {"mpc_fuel_l": p.evaluation.summary.fuel_l, "mpc_trip_time_s": t_mpc, "mpc_cpu_s": mpc_cpu,
                           "mpc_max_speed_kmh": float(np.max(p.evaluation.speed_mps)) * 3.6,
                           "same_problem": "route limits for both (no speed_reduction cap), comfort limits "
                                           f"{pref.max_accel_mps2:g}/{pref.max_decel_mps2:g} m/s^2, DP target = "
                                           "the MPC's trip time",
                           "dp_status": dp.status.value, "dp_cpu_s": cpu,
                           "dp_options": {"ds_m": ds_m, "dv_mps": dv_mps}}
    if dp.evaluation is not None:
        out["dp_fuel_l"] = dp.evaluation.summary.fuel_l
        out["dp_trip_time_s"] = dp.evaluation.summary.trip_time_s
        out["dp_max_speed_kmh"] = float(np.max(dp.evaluation.speed_mps)) * 3.6
        out["fuel_over_dp_pct"] = 100 * (out["mpc_fuel_l"] / out["dp_fuel_l"] - 1)
        out["trip_time_diff_pct"] = 100 * (t_mpc / out["dp_trip_time_s"] - 1)
        out["goal_pct"] = 2.0
        out["goal_met"] = bool(out["fuel_over_dp_pct"] <= 2.0)
    else:
        out["dp_message"] = dp.message
    return out


def update_times(solver: str, intervals: int, updates: int | None = None) -> dict[str, Any]:
    """Per-update QP time of the closed loop on the hilly route: wall and CPU (ms; the backend call,
    for the persistent OSQP its number update and solve), and the whole closed loop (s)."""
    pb = _problem()
    est = estimate(pb, "mpc", {"intervals": intervals, "qp_solver": solver})
    t0, c0 = time.perf_counter(), time.process_time()
    p = plan(pb, "mpc", {"intervals": intervals, "qp_solver": solver})
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    per = np.asarray(p.solver.extras["per_update"]["qp_time_ms"])
    per_cpu = np.asarray(p.solver.extras["per_update"]["qp_cpu_time_ms"])
    ev = p.evaluation
    return {
        "solver": solver,
        "intervals": intervals,
        "median_ms": float(np.median(per)),
        "p90_ms": float(np.percentile(per, 90)),
        "max_ms": float(per.max()),
        "cpu_median_ms": float(np.median(per_cpu)),
        "cpu_p90_ms": float(np.percentile(per_cpu, 90)),
        "cpu_max_ms": float(per_cpu.max()),
        "mean_iterations": statistics.mean(p.solver.extras["per_update"]["qp_iterations"]),
        "closed_loop_s": wall,
        "closed_loop_cpu_s": cpu,
        "estimated_s": est.seconds,  # solvers.planners.estimate, from the inputs only
        "energy_kwh": ev.summary.energy_j / J_PER_KWH if ev else math.nan,
        "trip_time_s": ev.summary.trip_time_s if ev else math.nan,
        "status": p.status.value,
    }


def convergence() -> dict[str, Any]:
    """Fig. 16: open-loop SQP cost per iteration at the closed loop's final lambda_t."""
    pb = _problem()
    p = plan(pb, "mpc", {"intervals": 400, "record_updates": False})
    lam = float(p.solver.extras["time_costate"])
    r = lh.solve_sqp(pb, lam, {"intervals": 400})
    costs = list(r.costs_j)
    return {
        "time_costate_w": lam,
        "costs_kwh": [c / J_PER_KWH for c in costs],
        "first_iterate_gap_pct": 100 * (costs[1] - costs[-1]) / costs[-1],
        "initial_guess_gap_pct": 100 * (costs[0] - costs[-1]) / costs[-1],
        "iterations": r.iterations,
    }


def arrival_change() -> dict[str, Any]:
    """Fig. 15: at 33 km the allowed arrival grows by 5 %; lambda_t re-converges."""
    pb = _problem()
    p0 = plan(pb, "mpc", {"intervals": 400})
    t_allowed = p0.solver.extras["max_trip_time_s"]
    new_t = 1.05 * t_allowed
    p = plan(pb, "mpc", {"intervals": 400, "new_max_trip_time_s": new_t, "new_max_trip_time_at_m": 33_000.0})
    per = p.solver.extras["per_update"]
    ev = p.evaluation
    assert ev is not None
    return {
        "allowed_before_s": t_allowed,
        "allowed_after_s": new_t,
        "arrival_s": ev.summary.trip_time_s,
        "time_costate_w_every_20_updates": per["time_costate_w"][::20],
        "energy_kwh_before_change": p0.evaluation.summary.energy_j / J_PER_KWH if p0.evaluation else math.nan,
        "energy_kwh_after_change": ev.summary.energy_j / J_PER_KWH,
    }


def dp_check() -> dict[str, Any]:
    """Converged SQP vs DP at the same trip time (5 % slower than the heuristic) on a 3 km hilly road."""
    from solvers import Route, Segment, baseline
    from solvers.planners.trip_time import TripTimeGoal, tune_time_weight

    kmh = 1 / 3.6
    route = Route.from_segments([Segment(1000.0, 70 * kmh), Segment(1000.0, 70 * kmh, grade_rad=0.03),
                                 Segment(1000.0, 70 * kmh, grade_rad=-0.03)])
    veh = load_preset("compact-ev")
    pb = PlanningProblem(veh, route, Preferences(speed_reduction=0.1))
    target = 1.05 * baseline(pb).summary.trip_time_s
    out: dict[str, Any] = {"target_trip_time_s": target}
    for n in (60, 150):
        grid_s = lh.build_model(pb, lh.LongHorizonOptions(intervals=n)).grid.s_m

        def sqp_at(beta: float, n: int = n) -> tuple[float, lh.SQPResult]:
            r = lh.solve_sqp(pb, beta, {"intervals": n})
            return r.trip_time_s, r

        goal = TripTimeGoal("exact", "target_trip_time_s", trip_time_s=target)
        tuned = tune_time_weight(sqp_at, goal, beta_lo_w=100.0, beta_hi_w=1e5)
        ev = evaluate(veh, route, grid_s, tuned.result.speed_mps, initial_speed_mps=pb.v0, final_speed_mps=pb.vf)
        out[f"sqp_n{n}_energy_kj"] = ev.summary.energy_j / 1e3
    pt = PlanningProblem(veh, route, Preferences(speed_reduction=0.1, target_trip_time_s=target))
    dp = plan(pt, "dp")
    assert dp.evaluation is not None
    out["dp_energy_kj"] = dp.evaluation.summary.energy_j / 1e3
    out["dp_trip_time_s"] = dp.evaluation.summary.trip_time_s
    out["sqp_n60_vs_dp_pct"] = 100 * (out["sqp_n60_energy_kj"] / out["dp_energy_kj"] - 1)
    return out


def qp_solver_trial(solver: str, intervals: int = 400, repeats: int = 6) -> dict[str, Any]:
    """The first update's QP (heuristic linearisation, lambda_t = 73 kW), solved ``repeats`` times
    in sequence as the RTI does (each from the previous solution); wall time per solve (ms)."""
    pb = _problem()
    m = lh.build_model(pb, lh.LongHorizonOptions(intervals=intervals))
    lin = initial_guess(pb, m)
    try:
        builder = QPBuilder(m, m.n, solver)
    except Exception as err:  # the backend refuses the QP: record why
        return {"solver": solver, "error": str(err)[:300]}
    times: list[float] = []
    cost = math.nan
    cur = lin
    for _ in range(repeats):
        try:
            sol = builder.solve(0, cur, 73_000.0, 0, True, cur)
        except Exception as err:  # a backend error is a result of the trial
            return {"solver": solver, "error": str(err)[:300], "solves_ms": times}
        if sol.trajectory is None:
            return {"solver": solver, "error": f"the QP did not converge: status {sol.solve.status}",
                    "solves_ms": times}
        ms = sol.solve.wall_ms
        times.append(ms)
        cost = lh.nlp_cost_j(m, sol.trajectory, 73_000.0) / J_PER_KWH
        cur = sol.trajectory
        if ms > 20_000:  # one slow solve tells enough
            break
    warm = statistics.median(times[1:] or times)
    return {"solver": solver, "intervals": intervals, "solves_ms": times, "warm_median_ms": warm, "cost_kwh": cost}


def request(cycle: str) -> dict[str, Any]:
    """``plan(problem, "mpc")`` on the route from ``cycle`` as a user sends it (median of
    REQUEST_REPEATS after the family's warm_up): wall and CPU (s), the sum of the updates' QP times
    (the inner loop), the start-up QPs, energy and trip time."""
    from solvers.planners import mpc

    pb = PlanningProblem.from_cycle(cycle, load_preset("compact-ev"))
    mpc.warm_up(("long_horizon",))
    walls, cpus = [], []
    p = None
    for _ in range(REQUEST_REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        p = plan(pb, "mpc", {})
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    assert p is not None and p.evaluation is not None
    ex = p.solver.extras
    per = ex["per_update"]
    upd_cpu = float(np.sum(per["qp_cpu_time_ms"])) / 1e3
    cpu = statistics.median(cpus)
    return {
        "cycle": cycle,
        "wall_s_median": round(statistics.median(walls), 3),
        "cpu_s_median": round(cpu, 3),
        "solve_time_ms": round(p.solver.solve_time_ms, 1),
        "updates": ex["updates"],
        "updates_qp_cpu_s": round(upd_cpu, 3),
        "updates_qp_wall_s": round(float(np.sum(per["qp_time_ms"])) / 1e3, 3),
        "update_cpu_median_ms": round(ex["update_cpu_time_ms_median"], 3),
        "startup_qps": ex["startup_qps"],
        "startup_s": round(ex["startup_time_ms"] / 1e3, 3),
        "qp_iterations": ex["qp_iterations"],
        "request_over_updates_cpu": round(cpu / upd_cpu, 2),
        "estimated_s": round(estimate(pb, "mpc", {}).seconds, 3),
        "energy_kwh": p.evaluation.summary.energy_j / J_PER_KWH,
        "trip_time_s": p.evaluation.summary.trip_time_s,
        "goal_s": GOAL_REQUEST_S,
        "meets_goal_cpu": cpu <= GOAL_REQUEST_S,
        "meets_goal_wall": statistics.median(walls) <= GOAL_REQUEST_S,
        "meets_updates_goal": cpu <= GOAL_REQUEST_OVER_UPDATES * upd_cpu,
    }


def _cache_reference() -> None:
    """Bench-only: the heuristic driver on 118 km takes ~30 s in pure Python; every plan here
    shares it (same vehicle, route, speed reduction and comfort limits)."""
    original = lh_reference.heuristic_reference
    cache: dict[tuple[Any, ...], Any] = {}

    def cached(problem: PlanningProblem) -> Any:
        pref = problem.preferences
        key = (problem.route.name, problem.vehicle.name, pref.speed_reduction, pref.max_accel_mps2,
               pref.max_decel_mps2, problem.v0, problem.vf)
        if key not in cache:
            cache[key] = original(problem)
        return cache[key]

    lh_reference.heuristic_reference = cached


def run() -> dict[str, Any]:
    res: dict[str, Any] = {"requests": [request(c) for c in ("eudc", "wltc_class3b")]}
    _cache_reference()
    res["qp_solvers_n400"] = [
        qp_solver_trial(s) for s in ("osqp_persistent", "osqp", "piqp", "qrqp", "daqp", "hpipm", "proxqp")
    ]
    # Fig. 17: the default backend (the osqp package, set up once) against N; CasADi's OSQP at N = 400.
    res["closed_loop_osqp_persistent"] = [update_times("osqp_persistent", n) for n in (100, 200, 400, 800)]
    res["closed_loop_casadi_osqp_n400"] = update_times("osqp", 400)
    res["fig17_single_qp_osqp_persistent"] = [
        qp_solver_trial("osqp_persistent", n, 4) for n in (100, 200, 400, 800, 1600)
    ]
    n400 = next(r for r in res["closed_loop_osqp_persistent"] if r["intervals"] == 400)
    res["goal_median_ms"] = GOAL_MEDIAN_MS
    # Judged on CPU time: the machine is shared, so wall time includes other jobs' turns.
    res["goal_met"] = bool(n400["cpu_median_ms"] <= GOAL_MEDIAN_MS)
    res["goal_met_wall"] = bool(n400["median_ms"] <= GOAL_MEDIAN_MS)
    res["table_ii"] = table_ii()
    res["fig16_convergence"] = convergence()
    res["fig15_arrival_change"] = arrival_change()
    res["sqp_vs_dp"] = dp_check()
    res["truck_closed_loop_n400"] = truck_update_times(400)
    res["truck_table_ii_cv"] = table_ii_cv()
    res["truck_vs_dp"] = truck_vs_dp()
    return res


if __name__ == "__main__":
    if "--write-route" in sys.argv:
        ROUTE_PATH.write_text(json.dumps(make_hilly_route_data()) + "\n")
        print(f"written {ROUTE_PATH}")
    else:
        print(json.dumps(run(), indent=2))
