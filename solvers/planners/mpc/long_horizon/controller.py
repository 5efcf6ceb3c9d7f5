"""The long-horizon MPC's closed loop: one RTI QP and one Newton step on lambda_t per grid interval.

Per update ``k`` (Hamednia et al., Sec. IV): the QP of the window starting at node ``k``
(shrinking horizon: the whole rest of the route; moving: at most ``max_horizon_m``), linearised
about the current point, with the executed past fixed; one Newton step on lambda_t so that the
predicted arrival meets the time allowed at the window's end (the allowed time is shared over
windows as the heuristic driver's interval times, eq. 20); the linearisation point moved by
eq. (65); the plant (:mod:`.plant`) drives interval ``k``. A QP that does not converge leaves the
last converged plan in force (its next interval is driven); with none left the run stops with
``iteration_limit`` (``solvers/planners/mpc/closed_loop.py``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.plan import CancelCheck, ProgressCallback
from solvers.planners.mpc import closed_loop
from solvers.planners.mpc.closed_loop import LoopResult, LoopStop, Solve, StepOutcome
from solvers.planners.mpc.fuel_fit import time_costate_max_w
from solvers.planners.mpc.long_horizon import reference as ref_mod
from solvers.planners.mpc.long_horizon.costate import TimeCostate
from solvers.planners.mpc.long_horizon.model import (
    Model,
    Trajectory,
    blend,
    build_model,
    interval_time_s,
    splice,
    trajectory_from_speeds,
)
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.planners.mpc.long_horizon.plant import drive_interval
from solvers.planners.mpc.long_horizon.reference import Reference, initial_guess
from solvers.planners.mpc.long_horizon.rti_qp import QPBuilder, WindowSolution
from solvers.planners.mpc.long_horizon.signals import SignalPlan, plan_windows, timed_guess
from solvers.planners.mpc.reach import check_grid_reach
from solvers.planners.options import parse_options
from solvers.planners.trip_time import TripTimeGoal, trip_time_goal
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["LongHorizonRun", "run_closed_loop", "window_intervals"]

FloatArray = npt.NDArray[np.float64]


def window_intervals(model_intervals: int, mean_ds_m: float, max_horizon_m: float | None) -> int:
    """Intervals of each QP window: all of them (shrinking horizon), or those within ``max_horizon_m``."""
    if max_horizon_m is None:
        return model_intervals
    return int(min(model_intervals, max(2, math.ceil(max_horizon_m / mean_ds_m))))


@dataclass(frozen=True, slots=True)
class LongHorizonRun:
    """The closed loop's result: node positions and executed speeds (m, m/s), the step log and
    the per-update lambda_t (W), positions (m) and allowed trip times (s), the start-up solves."""

    s_m: FloatArray
    speed_mps: FloatArray
    executed: Trajectory
    model: Model
    loop: LoopResult
    goal: TripTimeGoal
    time_costate_w: tuple[float, ...]
    update_s_m: tuple[float, ...]
    max_trip_time_s: tuple[float, ...]
    startup: tuple[Solve, ...]
    notes: tuple[str, ...]
    signals: SignalPlan | None = None

    @property
    def cancelled(self) -> bool:
        return self.loop.cancelled

    @property
    def log(self) -> closed_loop.StepLog:
        return self.loop.log


class _Controller:
    """State of the loop between updates (see the module docstring)."""

    def __init__(self, problem: PlanningProblem, opts: LongHorizonOptions, model: Model, ref: Reference,
                 goal: TripTimeGoal, signals: SignalPlan | None = None) -> None:
        self.problem, self.opts, self.model, self.goal = problem, opts, model, goal
        g = model.grid
        self.n_all = model.n
        self.n_win = window_intervals(model.n, float(np.mean(g.ds_m)), opts.max_horizon_m)
        self.builder = QPBuilder(model, self.n_win, opts.qp_solver, None if signals is None else signals.windows)
        self.lin = initial_guess(problem, model, ref) if signals is None else _signal_guess(problem, model, signals)
        # Heuristic interval times give each moving window its share of the allowed time (eq. 20).
        self.t_h_int = interval_time_s(model, self.lin.e_j) + g.dwell_s[:-1]
        self.t_h_int[-1] += g.dwell_s[-1]  # standing at a stop at the route's end counts too
        self.t_max = goal.trip_time_s if goal.trip_time_s is not None else ref.baseline.summary.trip_time_s
        if signals is not None:
            self.t_max = signals.end_s  # the goal's time, or the nearest later one the windows allow
        self.fixed_lambda = goal.time_weight_w
        self.costate = TimeCostate(opts.time_costate_max_w or time_costate_max_w(problem.vehicle, model))
        self.executed = self.lin  # nodes <= k are executed; the rest is the current plan
        self.planned: Trajectory | None = None  # the last converged plan
        self.plan_end = 0  # the node up to which it is a QP solution
        self.t_now, self.k = 0.0, 0
        self.lams: list[float] = []
        self.update_s: list[float] = []
        self.tmax: list[float] = []
        self.startup: list[Solve] = []
        self.notes: list[str] = []
        self._warm: list[tuple[float, Trajectory]] = []  # the start-up's solutions by lambda_t

    @property
    def finished(self) -> bool:
        return self.k >= self.n_all

    def progress(self) -> float:
        return self.k / self.n_all

    def _arrival(self, sol: Trajectory, w0: int) -> float:
        """The predicted arrival time (s) at the window's end; minus the time allowed there, the
        ``f`` of eq. (45)."""
        g, k, end = self.model.grid, self.k, w0 + self.n_win
        e = splice(self.executed, sol, w0).e_j[k : end + 1]
        v = self.model.speed_mps(e)
        dt = 2.0 * g.ds_m[k:end] / np.maximum(v[:-1] + v[1:], 1e-9)
        # Standing time at the nodes still ahead, the window's last node included.
        return self.t_now + float(dt.sum() + g.dwell_s[k : end + 1].sum())

    def _allowed(self, w0: int) -> float:
        remaining_h = float(self.t_h_int[self.k:].sum())
        window_h = float(self.t_h_int[self.k : w0 + self.n_win].sum())
        share = window_h / remaining_h if remaining_h > 0 else 1.0
        return self.t_now + (self.t_max - self.t_now) * share

    def _disturbance(self) -> None:
        """The paper's Fig. 15: from ``new_max_trip_time_at_m`` on, a new allowed arrival."""
        o, s = self.opts, float(self.model.grid.s_m[self.k])
        if (o.new_max_trip_time_s is not None and o.new_max_trip_time_at_m is not None
                and s >= o.new_max_trip_time_at_m and self.t_max != o.new_max_trip_time_s):
            self.t_max = o.new_max_trip_time_s
            self.notes.append(f"allowed arrival changed to {self.t_max:.1f} s at s_m={s:.0f}")

    def _solve(self, w0: int, lam: float, eps: float | None = None) -> WindowSolution:
        # The start-up QPs share one linearisation at different lambda_t: each starts from the
        # nearest one's solution (and the last duals), as the first update after them does.
        start = None
        if self.k == 0 and self._warm:
            start = min(self._warm, key=lambda lw: abs(math.log(max(lw[0], 1e-9) / max(lam, 1e-9))))[1]
        sol = self.builder.solve(w0, self.lin, lam, self.k, self.k == 0, self.executed, start=start, eps=eps,
                                 time_now_s=self.t_now)
        if self.k == 0 and sol.trajectory is not None:
            self._warm.append((lam, splice(self.executed, sol.trajectory, w0)))
        return sol

    def step(self) -> StepOutcome:
        k, g = self.k, self.model.grid
        self._disturbance()
        w0 = min(k, self.n_all - self.n_win)
        t_allow = self._allowed(w0)
        if self.fixed_lambda is None and k == 0:
            self.startup = self.costate.start(
                lambda lam: self._solve(w0, lam, self.model.startup_eps), lambda tr: self._arrival(tr, w0), t_allow,
                self.opts.initial_costate_iterations, self.goal, f"this {self.n_all}-interval grid",
            )
            self.notes += self.costate.notes
        lam = self.fixed_lambda if self.fixed_lambda is not None else self.costate.lam
        sol = self._solve(w0, lam)
        self.lams.append(lam)
        self.update_s.append(float(g.s_m[k]))
        self.tmax.append(self.t_max)
        if sol.trajectory is not None:
            if self.fixed_lambda is None:
                self.costate.update(self._arrival(sol.trajectory, w0) - t_allow, t_allow)
            self.planned = splice(self.executed, sol.trajectory, w0)
            self.plan_end = w0 + self.n_win
            self.lin = blend(self.lin, self.planned, self.opts.linearisation_step)
        elif self.planned is None or k >= self.plan_end:
            raise LoopStop(Status.ITERATION_LIMIT,
                           f"the QP ({self.opts.qp_solver}) did not converge at s_m={g.s_m[k]:.1f} (status "
                           f"{sol.solve.status!r}) and no converged plan is left to drive")
        self.executed, dt, misses = drive_interval(self.problem, self.model, self.executed, self.planned, k,
                                                   self.t_now)
        out = StepOutcome(float(g.s_m[k]), self.t_now, (sol.solve,), misses, fallback=sol.trajectory is None)
        self.t_now += dt
        self.k += 1
        return out


def run_closed_loop(
    problem: PlanningProblem,
    options: Mapping[str, Any] | LongHorizonOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
    reference: Reference | None = None,
) -> LongHorizonRun:
    """Drive the route with one RTI QP and one Newton step on ``lambda_t`` per grid interval.

    The allowed trip time is the goal of :func:`solvers.planners.trip_time.trip_time_goal`: the
    user's target or maximum, else the baseline's (the heuristic driver's, eq. 20, or the cycle's).
    """
    opts = parse_options(LongHorizonOptions, options)
    ref = reference or ref_mod.heuristic_reference(problem)
    model = build_model(problem, opts)
    g = model.grid
    check_grid_reach(problem, g.s_m, g.v_max_mps, g.v_min_mps, f"options.min_speed_mps = {opts.min_speed_mps:g}")
    goal = trip_time_goal(problem, ref.baseline)
    signals = None
    if problem.route.signals:
        end = goal.trip_time_s if goal.trip_time_s is not None else ref.baseline.summary.trip_time_s
        signals = plan_windows(problem, g, goal, end)
    ctl = _Controller(problem, opts, model, ref, goal, signals)
    if signals is not None and signals.note is not None:
        ctl.notes.append(signals.note)
    loop = closed_loop.run(ctl, cancel=cancel, progress=progress)
    return LongHorizonRun(
        s_m=g.s_m, speed_mps=model.speed_mps(ctl.executed.e_j), executed=ctl.executed, model=model, loop=loop,
        goal=goal, time_costate_w=tuple(ctl.lams), update_s_m=tuple(ctl.update_s), max_trip_time_s=tuple(ctl.tmax),
        startup=tuple(ctl.startup), notes=tuple(ctl.notes), signals=signals,
    )


def _signal_guess(problem: PlanningProblem, model: Model, signals: SignalPlan) -> Trajectory:
    """The first linearisation point on a route with signals: the heuristic driver of the route
    without them (no stop at a red), held to each leg's mean speed to its chosen crossing."""
    bare = dataclasses.replace(problem, route=dataclasses.replace(problem.route, signals=()))
    s_h, v_h = ref_mod.heuristic_profile(bare)
    v = np.interp(model.grid.s_m, s_h, v_h)
    return trajectory_from_speeds(model, timed_guess(model.grid, v, signals.crossings))
