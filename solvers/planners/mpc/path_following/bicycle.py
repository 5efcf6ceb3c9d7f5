"""Curvilinear single-track (bicycle) model of Rocha et al., eq. (1)-(3) and (7)-(8), in CasADi.

States (time domain, eq. 4): ``x = [s, d, dpsi, v_x, v_y, r, delta, T]`` (m, m, rad, m/s, m/s,
rad/s, rad, N m); inputs (eq. 5): ``u = [delta_dot, T_dot]`` (rad/s, N m/s). ``T`` is the total
machine torque of all motors; it is split between the axles by ``front_torque_share``.
The spatial reformulation (eq. 7-8) drops ``s``: ``xi = [d, dpsi, v_x, v_y, r, delta, T]`` with
``d xi / ds = f(xi, u, kappa) / s_dot``.

Modelling choices (the paper's, plus what it leaves open):

- Linear tyres: ``F_y,i = C_y,i sigma_y,i`` with ``C_y,i = c_y F_z,i`` (``c_y`` = the chassis'
  ``cornering_stiffness_per_load``, ``F_z,i`` the static axle loads); slip angles
  ``sigma_f = delta - atan((v_y + l_f r) / v_x)``, ``sigma_r = -atan((v_y - l_r r) / v_x)``.
- No wheel dynamics: ``F_x,i = C_T,i T`` with ``C_T,i = share_i G / r_w`` (driveline efficiency is
  left to the evaluation model). Longitudinal slip is static and linear, ``kappa_x,i = F_x,i /
  (c_y F_z,i)`` (the same stiffness per load as laterally, an assumption), so the motors turn at
  ``omega_i = G v_x,i (1 + kappa_x,i) / r_w``. That makes the power balance close exactly:
  ``omega T = dK/dt + P_lat_slip + P_lon_slip + P_rolling + P_drag`` with the chassis kinetic energy
  ``K = m (v_x^2 + v_y^2) / 2 + I_z r^2 / 2`` (:func:`power_terms`).
- Dissipative force ``F_d = f0 + f1 v_x + f2 v_x^2`` from the vehicle's road load (``f0`` is the
  rolling resistance ``c_rr m g``, the rest aerodynamic drag), acting along the body x axis.
- Electric loss (eq. 3): per motor ``sum p[n][m] omega^n T^m`` (6 x 3 coefficients, with
  ``p42 = p51 = p52 = 0``), fitted by least squares to the vehicle's own loss model
  (:func:`fit_loss_polynomial`), evaluated at each axle's motor speed.

All functions take and return CasADi expressions (SX or MX) or numbers, so the same equations
build the OCP, the plant and the tests.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = [
    "N_SPATIAL_STATES",
    "PLANT_QUADRATURES",
    "BicycleParams",
    "PowerTerms",
    "fit_loss_polynomial",
    "kinetic_energy_j",
    "power_terms",
    "rk4_spatial",
    "spatial_dynamics",
    "spatial_plant",
    "static_axle_loads_n",
    "time_dynamics",
]

FloatArray = npt.NDArray[np.float64]
N_SPATIAL_STATES = 7  # d, dpsi, v_x, v_y, r, delta, T
# Terms kept in the fitted loss polynomial (eq. 3): p42 = p51 = p52 = 0.
_LOSS_TERMS = tuple((n, m) for n in range(6) for m in range(3) if (n, m) not in ((4, 2), (5, 1), (5, 2)))


@dataclass(frozen=True, slots=True)
class BicycleParams:
    """Parameters of the single-track model (SI units; see the module docstring)."""

    mass_kg: float
    yaw_inertia_kgm2: float
    cg_to_front_m: float
    cg_to_rear_m: float
    cornering_stiffness_front_n_per_rad: float
    cornering_stiffness_rear_n_per_rad: float
    front_torque_share: float
    motor_speed_per_wheel_speed_1pm: float  # C_E = G / r_w (rad/s per m/s)
    rolling_force_n: float
    drag_linear_n_per_mps: float
    drag_quadratic_n_per_mps2: float
    motor_count: int
    loss_coefficients: tuple[tuple[float, float, float], ...]  # 6 x 3, per motor, W

    @classmethod
    def from_vehicle(
        cls,
        vehicle: Vehicle,
        loss_coefficients: FloatArray,
        *,
        front_torque_share: float = 0.5,
    ) -> BicycleParams:
        """Build from a :class:`Vehicle` with a ``chassis`` block and fitted loss coefficients (6 x 3, W)."""
        ch = vehicle.chassis
        if ch is None:
            raise ProblemError(
                "path following needs the vehicle's chassis block (cg_to_front_axle_m, cg_to_rear_axle_m, "
                "yaw_inertia_kgm2, cornering_stiffness_per_load)",
                ("vehicle", "chassis"),
            )
        if not (0.0 <= front_torque_share <= 1.0):
            raise ProblemError(f"must be in [0, 1]; got {front_torque_share!r}", ("options", "front_torque_share"))
        lf, lr = ch.cg_to_front_axle_m, ch.cg_to_rear_axle_m
        weight_n = vehicle.mass_kg * GRAVITY_MPS2
        fz_f, fz_r = weight_n * lr / (lf + lr), weight_n * lf / (lf + lr)
        pt, _ = vehicle.electric("path following")
        d = pt.driveline
        c = np.asarray(loss_coefficients, dtype=float)
        if c.shape != (6, 3):
            raise ValueError(f"loss_coefficients must be 6 x 3; got {c.shape}")
        return cls(
            mass_kg=vehicle.mass_kg,
            yaw_inertia_kgm2=ch.yaw_inertia_kgm2,
            cg_to_front_m=lf,
            cg_to_rear_m=lr,
            cornering_stiffness_front_n_per_rad=ch.cornering_stiffness_per_load * fz_f,
            cornering_stiffness_rear_n_per_rad=ch.cornering_stiffness_per_load * fz_r,
            front_torque_share=front_torque_share,
            motor_speed_per_wheel_speed_1pm=d.gear_ratio / d.wheel_radius_m,
            rolling_force_n=vehicle.road_load.f0_n,
            drag_linear_n_per_mps=vehicle.road_load.f1_n_per_mps,
            drag_quadratic_n_per_mps2=vehicle.road_load.f2_n_per_mps2,
            motor_count=pt.motor.count,
            loss_coefficients=tuple((float(r[0]), float(r[1]), float(r[2])) for r in c),
        )


def fit_loss_polynomial(vehicle: Vehicle, max_speed_mps: float) -> tuple[FloatArray, float]:
    """Least-squares fit of eq. (3) to the vehicle's per-motor loss model over its envelope.

    The envelope is sampled from 0 to ``max_speed_mps`` (m/s of vehicle speed) and from the regen
    to the traction torque limit at each speed. Returns the 6 x 3 coefficients (W, per motor;
    ``p42 = p51 = p52 = 0``) and the fit's RMS error (W). Scaled variables keep the normal equations
    well conditioned.
    """
    pt, _ = vehicle.electric("path following")
    m = pt.motor
    omega_max = float(pt.omega_radps(np.array([max_speed_mps]))[0])
    omega = np.linspace(0.0, omega_max, 61)
    w = np.maximum(omega, 1e-9)
    t_hi = np.minimum(m.max_torque_nm, m.max_power_w / w)
    t_lo = -np.minimum(m.max_regen_torque_nm, m.max_regen_power_w / w)
    frac = np.linspace(0.0, 1.0, 31)[:, None]
    torque = (t_lo + frac * (t_hi - t_lo)).ravel()
    om = np.broadcast_to(omega, (frac.size, omega.size)).ravel()
    loss = m.loss.loss_w(om, torque)
    w_scale, t_scale = max(omega_max, 1.0), max(m.max_torque_nm, 1.0)
    a = np.stack([(om / w_scale) ** n * (torque / t_scale) ** k for n, k in _LOSS_TERMS], axis=1)
    sol, *_ = np.linalg.lstsq(a, loss, rcond=None)
    coeffs = np.zeros((6, 3))
    for (n, k), value in zip(_LOSS_TERMS, sol, strict=True):
        coeffs[n, k] = value / (w_scale**n * t_scale**k)
    rmse = float(np.sqrt(np.mean((a @ sol - loss) ** 2)))
    return coeffs, rmse


def _loss_poly(p: BicycleParams, omega: ca.SX, torque: ca.SX) -> ca.SX:
    """Per-motor loss (W) of eq. (3) at ``omega`` (rad/s) and per-motor ``torque`` (N m), Horner form."""
    total = ca.SX(0) if isinstance(omega, ca.SX) else 0.0
    for k in range(3):
        acc = ca.SX(0) if isinstance(omega, ca.SX) else 0.0
        for n in range(5, -1, -1):
            acc = acc * omega + p.loss_coefficients[n][k]
        total = total + acc * torque**k
    return total


@dataclass(frozen=True)
class PowerTerms:
    """Forces and powers of one state (CasADi expressions or floats; W, N, m/s^2)."""

    s_dot: ca.SX
    accel_x: ca.SX
    accel_y: ca.SX
    force_y_front: ca.SX
    force_y_rear: ca.SX
    mechanical_w: ca.SX
    lateral_slip_w: ca.SX
    longitudinal_slip_w: ca.SX
    rolling_w: ca.SX
    drag_w: ca.SX
    electric_loss_w: ca.SX
    kinetic_energy_j: ca.SX


def power_terms(p: BicycleParams, xi: ca.SX, kappa: ca.SX | float) -> PowerTerms:
    """Forces, accelerations and the power balance at spatial state ``xi`` (7 entries) on curvature ``kappa`` (1/m).

    ``accel_x``/``accel_y`` are the body-frame accelerations ``(sum of forces)/m`` (m/s^2) that the
    paper's acceleration limits constrain.
    """
    d, dpsi, vx, vy, r, delta, torque = (xi[i] for i in range(N_SPATIAL_STATES))
    lf, lr, m = p.cg_to_front_m, p.cg_to_rear_m, p.mass_kg
    share_f = p.front_torque_share
    share_r = 1.0 - share_f
    c_e = p.motor_speed_per_wheel_speed_1pm
    cy_f, cy_r = p.cornering_stiffness_front_n_per_rad, p.cornering_stiffness_rear_n_per_rad
    # Slip angles and wheel-frame speeds.
    vyf, vyr = vy + lf * r, vy - lr * r
    sig_f = delta - ca.atan(vyf / vx)
    sig_r = -ca.atan(vyr / vx)
    speed_f = ca.sqrt(vx**2 + vyf**2)
    speed_r = ca.sqrt(vx**2 + vyr**2)
    vxf_w, vxr_w = speed_f * ca.cos(sig_f), speed_r * ca.cos(sig_r)
    fy_f, fy_r = cy_f * sig_f, cy_r * sig_r
    fx_f, fx_r = share_f * c_e * torque, share_r * c_e * torque
    # Static linear longitudinal slip; the stiffness per load is the lateral one, so C_x,i = C_y,i.
    slip_f, slip_r = fx_f / cy_f, fx_r / cy_r
    f_roll = p.rolling_force_n
    f_aero = p.drag_linear_n_per_mps * vx + p.drag_quadratic_n_per_mps2 * vx**2
    fx_body = ca.cos(delta) * fx_f - ca.sin(delta) * fy_f + fx_r - f_roll - f_aero
    fy_body = ca.cos(delta) * fy_f + ca.sin(delta) * fx_f + fy_r
    s_dot = (vx * ca.cos(dpsi) - vy * ca.sin(dpsi)) / (1 - kappa * d)
    omega_f = c_e * vxf_w * (1 + slip_f)
    omega_r = c_e * vxr_w * (1 + slip_r)
    mech = share_f * torque * omega_f + share_r * torque * omega_r
    t_motor = torque / p.motor_count
    loss = p.motor_count * (share_f * _loss_poly(p, omega_f, t_motor) + share_r * _loss_poly(p, omega_r, t_motor))
    return PowerTerms(
        s_dot=s_dot,
        accel_x=fx_body / m,
        accel_y=fy_body / m,
        force_y_front=fy_f,
        force_y_rear=fy_r,
        mechanical_w=mech,
        lateral_slip_w=fy_f * speed_f * ca.sin(sig_f) + fy_r * speed_r * ca.sin(sig_r),
        longitudinal_slip_w=fx_f * vxf_w * slip_f + fx_r * vxr_w * slip_r,
        rolling_w=f_roll * vx,
        drag_w=f_aero * vx,
        electric_loss_w=loss,
        kinetic_energy_j=0.5 * m * (vx**2 + vy**2) + 0.5 * p.yaw_inertia_kgm2 * r**2,
    )


def _xi_dot(p: BicycleParams, xi: ca.SX, u: ca.SX, kappa: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Time derivative of ``xi`` (eq. 1 without s) and ``s_dot``."""
    _, dpsi, vx, vy, r, delta, torque = (xi[i] for i in range(N_SPATIAL_STATES))
    pw = power_terms(p, xi, kappa)
    lf, lr = p.cg_to_front_m, p.cg_to_rear_m
    share_f = p.front_torque_share
    fx_f = share_f * p.motor_speed_per_wheel_speed_1pm * torque
    d_dot = vx * ca.sin(dpsi) + vy * ca.cos(dpsi)
    dpsi_dot = r - kappa * pw.s_dot
    vx_dot = pw.accel_x + vy * r
    vy_dot = pw.accel_y - vx * r
    r_dot = (lf * (ca.cos(delta) * pw.force_y_front + ca.sin(delta) * fx_f) - lr * pw.force_y_rear) / p.yaw_inertia_kgm2
    return ca.vertcat(d_dot, dpsi_dot, vx_dot, vy_dot, r_dot, u[0], u[1]), pw.s_dot


def time_dynamics(p: BicycleParams, x: ca.SX, u: ca.SX, kappa: ca.SX) -> ca.SX:
    """Eq. (1) with the lifted actuators: ``dx/dt`` for ``x = [s, xi]`` (8 entries), ``u`` (2)."""
    xi_dot, s_dot = _xi_dot(p, x[1:], u, kappa)
    return ca.vertcat(s_dot, xi_dot)


def spatial_dynamics(p: BicycleParams, xi: ca.SX, u: ca.SX, kappa: ca.SX) -> ca.SX:
    """Eq. (8): ``d xi / ds = f(xi, u, kappa) / s_dot`` (per metre of path)."""
    xi_dot, s_dot = _xi_dot(p, xi, u, kappa)
    return xi_dot / s_dot


def rk4_spatial(p: BicycleParams, xi: ca.SX, u: ca.SX, kappa: ca.SX, ds_m: float, steps: int = 1) -> ca.SX:
    """Explicit RK4 of eq. (8) over ``ds_m`` (m) in ``steps`` sub-steps, inputs and curvature held."""
    h = ds_m / steps
    x = xi
    for _ in range(steps):
        k1 = spatial_dynamics(p, x, u, kappa)
        k2 = spatial_dynamics(p, x + h / 2 * k1, u, kappa)
        k3 = spatial_dynamics(p, x + h / 2 * k2, u, kappa)
        k4 = spatial_dynamics(p, x + h * k3, u, kappa)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# Quadratures the plant integrates alongside the state, per metre of path: time and the energy
# of each power term (J).
PLANT_QUADRATURES = (
    "time_s",
    "mechanical_j",
    "lateral_slip_j",
    "longitudinal_slip_j",
    "rolling_j",
    "drag_j",
    "electric_loss_j",
)


@functools.lru_cache(maxsize=8)
def spatial_plant(p: BicycleParams, steps: int) -> ca.Function:
    """The plant: ``F(xi, u, kappa, ds) -> (xi_next, quadratures)`` over ``ds`` (m) in ``steps`` RK4 sub-steps.

    Quadratures (:data:`PLANT_QUADRATURES`) integrate ``1 / s_dot`` and each power term over
    ``s_dot`` with the same RK4 scheme, so time and energies are consistent with the state.
    Kept per vehicle and sub-steps (an immutable CasADi function): building it symbolically took
    0.5 s CPU of every request (issue 14, docs/mpc.md).
    """
    xi = ca.SX.sym("xi", N_SPATIAL_STATES)
    u = ca.SX.sym("u", 2)
    kappa = ca.SX.sym("kappa")
    ds = ca.SX.sym("ds")

    def rhs(z: ca.SX) -> ca.SX:
        x = z[:N_SPATIAL_STATES]
        xi_dot, s_dot = _xi_dot(p, x, u, kappa)
        pw = power_terms(p, x, kappa)
        q = ca.vertcat(
            1.0, pw.mechanical_w, pw.lateral_slip_w, pw.longitudinal_slip_w, pw.rolling_w, pw.drag_w, pw.electric_loss_w
        )
        return ca.vertcat(xi_dot, q) / s_dot

    h = ds / steps
    z = ca.vertcat(xi, ca.SX.zeros(len(PLANT_QUADRATURES)))
    for _ in range(steps):
        k1 = rhs(z)
        k2 = rhs(z + h / 2 * k1)
        k3 = rhs(z + h / 2 * k2)
        k4 = rhs(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("plant", [xi, u, kappa, ds], [z[:N_SPATIAL_STATES], z[N_SPATIAL_STATES:]])


def kinetic_energy_j(p: BicycleParams, xi: FloatArray) -> float:
    """Chassis kinetic energy ``m (v_x^2 + v_y^2) / 2 + I_z r^2 / 2`` (J) of a numeric state."""
    return float(0.5 * p.mass_kg * (xi[2] ** 2 + xi[3] ** 2) + 0.5 * p.yaw_inertia_kgm2 * xi[4] ** 2)


def static_axle_loads_n(p: BicycleParams) -> tuple[float, float]:
    """Static normal loads (N) on the front and rear axle."""
    weight = p.mass_kg * GRAVITY_MPS2
    length = p.cg_to_front_m + p.cg_to_rear_m
    return weight * p.cg_to_rear_m / length, weight * p.cg_to_front_m / length

