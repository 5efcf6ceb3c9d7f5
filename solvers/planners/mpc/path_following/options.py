"""Options of MPC mode ``path_following`` (Rocha et al.), described once (SI units; ``q_*`` are the
paper's tilde weights, scaled as in its Sec. III-B)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from solvers.planners.mpc.path_following.ocp import SolverName
from solvers.planners.options import option

__all__ = ["PathFollowingOptions"]


@dataclass(frozen=True, slots=True)
class PathFollowingOptions:
    """Options of MPC mode ``path_following``: spatial economic MPC on a bicycle model (SI units)."""

    horizon_m: float = option(50.0, "Look-ahead distance S_f (Sec. IV).", unit="m", gt=0)
    horizon_nodes: int = option(50, "Shooting intervals N; the control step is horizon_m / horizon_nodes.",
                                ge=2, le=400)
    q_d: float = option(10.0, "Weight on the lateral offset, scaled by 1 / d_max^2 (Table I).", ge=0)
    q_v: float = option(1.0, "Weight on v_x - v_ref, scaled by 1 / speed_error_scale_mps^2.", gt=0)
    q_steer_rate: float = option(0.1, "Weight on the steering rate, scaled by 1 / max_steer_rate_radps^2.", ge=0)
    q_torque_rate: float = option(0.05, "Weight on the torque rate, scaled by 1 / max_torque_rate_nmps^2.", ge=0)
    q_ax: float = option(1.0, "Weight on the longitudinal acceleration, scaled by 1 / a_x,max^2.", ge=0)
    q_e: float = option(10.0, "Economic weight on battery energy, scaled by 1 / (v_ref C_E T_max).", ge=0)
    max_lateral_accel_mps2: float = option(3.0, "a_y,max: soft limit and the reference speed of eq. (10).",
                                           unit="m/s^2", gt=0)
    max_long_accel_mps2: float = option(3.0, "Soft bound on |a_x|, lowered to the comfort limits when those are "
                                             "tighter.", unit="m/s^2", gt=0)
    speed_error_scale_mps: float = option(5.0, "(v_x - v_ref)_max of Sec. III-B.", unit="m/s", gt=0)
    lateral_scale_m: float | None = option(None, "d_max of Sec. III-B; null = the route's smallest half-width "
                                                 "(2 m where none).", unit="m", gt=0)
    vehicle_half_width_m: float = option(0.95, "Half the vehicle's width: the centre of gravity keeps this far "
                                               "inside the edge.", unit="m", ge=0)
    max_steer_rad: float = option(0.5, "Road-wheel steering limit.", unit="rad", gt=0)
    max_steer_rate_radps: float = option(0.5, "Steering-rate limit.", unit="rad/s", gt=0)
    max_torque_rate_nmps: float = option(4000.0, "Rate limit of the total machine torque.", unit="N m/s", gt=0)
    min_speed_mps: float = option(5.0, "Lowest speed the controller may plan (the spatial model is singular at 0).",
                                  unit="m/s", gt=0)
    terminal_kinetic_credit: float = option(1.0, "c in the terminal cost -q_e c K(xi_N): the value of a joule of "
                                                 "kinetic energy left at the horizon end relative to a joule from "
                                                 "the battery.", ge=0)
    slack_weight_quadratic: float = option(1e3, "Quadratic penalty on the slacks of the softened constraints.", ge=0)
    slack_weight_linear: float = option(1e2, "Linear (exact) penalty on the slacks.", ge=0)
    solver: SolverName = option("sqp_rti", "sqp_rti (one SQP iteration per step), ipopt or fatrop (solved to "
                                           "convergence every step).", choices=("sqp_rti", "ipopt", "fatrop"))
    qp_solver: Literal["qrqp", "hpipm"] = option("hpipm", "QP solver of sqp_rti (HPIPM gets the stage structure).",
                                                 choices=("qrqp", "hpipm"))
    hessian: Literal["exact", "cost"] = option("exact", "Hessian of sqp_rti: of the Lagrangian, or of the cost only "
                                                        "(Gauss-Newton like; kept for comparison).",
                                               choices=("exact", "cost"))
    codegen: Literal["auto", "off"] = option("auto", "auto: compile the RTI's stage function to C with the "
                                                     "machine's C compiler (cached), CasADi's virtual machine if "
                                                     "there is none; off: never.", choices=("auto", "off"))
    rti_input_damping: float = option(1.0, "Levenberg-Marquardt weight on the sqp_rti input steps in scaled units; "
                                           "damps the step, not the solution it converges to.", ge=0)
    sqp_iterations: int = option(1, "SQP iterations per step for sqp_rti (1: real-time iteration).", ge=1, le=100)
    max_iterations: int = option(100, "Iteration limit of ipopt/fatrop per step.", ge=1, le=10_000)
    model_rk4_steps: int | None = option(None, "Explicit RK4 steps per shooting interval of the MPC's model; null: "
                                               "enough for the route's slowest reference speed (the lateral "
                                               "dynamics are stiffer in space as 1/v^2; docs/path_following.md).",
                                         ge=1, le=20)
    plant: Literal["high_fidelity", "model"] = option("high_fidelity", "The closed loop's plant: high_fidelity "
                                                      "(double track, magic-formula tyres, load transfer, actuator "
                                                      "lags) or model (the controller's own single-track model).",
                                                      choices=("high_fidelity", "model"))
    plant_substeps: int = option(10, "RK4 sub-steps of the plant per control interval.", ge=1, le=100)
    front_torque_share: float = option(0.5, "Share of the torque on the front axle (4 equal motors: 0.5).",
                                       ge=0, le=1)
