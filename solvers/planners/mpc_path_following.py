"""MPC mode ``path_following``: spatial economic MPC on a curvilinear bicycle model (Rocha et al.).

Closed loop along the route: every ``ds = horizon_m / horizon_nodes`` metres the controller
measures the full state of the plant, solves the economic MPC of eq. (9) (``_path_ocp``) and
applies the first input for the next ``ds`` metres. The plant is the same single-track model
(``_bicycle``) integrated with ``plant_substeps`` RK4 sub-steps per interval and split at every
change of curvature: a consistency check of the controller, not a high-fidelity simulator.

The plan's ``evaluation`` is the core evaluation model's on the executed longitudinal profile
``v_x(s)`` (the nodes ``s_k`` where the controller ran); the path-following quantities (lateral
offset, heading error, steering, lateral acceleration, the model's torque, energy by dissipation
source, step times) are in ``solver.extras`` on the same nodes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from solvers.baselines import baseline
from solvers.errors import ProblemError
from solvers.evaluate import evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners._bicycle import (
    PLANT_QUADRATURES,
    BicycleParams,
    fit_loss_polynomial,
    kinetic_energy_j,
    power_terms,
    spatial_plant,
)
from solvers.planners._options import parse_options
from solvers.planners._path_ocp import OcpSettings, PathOcp, SolverName
from solvers.problem import PlanningProblem
from solvers.route import Route
from solvers.status import Status

__all__ = ["MODE", "NAME", "PathFollowingOptions", "plan"]

NAME = "mpc"
MODE = "path_following"
FloatArray = npt.NDArray[np.float64]
J_PER_KWH = 3.6e6
# The route's speed cap is hard in the MPC; the executed plant may overshoot the predicted node by
# the linearisation error of one SQP step, so the bound sits this far below the limit.
_SPEED_CAP_MARGIN_MPS = 0.05
# Same reason for the longitudinal acceleration bounds checked by the evaluation model; it is
# constrained at the nodes, the evaluation checks interval means (which a curvature step can lift).
_ACCEL_MARGIN_MPS2 = 0.1
# The track limit is softened in the MPC (as in the paper); planning it this far inside keeps the
# slack it may use (a fraction of a millimetre in practice) inside the road edge that is checked.
_TRACK_MARGIN_M = 0.05


@dataclass(frozen=True, slots=True)
class PathFollowingOptions:
    """Options of ``mpc`` mode ``path_following`` (SI units; ``q_*`` are the paper's tilde weights)."""

    horizon_m: float = 50.0
    """Look-ahead distance S_f (m). Default 50 (Sec. IV)."""
    horizon_nodes: int = 50
    """Shooting intervals N; the control step is ``horizon_m / horizon_nodes`` (m). Default 50."""
    q_d: float = 10.0
    """Weight on lateral offset, scaled by ``1 / d_max^2``. Default 10 (Table I)."""
    q_v: float = 1.0
    """Weight on ``v_x - v_ref``, scaled by ``1 / speed_error_scale_mps^2``. Default 1."""
    q_steer_rate: float = 0.1
    """Weight on steering rate, scaled by ``1 / max_steer_rate_radps^2``. Default 0.1."""
    q_torque_rate: float = 0.05
    """Weight on torque rate, scaled by ``1 / max_torque_rate_nmps^2``. Default 0.05."""
    q_ax: float = 1.0
    """Weight on longitudinal acceleration, scaled by ``1 / a_x,max^2``. Default 1."""
    q_e: float = 10.0
    """Economic weight on battery energy, scaled by ``1 / (v_ref C_E T_max)``. Default 10."""
    max_lateral_accel_mps2: float = 3.0
    """a_y,max (m/s^2): soft limit and the reference speed of eq. (10). Default 3."""
    max_long_accel_mps2: float = 3.0
    """Soft bound on |a_x| (m/s^2), lowered to the comfort limits when those are tighter. Default 3."""
    speed_error_scale_mps: float = 5.0
    """(v_x - v_ref)_max of Sec. III-B (m/s). Default 5."""
    lateral_scale_m: float | None = None
    """d_max of Sec. III-B (m); default: the route's smallest half-width (2 m where none)."""
    vehicle_half_width_m: float = 0.95
    """Half the vehicle's width (m): the centre of gravity keeps this far inside the edge. Default 0.95."""
    max_steer_rad: float = 0.5
    """Road-wheel steering limit (rad). Default 0.5."""
    max_steer_rate_radps: float = 0.5
    """Steering-rate limit (rad/s). Default 0.5."""
    max_torque_rate_nmps: float = 4000.0
    """Rate limit of the total machine torque (N m/s). Default 4000."""
    min_speed_mps: float = 5.0
    """Lowest speed the controller may plan (m/s); the spatial model is singular at 0. Default 5."""
    terminal_kinetic_credit: float = 1.0
    """c in the terminal cost ``-q_e c K(xi_N)``: the value of a joule of kinetic energy left at
    the horizon end relative to a joule from the battery. Default 1."""
    slack_weight_quadratic: float = 1e3
    """Quadratic penalty on the slacks of the softened constraints. Default 1e3."""
    slack_weight_linear: float = 1e2
    """Linear (exact) penalty on the slacks. Default 1e2."""
    solver: SolverName = "sqp_rti"
    """``sqp_rti`` (one SQP iteration per step), ``ipopt`` or ``fatrop``. Default ``sqp_rti``."""
    qp_solver: Literal["qrqp", "hpipm"] = "hpipm"
    """QP solver of ``sqp_rti`` (HPIPM gets the stage structure). Default ``hpipm``."""
    hessian: Literal["exact", "cost"] = "exact"
    """Hessian of ``sqp_rti``: ``exact`` (of the Lagrangian) or ``cost`` (of the cost only, Gauss-Newton
    like: drops the curvature of the dynamics and constraints; kept for comparison). Default ``exact``."""
    codegen: Literal["auto", "off"] = "auto"
    """``auto``: compile the RTI's stage function to C with the machine's C compiler (cached, see
    ``docs/path_following.md``), CasADi's virtual machine if there is none; ``off``: never. Default ``auto``."""
    rti_input_damping: float = 1.0
    """Levenberg-Marquardt weight on the ``sqp_rti`` input steps, in scaled units
    ``mu (delta_dot / delta_dot_max)^2 + mu (T_dot / T_dot_max)^2``; damps the step, not the
    solution it converges to (see ``docs/path_following.md``). Default 1."""
    sqp_iterations: int = 1
    """SQP iterations per step for ``sqp_rti``. Default 1 (real-time iteration)."""
    max_iterations: int = 100
    """Iteration limit of ipopt/fatrop per step. Default 100."""
    plant_substeps: int = 10
    """RK4 sub-steps of the plant per control interval. Default 10."""
    front_torque_share: float = 0.5
    """Share of the torque on the front axle (4 equal motors: 0.5). Default 0.5."""

    def __post_init__(self) -> None:
        positive = (
            "horizon_m", "q_v", "max_lateral_accel_mps2", "max_long_accel_mps2", "speed_error_scale_mps",
            "max_steer_rad", "max_steer_rate_radps", "max_torque_rate_nmps", "min_speed_mps",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ProblemError(f"must be a number > 0; got {value!r}", (name,))
        non_negative = (
            "q_d", "q_steer_rate", "q_torque_rate", "q_ax", "q_e", "vehicle_half_width_m",
            "terminal_kinetic_credit", "slack_weight_quadratic", "slack_weight_linear", "rti_input_damping",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ProblemError(f"must be a number >= 0; got {value!r}", (name,))
        for name, lo, hi in (("horizon_nodes", 2, 400), ("sqp_iterations", 1, 100), ("max_iterations", 1, 10_000),
                             ("plant_substeps", 1, 100)):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
                raise ProblemError(f"must be a whole number from {lo} to {hi}; got {value!r}", (name,))
        if self.solver not in ("sqp_rti", "ipopt", "fatrop"):
            raise ProblemError(f"must be one of ['sqp_rti', 'ipopt', 'fatrop']; got {self.solver!r}", ("solver",))
        if self.hessian not in ("exact", "cost"):
            raise ProblemError(f"must be one of ['exact', 'cost']; got {self.hessian!r}", ("hessian",))
        if self.codegen not in ("auto", "off"):
            raise ProblemError(f"must be one of ['auto', 'off']; got {self.codegen!r}", ("codegen",))
        if self.qp_solver not in ("qrqp", "hpipm"):
            raise ProblemError(f"must be one of ['qrqp', 'hpipm']; got {self.qp_solver!r}", ("qp_solver",))
        if self.lateral_scale_m is not None and not (math.isfinite(self.lateral_scale_m) and self.lateral_scale_m > 0):
            raise ProblemError(f"must be > 0 m; got {self.lateral_scale_m!r}", ("lateral_scale_m",))
        if not (0.0 <= self.front_torque_share <= 1.0):
            raise ProblemError(f"must be in [0, 1]; got {self.front_torque_share!r}", ("front_torque_share",))


@dataclass(frozen=True, slots=True, eq=False)
class _RouteLookup:
    """Route attributes queried along the horizon (beyond the end: the last segment continues)."""

    route: Route
    v_cap_mps: FloatArray  # per segment, hard
    v_ref_mps: FloatArray  # per segment, eq. (10) with (1 - tau) on the limit
    half_width_m: FloatArray  # per segment, inf where none

    def segment(self, s_m: FloatArray) -> npt.NDArray[np.int64]:
        return self.route.segment_at(np.minimum(s_m, self.route.length_m))

    def mean_curvature(self, s_a: FloatArray, s_b: FloatArray) -> FloatArray:
        """Length-weighted mean curvature (1/m) over each ``[s_a, s_b]``."""
        b = self.route.breaks_m
        heading = np.concatenate([[0.0], np.cumsum(np.diff(b) * self.route.curvature_1pm)])
        k_last = float(self.route.curvature_1pm[-1])

        def h(s: FloatArray) -> FloatArray:
            inside = np.interp(np.minimum(s, b[-1]), b, heading)
            return np.asarray(inside + k_last * np.maximum(s - b[-1], 0.0), dtype=float)

        return np.asarray((h(s_b) - h(s_a)) / (s_b - s_a), dtype=float)


def _lookup(problem: PlanningProblem, opts: PathFollowingOptions) -> _RouteLookup:
    route = problem.route
    kappa = np.abs(route.curvature_1pm)
    with np.errstate(divide="ignore"):
        corner = np.where(kappa > 0, np.sqrt(opts.max_lateral_accel_mps2 / np.maximum(kappa, 1e-300)), np.inf)
    cap = route.effective_speed_limit_mps
    cruise = cap * (1.0 - problem.preferences.speed_reduction)
    hw = np.where(np.isnan(route.half_width_m), np.inf, route.half_width_m)
    return _RouteLookup(route, cap, np.minimum(cruise, corner), hw)


def _check_problem(problem: PlanningProblem, opts: PathFollowingOptions) -> None:
    if problem.vehicle.chassis is None:
        raise ProblemError(
            "path following needs the vehicle's chassis block (cg_to_front_axle_m, cg_to_rear_axle_m, "
            "yaw_inertia_kgm2, cornering_stiffness_per_load)",
            ("vehicle", "chassis"),
        )
    if problem.route.stops:
        raise ProblemError(
            f"path following drives without stopping (the spatial model is singular at standstill); the route "
            f"has {len(problem.route.stops)} stop(s), the first at s_m={problem.route.stops[0].s_m:g}",
            ("route", "stops"),
        )
    for name, v in (("initial_speed_kmh", problem.v0), ("final_speed_kmh", problem.vf)):
        if v < opts.min_speed_mps:
            raise ProblemError(
                f"path following needs at least options.min_speed_mps = {opts.min_speed_mps * 3.6:.1f} km/h "
                f"(the spatial model is singular at standstill); got {v * 3.6:.2f} km/h",
                (name,),
            )
    hw = problem.route.half_width_m
    narrow = np.flatnonzero(~np.isnan(hw) & (hw <= opts.vehicle_half_width_m + _TRACK_MARGIN_M))
    if narrow.size:
        i = int(narrow[0])
        raise ProblemError(
            f"a half-width of {hw[i]:g} m leaves no room for a vehicle of half-width "
            f"{opts.vehicle_half_width_m:g} m (options.vehicle_half_width_m) and a {_TRACK_MARGIN_M:g} m margin",
            ("route", "segments", i, "half_width_m"),
        )


def _settings(problem: PlanningProblem, opts: PathFollowingOptions, params: BicycleParams) -> OcpSettings:
    veh, pref = problem.vehicle, problem.preferences
    m = veh.powertrain.motor
    v_top = float(np.max(problem.route.effective_speed_limit_mps))
    omega_top = float(veh.powertrain.omega_radps(np.array([v_top]))[0])
    t_max, t_min = veh.powertrain.torque_limits_nm(np.array([omega_top]))
    hw = problem.route.half_width_m
    finite = hw[~np.isnan(hw)]
    lateral_scale = opts.lateral_scale_m or (float(finite.min()) if finite.size else 2.0)
    a_max = min(opts.max_long_accel_mps2, pref.max_accel_mps2) - _ACCEL_MARGIN_MPS2
    a_min = min(opts.max_long_accel_mps2, pref.max_decel_mps2) - _ACCEL_MARGIN_MPS2
    return OcpSettings(
        nodes=opts.horizon_nodes,
        ds_m=opts.horizon_m / opts.horizon_nodes,
        q_d=opts.q_d,
        q_v=opts.q_v,
        q_steer_rate=opts.q_steer_rate,
        q_torque_rate=opts.q_torque_rate,
        q_ax=opts.q_ax,
        q_e=opts.q_e,
        lateral_scale_m=lateral_scale,
        speed_error_scale_mps=opts.speed_error_scale_mps,
        max_steer_rad=opts.max_steer_rad,
        max_steer_rate_radps=opts.max_steer_rate_radps,
        max_torque_rate_nmps=opts.max_torque_rate_nmps,
        # Constant boxes at the top speed, where the power limit is tightest (conservative below).
        min_torque_nm=float(t_min[0]),
        max_torque_nm=float(min(t_max[0], m.count * m.max_torque_nm)),
        min_speed_mps=opts.min_speed_mps,
        max_long_accel_mps2=a_max,
        max_long_decel_mps2=a_min,
        max_lateral_accel_mps2=opts.max_lateral_accel_mps2,
        auxiliary_power_w=veh.battery.auxiliary_power_w,
        terminal_kinetic_credit=opts.terminal_kinetic_credit,
        slack_weight_quadratic=opts.slack_weight_quadratic,
        slack_weight_linear=opts.slack_weight_linear,
        solver=opts.solver,
        qp_solver=opts.qp_solver,
        sqp_iterations=opts.sqp_iterations,
        hessian=opts.hessian,
        codegen=opts.codegen,
        rti_input_damping=opts.rti_input_damping,
        max_iterations=opts.max_iterations,
    )


def _steady_torque_nm(params: BicycleParams, speed_mps: float) -> float:
    """Torque (N m) that holds ``speed_mps`` on a straight: rolling plus drag over C_E."""
    v = speed_mps
    f = params.rolling_force_n + params.drag_linear_n_per_mps * v + params.drag_quadratic_n_per_mps2 * v**2
    return f / params.motor_speed_per_wheel_speed_1pm


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | PathFollowingOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Drive ``problem.route`` in closed loop with the spatial economic MPC; see the module docstring.

    Raises :class:`ProblemError` for a vehicle without chassis, a route with stops or boundary
    speeds below ``min_speed_mps``; :class:`PlannerError` when CasADi fails.
    """
    t_start = time.perf_counter()
    opts = parse_options(PathFollowingOptions, options, f"{NAME} ({MODE})")
    _check_problem(problem, opts)
    veh, route = problem.vehicle, problem.route
    v_top = float(np.max(route.effective_speed_limit_mps))
    coeffs, fit_rmse_w = fit_loss_polynomial(veh, 1.1 * v_top)
    params = BicycleParams.from_vehicle(veh, coeffs, front_torque_share=opts.front_torque_share)
    settings = _settings(problem, opts, params)
    ocp = PathOcp(params, settings)
    # Compiling happens once per machine and stage function (cached); it is reported, not timed as a step.
    codegen_extras: dict[str, Any] = {
        "stage_function": "compiled C" if ocp.codegen is not None else "CasADi virtual machine",
        "compile_time_s": ocp.codegen.compile_s if ocp.codegen is not None else 0.0,
    }
    plant = spatial_plant(params, opts.plant_substeps)
    look = _lookup(problem, opts)
    n, ds = settings.nodes, settings.ds_m
    length = route.length_m
    s_nodes = np.concatenate([np.arange(0.0, length - 1e-9, ds), [length]])
    if s_nodes.size >= 2 and s_nodes[-1] - s_nodes[-2] < 1e-6:
        s_nodes = np.delete(s_nodes, -2)
    steps = s_nodes.size - 1

    xi = np.array([0.0, 0.0, problem.v0, 0.0, 0.0, 0.0, _steady_torque_nm(params, problem.v0)])
    states = np.empty((steps + 1, xi.size))
    inputs = np.zeros((steps, 2))
    quad = np.zeros((steps + 1, len(PLANT_QUADRATURES)))
    states[0] = xi
    step_ms: list[float] = []
    step_cpu_ms: list[float] = []
    failures = 0
    iterations = 0
    max_slack = np.zeros(3)
    breaks = route.breaks_m
    a_dec = settings.max_long_decel_mps2

    def reference(s_h: FloatArray) -> tuple[FloatArray, FloatArray]:
        seg = look.segment(s_h)
        cap = look.v_cap_mps[seg].copy()
        prev = look.segment(np.maximum(s_h - 1e-6, 0.0))
        cap = np.minimum(cap, look.v_cap_mps[prev])  # at a boundary both limits apply
        # Eq. (10), and a braking envelope into the final speed at the route end.
        to_go = np.maximum(length - s_h, 0.0)
        v_ref = np.minimum(look.v_ref_mps[seg], np.sqrt(problem.vf**2 + 2 * a_dec * to_go))
        return v_ref, cap - _SPEED_CAP_MARGIN_MPS

    # One untimed solve at the initial state: CasADi allocates its workspace on the first call,
    # which would otherwise count as the slowest step. The warm start is reset afterwards.
    t_setup = time.perf_counter()
    s_h0 = np.asarray(ds * np.arange(n + 1), dtype=float)
    v_ref0, v_cap0 = reference(s_h0)
    hw0 = look.half_width_m[look.segment(0.5 * (s_h0[:-1] + s_h0[1:]))]
    d_bound0 = np.minimum(hw0 - opts.vehicle_half_width_m - _TRACK_MARGIN_M, 1e3)
    ocp.solve(xi, look.mean_curvature(s_h0[:-1], s_h0[1:]), v_ref0, v_cap0, d_bound0)
    ocp.initial_guess(xi)
    setup_ms = (time.perf_counter() - t_setup) * 1e3

    for k in range(steps):
        if cancel is not None and cancel():
            return Plan(
                planner=NAME,
                status=Status.CANCELLED,
                evaluation=None,
                solver=SolverStats(f"mpc-path-following/{opts.solver}", (time.perf_counter() - t_start) * 1e3,
                                   iterations, {"steps_done": k}),
                detail=f"cancelled at s_m={s_nodes[k]:.1f} of {length:.1f}",
            )
        s0 = s_nodes[k]
        s_h = s0 + ds * np.arange(n + 1)
        kappa_h = look.mean_curvature(s_h[:-1], s_h[1:])
        v_ref, v_cap = reference(s_h)
        hw = look.half_width_m[look.segment(0.5 * (s_h[:-1] + s_h[1:]))]
        d_bound = np.minimum(hw - opts.vehicle_half_width_m - _TRACK_MARGIN_M, 1e3)
        sol = ocp.solve(xi, kappa_h, v_ref, v_cap, d_bound)
        step_ms.append(sol.solve_time_ms)
        step_cpu_ms.append(sol.cpu_time_ms)
        iterations += sol.iterations
        if not sol.success:
            failures += 1
        max_slack = np.maximum(max_slack, sol.slack.max(axis=0))
        u = sol.u[0] if np.all(np.isfinite(sol.u[0])) else np.zeros(2)
        inputs[k] = u
        # Integrate the plant over [s_k, s_k+1], split at every change of curvature.
        s_a, s_b = s0, s_nodes[k + 1]
        cuts = breaks[(breaks > s_a + 1e-9) & (breaks < s_b - 1e-9)]
        q = np.zeros(len(PLANT_QUADRATURES))
        for a, b in zip(np.concatenate([[s_a], cuts]), np.concatenate([cuts, [s_b]]), strict=True):
            kap = float(route.curvature_1pm[route.segment_at(0.5 * (a + b))])
            x_next, dq = plant(xi, u, kap, b - a)
            xi = np.asarray(x_next, dtype=float).ravel()
            q += np.asarray(dq, dtype=float).ravel()
        if not np.all(np.isfinite(xi)) or xi[2] <= 0:
            return _failed(opts, t_start, iterations, k, s_b, "the plant left the model's range (speed <= 0 or NaN)")
        states[k + 1] = xi
        quad[k + 1] = quad[k] + q
        if progress is not None:
            progress((k + 1) / steps)
    solve_ms = (time.perf_counter() - t_start) * 1e3
    # Eq. (10) on the nodes, for plots and for how closely the lap tracked it.
    v_ref_nodes, _ = reference(s_nodes)
    codegen_extras["reference_speed_mps"] = v_ref_nodes.tolist()
    codegen_extras["mad_speed_error_kmh"] = float(3.6 * np.mean(np.abs(states[:, 2] - v_ref_nodes)))
    return _result(problem, opts, params, s_nodes, states, inputs, quad, step_ms, step_cpu_ms, failures,
                   iterations, max_slack, fit_rmse_w, solve_ms, setup_ms, codegen_extras)


def _failed(opts: PathFollowingOptions, t_start: float, iterations: int, k: int, s_m: float, why: str) -> Plan:
    return Plan(
        planner=NAME,
        status=Status.NUMERICAL_ERROR,
        evaluation=None,
        solver=SolverStats(f"mpc-path-following/{opts.solver}", (time.perf_counter() - t_start) * 1e3, iterations,
                           {"steps_done": k}),
        detail=f"at s_m={s_m:.1f}: {why}",
    )


def _result(
    problem: PlanningProblem,
    opts: PathFollowingOptions,
    params: BicycleParams,
    s_nodes: FloatArray,
    states: FloatArray,
    inputs: FloatArray,
    quad: FloatArray,
    step_ms: list[float],
    step_cpu_ms: list[float],
    failures: int,
    iterations: int,
    max_slack: FloatArray,
    fit_rmse_w: float,
    solve_ms: float,
    setup_ms: float,
    codegen_extras: Mapping[str, Any],
) -> Plan:
    veh, route, pref = problem.vehicle, problem.route, problem.preferences
    v_x = states[:, 2]
    # The controller tracks the final speed; it does not hit it exactly (see the docs), so the
    # evaluation checks the executed one and a warning reports the difference.
    ev = evaluate(
        veh, route, s_nodes, v_x,
        initial_speed_mps=problem.v0, final_speed_mps=float(v_x[-1]),
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )
    warnings: list[str] = []
    if abs(v_x[-1] - problem.vf) > 0.5 / 3.6:
        warnings.append(
            f"final speed {v_x[-1] * 3.6:.2f} km/h differs from the requested {problem.vf * 3.6:.2f} km/h "
            "(path following tracks the final speed, it does not constrain it)"
        )
    seg = route.segment_at(s_nodes)
    kappa_nodes = route.curvature_1pm[seg]
    a_y = np.empty(s_nodes.size)
    for i in range(s_nodes.size):
        a_y[i] = float(power_terms(params, states[i], float(kappa_nodes[i])).accel_y)
    hw = route.half_width_m[seg]
    edge_margin = np.where(np.isnan(hw), np.inf, hw - np.abs(states[:, 0]) - opts.vehicle_half_width_m)
    inside = bool(np.all(edge_margin >= -1e-6))
    q = quad[-1]
    names = list(PLANT_QUADRATURES)
    inertial_j = kinetic_energy_j(params, states[-1]) - kinetic_energy_j(params, states[0])
    by_source_j = {
        "inertial": inertial_j,
        "longitudinal_slip": float(q[names.index("longitudinal_slip_j")]),
        "lateral_slip": float(q[names.index("lateral_slip_j")]),
        "rolling": float(q[names.index("rolling_j")]),
        "drag": float(q[names.index("drag_j")]),
    }
    time_s = quad[:, names.index("time_s")]
    mechanical_j = float(q[names.index("mechanical_j")])
    loss_j = float(q[names.index("electric_loss_j")])
    aux_j = veh.battery.auxiliary_power_w * float(time_s[-1])
    steps_arr = np.asarray(step_ms)
    mean_ms = float(steps_arr.mean()) if steps_arr.size else 0.0
    extras: dict[str, Any] = {
        "mode": MODE,
        "s_m": s_nodes.tolist(),
        "lateral_offset_m": states[:, 0].tolist(),
        "heading_error_rad": states[:, 1].tolist(),
        "longitudinal_speed_mps": v_x.tolist(),
        "lateral_speed_mps": states[:, 3].tolist(),
        "yaw_rate_radps": states[:, 4].tolist(),
        "steering_rad": states[:, 5].tolist(),
        "model_torque_nm": states[:, 6].tolist(),
        "lateral_accel_mps2": a_y.tolist(),
        # Inputs hold over each interval; on nodes, node k carries interval k (the last repeats).
        "steering_rate_radps": np.concatenate([inputs[:, 0], inputs[-1:, 0]]).tolist(),
        "torque_rate_nmps": np.concatenate([inputs[:, 1], inputs[-1:, 1]]).tolist(),
        "model_time_s": time_s.tolist(),
        "mad_lateral_offset_m": float(np.mean(np.abs(states[:, 0]))),
        "max_abs_lateral_offset_m": float(np.max(np.abs(states[:, 0]))),
        "min_edge_margin_m": float(np.min(edge_margin)),
        "max_abs_lateral_accel_mps2": float(np.max(np.abs(a_y))),
        "mean_speed_kmh": float(3.6 * (s_nodes[-1] - s_nodes[0]) / time_s[-1]),
        "energy_by_source_kwh": {k: v / J_PER_KWH for k, v in by_source_j.items()},
        "energy_by_source_cumulative_kwh": {
            "longitudinal_slip": (quad[:, names.index("longitudinal_slip_j")] / J_PER_KWH).tolist(),
            "lateral_slip": (quad[:, names.index("lateral_slip_j")] / J_PER_KWH).tolist(),
            "rolling": (quad[:, names.index("rolling_j")] / J_PER_KWH).tolist(),
            "drag": (quad[:, names.index("drag_j")] / J_PER_KWH).tolist(),
        },
        "mechanical_energy_kwh": mechanical_j / J_PER_KWH,
        "electric_loss_kwh": loss_j / J_PER_KWH,
        "auxiliary_energy_kwh": aux_j / J_PER_KWH,
        "model_battery_energy_kwh": (mechanical_j + loss_j + aux_j) / J_PER_KWH,
        "step_time_ms_mean": mean_ms,
        "step_time_ms_max": float(steps_arr.max()) if steps_arr.size else 0.0,
        "step_cpu_ms_mean": float(np.mean(step_cpu_ms)) if step_cpu_ms else 0.0,
        "step_cpu_ms_max": float(np.max(step_cpu_ms)) if step_cpu_ms else 0.0,
        "setup_time_ms": setup_ms,
        "steps": int(steps_arr.size),
        "failed_steps": failures,
        "max_slack": {"long_accel_mps2": float(max_slack[0]), "lateral_accel_mps2": float(max_slack[1]),
                      "track_m": float(max_slack[2])},
        "loss_fit_rmse_w": fit_rmse_w,
        "qp_solver": opts.qp_solver if opts.solver == "sqp_rti" else None,
        **codegen_extras,
    }
    if failures:
        warnings.append(f"{failures} of {steps_arr.size} MPC steps did not converge; their first input was used")
    if not inside:
        status = Status.INFEASIBLE
        detail = f"the vehicle left the track (edge margin {float(np.min(edge_margin)):.3f} m)"
    elif ev.violations:
        status = Status.INFEASIBLE
        detail = "; ".join(v.describe() for v in ev.violations)
    else:
        status = Status.FEASIBLE
        detail = "closed-loop MPC: feasible, not proven optimal"
    return Plan(
        planner=NAME,
        status=status,
        evaluation=ev,
        solver=SolverStats(f"mpc-path-following/{opts.solver}", solve_ms, iterations, extras),
        baseline=baseline(problem),
        warnings=tuple(warnings),
        detail=detail,
    )
