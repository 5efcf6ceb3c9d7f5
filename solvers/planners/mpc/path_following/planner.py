"""MPC mode ``path_following``: ``plan`` (the closed loop on the bicycle model, scored by the
evaluation model on the executed ``v_x(s)``) and ``estimate``."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from solvers.baselines import baseline
from solvers.evaluate import Evaluation, evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats, WorkEstimate
from solvers.planners.mpc.closed_loop import finish_run, loop_extras, solve_count
from solvers.planners.mpc.path_following import ocp as ocp_module
from solvers.planners.mpc.path_following.bicycle import BicycleParams, fit_loss_polynomial
from solvers.planners.mpc.path_following.controller import PathFollowingRun, run_closed_loop
from solvers.planners.mpc.path_following.horizon import lookup
from solvers.planners.mpc.path_following.ocp import PathOcp
from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.planners.mpc.path_following.result import edge_margin_m, energy_extras, profile_extras
from solvers.planners.mpc.path_following.settings import check_problem, model_rk4_steps, ocp_settings
from solvers.planners.options import parse_options
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["MODE", "OPTIMALITY", "estimate", "plan"]

NAME = "mpc"
MODE = "path_following"
OPTIMALITY = (
    "feasible, not proven optimal: a closed loop of economic MPCs over a 50 m horizon (sqp_rti: one QP per step; "
    "ipopt/fatrop: solved per step) against the plant of options.plant"
)
_FINAL_SPEED_TOL_MPS = 0.5 / 3.6  # a lap ending further than this from the requested speed is warned about
_TRIP_TIME_PREFS = ("time_weight_w", "target_trip_time_s", "max_trip_time_s", "extra_time")


def _evaluation(problem: PlanningProblem, run: PathFollowingRun) -> Evaluation:
    """The evaluation model on the executed ``v_x(s)``. The controller tracks the final speed but
    does not constrain it (docs/path_following.md): the evaluation takes the speed it ended at."""
    pref = problem.preferences
    v_x = run.states[:, 2]
    return evaluate(
        problem.vehicle, problem.route, run.s_m, v_x, initial_speed_mps=problem.v0, final_speed_mps=float(v_x[-1]),
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )


def fair_baseline(problem: PlanningProblem, final_speed_mps: float | None) -> Evaluation:
    """The baseline, driven to the lap's own final speed when it has one: savings then compare two
    drives that end with the same kinetic energy (a lap ending at 66.5 km/h against a baseline
    braking to 50 km/h would count the kinetic energy left as a loss)."""
    if final_speed_mps is None:
        return baseline(problem)
    return baseline(PlanningProblem(problem.vehicle, problem.route, problem.preferences, problem.initial_speed_mps,
                                    final_speed_mps, problem.reference_time_s, problem.reference_speed_mps))


def _warnings(problem: PlanningProblem, run: PathFollowingRun, solver: str) -> list[str]:
    out = [f"preferences.{name} is not used: path following tracks the reference speed of eq. (10) and does "
           "not aim at a trip time" for name in _TRIP_TIME_PREFS if getattr(problem.preferences, name) is not None]
    if run.loop.completed and abs(run.states[-1, 2] - problem.vf) > _FINAL_SPEED_TOL_MPS:
        v = float(run.states[-1, 2])
        out.append(f"final speed {v:.2f} m/s ({v * 3.6:.1f} km/h) differs from the requested {problem.vf:.2f} m/s "
                   f"({problem.vf * 3.6:.1f} km/h): path following tracks the final speed, it does not constrain it; "
                   "the baseline is driven to the lap's final speed so that the savings compare like with like")
    out += run.loop.log.warnings(solver, "each applied the previous plan's input for its interval")
    if run.qp_capped_steps:
        out.append(f"in {run.qp_capped_steps} of {len(run.loop.log)} steps the QP solver stopped at its iteration "
                   f"cap ({ocp_module.QP_ITERATION_CAP}); each applied that QP's step, which satisfies the QP's "
                   "constraints but is not its optimum (status 'QP_iteration_limit')")
    return out


def _extras(opts: PathFollowingOptions, run: PathFollowingRun, params: BicycleParams, ocp: PathOcp,
            problem: PlanningProblem, fit_rmse_w: float) -> dict[str, Any]:
    log = run.loop.log
    margin = edge_margin_m(run, problem.route, opts.vehicle_half_width_m)
    out: dict[str, Any] = {"mode": MODE, "optimality": OPTIMALITY, "steps": len(log), "steps_done": len(log),
                           **loop_extras(log, "step"), "setup_time_ms": run.setup_ms,
                           "failed_steps": len(log.unconverged()), "qp_iterations": log.backend_iterations,
                           "max_slack": {"long_accel_mps2": float(run.max_slack[0]),
                                         "lateral_accel_mps2": float(run.max_slack[1]),
                                         "track_m": float(run.max_slack[2])},
                           "max_bound_projection": run.max_projection, "loss_fit_rmse_w": fit_rmse_w,
                           "qp_solver": opts.qp_solver if opts.solver == "sqp_rti" else None,
                           "stage_function": "compiled C" if ocp.codegen is not None else "CasADi virtual machine",
                           "compile_time_s": ocp.codegen.compile_s if ocp.codegen is not None else 0.0,
                           "plant": opts.plant, "model_rk4_steps": ocp.settings.rk4_steps,
                           "qp_iteration_limit_steps": run.qp_capped_steps,
                           "step_cpu_time_ms_per_step": log.solve_cpu_ms().tolist()}
    if opts.solver == "sqp_rti" and run.qp_iterations.size:
        out["qp_solver_iterations_mean"] = float(np.mean(run.qp_iterations))
        out["qp_solver_iterations_max"] = int(np.max(run.qp_iterations))
    if run.s_m.size > 1:
        out.update(profile_extras(run, params, problem.route, margin))
        out.update(energy_extras(run, params, problem.vehicle))
        v_ref, _ = lookup(problem, opts, ocp.settings.max_long_decel_mps2).reference(run.s_m)
        out["reference_speed_mps"] = v_ref.tolist()
        out["mad_speed_error_mps"] = float(np.mean(np.abs(run.states[:, 2] - v_ref)))
    return out


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | PathFollowingOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Drive ``problem.route`` in closed loop with the spatial economic MPC (:mod:`.controller`).

    Raises :class:`ProblemError` for a vehicle without chassis, a route with stops, boundary
    speeds below ``min_speed_mps`` or comfort limits at or below the planning margin;
    :class:`PlannerError` when CasADi fails.
    """
    t_start = time.perf_counter()
    opts = parse_options(PathFollowingOptions, options)
    check_problem(problem, opts)
    veh = problem.vehicle
    coeffs, fit_rmse_w = fit_loss_polynomial(veh, 1.1 * float(np.max(problem.route.effective_speed_limit_mps)))
    params = BicycleParams.from_vehicle(veh, coeffs, front_torque_share=opts.front_torque_share)
    ocp = PathOcp(params, ocp_settings(problem, opts))
    look = lookup(problem, opts, ocp.settings.max_long_decel_mps2)
    run, _setup = run_closed_loop(problem, params, ocp, look, opts.plant_substeps, plant=opts.plant,
                                  front_torque_share=opts.front_torque_share, progress=progress, cancel=cancel)
    ev = _evaluation(problem, run) if run.loop.completed else None
    base = fair_baseline(problem, float(run.states[-1, 2]) if ev is not None else None)
    stats = SolverStats(f"{NAME}/{MODE} ({opts.solver})", (time.perf_counter() - t_start) * 1e3,
                        solve_count(run.loop.log, 1), _extras(opts, run, params, ocp, problem, fit_rmse_w))
    margin = edge_margin_m(run, problem.route, opts.vehicle_half_width_m)

    def on_track() -> tuple[Status, str] | None:
        low = float(np.min(margin))
        return None if low >= -1e-6 else (Status.INFEASIBLE, f"the vehicle left the track (edge margin {low:.3f} m)")

    where = f" at s_m={run.s_m[-1]:.1f} of {problem.route.length_m:.1f}"
    return finish_run(NAME, run.loop, stats, baseline=base, evaluation=ev,
                      warnings=_warnings(problem, run, opts.solver), where=where, checks=[on_track])


# Per control step on the reference machine (2 shared cores), per horizon node: sqp_rti with a
# compiled stage function and HPIPM, or a converged solver; calibrated on the Rocha lap
# (docs/path_following.md, "Estimate").
_S_PER_NODE = {"sqp_rti": 5.5e-5, "ipopt": 4.0e-3, "fatrop": 4.0e-3}
_S_PER_STEP = 0.8e-3  # the horizon's route queries, the plant (RK4 sub-steps) and the records
_S_PER_STEP_HIGH_FIDELITY = 0.5e-3  # the compiled double-track plant, one to four calls per step
_PER_EXTRA_RK4_STEP = 0.3  # each RK4 step beyond the first adds this share to the per-node cost
_S_FIXED = 1.0  # the OCP's construction (CasADi), loading the compiled function, the fits, the baseline
_BYTES_FIXED = 10 * 2**20  # CasADi's and HPIPM's workspace (measured peak RSS growth)
_BYTES_PER_STEP = 2_000  # states, quadratures and the extras' lists per control node


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | PathFollowingOptions | None = None) -> WorkEstimate:
    """The work of a path-following plan from its inputs: steps x nodes.

    ``steps`` = route length / ``(horizon_m / horizon_nodes)``, each one NLP of ``horizon_nodes``
    stages (``work`` = steps x nodes x SQP iterations); ``seconds`` = steps x (nodes x a x (1 + 0.3
    (RK4 steps - 1)) + 0.8 ms + 0.5 ms for the high-fidelity plant) + 1 s with ``a`` = 55 us per
    node for ``sqp_rti`` (x ``sqp_iterations``) and 4 ms for ipopt/fatrop, calibrated on the
    reference machine against the Rocha lap (1.5 km, N = 50, before the RK4 steps and the plant
    terms: 5.5 s measured, 6.4 s estimated) and the two-corner test piece (2.4 s, 2.6 s); the
    one-off compile of the stage function and the plant on a machine that has not cached them
    (10-150 s, depending on the load) is not included (``warm_up`` pays it at start-up).
    ``memory_bytes`` = 10 MB + 2 kB per step (peak RSS growth measured on the lap).
    """
    opts = parse_options(PathFollowingOptions, options)
    ds = opts.horizon_m / opts.horizon_nodes
    steps = max(1, math.ceil(problem.route.length_m / ds - 1e-9))
    iters = opts.sqp_iterations if opts.solver == "sqp_rti" else 1
    rk4 = opts.model_rk4_steps or (model_rk4_steps(problem, opts) if problem.vehicle.chassis is not None else 1)
    per_step = (opts.horizon_nodes * _S_PER_NODE[opts.solver] * iters * (1 + _PER_EXTRA_RK4_STEP * (rk4 - 1))
                + _S_PER_STEP + (_S_PER_STEP_HIGH_FIDELITY if opts.plant == "high_fidelity" else 0.0))
    seconds = steps * per_step + _S_FIXED
    return WorkEstimate(
        memory_bytes=int(_BYTES_FIXED + steps * _BYTES_PER_STEP),
        work=float(steps * opts.horizon_nodes * iters),
        seconds=float(seconds),
        nodes=steps + 1,
        details={"steps": steps, "horizon_nodes": opts.horizon_nodes, "control_step_m": ds,
                 "sqp_iterations": iters, "model_rk4_steps": rk4,
                 "high_fidelity_plant": float(opts.plant == "high_fidelity")},
    )
