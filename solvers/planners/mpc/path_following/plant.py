"""The path-following closed loop's plants: the controller's own model, or a model of higher fidelity.

``options.plant = "model"``: the single-track model the MPC plans with (:mod:`.bicycle`), integrated
more finely; a consistency check of the controller. ``"high_fidelity"`` (default): this module's
double-track model, which the controller does not know:

- **Four wheels** at ``(l_f, +-w/2)`` and ``(-l_r, +-w/2)`` (track width ``w``), front wheels steered by
  ``delta``; each wheel's contact-point velocity in its own frame gives its slip angle
  ``tan(alpha) = -v_lat / v_long``.
- **Pacejka magic-formula tyres, combined slip.** Pure slip ``F0(sigma) = D F_z sin(C atan(B sigma -
  E (B sigma - atan(B sigma))))`` with ``D = mu (1 + p_D2 (F_z - F_z0) / F_z0)`` (load sensitivity);
  combined slip by the theoretical-slip method of Pacejka (Tire and Vehicle Dynamics, 3rd ed., 2012,
  Sec. 4.3.2): ``sigma_x = kappa / (1 + kappa)``, ``sigma_y = tan(alpha) / (1 + kappa)``,
  ``sigma = |(sigma_x, sigma_y)|``, ``F_x = F0(sigma) sigma_x / sigma``, ``F_y = F0(sigma) sigma_y /
  sigma``. Coefficients ``B = 10, C = 1.9, D = 1, E = 0.97``: Pacejka's typical values for dry
  tarmac as tabulated in MathWorks' Simscape Driveline reference "Tire-Road Interaction (Magic
  Formula)" (used here in both directions); ``p_D2 = -0.1`` (degressive load sensitivity, an
  assumed typical value); ``F_z0`` the static mean wheel load. The cornering stiffness per load is
  ``BCD = 19`` per rad against the controller's 17.
- **No wheel inertia** (as the paper's model): each wheel's torque balance is quasi-static,
  ``F_x = T_wheel / r_w``; the slip ``kappa`` that gives this ``F_x`` at the wheel's slip angle and load
  is solved by Newton's method (six safeguarded steps from the linear guess), so the wheel turns at
  ``omega_w = v_long (1 + kappa) / r_w``.
- **Load transfer**, longitudinal ``m a_x h / L`` and lateral ``chi_i m a_y h / w`` per axle (roll
  stiffness share ``chi_f``), on accelerations lagged by a first-order suspension response
  ``tau_lt`` (which also breaks the algebraic loop load -> force -> acceleration -> load).
- **Actuators**: the controller's commands ``delta_cmd``, ``T_cmd`` (its lifted states, integrated
  from its rate inputs) reach the road through first-order lags ``tau_delta`` (steering) and
  ``tau_T`` (motor torque).
- **Driveline**: each wheel's motor share ``T_i`` of the total machine torque (``front_torque_share``
  per axle, halved per wheel) reaches the wheel as ``G eta T_i`` when driving and ``G T_i / eta``
  when regenerating (the evaluation model's driveline, :class:`~solvers.vehicle.ElectricPowertrain`).
- **Resistances**: rolling ``c_rr F_z,i`` at each wheel along its heading (``c_rr = f0 / (m g)``),
  drag ``f1 v_x + f2 v_x^2`` at the centre of gravity.

Vehicle data the :class:`~solvers.vehicle.Vehicle` does not carry (centre-of-gravity height, track
width, roll stiffness share, time constants) are assumed values for a sports car of the class of
Rocha et al.'s (2100 kg, four motors): :class:`PlantParams` documents each.

**Energy.** The power balance at the wheels closes exactly (to the integration error):
``sum T_wheel,i omega_w,i = dK/dt + P_lon_slip + P_lat_slip + P_rolling + P_drag`` with
``K = m (v_x^2 + v_y^2) / 2 + I_z r^2 / 2``, ``P_lon_slip = sum F_x,i v_long,i kappa_i``,
``P_lat_slip = -sum F_y,i v_lat,i``, ``P_rolling = sum c_rr F_z,i v_long,i``. The motors deliver
``sum T_i G omega_w,i``; the difference is the driveline loss. The electric loss is the vehicle's own
motor loss model (the evaluation model's, ``vehicle.powertrain.motor.loss``) at each motor's speed and
torque, integrated over the plant's sub-steps (:meth:`HighFidelityPlant.electric_loss_j`).

States (spatial integration, ``d z / ds = z_dot / s_dot``, :data:`PLANT_STATES`):
``z = [d, dpsi, v_x, v_y, r, delta_cmd, T_cmd, delta, T, a_x,lag, a_y,lag]``; the first seven are
what the controller measures (full-state feedback, its own lifted input states included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import casadi as ca
import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.planners.mpc.path_following.bicycle import (
    N_SPATIAL_STATES,
    PLANT_QUADRATURES,
    BicycleParams,
    spatial_plant,
)
from solvers.vehicle import GRAVITY_MPS2, ElectricPowertrain, Vehicle

__all__ = [
    "HF_QUADRATURES",
    "PLANT_STATES",
    "HighFidelityPlant",
    "ModelPlant",
    "Plant",
    "PlantParams",
    "TyreParams",
    "hf_terms",
    "magic_formula",
    "make_plant",
]

FloatArray = npt.NDArray[np.float64]
PLANT_STATES = ("d", "dpsi", "v_x", "v_y", "r", "delta_cmd", "T_cmd", "delta", "T", "a_x_lag", "a_y_lag")
N_PLANT_STATES = len(PLANT_STATES)
# Quadratures of the high-fidelity plant per metre of path: time and the energy of each term (J).
HF_QUADRATURES = (
    "time_s",
    "mechanical_j",  # at the wheels: sum T_wheel omega_wheel
    "lateral_slip_j",
    "longitudinal_slip_j",
    "rolling_j",
    "drag_j",
    "driveline_j",
    "motor_mechanical_j",  # at the motors: sum T_i G omega_wheel,i
)
_NEWTON_STEPS = 6
_MAX_SLIP = 0.3  # |kappa| the Newton iterate is kept within (the peak of the curve is near 0.15)
_MIN_WHEEL_LOAD_N = 50.0  # smooth floor on a wheel's load (a lifted wheel keeps a little)
_MAX_SUBSTEP_S = 0.005  # the plant's sub-step is at most this long in time (the actuator lags are 20-50 ms)
_SUBSTEPS_PER_CALL = 10


@dataclass(frozen=True, slots=True)
class TyreParams:
    """Magic-formula coefficients (dimensionless): Pacejka's dry-tarmac ``B, C, D, E`` as tabulated
    by MathWorks (Simscape Driveline, "Tire-Road Interaction (Magic Formula)"), the same laterally
    and longitudinally, and an assumed load sensitivity ``p_D2`` of the peak friction."""

    b: float = 10.0
    c: float = 1.9
    d: float = 1.0
    e: float = 0.97
    load_sensitivity: float = -0.1


@dataclass(frozen=True, slots=True)
class PlantParams:
    """The high-fidelity plant's parameters (SI units). From the vehicle: mass, yaw inertia, axle
    positions, wheel radius, gear ratio, driveline efficiency, motor count, road load. Assumed for a
    2100 kg sports car (not in the vehicle file): ``cg_height_m`` 0.50 m, ``track_width_m`` 1.62 m,
    ``roll_stiffness_front_share`` 0.55 (a little more roll stiffness at the front, for understeer),
    ``steer_time_constant_s`` 0.05 s (electric power steering), ``torque_time_constant_s`` 0.02 s
    (motor and inverter current loop), ``load_transfer_time_constant_s`` 0.05 s (suspension)."""

    mass_kg: float
    yaw_inertia_kgm2: float
    cg_to_front_m: float
    cg_to_rear_m: float
    wheel_radius_m: float
    gear_ratio: float
    driveline_efficiency: float
    front_torque_share: float
    rolling_coefficient: float
    drag_linear_n_per_mps: float
    drag_quadratic_n_per_mps2: float
    motor_count: int
    cg_height_m: float = 0.50
    track_width_m: float = 1.62
    roll_stiffness_front_share: float = 0.55
    steer_time_constant_s: float = 0.05
    torque_time_constant_s: float = 0.02
    load_transfer_time_constant_s: float = 0.05
    tyre: TyreParams = field(default_factory=TyreParams)

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, *, front_torque_share: float = 0.5) -> PlantParams:
        """The plant of a vehicle with a chassis block and an electric powertrain."""
        ch = vehicle.chassis
        pt = vehicle.powertrain
        if ch is None:
            raise ProblemError("the high-fidelity plant needs the vehicle's chassis block", ("vehicle", "chassis"))
        if not isinstance(pt, ElectricPowertrain):
            raise ProblemError("the high-fidelity plant needs an electric powertrain", ("vehicle", "powertrain"))
        rl = vehicle.road_load
        return cls(
            mass_kg=vehicle.mass_kg, yaw_inertia_kgm2=ch.yaw_inertia_kgm2,
            cg_to_front_m=ch.cg_to_front_axle_m, cg_to_rear_m=ch.cg_to_rear_axle_m,
            wheel_radius_m=pt.driveline.wheel_radius_m, gear_ratio=pt.driveline.gear_ratio,
            driveline_efficiency=pt.driveline.efficiency, front_torque_share=front_torque_share,
            rolling_coefficient=rl.f0_n / (vehicle.mass_kg * GRAVITY_MPS2),
            drag_linear_n_per_mps=rl.f1_n_per_mps, drag_quadratic_n_per_mps2=rl.f2_n_per_mps2,
            motor_count=pt.motor.count,
        )

    @property
    def wheel_positions_m(self) -> tuple[tuple[float, float], ...]:
        """``(x, y)`` of front-left, front-right, rear-left, rear-right (m, body frame, y to the left)."""
        h = 0.5 * self.track_width_m
        return ((self.cg_to_front_m, h), (self.cg_to_front_m, -h), (-self.cg_to_rear_m, h), (-self.cg_to_rear_m, -h))

    @property
    def torque_shares(self) -> tuple[float, float, float, float]:
        """Share of the total machine torque at each wheel (front-left, front-right, rear-left, rear-right)."""
        f = 0.5 * self.front_torque_share
        r = 0.5 * (1.0 - self.front_torque_share)
        return (f, f, r, r)

    def static_wheel_loads_n(self) -> tuple[float, float, float, float]:
        """Wheel loads (N) at rest."""
        length = self.cg_to_front_m + self.cg_to_rear_m
        w = self.mass_kg * GRAVITY_MPS2
        f, r = 0.5 * w * self.cg_to_rear_m / length, 0.5 * w * self.cg_to_front_m / length
        return (f, f, r, r)


def magic_formula(t: TyreParams, sigma: ca.SX, load_n: ca.SX, nominal_load_n: float) -> ca.SX:
    """Pure-slip force magnitude ``F0(sigma)`` (N) at combined theoretical slip ``sigma >= 0``."""
    mu = t.d * (1.0 + t.load_sensitivity * (load_n - nominal_load_n) / nominal_load_n)
    bs = t.b * sigma
    return mu * load_n * ca.sin(t.c * ca.atan(bs - t.e * (bs - ca.atan(bs))))


def _combined(t: TyreParams, kappa: ca.SX, tan_alpha: ca.SX, load_n: ca.SX, nominal: float) -> tuple[ca.SX, ca.SX]:
    """``(F_x, F_y)`` (N) of the combined-slip model (module docstring)."""
    sx = kappa / (1.0 + kappa)
    sy = tan_alpha / (1.0 + kappa)
    sigma = ca.sqrt(sx**2 + sy**2 + 1e-16)
    f0 = magic_formula(t, sigma, load_n, nominal)
    return f0 * sx / sigma, f0 * sy / sigma


def _tyre_solver(t: TyreParams, nominal: float) -> ca.Function:
    """``(F_x demand, tan alpha, F_z) -> (kappa, F_y, friction use)``: Newton on kappa (module docstring)."""
    fxd, ta, fz = ca.SX.sym("fx"), ca.SX.sym("tan_alpha"), ca.SX.sym("fz")
    k = ca.SX.sym("kappa")
    fx_k, _ = _combined(t, k, ta, fz, nominal)
    step = ca.Function("newton_step", [k, fxd, ta, fz], [(fx_k - fxd) / ca.fmax(ca.jacobian(fx_k, k), 1e-3 * fz)])
    slope = t.b * t.c * t.d * fz  # the linear guess
    kappa = fxd / slope
    for _ in range(_NEWTON_STEPS):
        kappa = ca.fmin(ca.fmax(kappa - step(kappa, fxd, ta, fz), -_MAX_SLIP), _MAX_SLIP)
    fx, fy = _combined(t, kappa, ta, fz, nominal)
    mu = t.d * (1.0 + t.load_sensitivity * (fz - nominal) / nominal)
    use = ca.sqrt(fxd**2 + fy**2) / (mu * fz)
    del fx
    return ca.Function("tyre", [fxd, ta, fz], [kappa, fy, use])


@dataclass(frozen=True)
class HfTerms:
    """What one plant state gives (CasADi expressions): its derivative, ``s_dot``, the powers of
    :data:`HF_QUADRATURES` (after ``time_s``), the motors' speeds and torques per wheel, and the
    largest friction use (``|F| / (mu F_z)``) of the four tyres."""

    z_dot: ca.SX
    s_dot: ca.SX
    powers: ca.SX
    motor_speed_radps: ca.SX
    motor_torque_nm: ca.SX
    friction_use: ca.SX
    accel_x: ca.SX
    accel_y: ca.SX


def hf_terms(p: PlantParams, z: ca.SX, u: ca.SX, kappa_path: ca.SX) -> HfTerms:
    """The high-fidelity dynamics at state ``z`` (:data:`PLANT_STATES`), rate inputs ``u`` and path
    curvature ``kappa_path`` (1/m)."""
    d, dpsi, vx, vy, r, dcmd, tcmd, delta, torque, ax_l, ay_l = (z[i] for i in range(N_PLANT_STATES))
    m, g = p.mass_kg, GRAVITY_MPS2
    length = p.cg_to_front_m + p.cg_to_rear_m
    nominal = 0.25 * m * g
    tyre = _tyre_solver(p.tyre, nominal)
    # Loads: static, longitudinal and lateral transfer on the lagged accelerations.
    dlong = m * ax_l * p.cg_height_m / length
    dlat = m * ay_l * p.cg_height_m / p.track_width_m
    chi = (p.roll_stiffness_front_share, p.roll_stiffness_front_share,
           1.0 - p.roll_stiffness_front_share, 1.0 - p.roll_stiffness_front_share)
    static = p.static_wheel_loads_n()
    long_sign = (-0.5, -0.5, 0.5, 0.5)  # accelerating unloads the front
    lat_sign = (-1.0, 1.0, -1.0, 1.0)  # a left turn (a_y > 0) loads the right wheels
    eta = p.driveline_efficiency
    c_e = p.gear_ratio / p.wheel_radius_m
    fx_b = ca.SX(0)
    fy_b = ca.SX(0)
    mz = ca.SX(0)
    p_wheel = p_lon = p_lat = p_roll = p_motor = ca.SX(0)
    omegas, torques, uses = [], [], []
    for i, (xi_pos, yi_pos) in enumerate(p.wheel_positions_m):
        fz_raw = static[i] + long_sign[i] * dlong + lat_sign[i] * chi[i] * dlat
        fz = 0.5 * (fz_raw + ca.sqrt(fz_raw**2 + _MIN_WHEEL_LOAD_N**2))
        steer = delta if i < 2 else ca.SX(0)
        vbx, vby = vx - r * yi_pos, vy + r * xi_pos
        v_long = vbx * ca.cos(steer) + vby * ca.sin(steer)
        v_lat = -vbx * ca.sin(steer) + vby * ca.cos(steer)
        t_i = p.torque_shares[i] * torque  # machine torque at this wheel
        t_wheel = p.gear_ratio * t_i * ca.if_else(t_i >= 0, eta, 1.0 / eta)
        fx = t_wheel / p.wheel_radius_m
        kap, fy, use = tyre(fx, -v_lat / v_long, fz)
        f_roll = p.rolling_coefficient * fz
        f_long = fx - f_roll
        fxb_i = f_long * ca.cos(steer) - fy * ca.sin(steer)
        fyb_i = f_long * ca.sin(steer) + fy * ca.cos(steer)
        fx_b += fxb_i
        fy_b += fyb_i
        mz += xi_pos * fyb_i - yi_pos * fxb_i
        omega_w = v_long * (1.0 + kap) / p.wheel_radius_m
        p_wheel += t_wheel * omega_w
        p_lon += fx * v_long * kap
        p_lat += -fy * v_lat
        p_roll += f_roll * v_long
        p_motor += t_i * p.gear_ratio * omega_w
        omegas.append(c_e * p.wheel_radius_m * omega_w)
        torques.append(t_i)
        uses.append(use)
    f_aero = p.drag_linear_n_per_mps * vx + p.drag_quadratic_n_per_mps2 * vx**2
    ax = (fx_b - f_aero) / m
    ay = fy_b / m
    s_dot = (vx * ca.cos(dpsi) - vy * ca.sin(dpsi)) / (1 - kappa_path * d)
    z_dot = ca.vertcat(
        vx * ca.sin(dpsi) + vy * ca.cos(dpsi),
        r - kappa_path * s_dot,
        ax + vy * r,
        ay - vx * r,
        mz / p.yaw_inertia_kgm2,
        u[0],
        u[1],
        (dcmd - delta) / p.steer_time_constant_s,
        (tcmd - torque) / p.torque_time_constant_s,
        (ax - ax_l) / p.load_transfer_time_constant_s,
        (ay - ay_l) / p.load_transfer_time_constant_s,
    )
    powers = ca.vertcat(p_wheel, p_lat, p_lon, p_roll, f_aero * vx, p_motor - p_wheel, p_motor)
    use_max = ca.fmax(ca.fmax(uses[0], uses[1]), ca.fmax(uses[2], uses[3]))
    return HfTerms(z_dot, s_dot, powers, ca.vertcat(*omegas), ca.vertcat(*torques), use_max, ax, ay)


def _hf_function(p: PlantParams, substeps: int) -> ca.Function:
    """``F(z, u, kappa, ds) -> (z_next, quadratures, trace)`` over ``ds`` (m) in ``substeps`` RK4 steps;
    ``trace`` (10 x (substeps + 1)) holds, at each sub-step node, the time since the call's start (s),
    the four motor speeds (rad/s), the four wheels' machine torques (N m) and the largest friction use."""
    zs = ca.SX.sym("zs", N_PLANT_STATES)
    us, ks = ca.SX.sym("u", 2), ca.SX.sym("kappa")
    terms = hf_terms(p, zs, us, ks)
    nq = len(HF_QUADRATURES)
    rhs = ca.Function("hf_rhs", [zs, us, ks], [ca.vertcat(terms.z_dot, 1.0, terms.powers) / terms.s_dot])
    probe = ca.Function("hf_probe", [zs, us, ks], [ca.vertcat(terms.motor_speed_radps, terms.motor_torque_nm,
                                                                terms.friction_use)])
    # MX: the sub-steps call the two SX functions instead of inlining them (the inlined graph has
    # 94 000 nodes, too big to compile quickly).
    z = ca.MX.sym("z", N_PLANT_STATES)
    u = ca.MX.sym("u", 2)
    kap = ca.MX.sym("kappa")
    ds = ca.MX.sym("ds")
    h = ds / substeps
    y = ca.vertcat(z, ca.MX.zeros(nq))
    cols = [ca.vertcat(0.0, probe(z, u, kap))]
    for _ in range(substeps):
        k1 = rhs(y[:N_PLANT_STATES], u, kap)
        k2 = rhs(y[:N_PLANT_STATES] + h / 2 * k1[:N_PLANT_STATES], u, kap)
        k3 = rhs(y[:N_PLANT_STATES] + h / 2 * k2[:N_PLANT_STATES], u, kap)
        k4 = rhs(y[:N_PLANT_STATES] + h * k3[:N_PLANT_STATES], u, kap)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        cols.append(ca.vertcat(y[N_PLANT_STATES], probe(y[:N_PLANT_STATES], u, kap)))
    return ca.Function("hf_plant", [z, u, kap, ds], [y[:N_PLANT_STATES], y[N_PLANT_STATES:], ca.horzcat(*cols)])


class Plant(Protocol):
    """What the closed loop drives: ``xi`` (the controller's 7 measured states), the quadrature
    names, and :meth:`drive` over a stretch of constant curvature."""

    quadratures: tuple[str, ...]

    @property
    def xi(self) -> FloatArray: ...

    def drive(self, u: FloatArray, kappa_1pm: float, ds_m: float) -> FloatArray:
        """Integrate over ``ds_m`` (m) with rates ``u`` held; the quadratures' increments."""
        ...


class ModelPlant:
    """The controller's own single-track model (:func:`.bicycle.spatial_plant`)."""

    quadratures = PLANT_QUADRATURES

    def __init__(self, params: BicycleParams, xi0: FloatArray, substeps: int) -> None:
        self._f = spatial_plant(params, substeps)
        self._xi = np.asarray(xi0, dtype=float).copy()

    @property
    def xi(self) -> FloatArray:
        return self._xi

    def drive(self, u: FloatArray, kappa_1pm: float, ds_m: float) -> FloatArray:
        x_next, dq = self._f(self._xi, u, kappa_1pm, ds_m)
        self._xi = np.asarray(x_next, dtype=float).ravel()
        return np.asarray(dq, dtype=float).ravel()


class HighFidelityPlant:
    """The double-track plant (module docstring). Sub-steps are at most 5 ms long: each call to the
    compiled function covers ``10`` of them, and a control interval is split into as many calls as
    its length at the current speed needs. The motors' speeds and torques at every sub-step are kept
    for the electric loss (:meth:`electric_loss_j`)."""

    quadratures = HF_QUADRATURES

    def __init__(self, params: PlantParams, vehicle: Vehicle, xi0: FloatArray, *, codegen: bool = True) -> None:
        from solvers.planners.mpc.path_following.ocp import compile_function

        self.params = params
        self._vehicle = vehicle
        fn = _hf_function(params, _SUBSTEPS_PER_CALL)
        compiled = compile_function(fn) if codegen else None
        self.function = compiled.function if compiled is not None else fn
        self.compiled = compiled
        xi0 = np.asarray(xi0, dtype=float)
        # At rest on the actuators: the lagged torque and steering equal the commands.
        self._z = np.concatenate([xi0, xi0[5:7], [0.0, 0.0]])
        self._t0 = 0.0
        self._trace: list[FloatArray] = []
        self.max_friction_use = 0.0
        self._accel: ca.Function | None = None

    @property
    def xi(self) -> FloatArray:
        return self._z[:N_SPATIAL_STATES].copy()

    @property
    def state(self) -> FloatArray:
        """The full plant state (:data:`PLANT_STATES`)."""
        return self._z.copy()

    def drive(self, u: FloatArray, kappa_1pm: float, ds_m: float) -> FloatArray:
        total = np.zeros(len(HF_QUADRATURES))
        speed = max(float(self._z[2]), 0.5)
        calls = max(1, math.ceil(ds_m / (speed * _MAX_SUBSTEP_S * _SUBSTEPS_PER_CALL)))
        for _ in range(calls):
            z_next, dq, trace = self.function(self._z, u, kappa_1pm, ds_m / calls)
            self._z = np.asarray(z_next, dtype=float).ravel()
            q = np.asarray(dq, dtype=float).ravel()
            tr = np.array(trace, dtype=float)
            tr[0] += self._t0
            self._t0 += float(q[0])
            self._trace.append(tr)
            self.max_friction_use = max(self.max_friction_use, float(np.max(tr[9])))
            total += q
            if not (np.all(np.isfinite(self._z)) and self._z[2] > 0):
                break
        return total

    def accelerations(self, states: FloatArray, kappa_1pm: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Body-frame accelerations ``(a_x, a_y)`` (m/s^2, forces over mass) at full plant states
        ``(n, 11)`` on curvatures ``kappa_1pm`` (n)."""
        if self._accel is None:
            z, kap = ca.SX.sym("z", N_PLANT_STATES), ca.SX.sym("kappa")
            terms = hf_terms(self.params, z, ca.SX.zeros(2), kap)
            self._accel = ca.Function("hf_accel", [z, kap], [terms.accel_x, terms.accel_y])
        n = states.shape[0]
        ax, ay = self._accel.map(n)(np.asarray(states, dtype=float).T, np.asarray(kappa_1pm, dtype=float)[None, :])
        return np.asarray(ax, dtype=float).ravel(), np.asarray(ay, dtype=float).ravel()

    def trace(self) -> FloatArray:
        """The sub-step nodes of the whole run: rows time (s), 4 motor speeds (rad/s), 4 machine
        torques at the wheels (N m), friction use."""
        return np.concatenate(self._trace, axis=1) if self._trace else np.zeros((10, 0))

    def electric_loss_j(self) -> tuple[FloatArray, FloatArray]:
        """Sub-step times (s) and the cumulative electric loss (J) of the motors there: the vehicle's
        own loss model at each motor's speed and torque (``motor.count / 4`` motors per wheel),
        integrated by the trapezoidal rule over the sub-steps."""
        tr = self.trace()
        motor = self._vehicle.electric("path following")[0].motor
        per_wheel = motor.count / 4.0
        loss = np.zeros(tr.shape[1])
        for i in range(4):
            loss += per_wheel * motor.loss.loss_w(tr[1 + i], tr[5 + i] / per_wheel)
        t = tr[0]
        # Each call's first node repeats the previous call's last: zero-length steps add nothing.
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (loss[1:] + loss[:-1]) * np.diff(t))]) if t.size else t
        return t, cum


def make_plant(kind: str, vehicle: Vehicle, bicycle: BicycleParams, xi0: FloatArray, substeps: int,
               front_torque_share: float, codegen: bool) -> ModelPlant | HighFidelityPlant:
    """The plant ``options.plant`` names: ``"high_fidelity"`` or ``"model"``."""
    if kind == "model":
        return ModelPlant(bicycle, xi0, substeps)
    if kind == "high_fidelity":
        return HighFidelityPlant(PlantParams.from_vehicle(vehicle, front_torque_share=front_torque_share), vehicle,
                                 xi0, codegen=codegen)
    raise ProblemError(f"must be 'high_fidelity' or 'model'; got {kind!r}", ("options", "plant"))
