"""MPC mode ``long_horizon``: ``plan`` (the closed loop, scored by the evaluation model) and ``estimate``."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from solvers.evaluate import Evaluation, evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats, WorkEstimate
from solvers.planners.mpc.closed_loop import finish_run, loop_extras, solve_count
from solvers.planners.mpc.fuel_fit import conventional_extras
from solvers.planners.mpc.long_horizon import reference as ref_mod
from solvers.planners.mpc.long_horizon.controller import LongHorizonRun, run_closed_loop, window_intervals
from solvers.planners.mpc.long_horizon.grid import grid_intervals
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.planners.mpc.long_horizon.rti_qp import qp_size
from solvers.planners.mpc.long_horizon.signals import red_crossings
from solvers.planners.options import parse_options
from solvers.planners.trip_time import TRIP_TIME_RTOL
from solvers.powertrain import ConventionalPowertrain
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["MODE", "OPTIMALITY", "estimate", "plan"]

NAME = "mpc"
MODE = "long_horizon"
OPTIMALITY = (
    "feasible, not proven optimal: a closed loop of real-time iterations (one QP of the linearised eq. (41) "
    "problem per update, one Newton step on the time costate); the open-loop SQP of the same model "
    "(solve_sqp) is the converged reference (docs/mpc.md)"
)


def _extras(opts: LongHorizonOptions, run: LongHorizonRun) -> dict[str, Any]:
    m, log = run.model, run.log
    extras: dict[str, Any] = {
        "mode": MODE,
        "optimality": OPTIMALITY,
        "qp_solver": opts.qp_solver,
        "updates": len(log),
        **loop_extras(log, "update"),
        "qp_iterations": log.backend_iterations + sum(s.iterations for s in run.startup),
        "time_costate": run.time_costate_w[-1] if run.time_costate_w else 0.0,
        "startup_qps": len(run.startup),
        "startup_time_ms": sum(s.wall_ms for s in run.startup),
        "intervals": m.n,
        "horizon": "shrinking" if opts.max_horizon_m is None else f"moving, at most {opts.max_horizon_m:g} m",
        "fit_rmse_w": m.power.rmse_w,
        "power_fit": {"p0_w": m.power.p0_w, "p1_w_per_mps3": m.power.p1_w_per_mps3, "p2": m.power.p2,
                      "p3_per_n": m.power.p3_per_n},
        "force_limits": {
            "upper": {"cap_n": m.force_hi.cap_n, "y0_n": m.force_hi.c0_n, "y1_nmps": m.force_hi.c1_nmps},
            "lower": {"cap_n": m.force_lo.cap_n, "x0_n": m.force_lo.c0_n, "x1_nmps": m.force_lo.c1_nmps},
        },
        "max_trip_time_s": run.max_trip_time_s[-1] if run.max_trip_time_s else None,
    }
    if run.signals is not None:
        w = run.signals.windows
        extras["signals"] = {
            "crossing_choice": "choose_crossings (analytical): a DP over the green windows on each leg's cruise energy",
            "chosen_crossing_s": run.signals.crossings.times_s.tolist(),
            "window_lo_s": w.lo_s.tolist(), "window_hi_s": w.hi_s.tolist(),
            "planned_for_end_s": run.signals.end_s,
        }
    if opts.record_updates:
        extras["per_update"] = {
            "s_m": list(run.update_s_m),
            "time_costate_w": list(run.time_costate_w),
            "qp_time_ms": log.solve_ms().tolist(),
            "qp_cpu_time_ms": log.solve_cpu_ms().tolist(),
            "qp_iterations": [r.outcome.solves[0].iterations for r in log.records],
        }
    return extras


def _evaluation(problem: PlanningProblem, run: LongHorizonRun) -> Evaluation:
    pref = problem.preferences
    return evaluate(
        problem.vehicle, problem.route, run.s_m, run.speed_mps,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
        signal_margin_s=pref.signal_margin_s,
    )


def _signal_check(problem: PlanningProblem, ev: Evaluation | None) -> Callable[[], tuple[Status, str] | None]:
    """The plan tail's check on a route with signals: a crossing outside its window shrunk by the
    margin (read from the evaluated profile's own times) ends ``infeasible`` with the numbers."""
    def check() -> tuple[Status, str] | None:
        if ev is None:
            return None
        misses = red_crossings(problem, ev)
        return (Status.INFEASIBLE, "; ".join(misses)) if misses else None
    return check


def _arrival_warning(run: LongHorizonRun, trip_time_s: float) -> list[str]:
    """With a changed allowed arrival (Fig. 15) the goal is the new time, not the request's."""
    allowed = run.max_trip_time_s[-1]
    late = trip_time_s / allowed - 1.0
    if abs(late) <= TRIP_TIME_RTOL:
        return []
    return [f"the plan takes {trip_time_s:.1f} s against the changed allowed arrival {allowed:.1f} s "
            f"({100 * late:+.2f} %)"]


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | LongHorizonOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan ``problem`` with the closed-loop RTI MPC; every reported number comes from ``evaluate``."""
    opts = parse_options(LongHorizonOptions, options)
    t0 = time.perf_counter()
    ref = ref_mod.heuristic_reference(problem)
    run = run_closed_loop(problem, opts, progress=progress, cancel=cancel, reference=ref)
    ev = _evaluation(problem, run) if run.loop.completed else None
    extras = _extras(opts, run)
    pt = problem.vehicle.powertrain
    if isinstance(pt, ConventionalPowertrain):
        extras["fuel_model"] = ("eq. (37) over the optimal-gear rule, eq. (39) traction limit, F >= -p0 / (p2 v) "
                                "(fuel cut-off; Sec. V-A, fuel_fit.fuel_cut_limit)")
        if ev is not None:
            extras.update(conventional_extras(ev, pt.gear_count))
    stats = SolverStats(
        name=f"{NAME}/{MODE} (RTI-SQP, {opts.qp_solver})",
        solve_time_ms=1e3 * (time.perf_counter() - t0),
        iterations=solve_count(run.log, len(run.startup)),
        extras=extras,
    )
    changed = opts.new_max_trip_time_s is not None and run.max_trip_time_s and run.max_trip_time_s[-1] != (
        run.goal.trip_time_s)
    warnings = [*run.notes, *run.log.warnings(f"QP ({opts.qp_solver})", "each drove the last converged plan")]
    if changed and ev is not None:
        warnings += _arrival_warning(run, ev.summary.trip_time_s)
    where = f" at s_m={run.update_s_m[-1]:.1f}" if run.update_s_m else ""
    checks = (_signal_check(problem, ev),) if problem.route.signals else ()
    return finish_run(NAME, run.loop, stats, baseline=ref.baseline, evaluation=ev,
                      goal=None if changed else run.goal, warnings=warnings, where=where, checks=checks)


# The reference machine (2 shared cores), fitted to measured requests in a warm process (docs/mpc.md,
# "Estimate"): per QP solve a fixed part plus a part per QP variable. Since the QP is equilibrated
# once (solvers/planners/mpc/qp.py) the iterations no longer grow as the intervals shorten (EUDC at
# 17 m and the 118 km route at 294 m cost about the same per variable).
_S_FIXED = 0.1  # fits, the heuristic guess, the grid, the evaluation
_S_PER_SOLVE = 0.4e-3  # the QP's numbers, the plant and the records of one solve
# 1.2 us until the start-up's f'_max followed eq. (49) (costate.py): re-measured then (CPU, median of 3,
# shared machine) WLTC 1.05 s, EUDC 0.86 s, NEDC 0.89 s, the 118 km EV 0.9 s and truck 4.9-5.1 s at N = 400.
_S_PER_VAR = 1.0e-6
# diesel-truck-40t, 118 km, N = 400, with the fuel cut-off limit (fuel_fit.fuel_cut_limit): 15 start-up
# QPs 2.5 s CPU, the whole plan 4.9 s (estimated 5.1 s); with F >= 0 they took ~6.5 s (2e-4 here).
_S_PER_VAR_CV_STARTUP = 1.2e-4
_S_PER_SIGNAL_ENTRY = 0.4e-6  # per entry of the dense signal rows (8 signals x 407 nodes: +1.2 ms an update,
# measured on the 5 km corridor against WLTC's updates, both under load)
_BYTES_FIXED = 10 * 2**20  # the solver's and the evaluation's workspace (measured peak RSS growth)
_BYTES_PER_VAR = 1_600  # QP data and OSQP's factorisation per QP variable (measured)


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | LongHorizonOptions | None = None) -> WorkEstimate:
    """The work of a long-horizon plan from its inputs: ``intervals`` x ``updates`` x QP size.

    ``updates`` = the grid's intervals ``N`` (speed-limit changes and stops add a few), each one
    QP of ``5 n + 2`` variables (``n`` = the window's intervals: ``N`` for the shrinking horizon),
    plus ``2 + initial_costate_iterations`` start-up QPs when the time costate is tuned (for an
    engine each costs 0.4 ms + variables x 0.12 ms: near-linear programs, see ``fuel_fit``);
    ``work`` = QP solves x variables. ``seconds`` = 0.1 s + solves x (0.4 ms + variables x
    1.0 us), fitted on the reference machine (CPU time, warm process) to the EUDC, WLTC, NEDC and
    Artemis urban requests with compact-ev at N = 400, WLTC at N = 1600 and the 118 km truck closed
    loops at N = 100, 400 and 800 (last re-measured at N = 400: 1.0x to 1.35x). ``memory_bytes`` = 10 MB + 1.6 kB per QP
    variable (peak RSS growth measured at N = 400 and 1600). A route with signals adds one dense row
    per signal to each QP: 0.4 us per entry and solve (measured on the 5 km corridor). Computed in
    well under a millisecond (no fit, no QP).
    """
    opts = parse_options(LongHorizonOptions, options)
    route = problem.route
    n = grid_intervals(route, opts.intervals)
    ds = route.length_m / n
    n_win = window_intervals(n, ds, opts.max_horizon_m)
    nv, rows = qp_size(n_win, bool(route.signals), len(route.signals))
    startup = 0 if problem.preferences.time_weight_w is not None else 2 + opts.initial_costate_iterations
    solves = n + startup
    signal_entries = len(route.signals) * (n_win + 1)  # one dense time row per signal (rti_qp)
    per_solve = _S_PER_SOLVE + nv * _S_PER_VAR + signal_entries * _S_PER_SIGNAL_ENTRY
    # An engine's start-up QPs are nearly linear programs, slow for OSQP (fuel_fit.CV_STARTUP_EPS).
    per_startup = per_solve if problem.vehicle.is_electric else _S_PER_SOLVE + nv * _S_PER_VAR_CV_STARTUP
    seconds = _S_FIXED + n * per_solve + startup * per_startup
    return WorkEstimate(
        memory_bytes=int(_BYTES_FIXED + nv * _BYTES_PER_VAR),
        work=float(solves * nv),
        seconds=float(seconds),
        nodes=n + 1,
        details={"intervals": n, "updates": n, "window_intervals": n_win, "qp_variables": nv, "qp_rows": rows,
                 "startup_qps": startup, "qp_solves": solves, "mean_interval_m": ds,
                 "seconds_per_qp": per_solve, "seconds_per_startup_qp": per_startup,
                 "signal_rows": len(route.signals)},
    )
