"""MPC mode ``long_horizon``: RTI-SQP eco-driving over the whole route (Hamednia et al., EV case).

Spatial model (eq. 6-9): states kinetic energy ``E = m_eff v^2 / 2`` and acceleration ``a`` on
a distance grid, inputs the spatial jerk ``j = da/ds`` and the friction-brake force; the travel
time is adjoined to the objective with the time costate ``lambda_t`` (eq. 29, W). Stage cost
eq. (41): battery power eq. (40), fitted to the vehicle's evaluation model (``_mpc_fit``), plus
acceleration and jerk penalties; force limits eq. (42)-(43) as the Appendix B inner
approximations, linearised about the current trajectory (eq. 60-67), which keeps them inner.

Per MPC update (one per grid interval): one QP (real-time iteration), the linearisation point
moved by eq. (65), and one derivative-free Newton step on ``lambda_t`` (Appendix A, eq. 45-53)
so the predicted arrival meets the allowed time. Shrinking horizon over the whole route by
default, or a moving horizon of at most ``max_horizon_m``. The closed loop drives the core
evaluation model as the plant; the executed profile is the plan.

Grid conventions: interval ``i`` of length ``ds_i`` runs from node ``i`` to ``i+1`` at constant
acceleration ``a_i`` (so ``E_{i+1} = E_i + m_eff a_i ds_i`` is exact for the evaluation model),
its time is ``2 ds_i / (v_i + v_{i+1})`` (convex in the energies), its interval quantities use
the mean energy ``(E_i + E_{i+1}) / 2``.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.baselines import cycle_baseline, heuristic_profile
from solvers.errors import InfeasibleRouteError, PlannerError, ProblemError
from solvers.evaluate import Evaluation, evaluate, interval_response
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners._mpc_fit import BatteryPowerFit, ForceLimit, fit_battery_power, fit_force_limits
from solvers.planners._mpc_qp import QP_SOLVERS, SparsePattern, SparseQP
from solvers.planners._options import parse_options
from solvers.problem import PlanningProblem
from solvers.route import Route
from solvers.status import Status
from solvers.vehicle import GRAVITY_MPS2

__all__ = [
    "MODE",
    "LongHorizonOptions",
    "LongHorizonRun",
    "build_model",
    "load_hilly_route",
    "plan",
    "run_closed_loop",
    "solve_sqp",
]

MODE = "long_horizon"
PLANNER = "mpc"
FloatArray = npt.NDArray[np.float64]

_V_CLAMP_MPS = 0.5  # speed below which derivatives of 1/v are taken at this value (stops, start)
_COSTATE_TOL = 1e-4  # relative arrival-time error at which the start-up refinement stops
_COSTATE_FLOOR = 1e-6  # smallest lambda_t used by the Newton steps, as a fraction of lambda_max
_HEURISTIC = "heuristic driver (eq. 19-20)"
_NV = 5  # variables per interval: E, a, j, brake, F


@dataclass(frozen=True, slots=True)
class LongHorizonOptions:
    """Options of MPC mode ``long_horizon`` (units in the names).

    - ``intervals`` (400): grid intervals over the route (the paper's N); speed-limit changes and
      stops are always nodes, so the grid may hold a few more.
    - ``max_horizon_m`` (None): moving horizon of at most this length; None = shrinking horizon
      over the whole route.
    - ``qp_solver`` ("osqp_persistent"): the osqp package set up once and updated per MPC update
      (fastest, measured), or a CasADi conic plugin (osqp, qrqp, piqp, proxqp, daqp, highs, hpipm,
      qpoases), which sets its solver up again on every call.
    - ``linearisation_step`` (1.0): beta of eq. (65), in (0, 1].
    - ``accel_weight`` (0.0): w1 of eq. (41), J per (m/s^2)^2 per m of road.
    - ``jerk_weight`` (None): w2, J per (m/s^3)^2 per s (the cost of ``integral jerk^2 dt``);
      None takes ``preferences.jerk_weight``.
    - ``time_costate_max_w`` (None): lambda_t^max of eq. (49), W; None = twice the peak motor power.
    - ``min_speed_mps`` (1.0): v_min (eq. 12) between the ends and away from stops, m/s.
    - ``force_margin`` (0.99): the fitted force limits are scaled by this (a safety factor).
    - ``fit_min_speed_mps`` (2.0): lowest speed of the eq. (40) fit, m/s.
    - ``new_max_trip_time_s`` / ``new_max_trip_time_at_m`` (None): from this distance on, the
      allowed arrival time changes to this value (the paper's Fig. 15 disturbance).
    - ``record_updates`` (True): keep per-update lambda_t, QP time and iterations in ``solver``.
    - ``initial_costate_iterations`` (14): bisections in log(lambda_t) of the eq. (52) bracket at
      the first update (one QP each); 0 = the paper's eq. (52)-(53) start.
    """

    intervals: int = 400
    max_horizon_m: float | None = None
    qp_solver: str = "osqp_persistent"
    linearisation_step: float = 1.0
    accel_weight: float = 0.0
    jerk_weight: float | None = None
    time_costate_max_w: float | None = None
    min_speed_mps: float = 1.0
    force_margin: float = 0.99
    fit_min_speed_mps: float = 2.0
    new_max_trip_time_s: float | None = None
    new_max_trip_time_at_m: float | None = None
    record_updates: bool = True
    initial_costate_iterations: int = 14

    def __post_init__(self) -> None:
        if not (isinstance(self.intervals, int) and 2 <= self.intervals <= 20_000):
            raise ProblemError(f"must be a whole number from 2 to 20000; got {self.intervals!r}", ("intervals",))
        if self.max_horizon_m is not None and not (math.isfinite(self.max_horizon_m) and self.max_horizon_m > 0):
            raise ProblemError(f"must be > 0 m; got {self.max_horizon_m!r}", ("max_horizon_m",))
        if self.qp_solver not in QP_SOLVERS:
            raise ProblemError(f"must be one of {sorted(QP_SOLVERS)}; got {self.qp_solver!r}", ("qp_solver",))
        if not (isinstance(self.initial_costate_iterations, int) and 0 <= self.initial_costate_iterations <= 50):
            raise ProblemError(
                f"must be a whole number from 0 to 50; got {self.initial_costate_iterations!r}",
                ("initial_costate_iterations",),
            )
        if not (0 < self.linearisation_step <= 1):
            raise ProblemError(f"must be in (0, 1]; got {self.linearisation_step!r}", ("linearisation_step",))
        for name in ("accel_weight", "jerk_weight"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ProblemError(f"must be >= 0; got {v!r}", (name,))
        if self.time_costate_max_w is not None and not (
            math.isfinite(self.time_costate_max_w) and self.time_costate_max_w > 0
        ):
            raise ProblemError(f"must be > 0 W; got {self.time_costate_max_w!r}", ("time_costate_max_w",))
        if not (math.isfinite(self.min_speed_mps) and 0 < self.min_speed_mps < 50):
            raise ProblemError(f"must be in (0, 50) m/s; got {self.min_speed_mps!r}", ("min_speed_mps",))
        if not (0.5 <= self.force_margin <= 1):
            raise ProblemError(f"must be in [0.5, 1]; got {self.force_margin!r}", ("force_margin",))
        if not (math.isfinite(self.fit_min_speed_mps) and self.fit_min_speed_mps > 0):
            raise ProblemError(f"must be > 0 m/s; got {self.fit_min_speed_mps!r}", ("fit_min_speed_mps",))
        if (self.new_max_trip_time_s is None) != (self.new_max_trip_time_at_m is None):
            raise ProblemError(
                "give both new_max_trip_time_s and new_max_trip_time_at_m, or neither", ("new_max_trip_time_s",)
            )
        if self.new_max_trip_time_s is not None and not (
            math.isfinite(self.new_max_trip_time_s) and self.new_max_trip_time_s > 0
        ):
            raise ProblemError(f"must be > 0 s; got {self.new_max_trip_time_s!r}", ("new_max_trip_time_s",))
        if self.new_max_trip_time_at_m is not None and not (
            math.isfinite(self.new_max_trip_time_at_m) and self.new_max_trip_time_at_m >= 0
        ):
            raise ProblemError(f"must be >= 0 m; got {self.new_max_trip_time_at_m!r}", ("new_max_trip_time_at_m",))


# --- the route as the planner sees it ------------------------------------------------------


def load_hilly_route() -> Route:
    """The 118 km hilly test route (``solvers/data/routes/hilly_118km.json``; how it was made is in
    the file's ``description`` and in docs/mpc.md)."""
    import json
    from importlib import resources

    text = resources.files("solvers").joinpath("data/routes/hilly_118km.json").read_text()
    data = json.loads(text)
    return Route.from_elevation(
        data["s_m"],
        data["elevation_m"],
        np.asarray(data["speed_limit_kmh"], dtype=float) / 3.6,
        initial_speed_mps=float(data["initial_speed_kmh"]) / 3.6,
        final_speed_mps=float(data["final_speed_kmh"]) / 3.6,
        name=str(data["name"]),
    )


@dataclass(frozen=True, slots=True, eq=False)
class _Grid:
    s_m: FloatArray
    ds_m: FloatArray
    sin_grade: FloatArray
    cos_grade: FloatArray
    v_max_mps: FloatArray  # node upper bound
    v_min_mps: FloatArray  # node lower bound
    fixed: npt.NDArray[np.bool_]  # node speed fixed (ends, stops)
    dwell_s: FloatArray  # standing time at node


def _make_grid(problem: PlanningProblem, intervals: int, min_speed_mps: float) -> _Grid:
    route = problem.route
    length = route.length_m
    lim = route.effective_speed_limit_mps
    change = np.concatenate([[False], lim[1:] != lim[:-1], [False]])
    fixed_pts = np.unique(np.concatenate([[0.0, length], route.breaks_m[change], [st.s_m for st in route.stops]]))
    fixed_pts = fixed_pts[np.concatenate([[True], np.diff(fixed_pts) > 1e-3])]
    fixed_pts[-1] = length
    step = length / intervals
    pieces = np.diff(fixed_pts)
    counts = np.maximum(1, np.ceil(pieces / step - 1e-9)).astype(int)
    s = np.concatenate([fixed_pts[i] + pieces[i] * np.arange(counts[i]) / counts[i] for i in range(pieces.size)])
    s = np.concatenate([s, [length]])
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    here = route.speed_limit_at(s)
    before = route.speed_limit_at(np.maximum(s - 1e-6, 0.0))
    vmax = np.minimum(here, before)
    fixed = np.zeros(s.size, dtype=bool)
    fixed[[0, -1]] = True
    vmax[0], vmax[-1] = problem.v0, problem.vf
    dwell = np.zeros(s.size)
    for st in route.stops:
        k = int(np.argmin(np.abs(s - st.s_m)))
        fixed[k] = True
        vmax[k] = 0.0
        dwell[k] += st.dwell_s
    vmin = np.where(fixed, vmax, np.minimum(min_speed_mps, vmax))
    return _Grid(s, np.diff(s), sin_g, cos_g, vmax, vmin, fixed, dwell)


# --- the planning model --------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class Model:
    """Everything the QP needs that does not change between updates (SI units)."""

    grid: _Grid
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
    grid = _make_grid(problem, options.intervals, options.min_speed_mps)
    v_top = float(max(grid.v_max_mps.max(), options.fit_min_speed_mps * 2))
    v_lo = min(options.fit_min_speed_mps, 0.5 * v_top)
    power = fit_battery_power(veh, v_lo, v_top)
    lo, hi = fit_force_limits(veh, min(1.0, v_lo), v_top)
    jw = pref.jerk_weight if options.jerk_weight is None else options.jerk_weight
    return Model(
        grid=grid,
        m_eff_kg=veh.effective_mass_kg,
        f0_n=veh.road_load.f0_n,
        f1_n_per_mps=veh.road_load.f1_n_per_mps,
        f2_n_per_mps2=veh.road_load.f2_n_per_mps2,
        mass_kg=veh.mass_kg,
        power=power,
        force_lo=lo,
        force_hi=hi,
        force_margin=options.force_margin,
        max_accel_mps2=pref.max_accel_mps2,
        max_decel_mps2=pref.max_decel_mps2,
        max_jerk_mps3=pref.max_jerk_mps3,
        accel_weight=options.accel_weight,
        jerk_weight=jw,
    )


def _interval_time_s(model: Model, e_j: FloatArray) -> FloatArray:
    v = model.speed_mps(e_j)
    s = v[:-1] + v[1:]
    return np.asarray(2.0 * model.grid.ds_m / np.maximum(s, 1e-9))


def _trip_time_s(model: Model, e_j: FloatArray) -> float:
    return float(_interval_time_s(model, e_j).sum() + model.grid.dwell_s.sum())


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
    dt = _interval_time_s(model, traj.e_j)
    e_mean = 0.5 * (traj.e_j[:-1] + traj.e_j[1:])
    f = traj.force_n
    energy = (p.p0_w + time_costate_w) * dt + g.ds_m * (
        p.p1_w_per_mps3 * 2.0 * e_mean / model.m_eff_kg + p.p2 * f + p.p3_per_n * f * f
    )
    v_mean = model.speed_mps(e_mean)
    comfort = g.ds_m * (model.accel_weight * traj.a_mps2[:-1] ** 2 + model.jerk_weight * v_mean * traj.j_per_s2**2)
    return float(np.sum(energy + comfort) + (p.p0_w + time_costate_w) * g.dwell_s.sum())


def _trajectory_from_speeds(model: Model, v_mps: FloatArray) -> Trajectory:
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


# --- the QP --------------------------------------------------------------------------------


class _QPBuilder:
    """Fixed-pattern QP of one window of ``n`` intervals starting at grid interval ``w0``.

    Variables per interval i: ``[E_i, a_i, j_i, b_i, F_i]`` (J, m/s^2, 1/s^2, N, N), then
    ``[E_n, a_n]``; scaled by ``self.scale`` for the solver. Rows: E and a dynamics (2n), force
    definition (n), the hyperbolic parts of the two force limits (2n).
    """

    def __init__(self, model: Model, n: int, solver: str):
        self.model = model
        self.n = n
        nv = _NV * n + 2
        self.nv = nv
        i = np.arange(n)
        ie, ia, ij, ib, iF = _NV * i, _NV * i + 1, _NV * i + 2, _NV * i + 3, _NV * i + 4
        ie1, ia1 = _NV * (i + 1), _NV * (i + 1) + 1
        # Hessian pattern: time term couples E_i, E_{i+1}; diagonal for a, j, F; E_n diagonal.
        hr = [ie, ie1, ie, ie1, ia, ij, iF]
        hc = [ie, ie1, ie1, ie, ia, ij, iF]
        h_rows = np.concatenate(hr)
        h_cols = np.concatenate(hc)
        # E_i appears twice on the diagonal (intervals i-1 and i): sum via one entry each.
        key = h_rows * nv + h_cols
        uniq, inv = np.unique(key, return_inverse=True)
        self._h_inv = inv
        self.h_pattern = SparsePattern.from_triplets(uniq // nv, uniq % nv, (nv, nv))
        r_dyn_e, r_dyn_a, r_force, r_hi, r_lo = i, n + i, 2 * n + i, 3 * n + i, 4 * n + i
        a_rows = np.concatenate([r_dyn_e, r_dyn_e, r_dyn_e, r_dyn_a, r_dyn_a, r_dyn_a,
                                 r_force, r_force, r_force, r_force, r_force,
                                 r_hi, r_hi, r_hi, r_lo, r_lo, r_lo])
        a_cols = np.concatenate([ie1, ie, ia, ia1, ia, ij,
                                 iF, ib, ia, ie, ie1,
                                 iF, ie, ie1, iF, ie, ie1])
        self.a_pattern = SparsePattern.from_triplets(a_rows, a_cols, (5 * n, nv))
        self.qp = SparseQP(solver, self.h_pattern, self.a_pattern)
        # Variable scaling: energies by a kinetic-energy scale, forces by m_eff * 1 m/s^2.
        g = model.grid
        v_ref = max(float(g.v_max_mps.max()), 1.0)
        e_ref = 0.5 * model.m_eff_kg * v_ref**2
        f_ref = model.m_eff_kg
        ds_ref = float(np.mean(g.ds_m))
        sc = np.empty(nv)
        sc[ie], sc[ia], sc[ij], sc[ib], sc[iF] = e_ref, 1.0, 1.0 / ds_ref, f_ref, f_ref
        sc[_NV * n], sc[_NV * n + 1] = e_ref, 1.0
        self.scale = sc
        self.cost_scale = e_ref  # divide the objective by a kinetic-energy scale
        self.last_cpu_time_ms = 0.0  # CPU time of the last backend call (ms)

    def build(
        self, w0: int, lin: Trajectory, time_costate_w: float, fix_upto: int, free_a0: bool,
        fixed_traj: Trajectory,
    ) -> tuple[FloatArray, ...]:
        """Numbers of the QP for the window ``[w0, w0 + n]``, linearised about ``lin``.

        Nodes ``< fix_upto`` (global) and node ``fix_upto`` take their values from ``fixed_traj``
        (executed); ``a`` at node ``fix_upto`` is fixed unless ``free_a0``.
        """
        m = self.model
        n = self.n
        g = m.grid
        sl = slice(w0, w0 + n)
        ds = g.ds_m[sl]
        mass = m.m_eff_kg
        p = m.power
        lam = time_costate_w
        e_hat = np.maximum(lin.e_j[w0 : w0 + n + 1], m.energy_j(np.array(_V_CLAMP_MPS)))
        v_hat = m.speed_mps(e_hat)
        va, vb = v_hat[:-1], v_hat[1:]
        ssum = va + vb
        qa, qb = 1.0 / (mass * va), 1.0 / (mass * vb)
        c_t = (p.p0_w + lam) * 2.0 * ds
        # d(dt)/dE and second derivatives of dt = 2 ds / (v_a + v_b).
        grad_a = -c_t * qa / ssum**2
        grad_b = -c_t * qb / ssum**2
        h_aa = c_t * (2 * qa**2 / ssum**3 + 1.0 / (mass**2 * va**3 * ssum**2))
        h_bb = c_t * (2 * qb**2 / ssum**3 + 1.0 / (mass**2 * vb**3 * ssum**2))
        h_ab = c_t * 2 * qa * qb / ssum**3
        e_hat_mean = 0.5 * (e_hat[:-1] + e_hat[1:])
        v_hat_mean = m.speed_mps(e_hat_mean)
        # Hessian values per triplet (order of hr/hc in __init__), summed into unique entries.
        h_a = 2.0 * m.accel_weight * ds
        h_j = 2.0 * m.jerk_weight * v_hat_mean * ds
        h_f = 2.0 * p.p3_per_n * ds
        trip = np.concatenate([h_aa, h_bb, h_ab, h_ab, h_a, h_j, h_f])
        h_vals = np.bincount(self._h_inv, weights=trip, minlength=self.h_pattern.rows.size).astype(float)
        # The unique keys are sorted, so their order matches the pattern's triplets.
        nv = self.nv
        gvec = np.zeros(nv)
        i = np.arange(n)
        ie, ia, ij, ib, iF = _NV * i, _NV * i + 1, _NV * i + 2, _NV * i + 3, _NV * i + 4
        ie1 = _NV * (i + 1)
        # Linear part of the quadratic model: g = grad - H x_hat for the E terms of time.
        np.add.at(gvec, ie, grad_a - (h_aa * e_hat[:-1] + h_ab * e_hat[1:]))
        np.add.at(gvec, ie1, grad_b - (h_bb * e_hat[1:] + h_ab * e_hat[:-1]))
        # p1 v^3 dt = p1 (2 E_mean / m) ds
        np.add.at(gvec, ie, p.p1_w_per_mps3 * ds / mass)
        np.add.at(gvec, ie1, p.p1_w_per_mps3 * ds / mass)
        gvec[iF] += p.p2 * ds
        # Constraint rows.
        c_e = m.f2_n_per_mps2 * 2.0 / mass * 0.5  # drag per unit of each node's E
        c_e1 = 0.5 * m.f1_n_per_mps / (mass * np.maximum(v_hat_mean, _V_CLAMP_MPS))  # f1 v linearised
        ce = c_e + c_e1
        sin_g, cos_g = g.sin_grade[sl], g.cos_grade[sl]
        f_const = m.f0_n * cos_g + m.mass_kg * GRAVITY_MPS2 * sin_g + m.f1_n_per_mps * (
            v_hat_mean - 2 * c_e1 * e_hat_mean
        )
        # 1/v = sqrt(m / (2 E)) linearised at E_hat_mean (convex: the tangent lies below).
        inv_v = 1.0 / np.maximum(v_hat_mean, _V_CLAMP_MPS)
        d_inv_v = -inv_v / (2.0 * np.maximum(e_hat_mean, m.energy_j(np.array(_V_CLAMP_MPS))))
        inv_v0 = inv_v - d_inv_v * e_hat_mean  # intercept of the tangent
        hi, lo = m.force_hi, m.force_lo
        mg = m.force_margin
        one = np.ones(n)
        a_vals = np.concatenate([
            one, -one, -mass * ds,  # E_{i+1} - E_i - m ds a_i = 0
            one, -one, -ds,  # a_{i+1} - a_i - ds j_i = 0
            one, -one, -mass * one, -ce, -ce,  # F - b - m a - c E_i - c E_{i+1} = f_const
            one, -0.5 * hi.c1_nmps * d_inv_v * mg, -0.5 * hi.c1_nmps * d_inv_v * mg,
            one, -0.5 * lo.c1_nmps * d_inv_v * mg, -0.5 * lo.c1_nmps * d_inv_v * mg,
        ])
        inf = np.inf
        zeros = np.zeros(n)
        lba = np.concatenate([zeros, zeros, f_const, -inf * one, (lo.c0_n + lo.c1_nmps * inv_v0) * mg])
        uba = np.concatenate([zeros, zeros, f_const, (hi.c0_n + hi.c1_nmps * inv_v0) * mg, inf * one])
        # Bounds.
        nodes = slice(w0, w0 + n + 1)
        e_lo = m.energy_j(g.v_min_mps[nodes])
        e_hi = m.energy_j(g.v_max_mps[nodes])
        lbx = np.full(nv, -inf)
        ubx = np.full(nv, inf)
        lbx[_NV * np.arange(n + 1)] = e_lo
        ubx[_NV * np.arange(n + 1)] = e_hi
        a_nodes = _NV * np.arange(n + 1) + 1
        lbx[a_nodes] = -m.max_decel_mps2
        ubx[a_nodes] = m.max_accel_mps2
        if m.max_jerk_mps3 is not None:
            # Time jerk = v * da/ds; bound with the linearisation speed and a small margin.
            jmax = 0.95 * m.max_jerk_mps3 / np.maximum(np.maximum(va, vb), _V_CLAMP_MPS)
            lbx[ij], ubx[ij] = -jmax, jmax
        lbx[ib], ubx[ib] = 0.0, inf
        lbx[iF] = lo.cap_n * mg
        ubx[iF] = hi.cap_n * mg
        # Executed part of the window is fixed.
        k_loc = fix_upto - w0
        if k_loc >= 0:
            fe = fixed_traj.e_j[w0 : fix_upto + 1]
            fa = fixed_traj.a_mps2[w0 : fix_upto + 1]
            idx_e = _NV * np.arange(k_loc + 1)
            lbx[idx_e] = ubx[idx_e] = fe
            idx_a = idx_e + 1
            n_a = k_loc + (0 if free_a0 else 1)
            lbx[idx_a[:n_a]] = ubx[idx_a[:n_a]] = fa[:n_a]
            if k_loc > 0:
                fj = fixed_traj.j_per_s2[w0:fix_upto]
                idx_j = _NV * np.arange(k_loc) + 2
                lbx[idx_j] = ubx[idx_j] = fj
        x_hat = np.zeros(nv)
        x_hat[ie], x_hat[ia], x_hat[ij] = lin.e_j[w0 : w0 + n], lin.a_mps2[w0 : w0 + n], lin.j_per_s2[sl]
        x_hat[ib], x_hat[iF] = lin.brake_n[sl], lin.force_n[sl]
        x_hat[_NV * n], x_hat[_NV * n + 1] = lin.e_j[w0 + n], lin.a_mps2[w0 + n]
        return h_vals, gvec, a_vals, lba, uba, lbx, ubx, x_hat

    def solve(
        self, w0: int, lin: Trajectory, time_costate_w: float, fix_upto: int, free_a0: bool, fixed: Trajectory
    ) -> tuple[Trajectory, int, float]:
        """One QP; returns the window's trajectory, the backend's iterations and the wall time (ms)."""
        h, gvec, a, lba, uba, lbx, ubx, x_hat = self.build(w0, lin, time_costate_w, fix_upto, free_a0, fixed)
        sc = self.scale
        cs = self.cost_scale
        hr, hc = self.h_pattern.rows, self.h_pattern.cols
        ac = self.a_pattern.cols
        lbx_s, ubx_s = lbx / sc, ubx / sc  # equal bounds stay equal: the executed past stays fixed
        res = self.qp.solve(
            h * sc[hr] * sc[hc] / cs, gvec * sc / cs, a * sc[ac], lba, uba,
            lbx_s, ubx_s, np.clip(x_hat / sc, lbx_s, ubx_s),
        )
        self.last_cpu_time_ms = res.cpu_time_ms
        if not res.success:
            raise PlannerError(
                f"the QP ({self.qp.solver_name}) did not solve at grid interval {w0}: status {res.status}"
            )
        x = res.x * sc
        n = self.n
        i = np.arange(n)
        e = np.concatenate([x[_NV * i], [x[_NV * n]]])
        acc = np.concatenate([x[_NV * i + 1], [x[_NV * n + 1]]])
        traj = Trajectory(e, acc, x[_NV * i + 2], x[_NV * i + 3], x[_NV * i + 4])
        return traj, res.iterations, res.time_ms


def _splice(base: Trajectory, part: Trajectory, w0: int) -> Trajectory:
    """``base`` with the window starting at ``w0`` replaced by ``part``."""
    n = part.j_per_s2.size
    e, a = base.e_j.copy(), base.a_mps2.copy()
    j, b, f = base.j_per_s2.copy(), base.brake_n.copy(), base.force_n.copy()
    e[w0 : w0 + n + 1] = part.e_j
    a[w0 : w0 + n + 1] = part.a_mps2
    j[w0 : w0 + n], b[w0 : w0 + n], f[w0 : w0 + n] = part.j_per_s2, part.brake_n, part.force_n
    return Trajectory(e, a, j, b, f)


def _blend(lin: Trajectory, new: Trajectory, beta: float) -> Trajectory:
    """Eq. (65): move the linearisation point towards the new solution."""
    if beta >= 1.0:
        return new
    return Trajectory(
        lin.e_j + beta * (new.e_j - lin.e_j), lin.a_mps2 + beta * (new.a_mps2 - lin.a_mps2),
        lin.j_per_s2 + beta * (new.j_per_s2 - lin.j_per_s2), lin.brake_n + beta * (new.brake_n - lin.brake_n),
        lin.force_n + beta * (new.force_n - lin.force_n),
    )


# --- open-loop SQP (verification) ----------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SQPResult:
    """Open-loop SQP on the whole route at a fixed ``lambda_t``: cost (J) per iteration (index 0 is
    the initial guess), the final trajectory and its node speeds."""

    costs_j: tuple[float, ...]
    trajectory: Trajectory
    speed_mps: FloatArray
    iterations: int
    trip_time_s: float


def solve_sqp(
    problem: PlanningProblem,
    time_costate_w: float,
    options: Mapping[str, Any] | LongHorizonOptions | None = None,
    *,
    max_iterations: int = 30,
    rtol: float = 1e-7,
) -> SQPResult:
    """Full SQP (QPs until the cost stops changing) from the heuristic guess, at fixed ``lambda_t`` (W)."""
    opts = parse_options(LongHorizonOptions, options, PLANNER)
    model = build_model(problem, opts)
    builder = _QPBuilder(model, model.n, opts.qp_solver)
    lin = _initial_guess(problem, model)
    costs = [nlp_cost_j(model, lin, time_costate_w)]
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count is reported
        sol, _, _ = builder.solve(0, lin, time_costate_w, 0, True, lin)
        lin = _blend(lin, sol, opts.linearisation_step)
        costs.append(nlp_cost_j(model, sol, time_costate_w))
        if abs(costs[-1] - costs[-2]) <= rtol * abs(costs[-1]):
            break
    return SQPResult(tuple(costs), lin, model.speed_mps(lin.e_j), it, _trip_time_s(model, lin.e_j))


@dataclass(frozen=True, slots=True, eq=False)
class _Reference:
    """The heuristic driver's profile (the initial guess) and the baseline, computed once."""

    s_m: FloatArray
    speed_mps: FloatArray
    baseline: Evaluation


def _reference(problem: PlanningProblem) -> _Reference:
    s_h, v_h = heuristic_profile(problem)
    if problem.reference_time_s is not None:
        base = cycle_baseline(problem)
    else:  # what solvers.baselines.heuristic_baseline does, without driving the heuristic twice
        base = evaluate(
            problem.vehicle, problem.route, s_h, v_h, initial_speed_mps=problem.v0, final_speed_mps=problem.vf
        )
    return _Reference(s_h, v_h, base)


def _initial_guess(problem: PlanningProblem, model: Model, ref: _Reference | None = None) -> Trajectory:
    ref = ref or _reference(problem)
    v = np.interp(model.grid.s_m, ref.s_m, ref.speed_mps)
    v = np.clip(v, model.grid.v_min_mps, model.grid.v_max_mps)
    return _trajectory_from_speeds(model, v)


# --- closed loop ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LongHorizonRun:
    """The closed loop's result: node positions and speeds (m, m/s) and per-update records."""

    s_m: FloatArray
    speed_mps: FloatArray
    executed: Trajectory
    time_costate_w: tuple[float, ...]
    qp_time_ms: tuple[float, ...]
    qp_iterations: tuple[int, ...]
    qp_cpu_time_ms: tuple[float, ...]
    startup_qp_time_ms: tuple[float, ...]
    update_s_m: tuple[float, ...]
    max_trip_time_s: tuple[float, ...]
    model: Model
    cancelled: bool = False
    notes: tuple[str, ...] = field(default=())


def _max_trip_time_s(problem: PlanningProblem, ref: _Reference) -> tuple[float, str]:
    pref = problem.preferences
    if pref.target_trip_time_s is not None:
        return pref.target_trip_time_s, "target_trip_time_s"
    if pref.max_trip_time_s is not None:
        return pref.max_trip_time_s, "max_trip_time_s"
    return ref.baseline.summary.trip_time_s, _HEURISTIC


def run_closed_loop(
    problem: PlanningProblem,
    options: Mapping[str, Any] | LongHorizonOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
    reference: _Reference | None = None,
) -> LongHorizonRun:
    """Drive the route with one RTI QP and one Newton step on ``lambda_t`` per grid interval.

    The allowed trip time is the user's target or maximum, else the heuristic driver's (eq. 20).
    """
    opts = parse_options(LongHorizonOptions, options, PLANNER)
    ref = reference or _reference(problem)
    model = build_model(problem, opts)
    g = model.grid
    n_all = model.n
    if opts.max_horizon_m is None:
        n_win = n_all
    else:
        n_win = int(min(n_all, max(2, math.ceil(opts.max_horizon_m / float(np.mean(g.ds_m))))))
    builder = _QPBuilder(model, n_win, opts.qp_solver)
    lin = _initial_guess(problem, model, ref)
    # Heuristic interval times give each moving window its share of the allowed time (eq. 20).
    t_h_int = _interval_time_s(model, lin.e_j) + g.dwell_s[:-1]
    t_h_int[-1] += g.dwell_s[-1]  # standing at a stop at the route's end counts too
    t_max, source = _max_trip_time_s(problem, ref)
    pref = problem.preferences
    fixed_lambda = pref.time_weight_w
    veh = problem.vehicle
    lam_max = opts.time_costate_max_w or 2.0 * veh.powertrain.motor.count * veh.powertrain.motor.max_power_w
    lam_min = 0.0
    lam_floor = _COSTATE_FLOOR * lam_max  # log-bisection needs a positive lower end

    executed = lin  # nodes <= k are executed; the rest is the current plan
    t_now = 0.0
    rec_lam: list[float] = []
    rec_ms: list[float] = []  # the one QP of each update (wall)
    rec_cpu: list[float] = []  # and its CPU time
    rec_it: list[int] = []
    start_ms: list[float] = []  # the costate start-up QPs of the first update
    rec_s: list[float] = []
    rec_tmax: list[float] = []
    notes: list[str] = []

    def window(k: int) -> int:
        return min(k, n_all - n_win)

    def f_of(sol: Trajectory, k: int, w0: int, t_allowed: float) -> float:
        """Eq. (45): predicted arrival at the window's end minus the time allowed there."""
        full = _splice(executed, sol, w0)
        e = full.e_j[k : w0 + n_win + 1]
        dt = 2.0 * g.ds_m[k : w0 + n_win] / np.maximum(model.speed_mps(e[:-1]) + model.speed_mps(e[1:]), 1e-9)
        # Standing time at the nodes still ahead, the window's last node included.
        t_end = t_now + float(dt.sum() + g.dwell_s[k : w0 + n_win + 1].sum())
        return t_end - t_allowed

    def allowed(k: int, w0: int) -> float:
        remaining_h = float(t_h_int[k:].sum())
        window_h = float(t_h_int[k : w0 + n_win].sum())
        share = window_h / remaining_h if remaining_h > 0 else 1.0
        return t_now + (t_max_now - t_now) * share

    t_max_now = t_max
    lam = fixed_lambda if fixed_lambda is not None else 0.0
    f_prime_max = -1.0
    lam_prev: float | None = None
    f_prev: float | None = None
    cancelled = False
    for k in range(n_all):
        if cancel is not None and cancel():
            cancelled = True
            break
        if (
            opts.new_max_trip_time_s is not None
            and opts.new_max_trip_time_at_m is not None
            and g.s_m[k] >= opts.new_max_trip_time_at_m
            and t_max_now != opts.new_max_trip_time_s
        ):
            t_max_now = opts.new_max_trip_time_s
            notes.append(f"allowed arrival changed to {t_max_now:.1f} s at s_m={g.s_m[k]:.0f}")
        w0 = window(k)
        t_allow = allowed(k, w0)
        free_a0 = k == 0
        if fixed_lambda is None and k == 0:
            # Eq. (49)-(52): bracket with lambda_min and lambda_max, start on the secant.
            s_lo, _, ms_lo = builder.solve(w0, lin, lam_min, k, free_a0, executed)
            s_hi, _, ms_hi = builder.solve(w0, lin, lam_max, k, free_a0, executed)
            f_max = f_of(s_lo, k, w0, t_allow)
            f_min = f_of(s_hi, k, w0, t_allow)
            if f_min > 0:
                fastest = t_allow + f_min
                if source != _HEURISTIC:
                    raise InfeasibleRouteError(
                        f"the allowed trip time {t_max_now:.1f} s cannot be met on this {n_all}-interval grid: "
                        f"even lambda_t = {lam_max:.0f} W arrives after {fastest:.1f} s",
                        s_m=float(g.s_m[-1]), constraint="trip_time", needed=t_max_now, limit=fastest,
                        loc=("preferences", source),
                    )
                notes.append(
                    f"the heuristic driver's {t_max_now:.1f} s is not reachable on the {n_all}-interval grid "
                    f"(fastest {fastest:.1f} s); driving at lambda_t = lambda_max"
                )
            f_prime_max = (f_max - f_min) / (lam_min - lam_max)
            start_ms.extend([ms_lo, ms_hi])
            lam = lam_min - f_max / f_prime_max if f_max > 0 else lam_min  # eq. (52)
            if f_max > 0 and opts.initial_costate_iterations > 0:
                # f is strongly convex in lambda_t (crawling at lambda_min takes very long), so the
                # chord of eq. (52) lands far from the root. Bisection in log(lambda_t) on the same
                # linearisation refines the start; the bracket's chord slope then serves as f'_max.
                lo_pt, hi_pt = (lam_floor, math.inf), (lam_max, f_min)
                for _ in range(opts.initial_costate_iterations):
                    lam = math.sqrt(lo_pt[0] * hi_pt[0])
                    s_mid, _, ms_mid = builder.solve(w0, lin, lam, k, free_a0, executed)
                    start_ms.append(ms_mid)
                    f_mid = f_of(s_mid, k, w0, t_allow)
                    if f_mid > 0:
                        lo_pt = (lam, f_mid)
                    else:
                        hi_pt = (lam, f_mid)
                    if abs(f_mid) <= _COSTATE_TOL * t_allow:
                        break
                if math.isfinite(lo_pt[1]) and hi_pt[1] < lo_pt[1]:
                    f_prime_max = (hi_pt[1] - lo_pt[1]) / (hi_pt[0] - lo_pt[0])
                    lam = lo_pt[0] - lo_pt[1] / f_prime_max
        sol, iters, ms = builder.solve(w0, lin, lam, k, free_a0, executed)
        rec_lam.append(lam)
        rec_ms.append(ms)
        rec_cpu.append(builder.last_cpu_time_ms)
        rec_it.append(iters)
        rec_s.append(float(g.s_m[k]))
        rec_tmax.append(t_max_now)
        if fixed_lambda is None:
            f_now = f_of(sol, k, w0, t_allow)
            slope = f_prime_max
            if lam_prev is not None and f_prev is not None and abs(lam - lam_prev) > 1e-9:
                secant = (f_now - f_prev) / (lam - lam_prev)  # eq. (48)
                slope = min(secant, f_prime_max)  # eq. (47): never a flatter slope than the bracket's
            lam_prev, f_prev = lam, f_now
            step = lam - f_now / slope  # eq. (46)
            # One Newton step per update, at most a factor of 2 either way: f is so convex near
            # lambda_min that an overshoot there would make the vehicle crawl for an update.
            lam = float(np.clip(step, max(0.5 * lam, lam_floor), min(2.0 * lam, lam_max)))
        # Plan and linearisation point (eq. 65) for the rest of the route.
        planned = _splice(executed, sol, w0)
        lin = _blend(lin, planned, opts.linearisation_step)
        # Plant: the evaluation model over interval k with the acceleration decided for it.
        executed, t_step = _plant_step(problem, model, executed, planned, k)
        t_now += t_step
        if progress is not None:
            progress((k + 1) / n_all)
    return LongHorizonRun(
        s_m=g.s_m,
        speed_mps=model.speed_mps(executed.e_j),
        executed=executed,
        time_costate_w=tuple(rec_lam),
        qp_time_ms=tuple(rec_ms),
        qp_iterations=tuple(rec_it),
        qp_cpu_time_ms=tuple(rec_cpu),
        startup_qp_time_ms=tuple(start_ms),
        update_s_m=tuple(rec_s),
        max_trip_time_s=tuple(rec_tmax),
        model=model,
        cancelled=cancelled,
        notes=tuple(notes),
    )


def _plant_step(
    problem: PlanningProblem, model: Model, executed: Trajectory, planned: Trajectory, k: int
) -> tuple[Trajectory, float]:
    """Drive interval ``k`` on the evaluation model; returns the executed trajectory and the time (s).

    The acceleration of interval k is the executed state ``a_k``; if the powertrain cannot give it
    (a torque-envelope miss), the plant accelerates as hard as it can instead.
    """
    g = model.grid
    veh = problem.vehicle
    e_k = executed.e_j[k]
    a_k = executed.a_mps2[k] if k > 0 else planned.a_mps2[0]
    v_k = float(model.speed_mps(np.array(e_k)))
    ds = float(g.ds_m[k])

    def respond(a: float) -> tuple[float, bool]:
        e1 = max(e_k + model.m_eff_kg * a * ds, 0.0)
        v1 = float(model.speed_mps(np.array(e1)))
        dt = 2 * ds / max(v_k + v1, 1e-9)
        r = interval_response(
            veh, np.array([v_k]), np.array([v1]), np.array([dt]), np.array([ds]),
            g.sin_grade[k : k + 1], g.cos_grade[k : k + 1],
        )
        return dt, bool(r.miss[0])

    dt, miss = respond(a_k)
    if miss:
        lo, hi = -model.max_decel_mps2, a_k
        for _ in range(40):  # bisection on the largest acceleration the motors give
            mid = 0.5 * (lo + hi)
            if respond(mid)[1]:
                hi = mid
            else:
                lo = mid
        a_k = lo
        dt, _ = respond(a_k)
    # The plant's speed controller saturates at the node's bounds (the QP meets them only to its
    # tolerance); the interval's acceleration follows from the speeds reached.
    e_next = e_k + model.m_eff_kg * a_k * ds
    e_next = float(np.clip(e_next, model.energy_j(g.v_min_mps[k + 1]), model.energy_j(g.v_max_mps[k + 1])))
    a_k = (e_next - e_k) / (model.m_eff_kg * ds)
    e = executed.e_j.copy()
    a = executed.a_mps2.copy()
    j = executed.j_per_s2.copy()
    b = executed.brake_n.copy()
    f = executed.force_n.copy()
    e[k + 1:] = planned.e_j[k + 1:]
    a[k + 1:] = planned.a_mps2[k + 1:]
    j[k:], b[k:], f[k:] = planned.j_per_s2[k:], planned.brake_n[k:], planned.force_n[k:]
    a[k] = a_k
    e[k + 1] = e_next
    # Keep the fixed past consistent with the dynamics a_{i+1} = a_i + ds_i j_i.
    if k > 0:
        j[k - 1] = (a[k] - a[k - 1]) / g.ds_m[k - 1]
    j[k] = (a[k + 1] - a[k]) / g.ds_m[k]
    return Trajectory(e, a, j, b, f), dt + float(g.dwell_s[k])


# --- the planner entry point ---------------------------------------------------------------


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan ``problem`` with the closed-loop RTI MPC; every reported number comes from ``evaluate``."""
    opts = parse_options(LongHorizonOptions, options, PLANNER)
    t0 = time.perf_counter()
    ref = _reference(problem)
    run = run_closed_loop(problem, opts, progress=progress, cancel=cancel, reference=ref)
    elapsed_ms = 1e3 * (time.perf_counter() - t0)
    pref = problem.preferences
    base = ref.baseline
    m = run.model
    extras: dict[str, Any] = {
        "mode": MODE,
        "qp_solver": opts.qp_solver,
        "updates": len(run.time_costate_w),
        "update_time_ms_median": statistics.median(run.qp_time_ms) if run.qp_time_ms else 0.0,
        "update_time_ms_p90": float(np.percentile(run.qp_time_ms, 90)) if run.qp_time_ms else 0.0,
        "update_time_ms_max": max(run.qp_time_ms) if run.qp_time_ms else 0.0,
        "update_cpu_time_ms_median": statistics.median(run.qp_cpu_time_ms) if run.qp_cpu_time_ms else 0.0,
        "time_costate": run.time_costate_w[-1] if run.time_costate_w else 0.0,
        "startup_qps": len(run.startup_qp_time_ms),
        "startup_time_ms": sum(run.startup_qp_time_ms),
        "intervals": m.n,
        "horizon": "shrinking" if opts.max_horizon_m is None else f"moving, at most {opts.max_horizon_m:g} m",
        "fit_rmse_kw": m.power.rmse_w / 1e3,
        "power_fit": {
            "p0_w": m.power.p0_w, "p1_w_per_mps3": m.power.p1_w_per_mps3, "p2": m.power.p2,
            "p3_per_n": m.power.p3_per_n,
        },
        "force_limits": {
            "upper": {"cap_n": m.force_hi.cap_n, "y0_n": m.force_hi.c0_n, "y1_nmps": m.force_hi.c1_nmps},
            "lower": {"cap_n": m.force_lo.cap_n, "x0_n": m.force_lo.c0_n, "x1_nmps": m.force_lo.c1_nmps},
        },
        "max_trip_time_s": run.max_trip_time_s[-1] if run.max_trip_time_s else None,
    }
    if opts.record_updates:
        extras["per_update"] = {
            "s_m": list(run.update_s_m),
            "time_costate_w": list(run.time_costate_w),
            "qp_time_ms": list(run.qp_time_ms),
            "qp_cpu_time_ms": list(run.qp_cpu_time_ms),
            "qp_iterations": list(run.qp_iterations),
        }
    stats = SolverStats(
        name=f"{PLANNER}/{MODE} (RTI-SQP, {opts.qp_solver})",
        solve_time_ms=elapsed_ms,
        iterations=len(run.qp_time_ms) + len(run.startup_qp_time_ms),
        extras=extras,
    )
    if run.cancelled:
        return Plan(PLANNER, Status.CANCELLED, None, stats, baseline=base, detail="cancelled by the caller")
    ev = _evaluate(problem, run)
    status = Status.FEASIBLE if ev.feasible else Status.INFEASIBLE
    warnings = list(run.notes)
    detail = ""
    if not ev.feasible:
        detail = "; ".join(v.describe() for v in ev.violations[:3])
    if pref.target_trip_time_s is not None or pref.max_trip_time_s is not None or pref.time_weight_w is None:
        t_allowed = run.max_trip_time_s[-1]
        late = ev.summary.trip_time_s - t_allowed
        if late > 0.002 * t_allowed:
            warnings.append(f"arrives {late:.1f} s after the allowed {t_allowed:.1f} s")
    return Plan(PLANNER, status, ev, stats, baseline=base, warnings=tuple(warnings), detail=detail)


def _evaluate(problem: PlanningProblem, run: LongHorizonRun) -> Evaluation:
    pref = problem.preferences
    v = run.speed_mps.copy()
    v[0], v[-1] = problem.v0, problem.vf
    return evaluate(
        problem.vehicle, problem.route, run.s_m, v,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2,
        max_jerk_mps3=pref.max_jerk_mps3,
    )
