"""The car-following MPC's closed loop: one short-term problem per ``step_s`` behind the vehicle ahead.

Each step (Dehkordi et al., Sec. V): predict the vehicle ahead, cap the speed by the braking
envelope of the limits ahead and the route's limit, bound the position by the next stop or the
route's end, and solve the step problem (:mod:`.step_qp`, or :mod:`.step_dp`). The safety chain
(the step's fallback, ``solvers/planners/mpc/closed_loop.py``): with a jerk limit the problem is
solved with it first; when that plan enters the minimum gap, or does not converge, it is solved
again without it (safety first); when even that plan enters the minimum gap, or does not
converge, the step may brake up to ``emergency_decel_mps2``; if that does not converge either,
the step brakes as hard as allowed. The plant is the evaluation model's kinematics within what
the motors give; the last piece onto a stop or the route's end lands there (a recorded
correction), the ego stands for the dwell, and the next leg starts from rest.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError
from solvers.plan import CancelCheck, ProgressCallback
from solvers.planners.mpc import closed_loop
from solvers.planners.mpc.car_following.options import CarFollowingOptions
from solvers.planners.mpc.car_following.signals import SignalBounds, signal_bounds
from solvers.planners.mpc.car_following.step_dp import StepDP, StepDPModel
from solvers.planners.mpc.car_following.step_qp import (
    FORCE_MARGIN,
    V_CLAMP_MPS,
    Ego,
    StepArgs,
    StepQP,
    StepSolution,
)
from solvers.planners.mpc.car_following.target import (
    ENVELOPE_DECEL_SHARE,
    braking_envelope,
    inner_stops,
    target_profile,
)
from solvers.planners.mpc.car_following.traffic import LeadMotion, Traffic
from solvers.planners.mpc.car_following.weights import step_weights
from solvers.planners.mpc.closed_loop import LoopResult, PlantMiss, Solve, StepOutcome
from solvers.planners.mpc.fit import fit_vehicle
from solvers.planners.mpc.fuel_fit import fit_conventional
from solvers.planners.mpc.reach import check_route_time
from solvers.planners.options import parse_options
from solvers.problem import PlanningProblem

__all__ = ["CarFollowingRun", "intrusion_m", "make_ego", "run_closed_loop", "step_dp", "stops_served", "time_budget_s"]

FloatArray = npt.NDArray[np.float64]

_JERK_MARGIN = 0.98  # the jerk limit is planned at 98 %: the solvers meet constraints to a tolerance
_EMERGENCY_GAP_M = 0.05  # predicted intrusion into the minimum gap (m) that calls for emergency braking
_FIT_MIN_SPEED_MPS = 2.0
_HOLD_ROOM_M = 0.1  # standing, with less room than this to the minimum gap over the horizon: hold
_HOLD_SPEED_MPS = 1e-3  # "standing" for the hold: the QP's plans creep at its tolerance (1e-8 m/s)
_GO_SLACK_M = 0.01  # a plan through a green that needs more TIV/TTC slack than this is refused (the lead in the way)
_WINDOW_TRIES = 3  # the nearest signal's windows tried per step: the first that has not ended, then the next two


def make_ego(problem: PlanningProblem) -> Ego:
    """The ego with its planning models over the route's speeds: for a battery the eq. (40) fit and
    force limits, for an engine the eq. (37) fuel power over the optimal-gear rule, the eq. (39)
    traction limit and ``F >= 0`` (Hamednia Sec. V-A, :mod:`~solvers.planners.mpc.fuel_fit`; the
    brake is then engine brake, retarder and service brake, split by the evaluation model)."""
    veh = problem.vehicle
    v_top = float(problem.route.effective_speed_limit_mps.max())
    fitter = fit_vehicle if veh.is_electric else fit_conventional
    return Ego(veh, veh.effective_mass_kg, fitter(veh, _FIT_MIN_SPEED_MPS, v_top), problem.preferences)


def step_dp(ego: Ego, opts: CarFollowingOptions) -> StepDP:
    """The DP of the same step problem (same vehicle fit, limits, weights)."""
    veh, pw, hi, lo = ego.vehicle, ego.fit.power, ego.fit.force_hi, ego.fit.force_lo
    rl = veh.road_load
    w = step_weights(opts, ego.fit, ego.m_eff_kg)
    return StepDP(StepDPModel(
        m_eff_kg=ego.m_eff_kg, mass_kg=veh.mass_kg, f0_n=rl.f0_n, f1_n_per_mps=rl.f1_n_per_mps,
        f2_n_per_mps2=rl.f2_n_per_mps2, p0_w=pw.p0_w, p1_w_per_mps3=pw.p1_w_per_mps3, p2=pw.p2, p3_per_n=pw.p3_per_n,
        hi_cap_n=hi.cap_n, hi_c0_n=hi.c0_n, hi_c1_nmps=hi.c1_nmps, lo_cap_n=lo.cap_n, lo_c0_n=lo.c0_n,
        lo_c1_nmps=lo.c1_nmps, force_margin=FORCE_MARGIN, max_accel_mps2=ego.pref.max_accel_mps2,
        tiv_min_s=opts.tiv_min_s, ttc_min_s=opts.ttc_min_s, min_gap_m=opts.min_gap_m, step_s=opts.step_s,
        target_weight=w.target, jerk_weight=w.jerk, slack_weight=w.slack,
        accel_step_mps2=opts.dp_accel_step_mps2, v_clamp_mps=V_CLAMP_MPS,
    ))


def _dp_solve(dp: StepDP, a: StepArgs, decel_mps2: float, jerk_mps3: float | None) -> tuple[StepSolution | None, Solve]:
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        r = dp.solve(a.v0, a.a_prev, a.lead_s, a.lead_v, a.v_target, a.v_cap, a.s_cap, a.sin_g, a.cos_g, decel_mps2,
                     jerk_mps3)
    except PlannerError as err:  # no lattice path meets the hard constraints
        return None, Solve(False, str(err), 0, 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0))
    return r.solution, Solve(True, "solved", r.transitions, r.time_ms, r.cpu_time_ms)


def intrusion_m(s_next: FloatArray, lead_rel_m: FloatArray, min_gap_m: float) -> float:
    """How far a plan enters the minimum gap (m): the hard rule (TIV/TTC shortfalls alone are
    recovered comfortably)."""
    return float(np.max(s_next - lead_rel_m)) + min_gap_m


@dataclass(frozen=True, slots=True)
class CarFollowingRun:
    """Closed-loop time traces (s, m, m/s, m/s^2, N) of the ego and the vehicle ahead, the step log,
    and the safety chain's records: steps planned without the jerk limit, with emergency braking,
    and the failures that fell back further (descriptions); the steps held at a standstill behind
    the vehicle ahead without a solve."""

    t_s: FloatArray
    s_m: FloatArray
    speed_mps: FloatArray
    accel_mps2: FloatArray
    brake_n: FloatArray
    lead_s_m: FloatArray
    lead_speed_mps: FloatArray
    gap_m: FloatArray
    loop: LoopResult
    target_source: str
    reached_end: bool
    fallbacks: tuple[str, ...] = ()
    emergency_t_s: tuple[float, ...] = ()
    jerk_relaxed_t_s: tuple[float, ...] = ()
    hold_steps: int = 0
    signal_skips: int = 0

    @property
    def cancelled(self) -> bool:
        return self.loop.cancelled

    @property
    def tiv_s(self) -> list[float | None]:
        """Gap over ego speed (s); None while standing."""
        return [float(g / v) if v > 1e-6 else None for g, v in zip(self.gap_m, self.speed_mps, strict=True)]

    @property
    def ttc_s(self) -> list[float | None]:
        """Gap over closing speed (s); None when not closing in."""
        closing = self.speed_mps - self.lead_speed_mps
        return [float(g / c) if c > 1e-6 else None for g, c in zip(self.gap_m, closing, strict=True)]


def stops_served(run: CarFollowingRun, stops: list[tuple[float, float]]) -> str:
    """'' when the trace stands still at every stop for its dwell time, else what went wrong."""
    for s_stop, dwell in stops:
        at = np.flatnonzero((np.abs(run.s_m - s_stop) <= 0.05) & (run.speed_mps <= 1e-6))
        standing = float(run.t_s[at[-1]] - run.t_s[at[0]]) if at.size else -1.0
        if standing < dwell - 1e-6:
            return f"the ego did not stand at the stop at s_m={s_stop:g} for {dwell:g} s"
    return ""


class _Controller:
    """The state of the loop between steps (module docstring)."""

    def __init__(self, problem: PlanningProblem, opts: CarFollowingOptions, ego: Ego,
                 target: tuple[FloatArray, FloatArray], max_time_s: float) -> None:
        self.problem, self.opts, self.ego, self.target = problem, opts, ego, target
        route, pref = problem.route, problem.preferences
        self.length = route.length_m
        self.stops = inner_stops(problem)
        self.qp = StepQP(ego, opts)
        self.dp = step_dp(ego, opts) if opts.short_term_solver == "dp" else None
        v_top = float(route.effective_speed_limit_mps.max())
        assert opts.lead_vehicle is not None  # checked by the options
        self.traffic = Traffic(LeadMotion.from_options(opts.lead_vehicle, v_top), opts.cut_in, v_top)
        self.env_s, self.env_v = braking_envelope(problem, ENVELOPE_DECEL_SHARE * pref.max_decel_mps2)
        self.max_time = max_time_s
        self.emergency_decel = max(opts.emergency_decel_mps2 or 0.0, pref.max_decel_mps2)
        p = opts.horizon_steps
        self.offsets = np.asarray(opts.step_s * np.arange(1, p + 1), dtype=float)
        self.t, self.s_e, self.v_e, self.a_prev = 0.0, 0.0, problem.v0, 0.0
        self.v_hat, self.f_hat = np.full(p, max(problem.v0, V_CLAMP_MPS)), np.zeros(p)
        self.next_stop, self.reached = 0, False
        self.trace: dict[str, list[float]] = {"t": [0.0], "s": [0.0], "v": [problem.v0], "a": [], "b": [],
                                              "lead_s": [], "lead_v": []}
        self.jerk_relaxed: list[float] = []
        self.emergencies: list[float] = []
        self.fallbacks: list[str] = []
        self.holds = 0
        self.signals = route.signals
        self.signal_skips = 0  # steps that gave up the nearest signal's first window (stopped for the red)

    @property
    def finished(self) -> bool:
        return self.reached or self.t >= self.max_time

    def progress(self) -> float:
        return min(1.0, self.s_e / self.length)

    def _goal(self) -> float:
        """The position bound (m): the next stop, or the route's end."""
        return self.stops[self.next_stop][0] if self.next_stop < len(self.stops) else self.length

    def _args(self) -> StepArgs:
        route, dt, s_e, length = self.problem.route, self.opts.step_s, self.s_e, self.length
        s_target, v_target_tr = self.target
        s_hat = s_e + np.cumsum(0.5 * (np.concatenate([[self.v_e], self.v_hat[:-1]]) + self.v_hat) * dt)
        lead_s, lead_v = self.traffic.predict(self.t, self.t + self.offsets, s_e, self.opts.lead_prediction == "trace")
        s_a = np.concatenate([[s_e], s_hat[:-1]])
        sin_g, cos_g = route.mean_sin_cos(np.minimum(s_a, length), np.minimum(np.maximum(s_hat, s_a + 1e-3), length))
        near = np.minimum(s_hat, length)
        # Speed cap: the braking envelope of the limits and the route's end at the predicted
        # positions, and the limit where each step starts (a limit change inside it counts).
        v_lim = np.minimum(np.interp(near, self.env_s, self.env_v), route.speed_limit_at(np.clip(s_a, 0.0, length)))
        return StepArgs(self.v_e, self.a_prev, self.v_hat, self.f_hat, lead_s - s_e, lead_v,
                        np.interp(near, s_target, v_target_tr), np.maximum(v_lim, 0.0), self._goal() - s_e, sin_g,
                        cos_g)

    def _solve(self, a: StepArgs, decel: float, jerk: float | None) -> tuple[StepSolution | None, Solve]:
        if self.dp is not None:
            return _dp_solve(self.dp, a, decel, jerk)
        return self.qp.solve(a, decel, jerk)

    def _failed(self, rec: Solve) -> None:
        self.fallbacks.append(f"the step problem did not converge ({rec.status}) at t={self.t:.1f} s, "
                              f"s_m={self.s_e:.1f}")

    def _chain(self, a: StepArgs) -> tuple[StepSolution, list[Solve], bool]:
        """The step's solution by the safety chain (module docstring): solution, solves, fallback."""
        pref, gap = self.problem.preferences, self.opts.min_gap_m
        solves: list[Solve] = []
        sol: StepSolution | None = None
        if pref.max_jerk_mps3 is not None:
            sol, rec = self._solve(a, pref.max_decel_mps2, _JERK_MARGIN * pref.max_jerk_mps3)
            solves.append(rec)
            if sol is None or intrusion_m(sol.s_next_m, a.lead_s, gap) > _EMERGENCY_GAP_M:
                sol = None
                self.jerk_relaxed.append(self.t)
        emergency = False
        if sol is None:
            sol, rec = self._solve(a, pref.max_decel_mps2, None)
            solves.append(rec)
            if sol is None:
                self._failed(rec)
                emergency = True
            else:
                emergency = (self.emergency_decel > pref.max_decel_mps2
                             and intrusion_m(sol.s_next_m, a.lead_s, gap) > _EMERGENCY_GAP_M)
        if emergency:
            self.emergencies.append(self.t)
            sol, rec = self._solve(a, self.emergency_decel, None)
            solves.append(rec)
            if sol is None:
                self._failed(rec)
                p, dt = self.opts.horizon_steps, self.opts.step_s
                a_fb = np.full(p, -self.emergency_decel)
                zeros = np.zeros(p)
                v_fb = np.maximum(self.v_e + np.cumsum(a_fb) * dt, 0.0)
                return StepSolution(a_fb, zeros, zeros, zeros, v_fb, zeros), solves, True
        assert sol is not None
        return sol, solves, len(solves) > 1

    def _plant(self, a0: float) -> tuple[float, float, float, list[PlantMiss]]:
        """The evaluation model's kinematics over one step from the planned acceleration ``a0``:
        the executed acceleration, the end position and speed, the corrections."""
        veh, route, dt, length = self.ego.vehicle, self.problem.route, self.opts.step_s, self.length
        s_e, v_e, t = self.s_e, self.v_e, self.t
        misses: list[PlantMiss] = []
        v_next = max(v_e + a0 * dt, 0.0)
        if v_e + a0 * dt < 0.0:
            misses.append(PlantMiss("standstill", s_e, t, a0, (v_next - v_e) / dt))
        vb = 0.5 * (v_e + v_next)
        sg, cg = route.mean_sin_cos(np.array([min(s_e, length)]), np.array([min(s_e + vb * dt + 1e-3, length)]))
        f_cap = float(veh.powertrain.max_wheel_force_n(np.array([max(vb, 1e-3)]))[0])
        a_cap = (f_cap - float(veh.resistance_force_n(np.array([vb]), sg, cg)[0])) / self.ego.m_eff_kg
        if a0 > a_cap:
            misses.append(PlantMiss("traction", s_e, t, a0, a_cap))
            v_next = max(v_e + a_cap * dt, 0.0)
        return (v_next - v_e) / dt, s_e + 0.5 * (v_e + v_next) * dt, v_next, misses

    def _record(self, a: float, b: float, s: float, v: float) -> None:
        tr = self.trace
        l_s, l_v, _ = self.traffic.actual(self.t, s)
        for key, val in (("t", self.t), ("s", s), ("v", v), ("a", a), ("b", b), ("lead_s", l_s), ("lead_v", l_v)):
            tr[key].append(val)

    def _signal_bounds(self, a: StepArgs, skip: int) -> SignalBounds:
        opts = self.opts
        reach = float(np.max(a.v_cap)) * opts.step_s * opts.horizon_steps + 1.0
        return signal_bounds(self.signals, self.s_e, self.t, opts.step_s, opts.horizon_steps, reach,
                             self.problem.preferences.signal_margin_s, skip)

    def _with_signals(self, a: StepArgs, skip: int) -> tuple[StepArgs, bool]:
        """``a`` with the signals' position bounds (:mod:`.signals`), the nearest signal's
        ``skip``-th window; and whether that window forces a crossing inside the horizon."""
        b = self._signal_bounds(a, skip)
        forced = bool(np.any(np.isfinite(b.s_lo)))
        return replace(a, s_hi=b.s_hi, s_lo=b.s_lo if forced else None), forced

    def _can_cross(self, a: StepArgs) -> bool:
        """Whether the forced crossing (``a.s_lo``) can be met at all: at the comfort acceleration
        up to the speed cap, and with the vehicle ahead predicted past the line by the minimum gap
        (else the QP has no solution without slack, and proving that costs PIQP its iterations)."""
        assert a.s_lo is not None
        k = int(np.flatnonzero(np.isfinite(a.s_lo))[0])
        need = float(a.s_lo[k])
        if float(a.lead_s[k]) - self.opts.min_gap_m < need:
            return False
        t_k = self.opts.step_s * (k + 1)
        acc, v_top = self.problem.preferences.max_accel_mps2, max(float(np.max(a.v_cap)), self.v_e)
        t_acc = min(t_k, max(v_top - self.v_e, 0.0) / acc)
        reach = self.v_e * t_acc + 0.5 * acc * t_acc**2 + v_top * (t_k - t_acc)
        return reach >= need

    def _signal_chain(self, a: StepArgs) -> tuple[StepSolution, list[Solve], bool]:
        """The safety chain under the signals: through the nearest signal's first green window
        when that plan is found without slack (one solve), else the next windows (stopping at the
        line for the red between), each by the whole chain."""
        solves: list[Solve] = []
        pref = self.problem.preferences
        for skip in range(_WINDOW_TRIES):
            args, forced = self._with_signals(a, skip)
            if forced and skip < _WINDOW_TRIES - 1 and not self._can_cross(args):
                if skip == 0:
                    self.signal_skips += 1
                continue
            if forced and skip < _WINDOW_TRIES - 1:
                jerk = None if pref.max_jerk_mps3 is None else _JERK_MARGIN * pref.max_jerk_mps3
                sol, rec = self._solve(args, pref.max_decel_mps2, jerk)
                solves.append(rec)
                if (sol is not None and float(np.max(sol.slack_m)) <= _GO_SLACK_M
                        and intrusion_m(sol.s_next_m, args.lead_s, self.opts.min_gap_m) <= _EMERGENCY_GAP_M):
                    return sol, solves, False
                if skip == 0:
                    self.signal_skips += 1
                continue
            sol, more, fallback = self._chain(args)
            return sol, solves + more, fallback
        raise AssertionError("unreachable: the last window is solved by the chain")

    def _hold(self, a: StepArgs) -> StepSolution | None:
        """Standing with the vehicle ahead at the minimum gap all over the horizon, the one plan
        without slack is to stand: the brake holds the ego (no solve). The QP of that step has a
        feasible set of one point; PIQP needed more than 1000 iterations for it (a diesel truck
        behind the WLTC, 43 unconverged steps, each down the safety chain)."""
        if self.v_e > _HOLD_SPEED_MPS:
            return None
        gap_room = float(np.max(a.lead_s)) - self.opts.min_gap_m
        # Standing at a red's line until beyond the horizon is the same one-point problem.
        line_room = float(np.max(self._signal_bounds(a, 0).s_hi)) if self.signals else math.inf
        if min(gap_room, line_room) > _HOLD_ROOM_M:
            return None
        zeros = np.zeros(self.opts.horizon_steps)
        acc = zeros.copy()
        acc[0] = -self.v_e / self.opts.step_s  # the creep (at most 1 mm/s) braked to rest
        self.holds += 1
        return StepSolution(acc, zeros, zeros, zeros, zeros, zeros)

    def step(self) -> StepOutcome:
        t0, s0, s_goal = self.t, self.s_e, self._goal()
        args = self._args()
        held = self._hold(args)
        solves: list[Solve]
        if held is not None:
            sol, solves, fallback = held, [], False
        elif self.signals:
            sol, solves, fallback = self._signal_chain(args)
        else:
            sol, solves, fallback = self._chain(args)
        a0, s_next, v_next, misses = self._plant(float(sol.accel_mps2[0]))
        step_dt = self.opts.step_s
        at_stop = False
        if s_next >= s_goal - 0.05 or (s_goal - s_next < 0.5 and v_next < 0.3):
            # Last piece: brake uniformly onto the stop, or to the final speed, over the remaining distance.
            rem = max(s_goal - s0, 1e-3)
            at_stop = self.next_stop < len(self.stops)
            v_next = 0.0 if at_stop else self.problem.vf
            step_dt = 2 * rem / max(self.v_e + v_next, 1e-3)
            a_land = (v_next - self.v_e) / step_dt
            misses.append(PlantMiss("landing", s0, t0, a0, a_land))
            a0, s_next = a_land, s_goal
            self.reached = not at_stop
        self.t += step_dt
        self._record(a0, float(sol.brake_n[0]), s_next, v_next)
        self.s_e, self.v_e, self.a_prev = s_next, v_next, a0
        self.v_hat = np.concatenate([sol.v_next_mps[1:], sol.v_next_mps[-1:]])
        self.f_hat = np.concatenate([sol.force_n[1:], sol.force_n[-1:]])
        if at_stop:
            # Stand for the dwell time (the lead drives on), then plan the next leg from rest.
            self.t += self.stops[self.next_stop][1]
            self._record(0.0, 0.0, self.s_e, 0.0)
            self.next_stop += 1
            self.a_prev = 0.0
            self.v_hat, self.f_hat = np.full(self.opts.horizon_steps, V_CLAMP_MPS), np.zeros(self.opts.horizon_steps)
        return StepOutcome(s0, t0, tuple(solves), tuple(misses), fallback)

    def result(self, loop: LoopResult, source: str) -> CarFollowingRun:
        tr = self.traffic
        l0_s, l0_v, _ = tr.lead.state(np.array([0.0]))
        lead_s = np.concatenate([[float(l0_s[0])], self.trace["lead_s"]])
        lead_v = np.concatenate([[float(l0_v[0])], self.trace["lead_v"]])
        s_all = np.asarray(self.trace["s"])
        return CarFollowingRun(
            t_s=np.asarray(self.trace["t"]), s_m=s_all, speed_mps=np.asarray(self.trace["v"]),
            accel_mps2=np.asarray(self.trace["a"]), brake_n=np.asarray(self.trace["b"]), lead_s_m=lead_s,
            lead_speed_mps=lead_v, gap_m=lead_s - s_all, loop=loop, target_source=source, reached_end=self.reached,
            fallbacks=tuple(self.fallbacks), emergency_t_s=tuple(self.emergencies),
            jerk_relaxed_t_s=tuple(self.jerk_relaxed), hold_steps=self.holds,
            signal_skips=self.signal_skips,
        )


def time_budget_s(opts: CarFollowingOptions, problem: PlanningProblem, s_tr: FloatArray, v_tr: FloatArray) -> float:
    """The simulated time: ``max_time_s``, else 3x the target's trip time plus 60 s and the dwell."""
    if opts.max_time_s is not None:
        return opts.max_time_s
    t_guess = float(np.sum(2 * np.diff(s_tr) / np.maximum(v_tr[1:] + v_tr[:-1], 0.1)))
    return 3.0 * t_guess + 60.0 + sum(d for _, d in inner_stops(problem))


def run_closed_loop(
    problem: PlanningProblem,
    options: Mapping[str, Any] | CarFollowingOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> CarFollowingRun:
    """Drive the route behind the lead vehicle, one short-term problem per ``step_s``.

    Raises :class:`~solvers.errors.InfeasibleRouteError` (at the comfort limit) when the route
    cannot be driven within the default simulated time at the comfort limits."""
    opts = parse_options(CarFollowingOptions, options)
    s_tr, v_tr, source = target_profile(problem, opts)
    max_time = time_budget_s(opts, problem, s_tr, v_tr)
    if opts.max_time_s is None:
        check_route_time(problem, max_time, "the simulated time (3x the target's trip time plus 60 s)")
    ctl = _Controller(problem, opts, make_ego(problem), (s_tr, v_tr), max_time)
    loop = closed_loop.run(ctl, cancel=cancel, progress=progress)
    return ctl.result(loop, source)
