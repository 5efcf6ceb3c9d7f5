"""MPC mode ``car_following``: EcoSafe car following (Dehkordi et al., Sec. II, V-VI).

Two stages, as the paper's Fig. 1:

1. **Long-term target** ``v_tr(s)``: the analytical planner's PMP solution of the route without
   the lead vehicle (``solvers.plan(problem, "analytical")``), with the driver's speed reduction
   tau; if that planner is not built or fails, ``v_c = (1 - tau) V_limit`` (eq. 17/29).
2. **Short-term MPC** behind the lead vehicle, one QP per step (CasADi, ``_mpc_qp``; or the same
   step problem by dynamic programming, ``_mpc_step_dp``, option ``short_term_solver``): minimise the
   battery energy (eq. 40 fit of ``_mpc_fit``) plus the pull to the target speed, subject to the
   speed limits and ``v <= v_tr`` (eq. 28), comfort limits, the traction envelope (the Appendix B
   inner approximations), the minimum gap, ``TIV >= TIV_min`` and ``TTC >= TTC_min`` (eq. 28).
   Regeneration is bounded by the regen envelope; the rest of a braking demand goes to the
   friction brake (blended braking, eq. 25). The jerk limit is a constraint that gives way to the
   minimum gap; stops along the route are served (the next stop bounds the position).

Deviation from the paper, on purpose: the short-term problem is posed on a **time** grid (step
``step_s``) rather than on distance. The lead vehicle's trajectory is known (a trace) or predicted
(constant acceleration) in time, so on a time grid the gap, TIV and TTC constraints are *linear
and exact*; on a distance grid they would need a linearised arrival time, and a linearisation
error is not acceptable in a safety constraint. The energy objective is the same (the time grid
gives ``P dt`` directly instead of ``P/v ds``).

The closed loop drives the core evaluation model's kinematics (the plan is the executed time
trace, scored with ``solvers.evaluate.evaluate_trace``); TIV and TTC are soft (heavily penalised
slack) so the QP stays feasible after a cut-in, and the gap is checked at every step.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.baselines import baseline
from solvers.errors import EcoplanError, PlannerError, ProblemError
from solvers.evaluate import Evaluation, evaluate_trace
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners._mpc_fit import BatteryPowerFit, ForceLimit, fit_battery_power, fit_force_limits
from solvers.planners._mpc_qp import QP_SOLVERS, SparsePattern, SparseQP
from solvers.planners._mpc_step_dp import StepDP, StepDPModel
from solvers.planners._options import parse_options
from solvers.problem import PlanningProblem, Preferences
from solvers.status import Status
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = [
    "MODE",
    "CarFollowingOptions",
    "CarFollowingRun",
    "LeadVehicle",
    "plan",
    "run_closed_loop",
    "tau_sweep",
]

MODE = "car_following"
PLANNER = "mpc"
FloatArray = npt.NDArray[np.float64]
KMH = 1 / 3.6

_NV = 6  # variables per step: a, brake, F, slack, s_next, v_next
_SLACK_WEIGHT = 1e6  # J per m^2 of TIV/TTC shortfall: far above any energy at stake
_FAR_M = 1e5  # a lead this far ahead is no constraint
_V_CLAMP_MPS = 0.5  # 1/v is linearised at no lower speed


@dataclass(frozen=True, slots=True)
class LeadVehicle:
    """The lead vehicle's true motion: a time trace (s, m/s), or a constant-acceleration start.

    ``initial_gap_m``: bumper-to-bumper distance at t = 0. With a trace the lead follows it and
    then holds its last speed; with ``speed_mps``/``accel_mps2`` it accelerates constantly, never
    below 0 m/s nor above ``max_speed_mps``.
    """

    initial_gap_m: float
    time_s: tuple[float, ...] | None = None
    speed_trace_mps: tuple[float, ...] | None = None
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    max_speed_mps: float = math.inf

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> LeadVehicle:
        """From the API's ``options.lead_vehicle`` (km/h inside, as api.md spells it)."""
        if not isinstance(data, Mapping) or "initial_gap_m" not in data:
            raise ProblemError("needs initial_gap_m and either trace or speed_kmh", ("lead_vehicle",))
        gap = float(data["initial_gap_m"])
        if not (math.isfinite(gap) and gap > 0):
            raise ProblemError(f"must be > 0 m; got {gap!r}", ("lead_vehicle", "initial_gap_m"))
        if "trace" in data:
            tr = data["trace"]
            t = np.asarray(tr.get("time_s", []), dtype=float)
            v = np.asarray(tr.get("speed_kmh", []), dtype=float) * KMH
            if t.ndim != 1 or t.size < 2 or v.shape != t.shape:
                raise ProblemError("needs at least 2 times with one speed each", ("lead_vehicle", "trace"))
            if np.any(np.diff(t) <= 0) or np.any(v < 0) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
                raise ProblemError("times must increase and speeds be finite and >= 0", ("lead_vehicle", "trace"))
            return cls(gap, tuple((t - t[0]).tolist()), tuple(v.tolist()))
        if "speed_kmh" not in data:
            raise ProblemError("needs trace or speed_kmh", ("lead_vehicle",))
        v0 = float(data["speed_kmh"]) * KMH
        a0 = float(data.get("accel_mps2", 0.0))
        if not (math.isfinite(v0) and v0 >= 0 and math.isfinite(a0)):
            raise ProblemError("speed_kmh must be >= 0 and accel_mps2 finite", ("lead_vehicle",))
        return cls(gap, speed_mps=v0, accel_mps2=a0)

    def state(self, t_s: FloatArray, start_m: float = 0.0) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position of the rear bumper (m, ego's s frame), speed (m/s) and acceleration at ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        if self.time_s is not None and self.speed_trace_mps is not None:
            tt = np.asarray(self.time_s)
            vv = np.asarray(self.speed_trace_mps)
            ss = np.concatenate([[0.0], np.cumsum(0.5 * (vv[1:] + vv[:-1]) * np.diff(tt))])
            v = np.interp(t, tt, vv)
            s = np.interp(t, tt, ss) + np.maximum(t - tt[-1], 0.0) * vv[-1]
            acc = np.interp(t, tt[:-1], np.diff(vv) / np.diff(tt), right=0.0)
            acc = np.where(t >= tt[-1], 0.0, acc)
            return s + start_m + self.initial_gap_m, v, acc
        return _constant_accel(t, self.speed_mps, self.accel_mps2, self.max_speed_mps, start_m + self.initial_gap_m)


def _constant_accel(
    t: FloatArray, v0: float, a0: float, v_cap: float, s0: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant acceleration from (s0, v0), saturating at 0 and ``v_cap`` (the paper's prediction)."""
    t = np.asarray(t, dtype=float)
    if a0 < 0:
        t_sat = v0 / -a0
        v_sat = 0.0
    elif a0 > 0 and math.isfinite(v_cap):
        t_sat = max(v_cap - v0, 0.0) / a0
        v_sat = max(v_cap, v0)
    else:
        t_sat, v_sat = math.inf, v0
    tc = np.minimum(t, t_sat)
    v = v0 + a0 * tc
    s = s0 + v0 * tc + 0.5 * a0 * tc * tc + np.maximum(t - t_sat, 0.0) * v_sat
    acc = np.where(t < t_sat, a0, 0.0)
    return s, np.where(t >= t_sat, v_sat, v), acc


@dataclass(frozen=True, slots=True)
class CutIn:
    """At ``time_s`` a vehicle cuts in ``gap_m`` ahead at ``speed_mps`` and keeps ``accel_mps2``."""

    time_s: float
    gap_m: float
    speed_mps: float
    accel_mps2: float = 0.0


@dataclass(frozen=True, slots=True)
class CarFollowingOptions:
    """Options of MPC mode ``car_following`` (units in the names).

    - ``lead_vehicle`` (required): ``{"trace": {"time_s", "speed_kmh"}, "initial_gap_m"}`` or
      ``{"speed_kmh", "accel_mps2", "initial_gap_m"}`` (api.md).
    - ``lead_prediction`` ("constant_accel"): how the MPC predicts the lead: from its current
      speed and acceleration (the paper), or ``"trace"`` (the whole trace known in advance).
    - ``tiv_min_s`` (2.0), ``ttc_min_s`` (6.0), ``min_gap_m`` (5.0): eq. (28); ``min_gap_m`` is
      the l of ``gap >= v TIV_min + l``.
    - ``step_s`` (0.5): MPC time step (s); ``horizon_steps`` (24): prediction steps.
    - ``target`` ("analytical"): long-term target; "analytical" falls back to "speed_reduction"
      (``(1 - tau) V``, eq. 17) when the analytical planner is not built or fails.
    - ``target_weight`` (200.0): J per (m/s)^2 per s pulling the speed to the target.
    - ``jerk_weight`` (50.0): J s per (m/s^2)^2 on the change of acceleration between steps.
    - ``short_term_solver`` ("qp"): how each step's problem is solved: ``"qp"`` (a sparse QP,
      ``qp_solver``) or ``"dp"`` (dynamic programming on a speed lattice, ``_mpc_step_dp``; the
      paper's DP idea). Both meet the same constraints; the QP is the default: 4-7x faster per step
      (1.7 against 12.1 ms wall, 2.4 against 9.3 ms CPU on the bench route) and better where a gap constraint binds (the
      DP keeps one path per lattice speed; docs/mpc.md, bench/bench_mpc_car_following.py).
    - ``dp_accel_step_mps2`` (0.1): the DP's acceleration lattice step (m/s^2).
    - ``qp_solver`` ("piqp"): CasADi conic plugin; piqp solved every step of the benchmark
      scenarios (OSQP and qrqp stalled on some, see bench/bench_mpc_car_following.py).
    - ``cut_in`` (None): ``{"time_s", "gap_m", "speed_kmh", "accel_mps2"}``: a vehicle cuts in.
    - ``max_time_s`` (None): stop the simulation after this long (default: 3x the target's time).
    - ``emergency_decel_mps2`` (8.0, about the tyre limit): when the comfort-braking plan would
      enter the minimum gap, that step may brake up to this; None = never beyond comfort.
      An emergency stop breaks ``max_decel_mps2``, so the plan's evaluation flags it.
    """

    lead_vehicle: Mapping[str, Any] | None = None
    lead_prediction: str = "constant_accel"
    tiv_min_s: float = 2.0
    ttc_min_s: float = 6.0
    min_gap_m: float = 5.0
    step_s: float = 0.5
    horizon_steps: int = 24
    target: str = "analytical"
    target_weight: float = 200.0
    jerk_weight: float = 50.0
    short_term_solver: str = "qp"
    dp_accel_step_mps2: float = 0.1
    qp_solver: str = "piqp"
    cut_in: Mapping[str, Any] | None = None
    max_time_s: float | None = None
    emergency_decel_mps2: float | None = 8.0
    lead: LeadVehicle = field(init=False, repr=False, compare=False)
    cut: CutIn | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.lead_vehicle is None:
            raise ProblemError("car following needs options.lead_vehicle", ("lead_vehicle",))
        object.__setattr__(self, "lead", LeadVehicle.from_mapping(self.lead_vehicle))
        if self.lead_prediction not in ("constant_accel", "trace"):
            raise ProblemError(
                f"must be 'constant_accel' or 'trace'; got {self.lead_prediction!r}", ("lead_prediction",)
            )
        for name, lo, unit in (("tiv_min_s", 0.0, "s"), ("ttc_min_s", 0.0, "s"), ("min_gap_m", 0.0, "m")):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= lo):
                raise ProblemError(f"must be >= {lo:g} {unit}; got {v!r}", (name,))
        if not (isinstance(self.step_s, int | float) and 0.05 <= self.step_s <= 5.0):
            raise ProblemError(f"must be in [0.05, 5] s; got {self.step_s!r}", ("step_s",))
        if not (isinstance(self.horizon_steps, int) and 2 <= self.horizon_steps <= 400):
            raise ProblemError(f"must be a whole number from 2 to 400; got {self.horizon_steps!r}", ("horizon_steps",))
        if self.target not in ("analytical", "speed_reduction"):
            raise ProblemError(f"must be 'analytical' or 'speed_reduction'; got {self.target!r}", ("target",))
        for name in ("target_weight", "jerk_weight"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ProblemError(f"must be >= 0; got {v!r}", (name,))
        if self.qp_solver not in QP_SOLVERS:
            raise ProblemError(f"must be one of {sorted(QP_SOLVERS)}; got {self.qp_solver!r}", ("qp_solver",))
        if self.short_term_solver not in ("qp", "dp"):
            raise ProblemError(
                f"must be 'qp' or 'dp'; got {self.short_term_solver!r}", ("short_term_solver",)
            )
        da = self.dp_accel_step_mps2
        if not (isinstance(da, int | float) and math.isfinite(da) and 0.01 <= da <= 1.0):
            raise ProblemError(f"must be in [0.01, 1] m/s^2; got {da!r}", ("dp_accel_step_mps2",))
        cut: CutIn | None = None
        if self.cut_in is not None:
            c = self.cut_in
            try:
                cut = CutIn(float(c["time_s"]), float(c["gap_m"]), float(c["speed_kmh"]) * KMH,
                            float(c.get("accel_mps2", 0.0)))
            except (KeyError, TypeError, ValueError):
                raise ProblemError("needs time_s, gap_m, speed_kmh (and optionally accel_mps2)", ("cut_in",)) from None
            if not (cut.time_s >= 0 and cut.gap_m > 0 and cut.speed_mps >= 0):
                raise ProblemError("time_s >= 0, gap_m > 0 and speed_kmh >= 0 are needed", ("cut_in",))
        object.__setattr__(self, "cut", cut)
        e = self.emergency_decel_mps2
        if e is not None and not (isinstance(e, int | float) and math.isfinite(e) and 0 < e <= 15):
            raise ProblemError(f"must be in (0, 15] m/s^2; got {e!r}", ("emergency_decel_mps2",))
        if self.max_time_s is not None and not (math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ProblemError(f"must be > 0 s; got {self.max_time_s!r}", ("max_time_s",))


# --- the lead as the ego sees it (with an optional cut-in) ---------------------------------


class _Traffic:
    """The vehicle directly ahead at any time: the lead, or the one that cut in."""

    def __init__(self, opts: CarFollowingOptions, v_cap_mps: float):
        # A constant-acceleration lead (or cut-in) keeps to the road's highest limit.
        lead = opts.lead
        if lead.time_s is None and not math.isfinite(lead.max_speed_mps):
            lead = replace(lead, max_speed_mps=max(v_cap_mps, lead.speed_mps))
        self.lead = lead
        self.v_cap = v_cap_mps
        self.cut = opts.cut
        self._cut_state: tuple[float, float] | None = None  # (s at cut-in, v) fixed at cut-in

    def actual(self, t: float, ego_s: float) -> tuple[float, float, float]:
        """Position (m), speed (m/s) and acceleration of the vehicle ahead at time ``t``."""
        if self.cut is not None and t >= self.cut.time_s:
            if self._cut_state is None:
                self._cut_state = (ego_s + self.cut.gap_m, self.cut.time_s)
            s0, t0 = self._cut_state
            s, v, a = _constant_accel(
                np.array([t - t0]), self.cut.speed_mps, self.cut.accel_mps2, max(self.v_cap, self.cut.speed_mps), s0
            )
            return float(s[0]), float(v[0]), float(a[0])
        s, v, a = self.lead.state(np.array([t]))
        return float(s[0]), float(v[0]), float(a[0])

    def predict(self, t_now: float, times: FloatArray, ego_s: float, use_trace: bool) -> tuple[FloatArray, FloatArray]:
        """Predicted position and speed of the vehicle ahead at ``times`` (absolute, s)."""
        cut_active = self.cut is not None and t_now >= self.cut.time_s
        if use_trace and not cut_active:
            s, v, _ = self.lead.state(times)
            return s, v
        s0, v0, a0 = self.actual(t_now, ego_s)
        s, v, _ = _constant_accel(times - t_now, v0, a0, max(self.v_cap, v0), s0)
        return s, v


# --- the short-term QP ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _Ego:
    vehicle: Vehicle
    m_eff_kg: float
    power: BatteryPowerFit
    force_lo: ForceLimit
    force_hi: ForceLimit
    pref: Preferences


class _StepQP:
    """The QP of one MPC step: ``p`` steps of ``dt``, per step ``[a, b, F, slack, s', v']``.

    ``a`` (m/s^2) is the step's constant acceleration, ``b >= 0`` (N) the friction brake, ``F`` (N)
    the motor force at the wheel, ``slack`` (m) the TIV/TTC shortfall, ``s'``/``v'`` (m, m/s) the
    state at the step's end; positions are relative to the ego's current position. Rows per step
    (7): speed and position dynamics, force balance ``F - b = m a + F_res(v_bar)``, the linearised
    traction and regeneration limits at ``v_bar = v' - dt a / 2``, TIV and TTC. Variables are
    scaled (forces by the effective mass) and so is the cost (by the effective mass).
    """

    def __init__(self, ego: _Ego, opts: CarFollowingOptions):
        self.ego, self.opts = ego, opts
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
        r = [7 * k + c for c in range(7)]
        rv, rs, rf, rhi, rlo, rtiv, rttc = r
        self._a_rows = np.concatenate([
            rv, rv, rv[nxt],
            rs, rs, rs, rs[nxt],
            rf, rf, rf, rf,
            rhi, rhi, rhi, rlo, rlo, rlo,
            rtiv, rtiv, rtiv, rttc, rttc, rttc,
        ])
        self._a_cols = np.concatenate([
            iv1, ia, pv,
            is1, iv1, ia, ps,
            i_f, ia, ib, iv1,
            i_f, iv1, ia, i_f, iv1, ia,
            is1, iv1, isl, is1, iv1, isl,
        ])
        # Jerk rows (7p + k): a_k - a_{k-1} (a_{-1} is the executed one, on the bounds' side).
        rj = 7 * p + k
        self._a_rows = np.concatenate([self._a_rows, rj, rj[nxt]])
        self._a_cols = np.concatenate([self._a_cols, ia, pa])
        self.a_pattern = SparsePattern.from_triplets(self._a_rows, self._a_cols, (8 * p, nv))
        self.qp = SparseQP(opts.qp_solver, self.h_pattern, self.a_pattern, _SOLVER_OPTIONS.get(opts.qp_solver))
        m = ego.m_eff_kg
        sc = np.ones(nv)
        sc[ib], sc[i_f] = m, m  # forces in units of m_eff * 1 m/s^2
        self.scale = sc

    def solve(
        self, v0: float, a_prev: float, v_hat: FloatArray, f_hat: FloatArray, lead_s: FloatArray,
        lead_v: FloatArray, v_target: FloatArray, v_cap: FloatArray, s_cap: float, sin_g: FloatArray,
        cos_g: FloatArray, decel_mps2: float, max_jerk_mps3: float | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, int, float]:
        """One QP from speed ``v0`` (m/s); ``lead_s`` relative to the ego (m), ``s_cap`` the room
        to the route end (m), braking down to ``-decel_mps2``, the acceleration changing by at most
        ``max_jerk_mps3 * step_s`` per step (None = free). Returns a, brake, F, s', v' and the
        TIV/TTC slack (m) per step, iterations and time (ms)."""
        ego, opts, p = self.ego, self.opts, self.p
        dt = opts.step_s
        m = ego.m_eff_kg
        veh, pw, pref = ego.vehicle, ego.power, ego.pref
        rl = veh.road_load
        v_prev_hat = np.concatenate([[v0], v_hat[:-1]])
        vb = np.maximum(0.5 * (v_prev_hat + v_hat), _V_CLAMP_MPS)  # mean speed of each step
        # F_res(v_bar) ~ f0 + c1 v_bar (tangent of the quadratic road load).
        c1 = rl.f1_n_per_mps + 2.0 * rl.f2_n_per_mps2 * vb
        f0 = rl.f0_n * cos_g + veh.mass_kg * GRAVITY_MPS2 * sin_g - rl.f2_n_per_mps2 * vb**2
        # --- cost (J): energy dt (p0 + p1 v^3 + p2 v F + p3 v F^2) of eq. (40), the pull to the
        # target, the change of acceleration, the slack.
        wj = opts.jerk_weight / dt
        count = np.full(p, 2.0)
        count[-1] = 1.0  # the last step's acceleration has no successor
        h_a = 2.0 * wj * count
        h_f = 2.0 * pw.p3_per_n * vb * dt
        h_sl = np.full(p, 2.0 * _SLACK_WEIGHT)
        h_v = 2.0 * opts.target_weight * dt + 6.0 * pw.p1_w_per_mps3 * vb * dt
        h_off = np.full(p - 1, -2.0 * wj)
        # A tiny curvature on brake force and position keeps the KKT system regular (1e-6 of the
        # scaled units: far below anything the energy can tell apart).
        h_reg = np.full(p, _REGULARISATION * m)
        h = np.concatenate([h_a, h_f, h_sl, h_v, h_off, h_off, h_reg * m, h_reg])
        ia, ib, i_f, isl, is1, iv1 = self.idx
        g = np.zeros(self.nv)
        g[ia[0]] -= 2.0 * wj * a_prev
        # p2 v_bar F linearised (a bilinear term: no curvature kept), v_bar = v' - dt a / 2.
        g[i_f] += pw.p2 * vb * dt
        g[iv1] += pw.p2 * f_hat * dt
        g[ia] -= pw.p2 * f_hat * dt * dt / 2.0
        g[iv1] += -3.0 * pw.p1_w_per_mps3 * vb**2 * dt  # p1 v^3 about v_hat (with the Hessian above)
        g[iv1] += -2.0 * opts.target_weight * dt * v_target
        g[isl] += _SLACK_WEIGHT
        # --- constraints, values in the order of the pattern's triplets.
        one = np.ones(p)
        hi, lo = ego.force_hi, ego.force_lo
        inv_v = 1.0 / vb
        d_inv = -(inv_v**2)  # d(1/v)/dv at v_hat: the tangent lies below the convex 1/v
        y1d, x1d = _MARGIN * hi.c1_nmps * d_inv, _MARGIN * lo.c1_nmps * d_inv
        a_vals = np.concatenate([
            one, -dt * one, -one[1:],
            one, -dt * one, 0.5 * dt * dt * one, -one[1:],
            one, -(m - 0.5 * dt * c1), -one, -c1,
            one, -y1d, 0.5 * dt * y1d, one, -x1d, 0.5 * dt * x1d,
            one, opts.tiv_min_s * one, -one, one, opts.ttc_min_s * one, -one,
            one, -one[1:],
        ])
        inf = np.inf
        first = np.zeros(p)
        first[0] = 1.0
        rows_lo = [v0 * first, 0.0 * first, f0, -inf * one,
                   _MARGIN * (lo.c0_n + lo.c1_nmps * (inv_v - d_inv * vb)), -inf * one, -inf * one]
        rows_hi = [v0 * first, 0.0 * first, f0, _MARGIN * (hi.c0_n + hi.c1_nmps * (inv_v - d_inv * vb)), inf * one,
                   lead_s - opts.min_gap_m, lead_s + opts.ttc_min_s * lead_v]
        lba = np.empty(8 * p)
        uba = np.empty(8 * p)
        for c in range(7):
            lba[c : 7 * p : 7] = rows_lo[c]
            uba[c : 7 * p : 7] = rows_hi[c]
        # No limit: a bound no acceleration change can reach (PIQP drops rows that are infinite
        # on both sides, with a warning).
        dj = _NO_JERK_LIMIT_MPS2 if max_jerk_mps3 is None else max_jerk_mps3 * dt
        lba[7 * p :] = -dj + a_prev * first
        uba[7 * p :] = dj + a_prev * first
        lbx = np.full(self.nv, -inf)
        ubx = np.full(self.nv, inf)
        lbx[ia], ubx[ia] = -decel_mps2, pref.max_accel_mps2
        lbx[ib] = 0.0
        lbx[i_f], ubx[i_f] = _MARGIN * lo.cap_n, _MARGIN * hi.cap_n
        lbx[isl] = 0.0
        ubx[is1] = s_cap
        lbx[iv1], ubx[iv1] = 0.0, v_cap
        # Scale variables (x = sc * y) and the cost (by m_eff).
        sc = self.scale
        cs = m
        res = self.qp.solve(
            h * sc[self._h_rows] * sc[self._h_cols] / cs, g * sc / cs, a_vals * sc[self._a_cols], lba, uba,
            lbx / sc, ubx / sc,
        )
        if not res.success:
            raise PlannerError(f"the car-following QP ({self.qp.solver_name}) failed: status {res.status}")
        x = res.x * sc
        return x[ia], x[ib], x[i_f], x[is1], x[iv1], x[isl], res.iterations, res.time_ms


_StepSolution = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
_NO_JERK_LIMIT_MPS2 = 100.0  # change of acceleration per step (m/s^2) that stands for "no limit"
_JERK_MARGIN = 0.98  # the jerk limit is planned at 98 %: the solvers meet constraints to a tolerance
_EMERGENCY_GAP_M = 0.05  # predicted intrusion into the minimum gap (m) that calls for emergency braking
_REGULARISATION = 1e-6  # J per (unit)^2 on brake force and position, per kg of effective mass
_MARGIN = 0.99  # the fitted force limits are used at 99 % (a safety factor on the fit)
# Looser than the long-horizon defaults: a 0.5 s step needs 1e-5 m/s, not 1e-7.
_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 20000, "polish": True}},
}


_StepArgs = tuple[float, float, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float,
                  FloatArray, FloatArray]


def _solve_step(
    qp: _StepQP, dp: StepDP | None, args: _StepArgs, decel_mps2: float, jerk_mps3: float | None
) -> tuple[_StepSolution, int, float]:
    """One step's problem by the chosen solver: (a, brake, F, s', v', slack), iterations or DP
    transitions, wall time (ms). Raises PlannerError when it has no solution."""
    if dp is not None:
        v0, a_prev, _vh, _fh, lead_rel, lead_v, v_target, v_cap, s_cap, sin_g, cos_g = args
        r = dp.solve(v0, a_prev, lead_rel, lead_v, v_target, v_cap, s_cap, sin_g, cos_g, decel_mps2, jerk_mps3)
        return (r.accel_mps2, r.brake_n, r.force_n, r.s_next_m, r.v_next_mps, r.slack_m), r.transitions, r.time_ms
    a, b, f, s1, v1, sl, iters, ms = qp.solve(*args, decel_mps2, jerk_mps3)
    return (a, b, f, s1, v1, sl), iters, ms


def _intrusion_m(s_next: FloatArray, lead_rel_m: FloatArray, min_gap_m: float) -> float:
    """How far a plan enters the minimum gap (m): the hard rule (TIV/TTC shortfalls alone are
    recovered comfortably)."""
    return float(np.max(s_next - lead_rel_m)) + min_gap_m


def _step_dp(ego: _Ego, opts: CarFollowingOptions) -> StepDP:
    """The DP of the same step problem (same vehicle fit, limits, weights)."""
    veh, pw, hi, lo = ego.vehicle, ego.power, ego.force_hi, ego.force_lo
    rl = veh.road_load
    return StepDP(StepDPModel(
        m_eff_kg=ego.m_eff_kg, mass_kg=veh.mass_kg, f0_n=rl.f0_n, f1_n_per_mps=rl.f1_n_per_mps,
        f2_n_per_mps2=rl.f2_n_per_mps2, p0_w=pw.p0_w, p1_w_per_mps3=pw.p1_w_per_mps3, p2=pw.p2, p3_per_n=pw.p3_per_n,
        hi_cap_n=hi.cap_n, hi_c0_n=hi.c0_n, hi_c1_nmps=hi.c1_nmps, lo_cap_n=lo.cap_n, lo_c0_n=lo.c0_n,
        lo_c1_nmps=lo.c1_nmps, force_margin=_MARGIN, max_accel_mps2=ego.pref.max_accel_mps2,
        tiv_min_s=opts.tiv_min_s, ttc_min_s=opts.ttc_min_s, min_gap_m=opts.min_gap_m, step_s=opts.step_s,
        target_weight=opts.target_weight, jerk_weight=opts.jerk_weight, slack_weight=_SLACK_WEIGHT,
        accel_step_mps2=opts.dp_accel_step_mps2, v_clamp_mps=_V_CLAMP_MPS,
    ))


# --- long-term target ----------------------------------------------------------------------


def _target_profile(problem: PlanningProblem, opts: CarFollowingOptions) -> tuple[FloatArray, FloatArray, str]:
    """``v_tr(s)`` on nodes (m, m/s) and where it came from."""
    route = problem.route
    if opts.target == "analytical":
        from solvers.planners import available_planners
        from solvers.planners import plan as run_planner

        if "analytical" in available_planners():
            try:
                p = run_planner(problem, "analytical")
            except EcoplanError as err:
                reason = f"the analytical planner failed ({err})"
            else:
                if p.success and p.evaluation is not None:
                    ev = p.evaluation
                    keep = np.concatenate([[True], np.diff(ev.s_m) > 0])  # stops repeat a node
                    return ev.s_m[keep], ev.speed_mps[keep], "analytical (PMP, Wulf Ribelles et al.)"
                reason = f"the analytical planner returned {p.status.value}"
        else:
            reason = "the analytical planner is not built"
    else:
        reason = "asked for"
    # Eq. (17)/(29): v_c = (1 - tau) V_limit, with a comfortable stop at the route's end.
    grid = route.discretise(max(1.0, route.length_m / 2000))
    v = grid.max_speed_mps.copy()
    v[1:-1] *= 1.0 - problem.preferences.speed_reduction
    room = route.length_m - grid.s_m
    v = np.minimum(v, np.sqrt(2.0 * problem.preferences.max_decel_mps2 * 0.8 * room) + problem.vf)
    for s_stop, _ in _inner_stops(problem):  # and to each stop
        before = grid.s_m <= s_stop
        v[before] = np.minimum(v[before], np.sqrt(2.0 * problem.preferences.max_decel_mps2 * 0.8
                                                  * (s_stop - grid.s_m[before])))
    return grid.s_m, v, f"(1 - tau) V_limit, eq. (17) ({reason})"


# --- closed loop ---------------------------------------------------------------------------

_ENVELOPE_DECEL_SHARE = 0.8  # the speed cap brakes at 80 % of max_decel: room for prediction errors


def _braking_envelope(problem: PlanningProblem, decel_mps2: float) -> tuple[FloatArray, FloatArray]:
    """Highest speed (m/s) at each node (m) from which every lower limit ahead and the final
    speed can be reached braking at ``decel_mps2`` (a backward pass)."""
    route = problem.route
    grid = route.discretise(max(1.0, route.length_m / 20_000))
    s = grid.s_m
    v = grid.max_speed_mps.copy()
    # The route's end and the stops are left to the hard position bound and the target speed
    # (which brakes to them): a cap that must reach 0 at predicted positions can make the QP
    # infeasible, and would hold the ego at a stop it has served.
    v[0] = max(v[0], problem.v0)
    v[-1] = route.effective_speed_limit_mps[-1]
    standing = np.flatnonzero(grid.max_speed_mps[1:-1] <= 0.0) + 1
    v[standing] = np.minimum(route.speed_limit_at(s[standing]), route.speed_limit_at(np.maximum(s[standing] - 1e-6, 0)))
    ds = np.diff(s)
    for k in range(s.size - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2.0 * decel_mps2 * ds[k]))
    return s, v


@dataclass(frozen=True, slots=True)
class CarFollowingRun:
    """Closed-loop time traces (s, m, m/s, m/s^2, N) of the ego and the vehicle ahead."""

    t_s: FloatArray
    s_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray
    brake_n: FloatArray
    lead_s_m: FloatArray
    lead_speed_mps: FloatArray
    gap_m: FloatArray
    step_time_ms: tuple[float, ...]
    qp_iterations: tuple[int, ...]
    target_source: str
    reached_end: bool
    cancelled: bool = False
    fallbacks: tuple[str, ...] = ()
    emergency_t_s: tuple[float, ...] = ()
    jerk_relaxed_t_s: tuple[float, ...] = ()  # steps planned without the jerk limit (safety first)
    step_cpu_time_ms: tuple[float, ...] = ()  # CPU time of each step's solves (ms)

    @property
    def tiv_s(self) -> list[float | None]:
        """Gap over ego speed (s); None while standing."""
        return [float(g / v) if v > 1e-6 else None for g, v in zip(self.gap_m, self.speed_mps, strict=True)]

    @property
    def ttc_s(self) -> list[float | None]:
        """Gap over closing speed (s); None when not closing in."""
        closing = self.speed_mps - self.lead_speed_mps
        return [float(g / c) if c > 1e-6 else None for g, c in zip(self.gap_m, closing, strict=True)]


def _inner_stops(problem: PlanningProblem) -> list[tuple[float, float]]:
    """Stops between the route's ends as (s_m, dwell_s), in order. The ego stops there whatever
    the lead does (the lead is traffic: it does not serve the ego's stops)."""
    length = problem.route.length_m
    return sorted((st.s_m, st.dwell_s) for st in problem.route.stops if 0.05 < st.s_m < length - 0.05)


def _stops_served(run: CarFollowingRun, stops: Sequence[tuple[float, float]]) -> str:
    """'' when the trace stands still at every stop for its dwell time, else what went wrong."""
    for s_stop, dwell in stops:
        at = np.flatnonzero((np.abs(run.s_m - s_stop) <= 0.05) & (run.speed_mps <= 1e-6))
        standing = float(run.t_s[at[-1]] - run.t_s[at[0]]) if at.size else -1.0
        if standing < dwell - 1e-6:
            return f"the ego did not stand at the stop at s_m={s_stop:g} for {dwell:g} s"
    return ""


def run_closed_loop(
    problem: PlanningProblem,
    options: Mapping[str, Any] | CarFollowingOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> CarFollowingRun:
    """Drive the route behind the lead vehicle, one QP per ``step_s``."""
    opts = parse_options(CarFollowingOptions, options, PLANNER)
    stops = _inner_stops(problem)
    veh, route, pref = problem.vehicle, problem.route, problem.preferences
    length = route.length_m
    v_top = float(route.effective_speed_limit_mps.max())
    fit_lo = min(2.0, 0.5 * v_top)
    ego = _Ego(veh, veh.effective_mass_kg, fit_battery_power(veh, fit_lo, v_top),
               *fit_force_limits(veh, min(1.0, fit_lo), v_top), pref)
    s_tr, v_tr, source = _target_profile(problem, opts)
    qp = _StepQP(ego, opts)
    dp = _step_dp(ego, opts) if opts.short_term_solver == "dp" else None
    jerk_max = pref.max_jerk_mps3
    jerk_relaxed: list[float] = []
    cpu_ms: list[float] = []
    traffic = _Traffic(opts, v_top)
    dt, p = opts.step_s, opts.horizon_steps
    t_guess = float(np.sum(2 * np.diff(s_tr) / np.maximum(v_tr[1:] + v_tr[:-1], 0.1)))
    max_time = opts.max_time_s or 3.0 * t_guess + 60.0 + sum(d for _, d in stops)
    next_stop = 0  # index into stops of the next one to serve
    ts, ss, vs, accs, brakes, ls, lvs = [0.0], [0.0], [problem.v0], [], [], [], []
    ms: list[float] = []
    its: list[int] = []
    t, s_e, v_e, a_prev = 0.0, 0.0, problem.v0, 0.0
    v_hat = np.full(p, max(v_e, _V_CLAMP_MPS))
    f_hat = np.zeros(p)
    reached, cancelled = False, False
    offsets = np.asarray(dt * np.arange(1, p + 1), dtype=float)
    env_s, env_v = _braking_envelope(problem, _ENVELOPE_DECEL_SHARE * pref.max_decel_mps2)
    fallbacks: list[str] = []
    emergencies: list[float] = []
    emergency_decel = max(opts.emergency_decel_mps2 or 0.0, pref.max_decel_mps2)
    while t < max_time:
        if cancel is not None and cancel():
            cancelled = True
            break
        s_hat = s_e + np.cumsum(0.5 * (np.concatenate([[v_e], v_hat[:-1]]) + v_hat) * dt)
        lead_s, lead_v = traffic.predict(t, t + offsets, s_e, opts.lead_prediction == "trace")
        s_a = np.concatenate([[s_e], s_hat[:-1]])
        sin_g, cos_g = route.mean_sin_cos(np.minimum(s_a, length), np.minimum(np.maximum(s_hat, s_a + 1e-3), length))
        near = np.minimum(s_hat, length)
        # Speed cap: the braking envelope of the limits and the route's end at the predicted
        # positions, and the limit where each step starts (a limit change inside it counts).
        v_lim = np.minimum(np.interp(near, env_s, env_v), route.speed_limit_at(np.clip(s_a, 0.0, length)))
        v_target = np.interp(near, s_tr, v_tr)
        # The position bound: the next stop, or the route's end.
        s_goal = stops[next_stop][0] if next_stop < len(stops) else length
        args: _StepArgs = (v_e, a_prev, v_hat, f_hat, lead_s - s_e, lead_v, v_target, np.maximum(v_lim, 0.0),
                           s_goal - s_e, sin_g, cos_g)
        c_step = time.process_time()
        step_ms, step_its = 0.0, 0
        sol: _StepSolution | None = None
        emergency = False
        if jerk_max is not None:
            # Comfort first: the jerk limit as a constraint. When it cannot keep the minimum gap
            # (a cut-in, a hard-braking lead), safety wins: the step is re-planned without it.
            try:
                sol, n_it, t_ms = _solve_step(qp, dp, args, pref.max_decel_mps2, _JERK_MARGIN * jerk_max)
                step_ms, step_its = step_ms + t_ms, step_its + n_it
            except PlannerError:
                sol = None
            if sol is None or _intrusion_m(sol[3], args[4], opts.min_gap_m) > _EMERGENCY_GAP_M:
                sol = None
                jerk_relaxed.append(t)
        if sol is None:
            try:
                sol, n_it, t_ms = _solve_step(qp, dp, args, pref.max_decel_mps2, None)
                step_ms, step_its = step_ms + t_ms, step_its + n_it
                emergency = (emergency_decel > pref.max_decel_mps2
                             and _intrusion_m(sol[3], args[4], opts.min_gap_m) > _EMERGENCY_GAP_M)
            except PlannerError as err:
                fallbacks.append(f"{err} at t={t:.1f} s, s_m={s_e:.1f}")
                emergency = True
        if emergency:
            # Comfort braking cannot keep the minimum gap (a lead braking hard, a close cut-in):
            # allow emergency braking, and if even that fails, brake as hard as allowed.
            emergencies.append(t)
            try:
                sol, n_it, t_ms = _solve_step(qp, dp, args, emergency_decel, None)
                step_ms, step_its = step_ms + t_ms, step_its + n_it
            except PlannerError as err:
                fallbacks.append(f"{err} at t={t:.1f} s, s_m={s_e:.1f}")
                a_fb = np.full(p, -emergency_decel)
                sol = (a_fb, np.zeros(p), np.zeros(p), np.zeros(p), np.maximum(v_e + np.cumsum(a_fb) * dt, 0.0),
                       np.zeros(p))
        assert sol is not None
        a, b, f, _s1, v1, _slack = sol
        ms.append(step_ms)
        cpu_ms.append(1e3 * (time.process_time() - c_step))
        its.append(step_its)
        # Plant: the evaluation model's kinematics, within what the motors give at this speed.
        a0 = float(a[0])
        v_next = max(v_e + a0 * dt, 0.0)
        vb = 0.5 * (v_e + v_next)
        sg, cg = route.mean_sin_cos(np.array([min(s_e, length)]), np.array([min(s_e + vb * dt + 1e-3, length)]))
        f_cap = float(veh.powertrain.max_wheel_force_n(np.array([max(vb, 1e-3)]))[0])
        a_cap = (f_cap - float(veh.resistance_force_n(np.array([vb]), sg, cg)[0])) / ego.m_eff_kg
        if a0 > a_cap:
            a0 = a_cap
            v_next = max(v_e + a0 * dt, 0.0)
        a0 = (v_next - v_e) / dt
        step_dt = dt
        s_next = s_e + 0.5 * (v_e + v_next) * dt
        at_stop = False
        if s_next >= s_goal - 0.05 or (s_goal - s_next < 0.5 and v_next < 0.3):
            # Last piece: brake uniformly to the stop, or the final speed, over the remaining distance.
            rem = max(s_goal - s_e, 1e-3)
            v_next = 0.0 if next_stop < len(stops) else problem.vf
            step_dt = 2 * rem / max(v_e + v_next, 1e-3)
            a0 = (v_next - v_e) / step_dt
            s_next = s_goal
            at_stop = next_stop < len(stops)
            reached = not at_stop
        t += step_dt
        ts.append(t)
        ss.append(s_next)
        vs.append(v_next)
        accs.append(a0)
        brakes.append(float(b[0]))
        l_s, l_v, _ = traffic.actual(t, s_next)
        ls.append(l_s)
        lvs.append(l_v)
        s_e, v_e, a_prev = s_next, v_next, a0
        v_hat = np.concatenate([v1[1:], v1[-1:]])
        f_hat = np.concatenate([f[1:], f[-1:]])
        if at_stop:
            # Stand for the dwell time (the lead drives on), then plan the next leg from rest.
            t += stops[next_stop][1]
            ts.append(t)
            ss.append(s_e)
            vs.append(0.0)
            accs.append(0.0)
            brakes.append(0.0)
            l_s, l_v, _ = traffic.actual(t, s_e)
            ls.append(l_s)
            lvs.append(l_v)
            next_stop += 1
            a_prev = 0.0
            v_hat, f_hat = np.full(p, _V_CLAMP_MPS), np.zeros(p)
        if progress is not None:
            progress(min(1.0, s_e / length))
        if reached:
            break
    l0_s, l0_v, _ = traffic.lead.state(np.array([0.0]))
    lead_s_all = np.concatenate([[float(l0_s[0])], ls])
    lead_v_all = np.concatenate([[float(l0_v[0])], lvs])
    s_all = np.asarray(ss)
    return CarFollowingRun(
        t_s=np.asarray(ts), s_m=s_all, speed_mps=np.asarray(vs), accel_mps2=np.asarray(accs),
        brake_n=np.asarray(brakes), lead_s_m=lead_s_all, lead_speed_mps=lead_v_all, gap_m=lead_s_all - s_all,
        step_time_ms=tuple(ms), qp_iterations=tuple(its), target_source=source, reached_end=reached,
        cancelled=cancelled, fallbacks=tuple(fallbacks), emergency_t_s=tuple(emergencies),
        jerk_relaxed_t_s=tuple(jerk_relaxed), step_cpu_time_ms=tuple(cpu_ms),
    )


# --- the planner entry point ---------------------------------------------------------------


def _lead_evaluation(problem: PlanningProblem, run: CarFollowingRun) -> Evaluation:
    """The lead vehicle's own drive over the same time, on the ego's vehicle model and road (the
    grade at the lead's distance driven, i.e. shifted by the initial gap; per-km energy compares)."""
    keep = np.concatenate([[True], np.diff(run.t_s) > 1e-9])
    return evaluate_trace(problem.vehicle, run.t_s[keep], run.lead_speed_mps[keep], route=problem.route)


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Follow the lead vehicle along the route; every reported number comes from the evaluation model."""
    opts = parse_options(CarFollowingOptions, options, PLANNER)
    t0 = time.perf_counter()
    run = run_closed_loop(problem, opts, progress=progress, cancel=cancel)
    elapsed_ms = 1e3 * (time.perf_counter() - t0)
    base = baseline(problem)
    tiv = [x for x in run.tiv_s if x is not None]
    ttc = [x for x in run.ttc_s if x is not None]
    extras: dict[str, Any] = {
        "mode": MODE,
        "short_term_solver": opts.short_term_solver,
        "qp_solver": opts.qp_solver if opts.short_term_solver == "qp" else None,
        "steps": len(run.step_time_ms),
        "step_time_ms_mean": statistics.fmean(run.step_time_ms) if run.step_time_ms else 0.0,
        "step_time_ms_max": max(run.step_time_ms) if run.step_time_ms else 0.0,
        "step_cpu_time_ms_mean": statistics.fmean(run.step_cpu_time_ms) if run.step_cpu_time_ms else 0.0,
        "jerk_limit_relaxed_steps": len(run.jerk_relaxed_t_s),
        "target": run.target_source,
        "min_gap_m": float(run.gap_m.min()),
        "min_tiv_s": min(tiv) if tiv else None,
        "min_ttc_s": min(ttc) if ttc else None,
        "following": {
            "t_s": run.t_s.tolist(),
            "s_m": run.s_m.tolist(),
            "lead_speed_mps": run.lead_speed_mps.tolist(),
            "gap_m": run.gap_m.tolist(),
            "tiv_s": run.tiv_s,
            "ttc_s": run.ttc_s,
        },
    }
    how = f"QP, {opts.qp_solver}" if opts.short_term_solver == "qp" else f"DP, da={opts.dp_accel_step_mps2:g} m/s^2"
    stats = SolverStats(f"{PLANNER}/{MODE} (EcoSafe {how})", elapsed_ms, len(run.step_time_ms), extras)
    if run.cancelled:
        return Plan(PLANNER, Status.CANCELLED, None, stats, baseline=base, detail="cancelled by the caller")
    pref = problem.preferences
    keep = np.concatenate([[True], np.diff(run.t_s) > 1e-9])
    ev = evaluate_trace(
        problem.vehicle, run.t_s[keep], run.speed_mps[keep], route=problem.route,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )
    lead_ev = _lead_evaluation(problem, run)
    ego_whkm, lead_whkm = ev.summary.energy_wh_per_km, lead_ev.summary.energy_wh_per_km
    extras["lead_energy_j"] = lead_ev.summary.energy_j
    extras["lead_energy_wh_per_km"] = lead_whkm
    extras["energy_wh_per_km"] = ego_whkm
    extras["savings_vs_lead_pct"] = 100.0 * (1.0 - ego_whkm / lead_whkm) if lead_whkm > 0 else None
    warnings: list[str] = []
    extras["qp_fallbacks"] = len(run.fallbacks)
    extras["emergency_steps"] = len(run.emergency_t_s)
    if run.emergency_t_s:
        warnings.append(f"emergency braking beyond max_decel_mps2 allowed in {len(run.emergency_t_s)} steps, "
                        f"first at t={run.emergency_t_s[0]:.1f} s")
    if run.jerk_relaxed_t_s:
        warnings.append(
            f"the jerk limit {pref.max_jerk_mps3:g} m/s^3 was dropped in {len(run.jerk_relaxed_t_s)} steps to keep "
            f"the minimum gap (safety first), first at t={run.jerk_relaxed_t_s[0]:.1f} s"
        )
    if run.fallbacks:
        warnings.append(f"{len(run.fallbacks)} steps braked without a QP solution; first: {run.fallbacks[0]}")
    if run.gap_m.min() <= 0:
        status, detail = Status.INFEASIBLE, f"collision: the gap fell to {run.gap_m.min():.2f} m"
    elif not run.reached_end:
        status = Status.TIME_LIMIT
        detail = f"the ego did not reach the route's end within the simulated time (at s_m={run.s_m[-1]:.0f})"
    elif missed := _stops_served(run, _inner_stops(problem)):
        status, detail = Status.INFEASIBLE, missed
    elif not ev.feasible:
        status, detail = Status.INFEASIBLE, "; ".join(v.describe() for v in ev.violations[:3])
    else:
        status, detail = Status.FEASIBLE, ""
    if tiv and min(tiv) < opts.tiv_min_s * 0.98:
        warnings.append(f"TIV fell to {min(tiv):.2f} s (minimum {opts.tiv_min_s:g} s)")
    if ttc and min(ttc) < opts.ttc_min_s * 0.98:
        warnings.append(f"TTC fell to {min(ttc):.2f} s (minimum {opts.ttc_min_s:g} s)")
    return Plan(PLANNER, status, ev, stats, baseline=base, warnings=tuple(warnings), detail=detail)


def tau_sweep(
    problem: PlanningProblem, options: Mapping[str, Any], taus: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
) -> list[dict[str, Any]]:
    """Dehkordi Table 2: mean speed, trip time, energy and saving against the lead for each tau."""
    rows = []
    for tau in taus:
        pb = PlanningProblem(problem.vehicle, problem.route, replace(problem.preferences, speed_reduction=tau),
                             problem.initial_speed_mps, problem.final_speed_mps)
        p = plan(pb, options)
        ev = p.evaluation
        rows.append({
            "speed_reduction": tau,
            "status": p.status.value,
            "mean_speed_kmh": ev.summary.mean_speed_mps * 3.6 if ev else None,
            "trip_time_s": ev.summary.trip_time_s if ev else None,
            "energy_kwh": ev.summary.energy_j / 3.6e6 if ev else None,
            "savings_vs_lead_pct": p.solver.extras.get("savings_vs_lead_pct"),
        })
    return rows
