"""The QP of one car-following MPC step (Dehkordi et al., eq. 28 and 40, on a time grid).

``p`` steps of ``dt``, per step ``[a, b, F, slack, s', v']``: ``a`` (m/s^2) the step's constant
acceleration, ``b >= 0`` (N) the friction brake, ``F`` (N) the motor force at the wheel,
``slack`` (m) the TIV/TTC shortfall, ``s'``/``v'`` (m, m/s) the state at the step's end (positions
relative to the ego's). Rows per step (7): speed and position dynamics, the force balance
``F - b = m a + F_res(v_bar)``, the linearised traction and regeneration limits at
``v_bar = v' - dt a / 2``, TIV and TTC; then the jerk rows ``a_k - a_{k-1}``. Variables are
scaled (forces by the effective mass), and so is the cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.planners.mpc.car_following.options import CarFollowingOptions
from solvers.planners.mpc.car_following.weights import step_weights
from solvers.planners.mpc.closed_loop import Solve
from solvers.planners.mpc.fit import VehicleFit
from solvers.planners.mpc.qp import SparsePattern, SparseQP
from solvers.problem import Preferences
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = ["FORCE_MARGIN", "V_CLAMP_MPS", "Ego", "StepArgs", "StepQP", "StepSolution"]

FloatArray = npt.NDArray[np.float64]

_NV = 6  # variables per step: a, brake, F, slack, s_next, v_next
V_CLAMP_MPS = 0.5  # 1/v is linearised at no lower speed
FORCE_MARGIN = 0.99  # the fitted force limits are used at 99 % (a safety factor on the fit)
_NO_JERK_LIMIT_MPS2 = 100.0  # change of acceleration per step (m/s^2) that stands for "no limit"
_REGULARISATION = 1e-6  # J per (unit)^2 on brake force and position, per kg of effective mass
# Looser than the long-horizon defaults: a 0.5 s step needs 1e-5 m/s, not 1e-7.
_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 20000, "polish": True}},
}


@dataclass(frozen=True, slots=True, eq=False)
class Ego:
    """The ego vehicle as the step problem sees it: the vehicle, its effective mass, its fit, the comfort limits."""

    vehicle: Vehicle
    m_eff_kg: float
    fit: VehicleFit
    pref: Preferences


@dataclass(frozen=True, slots=True, eq=False)
class StepArgs:
    """One step's inputs: the ego's speed (m/s) and last acceleration, the linearisation speeds and
    forces per step, the vehicle ahead (position relative to the ego, m; speed), the target and the
    speed cap per step (m/s), the room to the next stop or the route's end (m), the grade."""

    v0: float
    a_prev: float
    v_hat: FloatArray
    f_hat: FloatArray
    lead_s: FloatArray
    lead_v: FloatArray
    v_target: FloatArray
    v_cap: FloatArray
    s_cap: float
    sin_g: FloatArray
    cos_g: FloatArray
    s_hi: FloatArray | None = None  # per-step position bounds (m, relative; traffic signals), None = free
    s_lo: FloatArray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class StepSolution:
    """Per step: acceleration, brake and motor force, end position and speed, slack."""

    accel_mps2: FloatArray
    brake_n: FloatArray
    force_n: FloatArray
    s_next_m: FloatArray
    v_next_mps: FloatArray
    slack_m: FloatArray


class StepQP:
    """The QP of one MPC step (module docstring), built once per run."""

    def __init__(self, ego: Ego, opts: CarFollowingOptions):
        self.ego, self.opts = ego, opts
        self.weights = step_weights(opts, ego.fit, ego.m_eff_kg)
        p = opts.horizon_steps
        self.p = p
        nv = _NV * p
        self.nv = nv
        k = np.arange(p)
        self.idx = tuple(_NV * k + c for c in range(_NV))
        ia, ib, i_f, isl, is1, iv1 = self.idx
        nxt = k[1:]
        pa, pv, ps = ia[nxt - 1], iv1[nxt - 1], is1[nxt - 1]  # previous step's a, v', s'
        # Hessian: a (diagonal and the jerk coupling with the previous step), F, slack, v'.
        self._h_rows = np.concatenate([ia, i_f, isl, iv1, ia[nxt], pa, ib, is1])
        self._h_cols = np.concatenate([ia, i_f, isl, iv1, pa, ia[nxt], ib, is1])
        self.h_pattern = SparsePattern.from_triplets(self._h_rows, self._h_cols, (nv, nv))
        rv, rs, rf, rhi, rlo, rtiv, rttc = (7 * k + c for c in range(7))
        rj = 7 * p + k  # jerk rows: a_k - a_{k-1} (a_{-1} is the executed one, on the bounds' side)
        self._a_rows = np.concatenate([
            rv, rv, rv[nxt], rs, rs, rs, rs[nxt], rf, rf, rf, rf,
            rhi, rhi, rhi, rlo, rlo, rlo, rtiv, rtiv, rtiv, rttc, rttc, rttc, rj, rj[nxt],
        ])
        self._a_cols = np.concatenate([
            iv1, ia, pv, is1, iv1, ia, ps, i_f, ia, ib, iv1,
            i_f, iv1, ia, i_f, iv1, ia, is1, iv1, isl, is1, iv1, isl, ia, pa,
        ])
        self.a_pattern = SparsePattern.from_triplets(self._a_rows, self._a_cols, (8 * p, nv))
        self.qp = SparseQP(opts.qp_solver, self.h_pattern, self.a_pattern, _SOLVER_OPTIONS.get(opts.qp_solver))
        sc = np.ones(nv)
        sc[ib], sc[i_f] = ego.m_eff_kg, ego.m_eff_kg  # forces in units of m_eff * 1 m/s^2
        self.scale = sc

    def _mean_speed(self, a: StepArgs) -> FloatArray:
        v_prev_hat = np.concatenate([[a.v0], a.v_hat[:-1]])
        return np.maximum(0.5 * (v_prev_hat + a.v_hat), V_CLAMP_MPS)  # mean speed of each step

    def _cost(self, a: StepArgs, vb: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hessian values and linear cost (J): the energy dt (p0 + p1 v^3 + p2 v F + p3 v F^2) of
        eq. (40), the pull to the target, the change of acceleration, the slack."""
        opts, p, m = self.opts, self.p, self.ego.m_eff_kg
        dt, pw, w = opts.step_s, self.ego.fit.power, self.weights
        wj = w.jerk / dt
        count = np.full(p, 2.0)
        count[-1] = 1.0  # the last step's acceleration has no successor
        h_off = np.full(p - 1, -2.0 * wj)
        # A tiny curvature on brake force and position keeps the KKT system regular (1e-6 of the
        # scaled units: far below anything the energy can tell apart).
        h_reg = np.full(p, _REGULARISATION * m)  # position (m): 1e-6 once scaled (the cost over m)
        h = np.concatenate([2.0 * wj * count, 2.0 * pw.p3_per_n * vb * dt, np.full(p, 2.0 * w.slack),
                            2.0 * w.target * dt + 6.0 * pw.p1_w_per_mps3 * vb * dt, h_off, h_off,
                            h_reg / m**2, h_reg])  # brake (N, scaled by m): 1e-6 once scaled
        ia, _ib, i_f, isl, _is1, iv1 = self.idx
        g = np.zeros(self.nv)
        g[ia[0]] -= 2.0 * wj * a.a_prev
        # p2 v_bar F linearised (a bilinear term: no curvature kept), v_bar = v' - dt a / 2.
        g[i_f] += pw.p2 * vb * dt
        g[iv1] += pw.p2 * a.f_hat * dt
        g[ia] -= pw.p2 * a.f_hat * dt * dt / 2.0
        g[iv1] += -3.0 * pw.p1_w_per_mps3 * vb**2 * dt  # p1 v^3 about v_hat (with the Hessian above)
        g[iv1] += -2.0 * w.target * dt * a.v_target
        g[isl] += w.slack
        return h, g

    def _rows(self, a: StepArgs, vb: FloatArray, max_jerk_mps3: float | None) -> tuple[FloatArray, ...]:
        """Constraint values (per triplet) and row bounds."""
        ego, opts, p = self.ego, self.opts, self.p
        dt, m = opts.step_s, ego.m_eff_kg
        rl = ego.vehicle.road_load
        # F_res(v_bar) ~ f0 + c1 v_bar (tangent of the quadratic road load).
        c1 = rl.f1_n_per_mps + 2.0 * rl.f2_n_per_mps2 * vb
        f0 = rl.f0_n * a.cos_g + ego.vehicle.mass_kg * GRAVITY_MPS2 * a.sin_g - rl.f2_n_per_mps2 * vb**2
        one = np.ones(p)
        hi, lo = ego.fit.force_hi, ego.fit.force_lo
        inv_v = 1.0 / vb
        d_inv = -(inv_v**2)  # d(1/v)/dv at v_hat: the tangent lies below the convex 1/v
        y1d, x1d = FORCE_MARGIN * hi.c1_nmps * d_inv, FORCE_MARGIN * lo.c1_nmps * d_inv
        vals = np.concatenate([
            one, -dt * one, -one[1:],
            one, -dt * one, 0.5 * dt * dt * one, -one[1:],
            one, -(m - 0.5 * dt * c1), -one, -c1,
            one, -y1d, 0.5 * dt * y1d, one, -x1d, 0.5 * dt * x1d,
            one, opts.tiv_min_s * one, -one, one, opts.ttc_min_s * one, -one,
            one, -one[1:],
        ])
        first = np.zeros(p)
        first[0] = 1.0
        inf = np.inf
        rows_lo = [a.v0 * first, 0.0 * first, f0, -inf * one,
                   FORCE_MARGIN * (lo.c0_n + lo.c1_nmps * (inv_v - d_inv * vb)), -inf * one, -inf * one]
        rows_hi = [a.v0 * first, 0.0 * first, f0, FORCE_MARGIN * (hi.c0_n + hi.c1_nmps * (inv_v - d_inv * vb)),
                   inf * one, a.lead_s - opts.min_gap_m, a.lead_s + opts.ttc_min_s * a.lead_v]
        lba, uba = np.empty(8 * p), np.empty(8 * p)
        for c in range(7):
            lba[c : 7 * p : 7] = rows_lo[c]
            uba[c : 7 * p : 7] = rows_hi[c]
        # No limit: a bound no acceleration change can reach (PIQP drops rows that are infinite
        # on both sides, with a warning).
        dj = _NO_JERK_LIMIT_MPS2 if max_jerk_mps3 is None else max_jerk_mps3 * dt
        lba[7 * p :] = -dj + a.a_prev * first
        uba[7 * p :] = dj + a.a_prev * first
        return vals, lba, uba

    def _bounds(self, a: StepArgs, decel_mps2: float) -> tuple[FloatArray, FloatArray]:
        ia, ib, i_f, isl, is1, iv1 = self.idx
        fit = self.ego.fit
        lbx, ubx = np.full(self.nv, -np.inf), np.full(self.nv, np.inf)
        lbx[ia], ubx[ia] = -decel_mps2, self.ego.pref.max_accel_mps2
        lbx[ib] = 0.0
        lbx[i_f], ubx[i_f] = FORCE_MARGIN * fit.force_lo.cap_n, FORCE_MARGIN * fit.force_hi.cap_n
        lbx[isl] = 0.0
        ubx[is1] = a.s_cap if a.s_hi is None else np.minimum(a.s_cap, a.s_hi)
        if a.s_lo is not None:
            lbx[is1] = a.s_lo
        lbx[iv1], ubx[iv1] = 0.0, a.v_cap
        return lbx, ubx

    def solve(self, args: StepArgs, decel_mps2: float,
              max_jerk_mps3: float | None = None) -> tuple[StepSolution | None, Solve]:
        """One QP, braking down to ``-decel_mps2``, the acceleration changing by at most
        ``max_jerk_mps3 * step_s`` per step (None = free). The solution is None when the QP did
        not converge."""
        vb = self._mean_speed(args)
        h, g = self._cost(args, vb)
        vals, lba, uba = self._rows(args, vb, max_jerk_mps3)
        lbx, ubx = self._bounds(args, decel_mps2)
        sc, cs = self.scale, self.ego.m_eff_kg  # variables x = sc * y; the cost over m_eff
        a_vals = vals * sc[self._a_cols]
        # Each row over its largest coefficient: the linearised traction row carries c1 / v^2 (a
        # 40 t truck's 296 kW at 0.5 m/s: 1.2e6 per m/s) beside the O(1) kinematic rows, and PIQP
        # ran out of its 250 iterations on such steps (docs/mpc.md, "A diesel truck behind a lead").
        row_max = np.zeros(self.a_pattern.shape[0])
        np.maximum.at(row_max, self._a_rows, np.abs(a_vals))
        r = 1.0 / np.maximum(row_max, 1e-12)
        res = self.qp.solve(h * sc[self._h_rows] * sc[self._h_cols] / cs, g * sc / cs, a_vals * r[self._a_rows],
                            lba * r, uba * r, lbx / sc, ubx / sc)
        record = Solve(res.success, res.status, res.iterations, res.time_ms, res.cpu_time_ms)
        if not res.success:
            return None, record
        x = res.x * sc
        ia, ib, i_f, isl, is1, iv1 = self.idx
        return StepSolution(x[ia], x[ib], x[i_f], x[is1], x[iv1], x[isl]), record
