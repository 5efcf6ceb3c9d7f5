"""DP planner speed and memory on the WLTC 3b route (compact-ev).

Goals (issues 4 and 14): the request as a user sends it, ``solvers.plan(problem, "dp", options)``
with the WLTC route from its cycle and the default preferences (trip time matched to the cycle),
at ds = 4 m, dv = 0.02 m/s (Wulf Ribelles et al., Sec. VII: 382 s in MATLAB) in <= 4 s and at the
default grid (ds = 4 m, dv = 0.05 m/s) in <= 1 s, <= 512 MB peak memory (``request_*``: wall and
CPU, the passes per grid). The inner-loop figures stay as extra columns: one plan at a fixed time
weight (the one the request found). Wall and CPU time are both reported: on a shared machine
the wall time includes waiting for a core, the CPU time is the work done on one. Peak memory is
the peak RSS of a fresh interpreter (everything: Python, NumPy, Numba), next to
tracemalloc's peak for the plan alone and the planner's own accounting. The NumPy backward pass
below (padded bands, vectorised per stage) is the alternative the kernel was chosen against.

Each timed plan is the default request at that grid: one pass at the fixed weight plus the
grid-error pass (``grid_error_ms``: a pass on the 2 dv speed grid, tables gathered from the fine
ones); the same plan without it is timed too (``grid_error: false``), and the planner's own
estimate (``solvers.planners.dp.estimate``) is recorded next to the measured figures.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

from solvers import PlanningProblem, Preferences, load_cycle, load_preset
from solvers.planners import dp
from solvers.planners.dp import kernel
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.solve import Stages, backward, build_stages

TRUCK_GRID = {"ds_m": 50.0, "dv_mps": 0.05, "grid_error": False}
TRUCK_TIME_WEIGHT_W = 20_000.0
GOAL_TRUCK_OVER_EV = 1.5
GOAL_PAPER_S = 4.0
GOAL_DEFAULT_S = 1.0
GOAL_MEMORY_MB = 512.0
PAPER_GRID = {"ds_m": 4.0, "dv_mps": 0.02}
REPEATS = 3
TRUCK_REPEATS = 2


def _problem(pref: Preferences) -> PlanningProblem:
    return PlanningProblem.from_cycle("wltc_class3b", load_preset("compact-ev"), pref)


def _walls(problem: PlanningProblem, options: dict[str, Any]) -> tuple[list[float], list[float], Any]:
    walls, cpus = [], []
    res = None
    for _ in range(REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        res = dp.plan(problem, options)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return walls, cpus, res


def _timed(problem: PlanningProblem, options: dict[str, Any]) -> dict[str, Any]:
    walls, cpus, res = _walls(problem, options)
    bare_walls, bare_cpus, bare = _walls(problem, {**options, "grid_error": False})
    assert res is not None and res.evaluation is not None and bare is not None and bare.evaluation is not None
    est = dp.estimate(problem, options)
    ex = res.solver.extras
    return {
        "grid": ex["grid"],
        "transitions": ex["transitions"],
        "tables": ex["tables"],
        "passes": ex["passes"],
        "wall_s_median": round(statistics.median(walls), 3),
        "wall_s_min": round(min(walls), 3),
        "cpu_s_median": round(statistics.median(cpus), 3),
        "without_grid_error_wall_s_median": round(statistics.median(bare_walls), 3),
        "without_grid_error_cpu_s_median": round(statistics.median(bare_cpus), 3),
        "tables_ms": ex["tables_ms"],
        "backward_ms": ex["backward_ms"],
        "grid_error_ms": ex["grid_error_ms"],
        "ns_per_transition": round(ex["backward_ms"] * 1e6 / ex["transitions"], 2),
        "accounted_peak_memory_mb": round(ex["peak_memory_bytes"] / 2**20, 2),
        "estimate_seconds": round(est.seconds, 3),
        "estimate_over_cpu": round(est.seconds / statistics.median(cpus), 2),
        "estimate_memory_mb": round(est.memory_bytes / 2**20, 2),
        "grid_error_estimate_j": round(ex["grid_error_estimate_j"], 1),
        "grid_error_estimate": round(ex["grid_error_estimate"], 6),
        "energy_kwh": round(res.evaluation.summary.energy_j / 3.6e6, 5),
        "energy_j": res.evaluation.summary.energy_j,
        "same_plan_without_grid_error": bool(
            res.evaluation.summary.energy_j == bare.evaluation.summary.energy_j
        ),
        "trip_time_s": round(res.evaluation.summary.trip_time_s, 2),
    }


def truck_vs_ev() -> dict[str, Any]:
    """Issue 15's row: one DP plan on the 118 km hilly route at ds 50 m, dv 0.05 m/s and a fixed time
    weight, the diesel truck (gear per transition: ``gear_search`` "table", the default) against the
    electric truck on the same grid; CPU seconds of one plan each (after a warm-up plan), the minimum
    of ``TRUCK_REPEATS`` alternating runs. The exhaustive gear search (the rule per transition) is
    compared on the same route at dv 0.4 m/s (:func:`engine_entries`): the full grid takes it 60 to
    80 s."""
    from solvers.tracks import load_hilly_route

    route = load_hilly_route()
    row: dict[str, Any] = {"grid": TRUCK_GRID, "time_weight_w": TRUCK_TIME_WEIGHT_W, "repeats": TRUCK_REPEATS}
    vehicles = {"ev": "ev-truck-40t", "diesel": "diesel-truck-40t"}
    problems = {key: PlanningProblem(load_preset(vid), route, Preferences(time_weight_w=TRUCK_TIME_WEIGHT_W))
                for key, vid in vehicles.items()}
    cpus: dict[str, list[float]] = {key: [] for key in problems}
    for problem in problems.values():
        dp.plan(problem, {"ds_m": 1000.0, "dv_mps": 1.0})  # kernels loaded (or compiled)
    for _ in range(TRUCK_REPEATS):
        for key, problem in problems.items():
            t0, c0 = time.perf_counter(), time.process_time()
            res = dp.plan(problem, TRUCK_GRID)
            cpus[key].append(time.process_time() - c0)
            assert res.evaluation is not None
            ex = res.solver.extras
            sm = res.evaluation.summary
            row[key] = {
                "vehicle": vehicles[key], "gear_search": "table",
                "cpu_s_min": round(min(cpus[key]), 2), "cpu_s": [round(c, 2) for c in cpus[key]],
                "wall_s": round(time.perf_counter() - t0, 2), "tables_ms": ex["tables_ms"],
                "backward_ms": ex["backward_ms"], "transitions": ex["transitions"],
                "objective_j": ex["objective_j"], "energy_kwh": round(sm.energy_j / 3.6e6, 3),
                "trip_time_s": round(sm.trip_time_s, 1),
                "fuel_l": None if sm.fuel_l is None else round(sm.fuel_l, 4),
                "violations": len(res.evaluation.violations),
            }
    row["diesel_over_ev_cpu"] = round(min(cpus["diesel"]) / min(cpus["ev"]), 2)
    row["goal_diesel_over_ev"] = GOAL_TRUCK_OVER_EV
    row["meets_goal"] = row["diesel_over_ev_cpu"] <= GOAL_TRUCK_OVER_EV
    row["entries"] = engine_entries()
    return row


def engine_entries(dv_mps: float = 0.4) -> dict[str, Any]:
    """On the 118 km route's grid (ds 50 m, ``dv_mps``): CPU nanoseconds per table entry of the
    electric truck and of the diesel with each ``gear_search`` (minimum of two builds), the
    "table" entries against the "exhaustive" ones (same forbidden transitions, largest relative
    difference, share bit-identical), and the plans with either (objective, fuel)."""
    from solvers.planners.dp import kernel
    from solvers.planners.dp.grid import key_bands, lay_out
    from solvers.tracks import load_hilly_route

    route = load_hilly_route()
    out: dict[str, Any] = {"dv_mps": dv_mps}
    energies: dict[str, Any] = {}
    plans: dict[str, Any] = {}
    for key, vid, search in (("ev", "ev-truck-40t", "table"), ("diesel_table", "diesel-truck-40t", "table"),
                             ("diesel_exhaustive", "diesel-truck-40t", "exhaustive")):
        problem = PlanningProblem(load_preset(vid), route, Preferences(time_weight_w=TRUCK_TIME_WEIGHT_W))
        pref = problem.preferences
        lay = lay_out(problem, 50.0, dv_mps)
        bands = key_bands(lay, pref.max_accel_mps2, pref.max_decel_mps2)
        k = lay.keys
        args = (problem.vehicle, lay.speeds, k[:, 0].copy(), k[:, 1].copy(), k[:, 2].copy(), bands, 0.0, search)
        kernel.build_tables(*args)  # compiled
        cpu = []
        for _ in range(2):
            c0 = time.process_time()
            t = kernel.build_tables(*args)
            cpu.append(time.process_time() - c0)
        out[f"{key}_ns_per_entry"] = round(min(cpu) / t.energy_j.size * 1e9, 1)
        out["entries"] = int(t.energy_j.size)
        energies[key] = t.energy_j
        if key != "ev":
            res = dp.plan(problem, {**TRUCK_GRID, "dv_mps": dv_mps, "gear_search": search})
            assert res.evaluation is not None and res.evaluation.summary.fuel_l is not None
            plans[key] = (res.solver.extras["objective_j"], res.evaluation.summary.fuel_l)
    a, e = energies["diesel_table"], energies["diesel_exhaustive"]
    fin = np.isfinite(e)
    out["same_forbidden"] = bool(np.array_equal(np.isinf(a), ~fin))
    out["identical_share"] = round(float(np.mean(a[fin] == e[fin])), 4)
    pos = fin & (e > 0)
    out["max_rel_diff"] = float(np.max(np.abs(a[pos] - e[pos]) / e[pos])) if pos.any() else 0.0
    (oa, fa), (oe, fe) = plans["diesel_table"], plans["diesel_exhaustive"]
    out["plan_objective_rel_diff"] = (oa - oe) / oe
    out["plan_fuel_l"] = {"table": round(fa, 4), "exhaustive": round(fe, 4)}
    return out


def _request(options: dict[str, Any]) -> dict[str, Any]:
    """The default request (trip time matched to the cycle) at a grid: median of REPEATS."""
    problem = _problem(Preferences())
    walls, cpus, res = _walls(problem, options)
    assert res is not None and res.evaluation is not None
    ex = res.solver.extras
    est = dp.estimate(problem, options)
    cpu = statistics.median(cpus)
    return {
        "grid": ex["grid"],
        "wall_s_median": round(statistics.median(walls), 3),
        "wall_s_min": round(min(walls), 3),
        "cpu_s_median": round(cpu, 3),
        "solve_time_ms": round(res.solver.solve_time_ms, 1),
        "passes": ex["passes"],
        "passes_fine": ex["passes_fine"],
        "passes_coarse": ex["passes_coarse"],
        "passes_by_dv_mps": ex["passes_by_dv_mps"],
        "grid_error_reused": ex["grid_error_reused"],
        "tables_ms": ex["tables_ms"],
        "backward_ms": ex["backward_ms"],
        "fine_backward_ms": ex["fine_backward_ms"],
        "time_weight_w": round(ex["time_weight_w"], 3),
        "trip_time_s": round(res.evaluation.summary.trip_time_s, 2),
        "energy_kwh": round(res.evaluation.summary.energy_j / 3.6e6, 5),
        "energy_j": res.evaluation.summary.energy_j,
        "estimate_seconds": round(est.seconds, 3),
        "estimate_over_cpu": round(est.seconds / cpu, 2),
    }


def _numpy_backward(st: Stages, beta: float) -> tuple[float, float]:
    """The same backward pass in vectorised NumPy: per key a padded (rows x widest band) table,
    per stage one gather, add and argmin. Returns (value at the start, seconds)."""
    t = st.tables
    lay = st.layout
    cost = np.empty_like(t.energy_j)
    kernel.stage_costs(t, beta, cost)
    padded = []
    for q in range(t.key_ds_m.size):
        g = slice(int(t.row_base[q]), int(t.row_base[q] + t.key_rows[q]))
        lo, w, ptr = t.band_lo[g], t.band_w[g], t.entry_ptr[g]
        width = int(w.max()) if w.size else 0
        off = np.arange(width)
        valid = off[None, :] < w[:, None]
        idx = lo[:, None] + off[None, :]
        c = np.where(valid, cost[np.minimum(ptr[:, None] + off[None, :], cost.size - 1)], np.inf)
        padded.append((np.where(valid, idx, 0), c))
    n = lay.stages
    t0 = time.perf_counter()
    value = np.full(lay.speeds.size, np.inf)
    value[lay.node_lo[n]] = 0.0
    for k in range(n - 1, -1, -1):
        idx, c = padded[lay.stage_key[k]]
        f_lo, f_hi = lay.node_lo[k], lay.node_hi[k]
        t_lo, t_hi = lay.node_lo[k + 1], lay.node_hi[k + 1]
        rows_idx, rows_c = idx[f_lo:f_hi], c[f_lo:f_hi]
        inside = (rows_idx >= t_lo) & (rows_idx < t_hi)
        total = np.where(inside, rows_c + value[rows_idx], np.inf)
        arg = np.argmin(total, axis=1)
        new = np.full(lay.speeds.size, np.inf)
        new[f_lo:f_hi] = total[np.arange(f_hi - f_lo), arg]
        st.policy[st.policy_off[k] : st.policy_off[k] + f_hi - f_lo] = rows_idx[np.arange(f_hi - f_lo), arg]
        value = new
    return float(value[lay.node_lo[0]]), time.perf_counter() - t0


_MEMORY_PROBE = """
import json, resource, sys, tracemalloc
def rss_mb():
    # VmHWM: this address space's peak RSS. ru_maxrss would also carry the parent's peak (Linux
    # keeps it across fork and exec), i.e. the benchmark's own.
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
from bench.bench_dp import _problem, PAPER_GRID
from solvers import Preferences
from solvers.planners import dp
after_import = rss_mb()
problem = _problem(Preferences(time_weight_w=float(sys.argv[1])))
dp.plan(problem, {"ds_m": 20.0, "dv_mps": 1.0})  # the Numba kernels loaded (or compiled)
before = rss_mb()
res = dp.plan(problem, PAPER_GRID)
peak = rss_mb()
tracemalloc.start()
dp.plan(problem, PAPER_GRID)
traced = tracemalloc.get_traced_memory()[1] / 2**20
tracemalloc.stop()
print(json.dumps({"rss_after_import_mb": after_import, "rss_before_plan_mb": before, "rss_peak_mb": peak,
                  "rss_increase_by_plan_mb": peak - before, "traced_peak_mb": traced,
                  "accounted_mb": res.solver.extras["peak_memory_bytes"] / 2**20}))
"""


def run() -> dict[str, Any]:
    out: dict[str, Any] = {
        "what": "dp.plan on the WLTC 3b route (23.3 km, 70 segments, 9 stops), compact-ev, one core",
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    cycle_time = load_cycle("wltc_class3b").duration_s
    # Compile (or load the Numba cache) outside the timings, as a service worker does.
    t0 = time.perf_counter()
    dp.PLANNER.warm_up()
    out["warmup_compile_or_cache_s"] = round(time.perf_counter() - t0, 3)
    # The front door: the request a user sends (the goals are judged on it, CPU time).
    for key, opts, goal in (("request_paper_grid", PAPER_GRID, GOAL_PAPER_S),
                            ("request_default_grid", {}, GOAL_DEFAULT_S)):
        req = _request(dict(opts))
        req["goal_s"] = goal
        req["meets_goal_cpu"] = req["cpu_s_median"] <= goal
        req["meets_goal_wall"] = req["wall_s_median"] <= goal
        req["headroom_cpu"] = round(1 - req["cpu_s_median"] / goal, 2)
        out[key] = req

    t0, c0 = time.perf_counter(), time.process_time()
    tuned = dp.plan(_problem(Preferences(target_trip_time_s=cycle_time)))
    assert tuned.evaluation is not None
    beta = float(tuned.solver.extras["time_weight_w"])
    out["tuned_to_cycle_time_default_grid"] = {
        "target_trip_time_s": cycle_time,
        "trip_time_s": round(tuned.evaluation.summary.trip_time_s, 2),
        "time_weight_w": round(beta, 3),
        "passes": tuned.solver.extras["passes"],
        "grid_error_ms": tuned.solver.extras["grid_error_ms"],
        "estimate_seconds": round(dp.estimate(_problem(Preferences(target_trip_time_s=cycle_time))).seconds, 3),
        "wall_s": round(time.perf_counter() - t0, 3),
        "cpu_s": round(time.process_time() - c0, 3),
    }
    fixed = _problem(Preferences(time_weight_w=beta))
    paper = _timed(fixed, PAPER_GRID)
    default = _timed(fixed, {})
    paper["paper_matlab_s"] = 382.04
    # Inner loop: one plan at the request's weight (a pass, the grid-error pass, the tables).
    out["fixed_weight_paper_grid"] = paper
    out["fixed_weight_default_grid"] = default

    probe = subprocess.run(
        [sys.executable, "-c", _MEMORY_PROBE, repr(beta)], capture_output=True, text=True, check=True,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    mem = json.loads(probe.stdout.strip().splitlines()[-1])
    mem = {k: round(v, 1) for k, v in mem.items()}
    mem["goal_mb"] = GOAL_MEMORY_MB
    mem["meets_goal"] = mem["rss_peak_mb"] <= GOAL_MEMORY_MB
    out["paper_grid_memory"] = mem

    # The alternative: the same backward pass in NumPy on the default grid (same tables and values).
    pref = fixed.preferences
    layout = lay_out(fixed, dp.DPOptions().ds_m, dp.DPOptions().dv_mps)
    st = build_stages(fixed, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    value_np, secs_np = _numpy_backward(st, beta)
    t0 = time.perf_counter()
    sol = backward(fixed, st, beta, None, None)
    secs_nb = time.perf_counter() - t0
    out["backend_choice_default_grid"] = {
        "numpy_backward_s": round(secs_np, 3),
        "numba_backward_s": round(secs_nb, 3),
        "same_value": bool(abs(value_np - sol.objective_j) <= 1e-9 * abs(sol.objective_j)),
    }
    out["truck_118km_diesel_vs_ev"] = truck_vs_ev()
    return out
