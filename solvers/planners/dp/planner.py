"""``plan()`` of the DP planner: the grid, the trip-time goal, the backward passes, the grid error, the tail.

One request: lay the grid and build its tables once (:mod:`~solvers.planners.dp.grid`,
:mod:`~solvers.planners.dp.solve`), take the baseline and the trip-time goal from
:mod:`solvers.planners.trip_time` (a fixed ``time_weight_w``, or beta tuned to the target, the
maximum or the baseline's trip time, on a ladder of coarser speed grids first:
:mod:`~solvers.planners.dp.tuning`), estimate the grid's error at the final beta
(:mod:`~solvers.planners.dp.grid_error`), evaluate the profile and end through
:func:`solvers.planners.outcome.finish`. Where the speed grid's rounding alone closes
every path, the request is solved again on a speed grid of half the step (``refine_speed_grid``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from solvers.baselines import baseline as baseline_evaluation
from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation, evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners.dp import fastest, kernel
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.grid_error import GridError
from solvers.planners.dp.lanes import backward_lanes, lanes_bytes
from solvers.planners.dp.options import REFINE_MEMORY_BYTES, DPOptions
from solvers.planners.dp.shift import GearSolution, gear_tables, penalty_j, shift_bytes, shift_options, solve_gears
from solvers.planners.dp.solve import (
    CancelledError,
    Solution,
    Stages,
    backward,
    build_stages,
    stages_bytes,
    trip_time_s,
)
from solvers.planners.dp.timed import timed_bytes, timed_solve
from solvers.planners.dp.tuning import WeightTuner
from solvers.planners.options import parse_options
from solvers.planners.outcome import finish, stopped
from solvers.planners.trip_time import GoalQueue, TripTimeGoal, trip_time_goal, tune_time_weight
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["FASTEST_FALLBACK_W", "GEAR_STATE_MAX_PASSES", "NAME", "plan", "plan_goals"]

NAME = "dp"
FASTEST_FALLBACK_W = 1e7
"""Time weight (W) of the fastest plan (an infinite weight asked for) where the fastest profile
does not run to the end: 10 MW, as a trade-off's other planners use."""
GEAR_STATE_MAX_PASSES = 10
"""The retuning's budget of passes over (speed, gear) (``max_evaluations`` of the tuner; each is
about gear-count passes). With a large shift penalty the trip time jumps with beta and the nearest
solve is taken with a warning (measured on the 4 km hilly test route at ds 20 m, dv 0.25 m/s: 1 to
3 passes where the target is met, up to 16 with the tuner's bracketing where it is not)."""
# The finest speed step the planner refines to by itself (m/s): the option's own lower bound.
_MIN_DV_MPS = 1e-3


@dataclass(slots=True, eq=False)
class _Run:
    """Counts, times and memory of one request, across the grids it tries."""

    problem: PlanningProblem
    opts: DPOptions
    progress: ProgressCallback | None
    cancel: CancelCheck | None
    t_start: float = field(default_factory=time.perf_counter)
    passes: int = 0
    passes_fine: int = 0
    lane_passes: int = 0
    backward_s: float = 0.0
    fine_backward_s: float = 0.0
    tables_s: float = 0.0
    peak_bytes: int = 0
    base: Evaluation | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    gear_energy: Any = None
    """The per-gear stage costs of the plan's grid (``shift_penalty_g``; :mod:`~solvers.planners.dp.shift`)."""

    def baseline(self) -> Evaluation:
        if self.base is None:
            self.base = baseline_evaluation(self.problem)
        return self.base

    def check_cancel(self) -> None:
        if self.cancel is not None and self.cancel():
            raise CancelledError

    @contextlib.contextmanager
    def counted(self, passes: int, *, fine: bool) -> Iterator[None]:
        """Count ``passes`` backward passes run inside (``fine``: on the plan's grid, else a coarse one)
        and add their time to the run's totals, a pass that raises included."""
        t0 = time.perf_counter()
        self.passes += passes
        self.passes_fine += passes * fine
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self.backward_s += dt
            self.fine_backward_s += dt if fine else 0.0

    def solve(self, st: Stages, beta: float, report: Callable[[float], None] | None, *, fine: bool = True) -> Solution:
        """One backward pass, counted and timed (``fine``: on the plan's grid, else a coarse one)."""
        with self.counted(1, fine=fine):
            return backward(self.problem, st, beta, report, self.cancel)

    def tuner(self, st: Stages) -> WeightTuner:
        """The ladder of ``st`` with this run's counted passes; progress over an unknown number of
        passes: pass i covers ``[1 - 2^-i, 1 - 2^-(i+1)]``."""
        def one(stages: Stages, beta: float) -> Solution:
            report = None
            if self.progress is not None:
                lo, width, cb = 1.0 - 0.5**self.passes, 0.5 ** (self.passes + 1), self.progress
                report = lambda x: cb(lo + width * x)  # noqa: E731
            return self.solve(stages, beta, report, fine=stages is st)

        def lanes(stages: Stages, betas: list[float]) -> list[Solution]:
            self.lane_passes += 1
            self.peak_bytes = max(self.peak_bytes, stages.memory_bytes + lanes_bytes(stages))
            with self.counted(len(betas), fine=stages is st):
                return backward_lanes(self.problem, stages, betas, self.cancel)

        return WeightTuner(self.problem, st, one, lanes)

    def stats(self) -> SolverStats:
        extras = {**self.extras, "passes": self.passes, "passes_fine": self.passes_fine,
                  "passes_coarse": self.passes - self.passes_fine, "lane_passes": self.lane_passes,
                  "backward_ms": round(self.backward_s * 1e3, 2),
                  "fine_backward_ms": round(self.fine_backward_s * 1e3, 2),
                  "tables_ms": round(self.tables_s * 1e3, 2), "peak_memory_bytes": self.peak_bytes}
        return SolverStats(NAME, (time.perf_counter() - self.t_start) * 1e3, self.passes, extras)


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | DPOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """The DP plan of ``problem`` (see :mod:`solvers.planners.dp`); ``progress`` gets the fraction
    of stages done, ``cancel`` is polled between chunks of stages.

    ``solver.iterations`` is the number of backward passes in the request (every beta tried, on
    every grid tried, the tuning's coarse grids and the grid-error pass), also in
    ``extras["passes"]``; ``passes_fine`` were on the plan's grid, ``passes_coarse`` on coarser ones
    (``passes_by_dv_mps`` per speed step).
    """
    opts = shift_options(problem, parse_options(DPOptions, options))
    run = _Run(problem, opts, progress, cancel)
    try:
        if problem.route.signals:
            return _plan_signals(run)
        return _plan_refining(run)
    except CancelledError:
        return stopped(NAME, Status.CANCELLED, run.stats(), baseline=run.base,
                       detail=f"after {run.passes} backward passes", warnings=_jerk_warning(problem))


def _plan_refining(run: _Run) -> Plan:
    """Plan on the requested grid; where its speed grid alone closes every path, on one of half the
    step, up to ``refine_speed_grid`` times (the first dead end is the answer when that is not
    allowed or the finer grid would need more than ``REFINE_MEMORY_BYTES``)."""
    opts = run.opts
    dv = opts.dv_mps
    first: InfeasibleRouteError | None = None
    refinements = 0
    while True:
        try:
            return _plan_on_grid(run, dv, first)
        except InfeasibleRouteError as err:
            last = refinements >= opts.refine_speed_grid or dv / 2 < _MIN_DV_MPS
            if err.constraint != "speed_grid" or last or "refinement_bytes" in err.details:
                raise
            first = first or err.with_traceback(None)  # no frames kept: they hold the old grid's tables
            refinements += 1
            dv /= 2


def _plan_on_grid(run: _Run, dv_mps: float, dead_end: InfeasibleRouteError | None) -> Plan:
    problem = run.problem
    st = _stages(run, dv_mps, dead_end)
    try:
        base = run.baseline()
    except InfeasibleRouteError:
        # The heuristic driver cannot drive the route; where the DP cannot either, its own
        # diagnosis (the torque envelope at a place, or the speed grid) is the answer.
        run.solve(st, 1.0, None)
        raise
    goal = trip_time_goal(problem, base)
    run.check_cancel()
    tuner, beta, sol, miss = _goal_solution(run, run.tuner(st), goal, [])
    return _finish_goal(run, st, tuner, base, goal, beta, sol, miss, dv_mps, dead_end)


def _finish_goal(
    run: _Run, st: Stages, tuner: WeightTuner, base: Evaluation, goal: TripTimeGoal, beta: float, sol: Solution,
    miss: str | None, dv_mps: float, dead_end: InfeasibleRouteError | None,
) -> Plan:
    """The plan of one goal's solution: the grid error, the evaluation, the extras and the tail."""
    problem, opts = run.problem, run.opts
    ge = None
    if opts.grid_error and math.isfinite(beta):  # the fastest profile is no grid's: nothing to estimate
        run.check_cancel()
        ge = tuner.grid_error(beta, sol.objective_j)
    # The coarse grids and the evaluations are held with the fine tables, not with their build's
    # temporaries.
    nodes = st.layout.grid.s_m.size + base.s_m.size
    held = st.memory_bytes - st.transient_bytes + tuner.coarse_bytes + kernel.EVALUATION_BYTES_PER_NODE * nodes
    run.peak_bytes = max(run.peak_bytes, held)
    gears = None
    shift_note: str | None = None
    if opts.shift_penalty_g is not None:
        sol, gears, beta, shift_note = _gear_state(run, st, beta, goal, miss is None)
    if run.progress is not None:
        run.progress(1.0)
    pref = problem.preferences
    grid = st.layout.grid
    evaluation = evaluate(
        problem.vehicle, problem.route, grid.s_m, sol.speed_mps,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, gears=gears,
    )
    run.extras.update(_extras(run, st, beta, sol, ge, evaluation))
    if gears is not None:
        run.extras["gear_state"] = _gear_extras(run, gears)
    warnings = _jerk_warning(problem)
    if shift_note is not None:
        warnings.append(shift_note)
    if dead_end is not None:
        warnings.insert(0, f"dv_mps={opts.dv_mps:g} left no path ({dead_end}); solved on a finer speed grid, "
                           f"dv_mps={dv_mps:g}")
    if miss is not None:
        warnings.append(f"{miss}; the target cannot be matched on the DP grid (ds_m={opts.ds_m:g}, "
                        f"dv_mps={dv_mps:g})")
    detail = _detail(st, ge, evaluation)
    if gears is not None:
        lay = st.layout
        detail = (f"optimal on its grid (ds_m={lay.ds_m:g}, dv_mps={lay.dv_mps:g}) with the gear as a state and a "
                  f"shift cost of {opts.shift_penalty_g:g} g ({run.extras['gear_state']['shifts']} shifts); the "
                  "fastest profile's state and the grid-error estimate are off with the gear state")
        run.extras["optimality"] = (
            f"Global optimum of the evaluation model's fuel energy + time_weight_w * trip time + shift_penalty_g "
            f"(as fuel energy) per change of gear over the profiles whose speed at every node (ds_m={lay.ds_m:g}) "
            f"is on the speed grid (dv_mps={lay.dv_mps:g}), in any gear per interval; the grid's error is not "
            "estimated with the gear state.")
    return finish(NAME, evaluation, run.stats(), baseline=base, claim=Status.OPTIMAL,
                  goal=goal if miss is None else None, warnings=warnings,
                  detail=detail if math.isfinite(beta)
                  else f"the fastest profile on its nodes (ds_m={st.layout.ds_m:g}): no profile within the limits is "
                       "faster")


def plan_goals(
    problem: PlanningProblem,
    goals: Sequence[TripTimeGoal],
    options: Mapping[str, Any] | DPOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
    then: Callable[[list[Plan | InfeasibleRouteError]], Sequence[TripTimeGoal]] | None = None,
) -> list[Plan | InfeasibleRouteError]:
    """One plan of ``problem`` per goal (a trade-off's points), on one grid: the tables are built
    once and the tuning ladder's passes are shared (a pass of one goal starts the next one's
    search). A goal out of the grid's reach is its :class:`InfeasibleRouteError` in the list.

    ``solver.solve_time_ms`` and ``iterations`` of each plan count its own work (the first also the
    tables); from the second goal on, the goal and the next ones are solved four betas per pass
    (:meth:`~solvers.planners.dp.tuning.WeightTuner._run_ahead`), counted in the goal that ran the pass
    (``extras["lane_passes"]``; a goal met by a pass run ahead counts none). Raises what
    :func:`plan` would before any goal (no path on the speed grid: the caller
    plans each goal with :func:`plan`, which refines the grid). ``progress`` gets the share of the
    goals done; a cancelled request raises :class:`~solvers.planners.dp.solve.CancelledError`.
    ``then(plans)``, when given, is called once the goals are planned and returns more goals to
    plan on the same tables (a trade-off's trip times, known once its fastest plan is).
    """
    opts = shift_options(problem, parse_options(DPOptions, options))
    run = _Run(problem, opts, None, cancel)
    st = _stages(run, opts.dv_mps, None)
    base = run.baseline()
    tuner = run.tuner(st)
    out: list[Plan | InfeasibleRouteError] = []
    grid_only: list[WeightTuner] = []
    queue = GoalQueue(goals, then, out)
    for i, goal in queue:
        run.check_cancel()
        if i:
            run.t_start, run.passes, run.passes_fine, run.lane_passes = time.perf_counter(), 0, 0, 0
            run.backward_s = run.fine_backward_s = run.tables_s = 0.0
        run.extras = {}
        tuner.upcoming = queue.todo[i + 1:]  # a trade-off's next points: planned ahead in lanes
        try:
            used, beta, sol, miss = _goal_solution(run, tuner, goal, grid_only)
            out.append(_finish_goal(run, st, used, base, goal, beta, sol, miss, opts.dv_mps, None))
        except InfeasibleRouteError as err:
            if err.constraint in ("speed_grid", "torque_envelope") and not out:
                raise
            out.append(err.with_traceback(None))
        if progress is not None:
            progress(queue.share_done(i))
    return out


def _stages(run: _Run, dv_mps: float, dead_end: InfeasibleRouteError | None) -> Stages:
    """The grid at ``dv_mps`` with its tables; a refinement (``dead_end`` set) only within
    ``REFINE_MEMORY_BYTES``, checked before anything large is allocated."""
    t0 = time.perf_counter()
    problem, pref = run.problem, run.problem.preferences
    layout = lay_out(problem, run.opts.ds_m, dv_mps)
    bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
    need = (stages_bytes(layout, bands, evaluated=kernel.chunked(problem.vehicle), chain=run.opts.fastest_profile)
            if dead_end is not None else 0)
    if dead_end is not None and need > REFINE_MEMORY_BYTES:
        raise InfeasibleRouteError(
            f"{dead_end.msg} (the planner refines by itself only to grids of at most "
            f"{REFINE_MEMORY_BYTES / 2**20:.0f} MiB; dv_mps={dv_mps:g} would need {need / 2**20:.0f} MiB)",
            s_m=dead_end.s_m, constraint=dead_end.constraint, needed=dead_end.needed, limit=dead_end.limit,
            segment_index=dead_end.segment_index, loc=dead_end.loc, refinement_bytes=need,
        )
    st = build_stages(problem, layout, bands, run.opts.accel_weight, run.opts.gear_search,
                      chain=run.opts.fastest_profile)
    run.tables_s += time.perf_counter() - t0
    run.peak_bytes = max(run.peak_bytes, st.memory_bytes)
    return st


def _gear_state(
    run: _Run, st: Stages, beta: float, goal: TripTimeGoal, reachable: bool
) -> tuple[Solution, Any, float, str | None]:
    """The final passes over (speed, gear): at the ``beta`` tuned on the rule's tables (the coarse
    ladder and the fine grid's passes choose the gear per transition by the rule), and where the
    goal has a trip time that plan misses (and the rule's tuning met it: ``reachable``), tuned
    again with the gear state from there (:func:`~solvers.planners.trip_time.tune_time_weight`:
    a secant or two in log beta, each a pass over (speed, gear)). Returns the solution, the gears
    per interval, the time weight and a warning when the goal is still missed."""
    problem, opts = run.problem, run.opts
    assert opts.shift_penalty_g is not None
    run.check_cancel()
    t0 = time.perf_counter()
    if run.gear_energy is None:
        run.gear_energy = gear_tables(problem, st, opts.accel_weight)
        run.tables_s += time.perf_counter() - t0
    energy = run.gear_energy
    lay = st.layout
    run.peak_bytes = max(run.peak_bytes, st.memory_bytes + shift_bytes(int(st.tables.energy_j.size), lay.cells,
                                                                       lay.speeds.size, energy.shape[0]))
    p_j = penalty_j(problem, opts.shift_penalty_g)
    passes0, seconds0 = run.passes, run.fine_backward_s

    def solve(b: float) -> tuple[float, GearSolution]:
        with run.counted(1, fine=True):
            gs = solve_gears(problem, st, energy, b, p_j, run.cancel)
        return trip_time_s(lay, gs.speed_mps), gs

    t_plan, gs = solve(beta)
    note = None
    if goal.time_weight_w is None and goal.trip_time_s is not None and reachable and not goal.met_by(t_plan):
        tuned = tune_time_weight(solve, goal, beta_start_w=beta, nearest_on_miss=True,
                                 max_evaluations=GEAR_STATE_MAX_PASSES)
        beta, gs, note = tuned.time_weight_w, tuned.result, tuned.warning
        if note is not None:
            note = f"with the gear state (shift_penalty_g={opts.shift_penalty_g:g}): {note}"
    run.extras["gear_state_passes"] = run.passes - passes0
    run.extras["gear_state_ms"] = round((run.fine_backward_s - seconds0) * 1e3, 2)
    return Solution(gs.speed_mps, gs.objective_j, gs.transitions), gs.gears, beta, note


def _gear_extras(run: _Run, gears: Any) -> dict[str, Any]:
    """The gear state's block of ``solver.extras``: the penalty, gears and shifts of the plan."""
    opts = run.opts
    assert opts.shift_penalty_g is not None
    return {"shift_penalty_g": opts.shift_penalty_g, "shift_penalty_j": penalty_j(run.problem, opts.shift_penalty_g),
            "shifts": int((gears[1:] != gears[:-1]).sum()), "highest_gear": int(gears.max()) if gears.size else 0,
            "fastest_profile_state": False, "grid_error": False,
            "note": "the time weight is tuned with the optimal-gear rule's gears on the coarse grids and the "
                    "plan's, then (where the plan misses the trip time) with the gear state on the plan's grid"}


def _plan_signals(run: _Run) -> Plan:
    """A route with traffic signals: the time-expanded pass (:mod:`~solvers.planners.dp.timed`) on
    the signal grid (``signal_ds_m``, ``signal_dv_mps``, ``time_step_s``); the trip-time goal is read
    off its last node, so no time weight is tuned and no grid-error pass runs."""
    problem, opts, pref = run.problem, run.opts, run.problem.preferences
    t0 = time.perf_counter()
    layout = lay_out(problem, opts.signal_ds_m, opts.signal_dv_mps)
    bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
    st = build_stages(problem, layout, bands, opts.accel_weight, chain=False)  # the timed pass reads the tables only
    run.tables_s += time.perf_counter() - t0
    base = run.baseline()
    goal = trip_time_goal(problem, base)
    run.check_cancel()
    t1 = time.perf_counter()
    sol = timed_solve(problem, st, goal, base.summary.trip_time_s, opts.time_step_s)
    run.passes += 1
    run.passes_fine += 1
    run.backward_s += time.perf_counter() - t1
    run.fine_backward_s += time.perf_counter() - t1
    nodes = layout.grid.s_m.size + base.s_m.size
    run.peak_bytes = max(run.peak_bytes, st.memory_bytes + timed_bytes(sol.cells, layout)
                         + kernel.EVALUATION_BYTES_PER_NODE * nodes)
    if run.progress is not None:
        run.progress(1.0)
    evaluation = evaluate(
        problem.vehicle, problem.route, layout.grid.s_m, sol.speed_mps,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2,
        signal_margin_s=pref.signal_margin_s,
    )
    run.extras.update({
        "grid": {"ds_m": layout.ds_m, "dv_mps": layout.dv_mps, "time_step_s": opts.time_step_s,
                 "stages": layout.stages, "speeds": int(layout.speeds.size)},
        "time_expanded": True, "cells": sol.cells, "labels": sol.labels, "transitions": sol.transitions,
        "time_weight_w": goal.time_weight_w, "objective_j": sol.energy_j, "backend": "numba",
        "optimality": (f"Least energy of the evaluation model over the profiles whose speed at every node "
                       f"(ds_m={layout.ds_m:g}) is on the speed grid (dv_mps={layout.dv_mps:g}) and that cross every "
                       f"signal inside a green window shrunk by signal_margin_s={pref.signal_margin_s:g} s (or stop "
                       f"at its line and wait), for the trip-time goal; up to the time bins' dominance "
                       f"(time_step_s={opts.time_step_s:g})."),
    })
    detail = (f"optimal on its grid (ds_m={layout.ds_m:g}, dv_mps={layout.dv_mps:g}, time bins of "
              f"{opts.time_step_s:g} s) through {len(problem.route.signals)} signals")
    warnings = _jerk_warning(problem)
    target = goal.trip_time_s
    if target is not None and not goal.met_by(sol.trip_time_s) and sol.trip_time_s > target:
        # The coarse signal grid holds no slow full-power acceleration (a 40 t truck: +4.9 % over the
        # heuristic driver's time at signal_dv_mps 0.25, +0.8 % at 0.1): say what gets nearer.
        warnings.append(f"the fastest plan on the signal grid (signal_ds_m={layout.ds_m:g}, "
                        f"signal_dv_mps={layout.dv_mps:g}, time_step_s={opts.time_step_s:g}) takes "
                        f"{sol.trip_time_s:.1f} s, slower than the trip time {target:.1f} s; a finer signal_dv_mps "
                        "or signal_ds_m gets nearer to it")
    return finish(NAME, evaluation, run.stats(), baseline=base, claim=Status.OPTIMAL, goal=goal,
                  warnings=warnings, detail=detail)


def _goal_solution(
    run: _Run, tuner: WeightTuner, goal: TripTimeGoal, grid_only: list[WeightTuner]
) -> tuple[WeightTuner, float, Solution, str | None]:
    """(the tuner used, beta, solution, miss) for ``goal``. With the fastest profile's state a
    plan's trip time can jump over a target (that state is one path per node, taken or not), so a
    target the tuning misses is tuned again on the grid alone (the same tables, the coarse grids'
    passes reused; ``grid_only`` keeps that tuner for a request's later goals), and its plan is
    taken when it meets the target (measured: 1.6 km with a stop at ds 20 m, dv 0.5 m/s, +8 %:
    +0.36 % off with the state, -0.12 % on the grid alone)."""
    beta, sol, miss = _solve_for_goal(run, tuner, goal)
    if tuner.fine.chain is None or goal.trip_time_s is None or not math.isfinite(beta) or goal.met_by(
            trip_time_s(tuner.fine.layout, sol.speed_mps)):
        return tuner, beta, sol, miss
    if not grid_only:
        grid = run.tuner(dataclasses.replace(tuner.fine, chain=None))
        grid.levels.update({f: lv for f, lv in tuner.levels.items() if f > 1})
        grid_only.append(grid)
    b2, s2, m2 = _solve_for_goal(run, grid_only[0], goal)
    if not goal.met_by(trip_time_s(tuner.fine.layout, s2.speed_mps)):
        return tuner, beta, sol, miss
    run.extras["fastest_profile_state"] = "not used: the plans with it missed the trip-time target"
    return grid_only[0], b2, s2, m2


def _solve_for_goal(run: _Run, tuner: WeightTuner, goal: TripTimeGoal) -> tuple[float, Solution, str | None]:
    """(beta, the solution at it, the warning when a default goal is out of the grid's reach). An
    infinite weight (a trade-off's fastest point) is the fastest profile itself, no pass, where it
    runs to the end (:func:`~solvers.planners.dp.fastest.fastest_speeds`); else a pass at
    :data:`FASTEST_FALLBACK_W`."""
    if goal.time_weight_w is not None and math.isinf(goal.time_weight_w):
        st = tuner.fine
        v = None if st.chain is None else fastest.fastest_speeds(st.layout, st.chain, run.problem.vf)
        if v is not None:
            run.extras["fastest_profile"] = True
            return math.inf, Solution(v, math.nan, 0), None
        return FASTEST_FALLBACK_W, tuner.at(FASTEST_FALLBACK_W), None
    if goal.time_weight_w is not None:
        return goal.time_weight_w, tuner.at(goal.time_weight_w), None
    tuned = tuner.tune(goal)
    run.extras["passes_by_dv_mps"] = {k: v for k, v in tuned.passes_by_dv.items() if v}
    return tuned.time_weight_w, tuned.solution, tuned.warning


def _extras(
    run: _Run, st: Stages, beta: float, sol: Solution, ge: GridError | None, evaluation: Evaluation
) -> dict[str, Any]:
    lay = st.layout
    dwell = float(lay.grid.dwell_s.sum())
    if not math.isfinite(beta):  # the fastest profile (fastest.py)
        return {
            "grid": {"ds_m": lay.ds_m, "dv_mps": lay.dv_mps, "stages": lay.stages, "speeds": int(lay.speeds.size)},
            "tables": int(st.tables.key_ds_m.size), "transitions": 0, "time_weight_w": None, "objective_j": None,
            "backend": "numba", "fastest_profile": True,
            "optimality": (f"The fastest profile on the route's grid (ds_m={lay.ds_m:g}): the most the comfort limits "
                           "and the powertrain give from the initial speed, braking in time for every limit, stop and "
                           "the final speed; every profile within the limits is at or below it at every node (the "
                           "limit of an infinite time weight)."),
            "grid_error_estimate_j": None, "grid_error_estimate": None, "grid_error_ms": None,
            "grid_error_reused": None,
        }
    rel = None
    if ge is not None and ge.estimate_j is not None and evaluation.summary.energy_j != 0:
        rel = ge.estimate_j / abs(evaluation.summary.energy_j)
    return {
        "grid": {"ds_m": lay.ds_m, "dv_mps": lay.dv_mps, "stages": lay.stages, "speeds": int(lay.speeds.size)},
        "tables": int(st.tables.key_ds_m.size),
        "transitions": sol.transitions,
        "time_weight_w": beta,
        "objective_j": sol.objective_j + (run.problem.vehicle.standstill_power_w + beta) * dwell,
        "backend": "numba",
        "optimality": _optimality(run.opts, lay.ds_m, lay.dv_mps, ge),
        "grid_error_estimate_j": ge.estimate_j if ge is not None else None,
        "grid_error_estimate": rel,
        "grid_error_ms": round(ge.ms, 2) if ge is not None else None,
        "grid_error_reused": ge.reused if ge is not None else None,
    }


def _optimality(opts: DPOptions, ds_m: float, dv_mps: float, ge: GridError | None) -> str:
    comfort = " + accel_weight * a^2 * dt" if opts.accel_weight > 0 else ""
    how = (f"grid_error_estimate_j (one pass on a {ge.dv_mps:g} m/s speed grid) estimates to first order how much "
           "less energy a profile off the grid could use at the same trip time" if ge is not None
           else "the grid's error was not estimated (options.grid_error is false)")
    return (f"Global optimum of the evaluation model's energy + time_weight_w * trip time{comfort} over the profiles "
            f"whose speed at every node of the route's grid (ds_m={ds_m:g}) is on the speed grid "
            f"(dv_mps={dv_mps:g}); {how}.")


def _detail(st: Stages, ge: GridError | None, evaluation: Evaluation) -> str:
    lay = st.layout
    head = f"optimal on its grid (ds_m={lay.ds_m:g}, dv_mps={lay.dv_mps:g})"
    if ge is None:
        return f"{head}; its error not estimated (options.grid_error is false)"
    if ge.estimate_j is None:
        return f"{head}; no grid-error estimate: {ge.reason}"
    energy = abs(evaluation.summary.energy_j)
    share = f" ({100 * ge.estimate_j / energy:.2g} % of its energy)" if energy > 0 else ""
    return (f"{head}: a profile off the grid could use about {ge.estimate_j:.4g} J{share} less energy at the same "
            f"trip time (grid_error_estimate_j, first order, from a {ge.dv_mps:g} m/s speed grid)")


def _jerk_warning(problem: PlanningProblem) -> list[str]:
    pref = problem.preferences
    if pref.max_jerk_mps3 is not None or pref.jerk_weight > 0:
        return ["the dp planner's state is the speed only: max_jerk_mps3 and jerk_weight are not honoured"]
    return []
