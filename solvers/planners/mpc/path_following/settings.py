"""What path following needs of a request (a chassis, no stops, moving ends, room on the road,
comfort limits above the planning margin), and the OCP settings made from it."""

from __future__ import annotations

import math

import numpy as np

from solvers.errors import ProblemError
from solvers.planners.mpc.path_following.horizon import TRACK_MARGIN_M
from solvers.planners.mpc.path_following.ocp import OcpSettings
from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.problem import PlanningProblem
from solvers.vehicle import GRAVITY_MPS2, ElectricPowertrain

__all__ = ["ACCEL_MARGIN_MPS2", "check_problem", "model_rk4_steps", "ocp_settings"]

# The longitudinal acceleration is constrained at the nodes; the evaluation model checks interval
# means (which a curvature step can lift), so the MPC plans this far inside the comfort limits.
ACCEL_MARGIN_MPS2 = 0.1


def check_problem(problem: PlanningProblem, opts: PathFollowingOptions) -> None:
    """Refuse what the spatial model cannot drive, naming the field."""
    if not isinstance(problem.vehicle.powertrain, ElectricPowertrain):
        raise ProblemError(
            f"path following models electric machines (torque and speed at each wheel, the loss polynomial of "
            f"Rocha et al. eq. 3) and needs an electric powertrain; this vehicle has a "
            f"{type(problem.vehicle.powertrain).__name__}",
            ("vehicle", "powertrain"),
        )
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
    for name, v in (("initial_speed_mps", problem.v0), ("final_speed_mps", problem.vf)):
        if v < opts.min_speed_mps:
            raise ProblemError(
                f"path following needs at least options.min_speed_mps = {opts.min_speed_mps:g} m/s "
                f"({opts.min_speed_mps * 3.6:.1f} km/h; the spatial model is singular at standstill); got "
                f"{v:.3g} m/s",
                (name,),
            )
    pref = problem.preferences
    for name, v in (("max_accel_mps2", pref.max_accel_mps2), ("max_decel_mps2", pref.max_decel_mps2)):
        if v <= ACCEL_MARGIN_MPS2:
            raise ProblemError(
                f"path following plans the longitudinal acceleration {ACCEL_MARGIN_MPS2:g} m/s^2 inside the "
                f"comfort limit, so it needs more than that; got {v:g} m/s^2",
                ("preferences", name),
            )
    hw = problem.route.half_width_m
    narrow = np.flatnonzero(~np.isnan(hw) & (hw <= opts.vehicle_half_width_m + TRACK_MARGIN_M))
    if narrow.size:
        i = int(narrow[0])
        raise ProblemError(
            f"a half-width of {hw[i]:g} m leaves no room for a vehicle of half-width "
            f"{opts.vehicle_half_width_m:g} m (options.vehicle_half_width_m) and a {TRACK_MARGIN_M:g} m margin",
            ("route", "segments", i, "half_width_m"),
        )


def ocp_settings(problem: PlanningProblem, opts: PathFollowingOptions) -> OcpSettings:
    """The OCP's structure and weights: torque boxes at the route's top speed, where the power limit
    is tightest (conservative below), comfort limits less the planning margin."""
    veh, pref = problem.vehicle, problem.preferences
    pt, battery = veh.electric("path following")
    m = pt.motor
    v_top = float(np.max(problem.route.effective_speed_limit_mps))
    omega_top = float(pt.omega_radps(np.array([v_top]))[0])
    t_max, t_min = pt.torque_limits_nm(np.array([omega_top]))
    hw = problem.route.half_width_m
    finite = hw[~np.isnan(hw)]
    return OcpSettings(
        nodes=opts.horizon_nodes, ds_m=opts.horizon_m / opts.horizon_nodes,
        q_d=opts.q_d, q_v=opts.q_v, q_steer_rate=opts.q_steer_rate, q_torque_rate=opts.q_torque_rate,
        q_ax=opts.q_ax, q_e=opts.q_e,
        lateral_scale_m=opts.lateral_scale_m or (float(finite.min()) if finite.size else 2.0),
        speed_error_scale_mps=opts.speed_error_scale_mps,
        max_steer_rad=opts.max_steer_rad, max_steer_rate_radps=opts.max_steer_rate_radps,
        max_torque_rate_nmps=opts.max_torque_rate_nmps,
        min_torque_nm=float(t_min[0]), max_torque_nm=float(min(t_max[0], m.count * m.max_torque_nm)),
        min_speed_mps=opts.min_speed_mps,
        max_long_accel_mps2=min(opts.max_long_accel_mps2, pref.max_accel_mps2) - ACCEL_MARGIN_MPS2,
        max_long_decel_mps2=min(opts.max_long_accel_mps2, pref.max_decel_mps2) - ACCEL_MARGIN_MPS2,
        max_lateral_accel_mps2=opts.max_lateral_accel_mps2,
        auxiliary_power_w=battery.auxiliary_power_w,
        terminal_kinetic_credit=opts.terminal_kinetic_credit,
        slack_weight_quadratic=opts.slack_weight_quadratic, slack_weight_linear=opts.slack_weight_linear,
        solver=opts.solver, qp_solver=opts.qp_solver, sqp_iterations=opts.sqp_iterations, hessian=opts.hessian,
        codegen=opts.codegen, rti_input_damping=opts.rti_input_damping, max_iterations=opts.max_iterations,
        rk4_steps=opts.model_rk4_steps or model_rk4_steps(problem, opts),
    )


# Largest |h lambda| of one explicit RK4 step of the model: RK4 is stable to 2.8 on the real axis
# and accurate well inside it.
_RK4_STEP_STIFFNESS = 1.4


def model_rk4_steps(problem: PlanningProblem, opts: PathFollowingOptions) -> int:
    """RK4 steps per interval for the route's slowest planned speed.

    The single-track model's lateral and yaw modes decay at about ``c_y g / v`` per second
    (``c_y`` the cornering stiffness per load), i.e. ``c_y g / v^2`` per metre in the spatial
    form: 1.9 /m at 9.5 m/s but 3.7 /m at 6.7 m/s (a 15 m corner at 3 m/s^2). One RK4 step per
    metre there is unstable (|h lambda| > 2.8): the closed loop on the circuit track lost the 25 m
    corner with QPs still converging (docs/path_following.md). Steps are chosen so that
    ``h c_y g / v_low^2 <= 1.4`` with ``v_low`` the lowest of eq. (10) and the boundary speeds
    (not below ``min_speed_mps``)."""
    ch = problem.vehicle.chassis
    assert ch is not None
    route = problem.route
    kappa = np.abs(route.curvature_1pm)
    corner = np.sqrt(opts.max_lateral_accel_mps2 / np.maximum(kappa, 1e-12))
    v_low = max(min(float(np.min(np.minimum(corner, route.effective_speed_limit_mps))), problem.v0, problem.vf),
                opts.min_speed_mps)
    stiffness_per_m = ch.cornering_stiffness_per_load * GRAVITY_MPS2 / v_low**2
    ds = opts.horizon_m / opts.horizon_nodes
    return max(1, min(20, math.ceil(ds * stiffness_per_m / _RK4_STEP_STIFFNESS)))
