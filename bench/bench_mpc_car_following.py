"""EcoSafe car following (Dehkordi et al., Sec. VI-C) on a 10-minute highway-urban mix.

Measures: the request as a user sends it (``plan(problem, "mpc", options)``: wall and CPU, against
the sum of its step solves; issue 14: a request within 2x its solves), ego energy against the lead
vehicle's own energy on the same vehicle model (their 5 %
headline), the time per MPC step (goal: mean <= 10 ms; paper 64 ms in MATLAB), the QP solvers
and the short-term DP (closed loop, and the same step problem solved both ways), the jerk limit
as a constraint, the speed-reduction sweep (their Table 2 shape) and the safety scenarios (a lead braking at
6 m/s^2 from 80 km/h, a cut-in): minimum gap, TIV and TTC. ``diesel_truck()``: the diesel
truck (issue 15.3) behind a standard cycle, fuel against the heuristic and the DP at its trip time.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from solvers import PlanningProblem, Preferences, Route, Segment, load_cycle, load_preset, plan
from solvers.planners import estimate
from solvers.planners.mpc import car_following as cf
from solvers.planners.mpc.car_following.controller import step_dp
from solvers.planners.mpc.car_following.step_qp import StepArgs, StepQP
from solvers.planners.options import parse_options

GOAL_MEAN_MS = 10.0
KMH = 1 / 3.6


def hat_route() -> Route:
    """About 10 km with a hat-shaped limit: 50, 70, 100, 70, 50 km/h (their Fig. 10 shape)."""
    limits_kmh = [50, 70, 100, 70, 50]
    lengths_m = [1500.0, 2000.0, 4000.0, 1500.0, 1000.0]
    return Route.from_segments([Segment(length, lim * KMH) for length, lim in zip(lengths_m, limits_kmh, strict=True)])


def human_lead(route: Route, gap_m: float, dt_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """A lead driver: brisk acceleration (up to 1.8 m/s^2), +-6 % speed wander around the limit,
    late braking (2.5 m/s^2, looking 40 m ahead) at limit drops, a stop 50 m past the route's end."""
    t, s, v = 0.0, gap_m, 0.0
    ts, vs = [0.0], [0.0]
    end = route.length_m + 50.0
    while s < end and t < 3600.0:
        look = min(s + 40.0, route.length_m)
        lim = float(min(route.speed_limit_at(min(s, route.length_m)), route.speed_limit_at(look)))
        want = lim * (1.0 + 0.06 * math.sin(2 * math.pi * t / 45.0))
        room = end - s
        want = min(want, math.sqrt(max(2 * 2.0 * (room - 5.0), 0.0)))
        a = float(np.clip(0.6 * (want - v), -2.5, 1.8))
        v_new = max(v + a * dt_s, 0.0)
        s += 0.5 * (v + v_new) * dt_s
        v = v_new
        t += dt_s
        ts.append(t)
        vs.append(v)
        if room < 5.0 and v < 0.05:
            break
    ts.append(t + 600.0)
    vs.append(0.0)
    return np.asarray(ts), np.asarray(vs)


def _options(route: Route, **extra: Any) -> dict[str, Any]:
    t, v = human_lead(route, 25.0)
    return {"mode": "car_following", "lead_vehicle": {"trace": {"time_s": t.tolist(), "speed_mps": v.tolist()},
                                                      "initial_gap_m": 25.0}, **extra}


def scenario(
    qp_solver: str = "piqp", tau: float = 0.0, short_term_solver: str = "qp", max_jerk_mps3: float | None = None
) -> dict[str, Any]:
    route = hat_route()
    pb = PlanningProblem(load_preset("compact-ev"), route,
                         Preferences(speed_reduction=tau, max_jerk_mps3=max_jerk_mps3))
    opts = _options(route, qp_solver=qp_solver, short_term_solver=short_term_solver)
    est = estimate(pb, "mpc", opts)
    t0, c0 = time.perf_counter(), time.process_time()
    p = plan(pb, "mpc", opts)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ex = p.solver.extras
    ev = p.evaluation
    return {
        "short_term_solver": short_term_solver,
        "qp_solver": qp_solver if short_term_solver == "qp" else None,
        "max_jerk_mps3": max_jerk_mps3,
        "status": p.status.value,
        "target": ex["target"],
        "steps": ex["steps"],
        "request_s": wall,
        "request_cpu_s": cpu,
        "steps_solve_cpu_s": ex["step_cpu_time_ms_mean"] * ex["steps"] / 1e3,
        "request_over_solves_cpu": cpu / max(ex["step_cpu_time_ms_mean"] * ex["steps"] / 1e3, 1e-9),
        "estimated_s": est.seconds,  # solvers.planners.estimate, from the inputs only
        "estimated_steps": est.details["steps"],
        "step_time_ms_mean": ex["step_time_ms_mean"],
        "step_time_ms_max": ex["step_time_ms_max"],
        "step_cpu_time_ms_mean": ex["step_cpu_time_ms_mean"],
        "jerk_limit_relaxed_steps": ex["jerk_limit_relaxed_steps"],
        "max_abs_jerk_mps3": float(np.abs(ev.jerk_mps3).max()) if ev and ev.jerk_mps3.size else None,
        "rms_jerk_mps3": ev.summary.rms_jerk_mps3 if ev else None,
        "qp_fallbacks": ex["qp_fallbacks"],
        "unconverged_steps": ex["unconverged_steps"],
        "plant_misses": ex["plant_misses"],
        "energy_wh_per_km": ex["energy_j_per_m"] / 3.6,
        "lead_energy_wh_per_km": ex["lead_energy_j_per_m"] / 3.6,
        "savings_vs_lead_pct": 100 * ex["savings_vs_lead"],
        "trip_time_s": ev.summary.trip_time_s if ev else None,
        "friction_brake_kwh": ev.summary.friction_brake_j / 3.6e6 if ev else None,
        "min_gap_m": ex["min_gap_m"],
        "min_tiv_s": ex["min_tiv_s"],
        "min_ttc_s": ex["min_ttc_s"],
    }


def safety(short_term_solver: str = "qp") -> dict[str, Any]:
    veh = load_preset("compact-ev")
    route = Route.from_segments([Segment(1500.0, 90 * KMH)], initial_speed_mps=80 * KMH, final_speed_mps=0.0)
    t = np.arange(0.0, 60.0, 0.1)
    v_lead = np.where(t < 5.0, 80 * KMH, np.maximum(80 * KMH - 6.0 * (t - 5.0), 0.0))
    out: dict[str, Any] = {}
    for decel in (2.5, 4.0):
        pb = PlanningProblem(veh, route, Preferences(max_decel_mps2=decel))
        run = cf.run_closed_loop(pb, {
            "lead_vehicle": {"trace": {"time_s": t.tolist(), "speed_mps": v_lead.tolist()},
                             "initial_gap_m": 80 * KMH * 2 + 6.0},
            "max_time_s": 30.0, "short_term_solver": short_term_solver,
        })
        out[f"lead_brakes_6mps2_ego_decel_{decel:g}"] = _safety_row(run)
    pb = PlanningProblem(veh, route, Preferences())
    run = cf.run_closed_loop(pb, {
        "lead_vehicle": {"speed_mps": 80 * KMH, "initial_gap_m": 200.0},
        "cut_in": {"time_s": 10.0, "gap_m": 15.0, "speed_mps": 60 * KMH},
        "max_time_s": 40.0, "short_term_solver": short_term_solver,
    })
    out["cut_in_15m_at_60kmh"] = _safety_row(run)
    # The jerk limit as a constraint through the cut-in: safety wins where they conflict.
    pb = PlanningProblem(veh, route, Preferences(max_jerk_mps3=1.0))
    run = cf.run_closed_loop(pb, {
        "lead_vehicle": {"speed_mps": 80 * KMH, "initial_gap_m": 200.0},
        "cut_in": {"time_s": 10.0, "gap_m": 15.0, "speed_mps": 60 * KMH},
        "max_time_s": 40.0, "short_term_solver": short_term_solver,
    })
    out["cut_in_15m_at_60kmh_jerk_limit_1"] = _safety_row(run)
    return out


def step_cross_check() -> list[dict[str, Any]]:
    """The same step problem (compact EV at 15 m/s, 24 steps of 0.5 s) by the QP (linearisation
    converged over 8 QPs) and the DP (0.1 m/s^2 lattice): both plans scored on the DP's exact
    model (J), first moves (m/s^2), CPU time per solve (ms, the QP's last solve; the DP's second
    call, after Numba's compilation)."""
    from solvers.planners.mpc.car_following.step_qp import Ego
    from solvers.planners.mpc.fit import fit_vehicle

    veh = load_preset("compact-ev")
    pref = Preferences()
    ego = Ego(veh, veh.effective_mass_kg, fit_vehicle(veh, 2.0, 25.0), pref)
    opts = parse_options(cf.CarFollowingOptions, {"lead_vehicle": {"speed_mps": 50 * KMH, "initial_gap_m": 30.0}})
    qp, dp = StepQP(ego, opts), step_dp(ego, opts)
    p, dt, v0 = opts.horizon_steps, opts.step_s, 15.0
    t = dt * np.arange(1, p + 1)
    far = (np.full(p, 1e5), np.full(p, 30.0))
    cases: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
        "free_flow_flat": (*far, np.zeros(p)),
        "free_flow_hill_4pct": (*far, np.where(t < 6.0, 0.04, -0.04)),
        "lead_at_15mps_gap_36m": (36.0 + 15.0 * t, np.full(p, 15.0), np.zeros(p)),
    }
    for gap, decel in ((40.0, 1.0), (45.0, 2.0), (60.0, 3.0)):
        tt = np.minimum(t, 15.0 / decel)
        cases[f"lead_brakes_{decel:g}mps2_gap_{gap:g}m"] = (gap + 15.0 * tt - 0.5 * decel * tt**2,
                                                            np.maximum(15.0 - decel * t, 0.0), np.zeros(p))
    rows = []
    for name, (lead_s, lead_v, sin_g) in cases.items():
        cos_g = np.sqrt(1 - sin_g**2)
        v_tgt, v_cap = np.full(p, 18.0), np.full(p, 19.0)
        v_hat, f_hat = np.full(p, v0), np.zeros(p)
        for _ in range(8):
            c0 = time.process_time()
            sol, _rec = qp.solve(StepArgs(v0, 0.0, v_hat, f_hat, lead_s, lead_v, v_tgt, v_cap, 1e5, sin_g, cos_g),
                                 pref.max_decel_mps2)
            qp_cpu = 1e3 * (time.process_time() - c0)
            assert sol is not None
            a, f, s1, v1 = sol.accel_mps2, sol.force_n, sol.s_next_m, sol.v_next_mps
            v_hat, f_hat = v1, f
        dp.solve(v0, 0.0, lead_s, lead_v, v_tgt, v_cap, 1e5, sin_g, cos_g, pref.max_decel_mps2)
        r = dp.solve(v0, 0.0, lead_s, lead_v, v_tgt, v_cap, 1e5, sin_g, cos_g, pref.max_decel_mps2)
        qp_cost = dp.path_cost_j(v0, 0.0, v1, lead_s, lead_v, v_tgt, sin_g, cos_g)
        rows.append({
            "case": name,
            "qp_cost_j": qp_cost,
            "dp_cost_j": r.cost_j,
            "dp_minus_qp_pct_of_abs_qp": 100 * (r.cost_j - qp_cost) / abs(qp_cost),
            "qp_first_accel_mps2": float(a[0]),
            "dp_first_accel_mps2": float(r.solution.accel_mps2[0]),
            "qp_min_gap_margin_m": float(np.min(lead_s - opts.min_gap_m - s1)),
            "dp_min_gap_margin_m": float(np.min(lead_s - opts.min_gap_m - r.solution.s_next_m)),
            "qp_cpu_ms": qp_cpu,
            "dp_cpu_ms": r.cpu_time_ms,
            "dp_transitions": r.transitions,
        })
    return rows


def _safety_row(run: cf.CarFollowingRun) -> dict[str, Any]:
    tiv = [x for x in run.tiv_s if x is not None]
    ttc = [x for x in run.ttc_s if x is not None]
    return {
        "min_gap_m": float(run.gap_m.min()),
        "min_tiv_s": min(tiv) if tiv else None,
        "min_ttc_s": min(ttc) if ttc else None,
        "max_decel_mps2": float(-run.accel_mps2.min()),
        "qp_fallbacks": len(run.fallbacks),
        "emergency_steps": len(run.emergency_t_s),
        "jerk_limit_relaxed_steps": len(run.jerk_relaxed_t_s),
        "max_abs_jerk_mps3": float(np.abs(np.diff(run.accel_mps2)).max() / 0.5) if run.accel_mps2.size > 1 else 0.0,
        "collision": bool(run.gap_m.min() <= 0.0),
    }


def diesel_truck(cycles: tuple[str, ...] = ("ece15", "eudc", "wltc_class3b"), dp_up_to_m: float = 8000.0
                 ) -> list[dict[str, Any]]:
    """diesel-truck-40t behind a lead driving each cycle, 20 m ahead at rest, on a flat road at
    90 km/h ending 25 m short of the lead's last stop: fuel (l), trip time, the gap rules, step
    failures, CPU per step; the heuristic at its own (free-road) time, and the DP at the follower's
    trip time on the same road without the lead (a lower bound: it need not stop behind anyone;
    run on roads up to ``dp_up_to_m``)."""
    veh = load_preset("diesel-truck-40t")
    rows = []
    for name in cycles:
        cyc = load_cycle(name)
        route = Route.from_segments([Segment(float(cyc.distance_m[-1]) - 25.0, 90 * KMH)])
        pb = PlanningProblem(veh, route, Preferences())
        lead = {"trace": {"time_s": cyc.time_s.tolist(), "speed_mps": cyc.speed_mps.tolist()}, "initial_gap_m": 20.0}
        c0 = time.process_time()
        p = plan(pb, "mpc", {"mode": "car_following", "lead_vehicle": lead})
        cpu = time.process_time() - c0
        ex, ev = p.solver.extras, p.evaluation
        row: dict[str, Any] = {
            "cycle": name, "status": p.status.value, "request_cpu_s": cpu, "steps": ex["steps"],
            "step_cpu_time_ms_mean": ex["step_cpu_time_ms_mean"], "unconverged_steps": ex["unconverged_steps"],
            "qp_fallbacks": ex["qp_fallbacks"], "emergency_steps": ex["emergency_steps"],
            "hold_steps": ex["hold_steps"], "min_gap_m": ex["min_gap_m"], "min_tiv_s": ex["min_tiv_s"],
            "violations": [v.constraint for v in ev.violations] if ev else None,
            "fuel_l": ev.summary.fuel_l if ev else None, "trip_time_s": ev.summary.trip_time_s if ev else None,
            "service_brake_mj": ex.get("braking", {}).get("service_brake_j", math.nan) / 1e6,
            "lead_beyond_envelope": ex.get("lead_beyond_envelope"),
            "baseline_fuel_l": p.baseline.summary.fuel_l if p.baseline else None,
            "baseline_trip_time_s": p.baseline.summary.trip_time_s if p.baseline else None,
        }
        if ev is not None and route.length_m <= dp_up_to_m:
            dp = plan(PlanningProblem(veh, route, Preferences(target_trip_time_s=ev.summary.trip_time_s)), "dp")
            if dp.evaluation is not None:
                row["dp_fuel_l"] = dp.evaluation.summary.fuel_l
                row["dp_trip_time_s"] = dp.evaluation.summary.trip_time_s
        rows.append(row)
    return rows


def run() -> dict[str, Any]:
    from solvers.planners import mpc

    mpc.warm_up(("car_following",))  # as a service worker does before its first task
    res: dict[str, Any] = {"solvers": [scenario(s) for s in ("piqp", "osqp", "proxqp")]}
    res["solvers"].append(scenario(short_term_solver="dp"))
    res["jerk_limit_2"] = [scenario(short_term_solver=s, max_jerk_mps3=2.0) for s in ("qp", "dp")]
    res["step_qp_vs_dp"] = step_cross_check()
    res["table_2_tau_sweep"] = [scenario("piqp", tau) for tau in (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)]
    res["safety"] = safety()
    res["safety_dp"] = safety("dp")
    res["diesel_truck"] = diesel_truck()
    res["goal_mean_ms"] = GOAL_MEAN_MS
    res["goal_met"] = bool(res["solvers"][0]["step_time_ms_mean"] <= GOAL_MEAN_MS)
    res["request_within_2x_solves"] = bool(res["solvers"][0]["request_over_solves_cpu"] <= 2.0)
    return res


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
