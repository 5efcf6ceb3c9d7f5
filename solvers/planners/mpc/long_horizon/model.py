"""The planning model of the long-horizon MPC (Hamednia et al., eq. 6-9, 37-43) and its trajectories.

States per node: kinetic energy ``E = m_eff v^2 / 2`` and acceleration ``a``; per interval the
spatial jerk ``j = da/ds``, the brake force and the powertrain's force ``F`` at the wheel (an electric
drive: eq. 40-43, ``F < 0`` regenerates, the brake is friction; an engine: eq. 37-39 fitted by
:mod:`solvers.planners.mpc.fuel_fit`, ``F`` down to the fuel cut-off limit of
:func:`~solvers.planners.mpc.fuel_fit.fuel_cut_limit`, the brake is engine brake, retarder and
service brake together). An
interval's time is ``2 ds / (v_i + v_{i+1})`` (convex in the energies, exact for the evaluation
model); its road load and power use the mean energy ``(E_i + E_{i+1}) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.planners.mpc.fit import BatteryPowerFit, ForceLimit, fit_vehicle
from solvers.planners.mpc.fuel_fit import CV_STARTUP_EPS, fit_conventional, fuel_cut_limit
from solvers.planners.mpc.long_horizon.grid import Grid, make_grid
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.problem import PlanningProblem
from solvers.vehicle import GRAVITY_MPS2

__all__ = [
    "Model",
    "Trajectory",
    "blend",
    "build_model",
    "interval_time_s",
    "nlp_cost_j",
    "splice",
    "trajectory_from_speeds",
    "trip_time_s",
]

FloatArray = npt.NDArray[np.float64]

STARTUP_EPS = 1e-4
"""OSQP's tolerance for the time costate's start-up QPs, which only locate lambda_t (the closed
loop's Newton steps take it on): 1e-4 against the updates' 1e-6. Measured against 1e-5 (compact-ev
from the cycles, N = 400, CPU least of 3): the 16 WLTC start-up QPs take 3 900 OSQP iterations
instead of 6 700 (the request 1.24 -> 1.21 s; its first lambda_t 0.1 % higher and its updates a
few more iterations), EUDC 0.92 -> 0.81 s; energies within 0.04 % (WLTC +0.041 %, EUDC and the
118 km route ev-truck-40t within 1e-6). An engine's QPs take
:data:`~solvers.planners.mpc.fuel_fit.CV_STARTUP_EPS` (:attr:`Model.startup_eps`), the same 1e-4."""


@dataclass(frozen=True, slots=True, eq=False)
class Model:
    """Everything the QP needs that does not change between updates (SI units)."""

    grid: Grid
    m_eff_kg: float
    f0_n: float
    f1_n_per_mps: float
    f2_n_per_mps2: float
    mass_kg: float
    power: BatteryPowerFit
    force_lo: ForceLimit
    force_hi: ForceLimit
    force_margin: float
    max_accel_mps2: float
    max_decel_mps2: float
    max_jerk_mps3: float | None
    accel_weight: float
    jerk_weight: float
    startup_eps: float = STARTUP_EPS

    @property
    def n(self) -> int:
        return int(self.grid.ds_m.size)

    def energy_j(self, v_mps: FloatArray) -> FloatArray:
        return np.asarray(0.5 * self.m_eff_kg * np.asarray(v_mps) ** 2)

    def speed_mps(self, e_j: FloatArray) -> FloatArray:
        return np.asarray(np.sqrt(np.maximum(2.0 * np.asarray(e_j) / self.m_eff_kg, 0.0)))

    def resistance_n(self, e_mean_j: FloatArray) -> FloatArray:
        """Road load (N) of each interval at its mean kinetic energy (J)."""
        g = self.grid
        v = self.speed_mps(e_mean_j)
        return np.asarray(
            self.f0_n * g.cos_grade + self.mass_kg * GRAVITY_MPS2 * g.sin_grade + self.f1_n_per_mps * v
            + self.f2_n_per_mps2 * 2.0 * np.asarray(e_mean_j) / self.m_eff_kg
        )


def build_model(problem: PlanningProblem, options: LongHorizonOptions) -> Model:
    """Grid, fitted power model and force limits for ``problem`` (no solver yet)."""
    veh, pref = problem.vehicle, problem.preferences
    grid = make_grid(problem, options.intervals, options.min_speed_mps)
    v_top = float(max(grid.v_max_mps.max(), options.fit_min_speed_mps * 2))
    # An engine: eq. (37) over the optimal-gear rule, eq. (39) and the fuel cut-off limit (Sec. V-A);
    # else eq. (40)-(43).
    fitter = fit_vehicle if veh.is_electric else fit_conventional
    fit = fitter(veh, options.fit_min_speed_mps, v_top)
    force_lo = fit.force_lo if veh.is_electric else fuel_cut_limit(fit.power)
    jw = pref.jerk_weight if options.jerk_weight is None else options.jerk_weight
    return Model(
        grid=grid,
        m_eff_kg=veh.effective_mass_kg,
        f0_n=veh.road_load.f0_n,
        f1_n_per_mps=veh.road_load.f1_n_per_mps,
        f2_n_per_mps2=veh.road_load.f2_n_per_mps2,
        mass_kg=veh.mass_kg,
        power=fit.power,
        force_lo=force_lo,
        force_hi=fit.force_hi,
        force_margin=options.force_margin,
        max_accel_mps2=pref.max_accel_mps2,
        max_decel_mps2=pref.max_decel_mps2,
        max_jerk_mps3=pref.max_jerk_mps3,
        accel_weight=options.accel_weight,
        jerk_weight=jw,
        startup_eps=STARTUP_EPS if veh.is_electric else CV_STARTUP_EPS,
    )


def interval_time_s(model: Model, e_j: FloatArray) -> FloatArray:
    """Driving time (s) of each interval between node energies ``e_j`` (J)."""
    v = model.speed_mps(e_j)
    s = v[:-1] + v[1:]
    return np.asarray(2.0 * model.grid.ds_m / np.maximum(s, 1e-9))


def trip_time_s(model: Model, e_j: FloatArray) -> float:
    """Trip time (s): driving plus standing at the stops."""
    return float(interval_time_s(model, e_j).sum() + model.grid.dwell_s.sum())


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Node energies ``e_j`` (J) and accelerations; interval jerks, brake and motor forces (N)."""

    e_j: FloatArray
    a_mps2: FloatArray
    j_per_s2: FloatArray
    brake_n: FloatArray
    force_n: FloatArray


def nlp_cost_j(model: Model, traj: Trajectory, time_costate_w: float) -> float:
    """The planning model's objective (J): eq. (41) summed with the exact interval times."""
    g = model.grid
    p = model.power
    dt = interval_time_s(model, traj.e_j)
    e_mean = 0.5 * (traj.e_j[:-1] + traj.e_j[1:])
    f = traj.force_n
    energy = (p.p0_w + time_costate_w) * dt + g.ds_m * (
        p.p1_w_per_mps3 * 2.0 * e_mean / model.m_eff_kg + p.p2 * f + p.p3_per_n * f * f
    )
    v_mean = model.speed_mps(e_mean)
    comfort = g.ds_m * (model.accel_weight * traj.a_mps2[:-1] ** 2 + model.jerk_weight * v_mean * traj.j_per_s2**2)
    return float(np.sum(energy + comfort) + (p.p0_w + time_costate_w) * g.dwell_s.sum())


def trajectory_from_speeds(model: Model, v_mps: FloatArray) -> Trajectory:
    """A consistent trajectory through node speeds (the heuristic guess as linearisation point)."""
    g = model.grid
    e = model.energy_j(v_mps)
    a_int = np.diff(e) / (model.m_eff_kg * g.ds_m)
    a = np.concatenate([a_int, a_int[-1:]])
    j = np.diff(a) / g.ds_m
    f_w = model.m_eff_kg * a_int + model.resistance_n(0.5 * (e[:-1] + e[1:]))
    v_mean = model.speed_mps(0.5 * (e[:-1] + e[1:]))
    f_lo = model.force_lo.value_n(v_mean) * model.force_margin
    force = np.maximum(f_w, f_lo)
    return Trajectory(e, a, j, force - f_w, force)


def splice(base: Trajectory, part: Trajectory, w0: int) -> Trajectory:
    """``base`` with the window starting at node ``w0`` replaced by ``part``."""
    n = part.j_per_s2.size
    e, a = base.e_j.copy(), base.a_mps2.copy()
    j, b, f = base.j_per_s2.copy(), base.brake_n.copy(), base.force_n.copy()
    e[w0 : w0 + n + 1] = part.e_j
    a[w0 : w0 + n + 1] = part.a_mps2
    j[w0 : w0 + n], b[w0 : w0 + n], f[w0 : w0 + n] = part.j_per_s2, part.brake_n, part.force_n
    return Trajectory(e, a, j, b, f)


def blend(lin: Trajectory, new: Trajectory, beta: float) -> Trajectory:
    """Eq. (65): move the linearisation point towards the new solution."""
    if beta >= 1.0:
        return new
    return Trajectory(
        lin.e_j + beta * (new.e_j - lin.e_j), lin.a_mps2 + beta * (new.a_mps2 - lin.a_mps2),
        lin.j_per_s2 + beta * (new.j_per_s2 - lin.j_per_s2), lin.brake_n + beta * (new.brake_n - lin.brake_n),
        lin.force_n + beta * (new.force_n - lin.force_n),
    )
