"""MPC mode ``car_following``: ``plan`` (the closed loop behind the lead, scored by the evaluation
model), ``estimate`` and the Table 2 sweep."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from solvers.baselines import baseline
from solvers.evaluate import Evaluation, evaluate_trace
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats, WorkEstimate
from solvers.planners.mpc.car_following.controller import CarFollowingRun, run_closed_loop, stops_served
from solvers.planners.mpc.car_following.options import CarFollowingOptions
from solvers.planners.mpc.car_following.signals import red_crossings, trace_passages
from solvers.planners.mpc.car_following.target import inner_stops
from solvers.planners.mpc.closed_loop import finish_run, loop_extras, solve_count
from solvers.planners.mpc.fuel_fit import conventional_extras
from solvers.planners.options import parse_options
from solvers.powertrain import ConventionalPowertrain
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["MODE", "OPTIMALITY", "estimate", "plan", "tau_sweep"]

NAME = "mpc"
MODE = "car_following"
OPTIMALITY = (
    "feasible, not proven optimal: a closed loop of short-term problems (one per step, over a horizon of "
    "horizon_steps x step_s, behind a predicted lead) towards a long-term target; safety (the minimum gap, "
    "TIV and TTC) comes before energy"
)
_SAFETY_RTOL = 0.02  # TIV and TTC are soft (penalised slack): a warning below 98 % of the minimum


def _keep(run: CarFollowingRun) -> np.ndarray:
    return np.concatenate([[True], np.diff(run.t_s) > 1e-9])


def _evaluation(problem: PlanningProblem, run: CarFollowingRun) -> Evaluation:
    pref, keep = problem.preferences, _keep(run)
    ev = evaluate_trace(
        problem.vehicle, run.t_s[keep], run.speed_mps[keep], route=problem.route,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )
    if problem.route.signals:  # the time trace's own crossings (evaluate_trace has no signal nodes)
        ev = replace(ev, signals=tuple(trace_passages(problem.route.signals, run.t_s, run.s_m, run.speed_mps)))
    return ev


def _lead_extras(problem: PlanningProblem, run: CarFollowingRun, ev: Evaluation) -> dict[str, Any]:
    """The lead vehicle's own drive over the same time, on the ego's vehicle model and road (the
    grade at the lead's distance driven, i.e. shifted by the initial gap; per-metre energy compares)."""
    keep = _keep(run)
    lead = evaluate_trace(problem.vehicle, run.t_s[keep], run.lead_speed_mps[keep], route=problem.route)
    # A lead that drives beyond the ego's envelope (a 40 t truck behind a car on the WLTC): its
    # energy is what the ego's model gives within the envelope, and the comparison says so.
    lead_miss = any(v.constraint in ("torque_envelope", "engine_speed") for v in lead.violations)
    ego_jpm = ev.summary.energy_j / ev.summary.distance_m if ev.summary.distance_m > 0 else math.nan
    lead_jpm = lead.summary.energy_j / lead.summary.distance_m if lead.summary.distance_m > 0 else math.nan
    return {
        "lead_energy_j": lead.summary.energy_j,
        "lead_energy_j_per_m": lead_jpm,
        "energy_j_per_m": ego_jpm,
        "savings_vs_lead": 1.0 - ego_jpm / lead_jpm if lead_jpm > 0 else None,
        "lead_beyond_envelope": lead_miss,
    }


def _extras(opts: CarFollowingOptions, run: CarFollowingRun) -> dict[str, Any]:
    tiv = [x for x in run.tiv_s if x is not None]
    ttc = [x for x in run.ttc_s if x is not None]
    log = run.loop.log
    return {
        "mode": MODE,
        "optimality": OPTIMALITY,
        "short_term_solver": opts.short_term_solver,
        "qp_solver": opts.qp_solver if opts.short_term_solver == "qp" else None,
        "steps": len(log),
        **loop_extras(log, "step"),
        "qp_iterations": log.backend_iterations,
        "jerk_limit_relaxed_steps": len(run.jerk_relaxed_t_s),
        "qp_fallbacks": len(run.fallbacks),
        "emergency_steps": len(run.emergency_t_s),
        "hold_steps": run.hold_steps,
        "signal_window_skips": run.signal_skips,
        "target": run.target_source,
        "min_gap_m": float(run.gap_m.min()),
        "min_tiv_s": min(tiv) if tiv else None,
        "min_ttc_s": min(ttc) if ttc else None,
        "following": {"t_s": run.t_s.tolist(), "s_m": run.s_m.tolist(), "lead_speed_mps": run.lead_speed_mps.tolist(),
                      "gap_m": run.gap_m.tolist(), "tiv_s": run.tiv_s, "ttc_s": run.ttc_s},
    }


def _warnings(problem: PlanningProblem, opts: CarFollowingOptions, run: CarFollowingRun) -> list[str]:
    pref, out = problem.preferences, []
    if run.emergency_t_s:
        out.append(f"emergency braking beyond max_decel_mps2 allowed in {len(run.emergency_t_s)} steps, "
                   f"first at t={run.emergency_t_s[0]:.1f} s")
    if run.jerk_relaxed_t_s:
        out.append(f"the jerk limit {pref.max_jerk_mps3:g} m/s^3 was dropped in {len(run.jerk_relaxed_t_s)} steps to "
                   f"keep the minimum gap (safety first), first at t={run.jerk_relaxed_t_s[0]:.1f} s")
    if run.fallbacks:
        out.append(f"{len(run.fallbacks)} steps went further down the safety chain; first: {run.fallbacks[0]}")
    what = f"QP ({opts.qp_solver})" if opts.short_term_solver == "qp" else "step DP"
    out += run.loop.log.warnings(what, "each went on down the safety chain (without the jerk limit, with "
                                       "emergency braking, braking as hard as allowed)")
    out += _signal_warnings(problem, run)
    tiv = [x for x in run.tiv_s if x is not None]
    ttc = [x for x in run.ttc_s if x is not None]
    if tiv and min(tiv) < opts.tiv_min_s * (1 - _SAFETY_RTOL):
        out.append(f"TIV fell to {min(tiv):.2f} s (minimum {opts.tiv_min_s:g} s)")
    if ttc and min(ttc) < opts.ttc_min_s * (1 - _SAFETY_RTOL):
        out.append(f"TTC fell to {min(ttc):.2f} s (minimum {opts.ttc_min_s:g} s)")
    return out


def _signal_warnings(problem: PlanningProblem, run: CarFollowingRun) -> list[str]:
    """A signal the ego never crossed: why, with the numbers (a forecast with no green left, or the
    simulated time over)."""
    out, margin = [], problem.preferences.signal_margin_s
    for sig in problem.route.signals:
        if float(run.s_m[-1]) >= sig.s_m:
            continue
        near = np.flatnonzero(run.s_m >= sig.s_m - 1.0)
        at = f"; the ego reached its line at t={run.t_s[near[0]]:.1f} s" if near.size else ""
        last = sig.last_green_end_s(margin)
        if last < float(run.t_s[-1]):
            out.append(f"the signal at s_m={sig.s_m:g} has no green window left: its last, shrunk by "
                       f"signal_margin_s={margin:g} s, ended at {last:.1f} s{at}; the ego waited there (never on red)")
        else:
            out.append(f"the ego had not crossed the signal at s_m={sig.s_m:g} when the simulated time ended at "
                       f"t={run.t_s[-1]:.1f} s{at}")
        break  # the signals beyond were never approached
    return out


def _checks(problem: PlanningProblem, run: CarFollowingRun) -> list[Any]:
    """The mode's own outcome checks, in order: a collision, the end not reached, a stop not served."""
    def collision() -> tuple[Status, str] | None:
        gap = float(run.gap_m.min())
        return (Status.INFEASIBLE, f"collision: the gap fell to {gap:.2f} m") if gap <= 0 else None

    def end() -> tuple[Status, str] | None:
        if run.reached_end:
            return None
        return (Status.TIME_LIMIT, "the ego did not reach the route's end within the simulated time "
                                   f"(at s_m={run.s_m[-1]:.0f})")

    def stops() -> tuple[Status, str] | None:
        missed = stops_served(run, inner_stops(problem))
        return (Status.INFEASIBLE, missed) if missed else None

    def signals() -> tuple[Status, str] | None:
        sigs = problem.route.signals
        if not sigs:
            return None
        red = red_crossings(sigs, trace_passages(sigs, run.t_s, run.s_m, run.speed_mps),
                            problem.preferences.signal_margin_s)
        return (Status.INFEASIBLE, "; ".join(red)) if red else None

    return [collision, signals, end, stops]


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | CarFollowingOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Follow the lead vehicle along the route; every reported number comes from the evaluation model."""
    opts = parse_options(CarFollowingOptions, options)
    t0 = time.perf_counter()
    # The baseline first: a route it cannot drive (a signal with no green left) is refused before the run.
    base = baseline(problem)
    run = run_closed_loop(problem, opts, progress=progress, cancel=cancel)
    extras = _extras(opts, run)
    ev = None
    if run.loop.completed and run.t_s.size > 1:
        ev = _evaluation(problem, run)
        extras.update(_lead_extras(problem, run, ev))
    pt = problem.vehicle.powertrain
    if isinstance(pt, ConventionalPowertrain):
        extras["fuel_model"] = ("eq. (37) over the optimal-gear rule, eq. (39) traction limit, F >= 0 "
                                "(Hamednia Sec. V-A)")
        if ev is not None:
            extras.update(conventional_extras(ev, pt.gear_count))
    how = f"QP, {opts.qp_solver}" if opts.short_term_solver == "qp" else f"DP, da={opts.dp_accel_step_mps2:g} m/s^2"
    stats = SolverStats(f"{NAME}/{MODE} (EcoSafe {how})", 1e3 * (time.perf_counter() - t0), solve_count(run.loop.log),
                        extras)
    where = f" at t={run.t_s[-1]:.1f} s, s_m={run.s_m[-1]:.1f}"
    return finish_run(NAME, run.loop, stats, baseline=base, evaluation=ev, warnings=_warnings(problem, opts, run),
                      where=where, checks=_checks(problem, run))


def tau_sweep(
    problem: PlanningProblem, options: Mapping[str, Any], taus: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
) -> list[dict[str, Any]]:
    """Dehkordi Table 2: mean speed (m/s), trip time (s), energy (J) and the saving against the lead
    (a fraction) for each speed reduction tau. ``options`` are the mode's (a ``mode`` key is ignored)."""
    options = {k: v for k, v in options.items() if k != "mode"}
    rows = []
    for tau in taus:
        pb = PlanningProblem(problem.vehicle, problem.route, replace(problem.preferences, speed_reduction=tau),
                             problem.initial_speed_mps, problem.final_speed_mps)
        p = plan(pb, options)
        ev = p.evaluation
        rows.append({
            "speed_reduction": tau,
            "status": p.status.value,
            "mean_speed_mps": ev.summary.mean_speed_mps if ev else None,
            "trip_time_s": ev.summary.trip_time_s if ev else None,
            "energy_j": ev.summary.energy_j if ev else None,
            "savings_vs_lead": p.solver.extras.get("savings_vs_lead"),
        })
    return rows


# Per step on the reference machine (2 shared cores), calibrated on the bench scenario (docs/mpc.md,
# "Estimate"; CPU time in a warm process): the QP (PIQP) per variable, the DP per lattice transition
# (0.1 m/s^2).
_S_PER_QP_VAR = 6.8e-6
_S_PER_DP_TRANSITION = 7.5e-9
_S_PER_STEP = 0.57e-3  # the step's numbers, the prediction, the plant and the records
_S_FIXED = 0.05  # fits, the long-term target (the analytical planner) and the evaluations
_BYTES_FIXED = 10 * 2**20  # the solver's, the target planner's and the evaluations' workspace (measured)
_BYTES_PER_STEP = 1_000  # trace entries, per-step records and the evaluation of one step


def _route_time_s(problem: PlanningProblem) -> float:
    """The trip time at (1 - tau) of the limits, with the dwell: the steps a run takes (s)."""
    route = problem.route
    lengths = np.diff(route.breaks_m)
    v = np.maximum(route.effective_speed_limit_mps * (1.0 - problem.preferences.speed_reduction), 1.0)
    return float(np.sum(lengths / v) + sum(st.dwell_s for st in route.stops))


def _lead_time_s(problem: PlanningProblem, opts: CarFollowingOptions) -> float:
    """When the lead has driven far enough for the ego, who stays behind it, to reach the route's
    end (s; ``inf`` when it never does): the ego cannot finish sooner."""
    lead = opts.lead_vehicle
    assert lead is not None  # the options require it
    need = max(0.0, problem.route.length_m - (lead.initial_gap_m or 0.0))
    if need <= 0:
        return 0.0
    if lead.trace is not None:
        t = np.asarray(lead.trace.time_s, dtype=float)
        v = np.asarray(lead.trace.speed_mps, dtype=float)
        s = np.concatenate([[0.0], np.cumsum(np.diff(t) * 0.5 * (v[1:] + v[:-1]))])
        if s[-1] >= need:
            return float(np.interp(need, s, t) - t[0])
        return float(t[-1] - t[0] + (need - s[-1]) / v[-1]) if v[-1] > 0 else math.inf
    v0, a = float(lead.speed_mps or 0.0), float(lead.accel_mps2)
    v_top = float(problem.route.effective_speed_limit_mps.max())
    if a > 0 and v0 < v_top:  # accelerates to the highest limit, then holds it
        t1 = (v_top - v0) / a
        s1 = 0.5 * (v0 + v_top) * t1
        if s1 >= need:
            return (math.sqrt(v0 * v0 + 2 * a * need) - v0) / a
        return t1 + (need - s1) / v_top
    if a < 0:  # brakes to a standstill
        if v0 * v0 / (-2 * a) < need:
            return math.inf
        return (v0 - math.sqrt(max(0.0, v0 * v0 + 2 * a * need))) / -a
    return need / min(v0, v_top) if v0 > 0 else math.inf


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | CarFollowingOptions | None = None) -> WorkEstimate:
    """The work of a car-following plan from its inputs: steps x horizon.

    ``steps`` = the route's time at ``(1 - tau)`` of its limits (plus the stops' dwell), or the time
    the lead needs to let the ego reach the end when that is longer, over ``step_s``; at most the
    simulated time (``max_time_s``, else 3x the route's time plus 60 s) over ``step_s``; each step
    one short-term problem of ``6 horizon_steps`` QP variables (``work`` = steps x variables), or for the DP about
    ``horizon_steps x speeds x accelerations`` lattice transitions. ``seconds`` = steps x (variables x
    6.8 us + 0.57 ms) + 0.05 s for the QP, steps x (transitions x 7.5 ns + 0.57 ms) + 0.05 s for the
    DP, calibrated on the reference machine (CPU, warm process) against the bench scenario (10 km hat
    route behind a human lead: 1.8 s measured, 1.6 s estimated; the DP 5.2 s against 4.7 s; 24 and
    48 steps of horizon, 60 s and the whole route: within 0.9x to 1.2x); ``memory_bytes`` =
    10 MB + 1 kB per step (peak RSS growth measured there). Computed without building anything.
    """
    opts = parse_options(CarFollowingOptions, options)
    t_route = _route_time_s(problem)
    # A lead slower than the limits holds the ego back: the run lasts until the ego can reach the
    # end, at most the simulated time (max_time_s, else about 3x the trip time plus a minute).
    budget = opts.max_time_s if opts.max_time_s is not None else 3.0 * t_route + 60.0
    t_route = min(budget, max(t_route, _lead_time_s(problem, opts)))
    steps = max(1, math.ceil(t_route / opts.step_s))
    nv = 6 * opts.horizon_steps
    v_top = float(problem.route.effective_speed_limit_mps.max())
    speeds = v_top / (opts.dp_accel_step_mps2 * opts.step_s)
    accels = (problem.preferences.max_accel_mps2 + problem.preferences.max_decel_mps2) / opts.dp_accel_step_mps2
    transitions = opts.horizon_steps * speeds * accels
    per_step = nv * _S_PER_QP_VAR if opts.short_term_solver == "qp" else transitions * _S_PER_DP_TRANSITION
    seconds = steps * (per_step + _S_PER_STEP) + _S_FIXED
    return WorkEstimate(
        memory_bytes=int(_BYTES_FIXED + steps * _BYTES_PER_STEP),
        work=float(steps * (nv if opts.short_term_solver == "qp" else transitions)),
        seconds=float(seconds),
        nodes=steps + 1 + len(problem.route.stops),
        details={"steps": steps, "horizon_steps": opts.horizon_steps, "qp_variables": nv,
                 "dp_transitions_per_step": transitions, "route_time_s": t_route},
    )
