"""The DP's time weight for a trip-time goal: coarse speed grids first, then few passes on the plan's grid.

A pass's cost grows with the square of the speed grid's size, and its trip time at a given beta
barely depends on the grid: on the WLTC at ds 4 m the 2, 4 and 8 times coarser speed subsets of
the plan's grid give trip times within 0.1-0.3 % of its own at the same beta, for 1/4, 1/16 and
1/64 of a pass. So the weight is found on a ladder of grids (:class:`WeightTuner`):

1. a first guess from the target's mean moving speed, eq. (21b) of Wulf Ribelles et al. (the
   analytical planner's cruise weight, within a factor 2 of the DP's on the WLTC);
2. on the coarsest grid of the ladder the shared root find from that guess
   (:func:`~solvers.planners.trip_time.tune_time_weight` with ``beta_start_w``), aiming within
   :data:`LEVEL_SHARE` of the band; each finer grid starts at the beta of the one before with its
   measured slope ``d ln T / d ln beta``, usually met in one pass;
3. on the plan's grid the goal itself, from the last coarse beta: one pass when the coarse grids'
   offset in trip time is inside the band, two otherwise (measured).

The ladder's grids are the speed subsets of the plan's grid that the grid-error estimate uses
(:func:`~solvers.planners.dp.grid.subset`, tables read from the fine ones), coarsened by factors of
2 while ``dv`` stays at most :data:`COARSE_DV_PER_DS` times ``ds`` (a coarser grid's acceleration
steps, ``v dv / ds``, cannot follow the limits: on the WLTC at ds 4 m, 0.4 m/s gives about 1990 s
for every beta against 1660-2200 s). The grid-error pass (the 2x subset at the final beta) is the
ladder's last coarse pass when that was at the final beta, else one more pass on its grid.

Every pass is kept (beta, trip time, solution) per grid, so a second goal on the same tables (a
trade-off's next trip time) starts from the points the first one measured: one pass on the plan's
grid at the beta extrapolated from the nearest of them, no ladder, when that meets it (WLTC, 10
points: 1 fine pass and the grid-error pass per point from the third on, against a ladder of 2-3
coarse passes, one fine and the grid-error pass before).

A multi-goal request goes further (:meth:`WeightTuner._run_ahead`, with the caller's
:attr:`WeightTuner.upcoming` goals and a lane solver, :mod:`~solvers.planners.dp.lanes`): from the
second goal on, the goal and the next ones without a pass (up to ``LANES`` in all) are placed on the
coarsest grid of the ladder (offset to the plan's grid at its nearest pass) and solved in one lane
pass on the plan's grid, and their grid-error passes likewise (WLTC, 10 points: the 9 tuned points
in 1 + 2 lane passes on the plan's grid, 2.8x one plan's CPU time against 3.6x one point at a time).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from solvers.errors import InfeasibleRouteError
from solvers.planners.analytical.fit import time_weight_from_mean_speed_w
from solvers.planners.dp.grid import key_bands, subset
from solvers.planners.dp.grid_error import COARSENING, GridError, grid_error_of
from solvers.planners.dp.lanes import LANES
from solvers.planners.dp.solve import Solution, Stages, gathered_stages, trip_time_s
from solvers.planners.trip_time import DEFAULT_LOG_SLOPE, TripTimeGoal, tune_time_weight
from solvers.problem import PlanningProblem

__all__ = [
    "COARSEST_PASSES", "COARSE_DV_PER_DS", "FINE_SHARE", "LAST_LEVEL_SHARE", "LEVEL_PASSES", "LEVEL_SHARE", "Level",
    "Tuned", "WeightTuner", "first_guess_w", "ladder_factors",
]

COARSE_DV_PER_DS = 0.05
"""The coarsest speed step of the ladder, per metre of distance step (1/s): 0.2 m/s at ds 4 m."""
LEVEL_SHARE = 0.5
"""A coarse grid's pass is taken when its trip time is within this share of the band's half-width
from its centre (0.1 % for an exact goal), so that the next grid's offset leaves it near it."""
LAST_LEVEL_SHARE = 0.15
"""The same on the finest coarse grid (0.03 %): its passes cost a quarter of the plan's, and its
offset to the plan's grid (measured up to 0.1 %) is what the plan's first pass is left with."""
FINE_SHARE = 0.35
"""The plan's grid aims within this share of the half-width (0.1 %): a plan near the band's centre
(an energy within about 0.1 % of the one at the exact target), for at most one more pass."""
COARSEST_PASSES = 6
"""Passes at most on the ladder's first grid (from the eq. (21b) guess)."""
LEVEL_PASSES = 2
"""Passes at most on each finer coarse grid (from the estimate of the one before)."""
# Passes on the plan's grid for the centred aim before the goal's own rule takes over.
_FINE_EVALUATIONS = 4
# Log-beta spans: a slope needs passes this far apart (a staircase's treads are flat); a bracket
# this narrow ends a coarse grid's search; a step from a guess is at most a decade.
_SLOPE_SPAN = 0.02
_BRACKET_SPAN = 0.01
_FINE_BRACKET_SPAN = 0.002
# A coarse grid's trip-time offset to the plan's grid is taken from its pass at most this far (log
# beta) from the plan's grid's.
_OFFSET_SPAN = 0.05
_MAX_STEP = math.log(10.0)
_LOG_BETA_MIN, _LOG_BETA_MAX = math.log(1e-6), math.log(1e9)
# The smallest first guess (W): eq. (21b) at a crawl gives nearly nothing.
_MIN_GUESS_W = 10.0
_GRID_ERRORS = ("speed_grid", "torque_envelope")

Solver = Callable[[Stages, float], Solution]
"""One backward pass on a grid at a beta (counted and timed by the caller)."""
LaneSolver = Callable[[Stages, list[float]], list[Solution]]
"""One pass on a grid for up to :data:`~solvers.planners.dp.lanes.LANES` betas (counted and timed
by the caller; :func:`~solvers.planners.dp.lanes.backward_lanes`)."""
AHEAD_ROUNDS = 3
"""Lane passes at most on the coarsest grid that place the betas of a batch of goals run ahead."""
AHEAD_SHARE = 0.35
"""A goal run ahead is placed on the coarsest grid within this share of its band's half-width
(0.3 % for a trade-off of 10 points over 30 %): that grid's offset to the plan's, taken at the
nearest pass on the plan's grid, leaves it within the band (measured on the WLTC: 0.03-0.26 % off
the target at 0.15)."""


def _centred(goal: TripTimeGoal, share: float) -> tuple[TripTimeGoal, float]:
    """An exact goal at the centre of ``goal``'s band (``+-rtol`` for an exact goal, ``[-rtol, 0]``
    for a maximum) and its tolerance, ``share * rtol``."""
    assert goal.trip_time_s is not None
    centre = goal.trip_time_s * (1 - goal.rtol / 2) if goal.at_most else goal.trip_time_s
    return dataclasses.replace(goal, kind="exact", trip_time_s=centre), share * goal.rtol


def ladder_factors(ds_m: float, dv_mps: float) -> list[int]:
    """Coarsening factors of the ladder, coarsest first (empty when the plan's grid is coarse
    enough already): powers of 2 while ``factor * dv <= COARSE_DV_PER_DS * ds``."""
    out: list[int] = []
    f = 2
    while f * dv_mps <= COARSE_DV_PER_DS * ds_m * (1 + 1e-9):
        out.insert(0, f)
        f *= 2
    return out


def first_guess_w(problem: PlanningProblem, target_s: float, dwell_s: float) -> float:
    """Eq. (21b) at the mean moving speed ``target_s`` leaves after ``dwell_s`` of standing (W)."""
    moving_s = max(target_s - dwell_s, 1.0)
    return max(time_weight_from_mean_speed_w(problem.vehicle, problem.route.length_m / moving_s), _MIN_GUESS_W)


@dataclass(slots=True, eq=False)
class Level:
    """One grid of the ladder (``factor`` 1: the plan's) and every pass run on it: beta (W) ->
    (trip time in s, solution); ``dead`` when its speed grid left no path (it is skipped)."""

    factor: int
    stages: Stages
    points: dict[float, tuple[float, Solution]] = field(default_factory=dict)
    dead: bool = False

    def slope(self, beta: float) -> float | None:
        """``d ln T / d ln beta`` (None when unknown, or when it does not fall): the secant of the
        pass nearest ``beta`` and the nearest one at least :data:`_SLOPE_SPAN` away in log beta (a
        coarse grid's trip time is a staircase in beta: closer passes give its treads, not its slope)."""
        if not self.points:
            return None
        b1 = min(self.points, key=lambda b: abs(math.log(b / beta)))
        far = [b for b in self.points if abs(math.log(b / b1)) >= _SLOPE_SPAN]
        if not far:
            return None
        b2 = min(far, key=lambda b: abs(math.log(b / beta)))
        t1, t2 = self.points[b1][0], self.points[b2][0]
        s = (math.log(t1) - math.log(t2)) / (math.log(b1) - math.log(b2))
        return s if math.isfinite(s) and s < 0 else None

    def interpolated(self, target_s: float) -> float | None:
        """Beta (W) interpolated in logs between the two passes whose trip times bracket
        ``target_s`` (None when none do)."""
        pts = sorted((t, b) for b, (t, _) in self.points.items())
        for (t_a, b_a), (t_b, b_b) in itertools.pairwise(pts):
            if t_a <= target_s <= t_b and t_a < t_b and b_a != b_b:
                w = (math.log(target_s) - math.log(t_a)) / (math.log(t_b) - math.log(t_a))
                return math.exp(math.log(b_a) + w * (math.log(b_b) - math.log(b_a)))
        return None


@dataclass(frozen=True, slots=True)
class Tuned:
    """The plan's beta (W), its solution on the plan's grid, a warning when a default goal was out
    of the grid's reach, and the ladder's route to it (passes per grid, keyed by its ``dv_mps``)."""

    time_weight_w: float
    solution: Solution
    warning: str | None
    passes_by_dv: dict[str, int]


class WeightTuner:
    """The ladder of one request: the plan's grid, its coarse subsets (built on first use, tables
    gathered from the fine ones) and the passes run on them (module docstring). ``solve`` runs one
    backward pass; the caller counts and times it (and polls cancellation inside it)."""

    def __init__(self, problem: PlanningProblem, fine: Stages, solve: Solver,
                 solve_lanes: LaneSolver | None = None) -> None:
        self.problem, self.fine, self._solve, self._lanes = problem, fine, solve, solve_lanes
        lay = fine.layout
        self.levels: dict[int, Level] = {1: Level(1, fine)}
        self.factors = ladder_factors(lay.ds_m, lay.dv_mps)
        self.upcoming: list[TripTimeGoal] = []
        """The goals after the one being tuned (a trade-off's next points; the caller sets them)."""
        # Target trip time (s) -> beta (W) of a pass on the plan's grid run ahead for that goal, and
        # the grid-error passes run ahead (not the ladder's own).
        self.ahead: dict[float, float] = {}
        self._ahead_met: list[float] = []
        self._ge_ahead: set[float] = set()

    def level(self, factor: int) -> Level:
        """The grid ``factor`` times coarser than the plan's (built on first use)."""
        if factor not in self.levels:
            pref = self.problem.preferences
            layout, sub = subset(self.fine.layout, factor)
            bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
            self.levels[factor] = Level(factor, gathered_stages(self.fine, layout, sub, bands))
        return self.levels[factor]

    @property
    def coarse_bytes(self) -> int:
        """Bytes the coarse grids hold beside the plan's tables."""
        return sum(lv.stages.memory_bytes for f, lv in self.levels.items() if f > 1)

    def point(self, level: Level, beta: float) -> tuple[float, Solution]:
        """The pass at ``beta`` on ``level`` (run once): (trip time in s, solution)."""
        if beta not in level.points:
            sol = self._solve(level.stages, beta)
            level.points[beta] = (trip_time_s(level.stages.layout, sol.speed_mps), sol)
        return level.points[beta]

    def points_at(self, level: Level, betas: list[float]) -> None:
        """The passes at ``betas`` on ``level`` not run yet, :data:`LANES` betas per pass where the
        caller gave a lane solver (one pass each otherwise)."""
        todo = [b for b in dict.fromkeys(betas) if b not in level.points]
        if self._lanes is None or len(todo) < 2:
            for b in todo:
                self.point(level, b)
            return
        for at in range(0, len(todo), LANES):
            chunk = todo[at: at + LANES]
            for b, sol in zip(chunk, self._lanes(level.stages, chunk), strict=True):
                level.points[b] = (trip_time_s(level.stages.layout, sol.speed_mps), sol)

    def at(self, beta: float) -> Solution:
        """The plan's grid at a fixed beta (W)."""
        return self.point(self.levels[1], beta)[1]

    def tune(self, goal: TripTimeGoal) -> Tuned:
        """Beta for ``goal`` (a trip time, exact or at most) down the ladder (module docstring)."""
        target = goal.trip_time_s
        if target is None:
            raise ValueError("a fixed time weight needs no tuning")
        counts = {f: len(lv.points) for f, lv in self.levels.items()}
        fine = self.levels[1]
        aim, rtol = _centred(goal, FINE_SHARE)
        centre: float = aim.trip_time_s if aim.trip_time_s is not None else target
        done = [b for b, (t, _) in fine.points.items() if abs(t / centre - 1.0) <= rtol]
        if done:  # a pass of an earlier goal meets this one
            b = min(done, key=lambda b: abs(fine.points[b][0] / centre - 1.0))
            return Tuned(b, fine.points[b][1], None, {})
        b_ahead = self.ahead.get(target)
        if b_ahead is not None and goal.met_by(fine.points[b_ahead][0]):  # run ahead with an earlier goal
            return Tuned(b_ahead, fine.points[b_ahead][1], None, {})
        if self._lanes is not None and self.upcoming and fine.points and self._alive_coarse() is not None:
            b_ahead = self._run_ahead(goal)
            if goal.met_by(fine.points[b_ahead][0]):
                passes = {self._dv_key(f): len(lv.points) - counts.get(f, 0) for f, lv in self.levels.items()}
                return Tuned(b_ahead, fine.points[b_ahead][1], None, passes)
        extrapolated = self._from_neighbours(fine, goal, centre)
        if extrapolated is not None:  # one pass from the earlier goals' passes met it: no ladder
            passes = {self._dv_key(f): len(lv.points) - counts.get(f, 0) for f, lv in self.levels.items()}
            return Tuned(extrapolated, fine.points[extrapolated][1], None, passes)
        beta = first_guess_w(self.problem, target, float(self.fine.layout.grid.dwell_s.sum()))
        slope: float | None = None
        # With the plan's grid bracketing the target already (an earlier goal), the ladder has
        # nothing to add.
        for factor in [] if fine.interpolated(target) else self.factors:
            lv = self.level(factor)
            if lv.dead:
                continue
            beta, slope = self._coarse(lv, goal, lv.interpolated(target) or beta, slope)
        start = fine.interpolated(target) or beta
        slope = fine.slope(start) or slope

        # Aim at the band's centre (within FINE_SHARE of it) and take the pass nearest it that
        # meets the goal; a goal none meets (out of reach, or a staircase too coarse in time for
        # this route) gets the goal's own rule, the passes so far reused.
        self._search(fine, centre, rtol, start, slope, _FINE_EVALUATIONS, _FINE_BRACKET_SPAN)
        met = [b for b, (t, _) in fine.points.items() if goal.met_by(t)]
        if met:
            b = min(met, key=lambda b: abs(fine.points[b][0] / centre - 1.0))
            result: tuple[float, Solution, str | None] = (b, fine.points[b][1], None)
        else:
            def at_fine(b: float) -> tuple[float, Solution]:
                return self.point(fine, b)

            near = min(fine.points, key=lambda b: abs(fine.points[b][0] / target - 1.0), default=start)
            tuned = tune_time_weight(at_fine, goal, beta_start_w=near,
                                     log_slope=fine.slope(near) or slope or DEFAULT_LOG_SLOPE)
            result = (tuned.time_weight_w, tuned.result, tuned.warning)
        passes = {self._dv_key(f): len(lv.points) - counts.get(f, 0) for f, lv in self.levels.items()}
        return Tuned(*result, passes)

    def _alive_coarse(self) -> Level | None:
        """The coarsest grid of the ladder with passes and a path (None when there is none)."""
        for f in sorted(self.levels, reverse=True):
            lv = self.levels[f]
            if f > 1 and lv.points and not lv.dead:
                return lv
        return None

    def _run_ahead(self, goal: TripTimeGoal) -> float:
        """One lane pass on the plan's grid for ``goal`` and the next goals (a trade-off's points,
        up to :data:`LANES` in all) that have no pass meeting them yet; its beta for ``goal``.

        Extrapolating the plan's grid's passes misses a point two or more spacings away (its trip
        time is a staircase in beta), so each goal's beta is placed on the coarsest grid of the
        ladder (a sixteenth of a pass per beta, in lanes too), aimed at the goal's trip time offset
        by that grid's against the plan's at the nearest pass on the plan's grid
        (:data:`AHEAD_ROUNDS` lane passes at most, within :data:`AHEAD_SHARE` of the band)."""
        fine = self.levels[1]
        goals = [goal]
        for g in self.upcoming:
            if len(goals) == LANES:
                break
            t = g.trip_time_s
            b = self.ahead.get(t) if t is not None else None
            if g.kind == "exact" and t is not None and (b is None or not g.met_by(fine.points[b][0])):
                goals.append(g)
        lv = self._alive_coarse()
        assert lv is not None
        centres = [_centred(g, FINE_SHARE)[0].trip_time_s or 0.0 for g in goals]
        near = [self._nearest(fine, c) for c in centres]
        try:
            self.points_at(lv, near)
            aims = [c * lv.points[b][0] / fine.points[b][0] for c, b in zip(centres, near, strict=True)]
            rtols = [AHEAD_SHARE * g.rtol for g in goals]
            betas = [self._place(lv, a, b) for a, b in zip(aims, near, strict=True)]
            for _ in range(AHEAD_ROUNDS):
                open_ = [i for i, (a, r) in enumerate(zip(aims, rtols, strict=True))
                         if not any(abs(t / a - 1.0) <= r for t, _ in lv.points.values())]
                if not open_:
                    break
                self.points_at(lv, [betas[i] for i in open_])
                for i in open_:
                    betas[i] = self._place(lv, aims[i], betas[i])
            for i, (a, r) in enumerate(zip(aims, rtols, strict=True)):
                met = [b for b, (t, _) in lv.points.items() if abs(t / a - 1.0) <= r]
                if met:
                    betas[i] = min(met, key=lambda b: abs(lv.points[b][0] / aims[i] - 1.0))
        except InfeasibleRouteError as err:
            if err.constraint not in _GRID_ERRORS:
                raise
            lv.dead = True  # no path on this grid: the plan's grid's own extrapolation instead
            betas = [self._place(fine, c, b) for c, b in zip(centres, near, strict=True)]
        self.points_at(fine, betas)
        for g, b in zip(goals, betas, strict=True):
            assert g.trip_time_s is not None
            self.ahead[g.trip_time_s] = b
            if g.met_by(fine.points[b][0]) and b not in self._ahead_met:
                self._ahead_met.append(b)
        return betas[0]

    @staticmethod
    def _nearest(lv: Level, t_s: float) -> float:
        """The beta (W) of ``lv``'s pass nearest the trip time ``t_s`` (in logs)."""
        return min(lv.points, key=lambda b: abs(math.log(lv.points[b][0] / t_s)))

    @staticmethod
    def _place(lv: Level, aim_s: float, beta: float) -> float:
        """Beta (W) for the trip time ``aim_s`` on ``lv`` from its passes: interpolated between the
        two bracketing it, else a Newton step (at most a decade) from the pass nearest in trip time."""
        inside = lv.interpolated(aim_s)
        if inside is not None:
            return inside
        b1 = min(lv.points, key=lambda b: abs(math.log(lv.points[b][0] / aim_s)), default=beta)
        if b1 not in lv.points:
            return beta
        step = (math.log(aim_s) - math.log(lv.points[b1][0])) / (lv.slope(b1) or DEFAULT_LOG_SLOPE)
        step = min(max(step, -_MAX_STEP), _MAX_STEP)
        return math.exp(min(max(math.log(b1) + step, _LOG_BETA_MIN), _LOG_BETA_MAX))

    def _from_neighbours(self, fine: Level, goal: TripTimeGoal, centre: float) -> float | None:
        """A trade-off's next point: where the plan's grid has passes of earlier goals but none
        bracketing this one, one pass at the beta a coarse grid's passes bracket (their trip times
        offset by that grid's against the plan's at the nearest earlier pass), else extrapolated from
        it (``ln T`` against ``ln beta``, the plan's grid's secant or a coarse grid's slope). Its
        beta when that pass meets ``goal`` (within the goal's band), else None (the pass is kept
        for the search that follows)."""
        if not fine.points or fine.interpolated(centre) is not None:
            return None
        near = sorted(fine.points, key=lambda b: abs(math.log(fine.points[b][0] / centre)))
        b1, t1 = near[0], fine.points[near[0]][0]
        beta = None
        for f in sorted(self.levels)[1:]:  # a coarse grid's passes bracketing it, offset to the plan's grid
            lv = self.levels[f]
            b_c = min(lv.points, key=lambda b: abs(math.log(b / b1)), default=None)
            if b_c is not None and abs(math.log(b_c / b1)) <= _OFFSET_SPAN:
                beta = lv.interpolated(centre * lv.points[b_c][0] / t1)
                if beta is not None:
                    break
        if beta is None:
            slope = fine.slope(b1)
            for f in sorted(self.levels)[1:]:  # else the finest coarse grid's slope that is known
                slope = slope or self.levels[f].slope(b1)
            step = (math.log(centre) - math.log(t1)) / (slope or DEFAULT_LOG_SLOPE)
            beta = math.exp(min(max(math.log(b1) + step, _LOG_BETA_MIN), _LOG_BETA_MAX))
        if beta in fine.points:
            return None
        t = self.point(fine, beta)[0]
        return beta if goal.met_by(t) else None

    def _coarse(self, lv: Level, goal: TripTimeGoal, start: float, slope: float | None) -> tuple[float, float | None]:
        """An estimate of beta (W) on a coarse grid for the centre of the goal's band (within
        ``LEVEL_SHARE * rtol``, or ``LAST_LEVEL_SHARE`` on the finest coarse grid), and the slope
        there (:meth:`_search`, :data:`COARSEST_PASSES` on the first grid, :data:`LEVEL_PASSES` on
        the others). A grid with no path leaves ``start`` and ``slope``."""
        last = lv.factor == min(self.factors)  # the plan's grid is next: aim as close as it will
        aim, rtol = _centred(goal, LAST_LEVEL_SHARE if last else LEVEL_SHARE)
        assert aim.trip_time_s is not None
        budget = COARSEST_PASSES if lv.factor == max(self.factors) else LEVEL_PASSES + last
        try:
            beta = self._search(lv, aim.trip_time_s, rtol, start, slope, budget, _BRACKET_SPAN)
        except InfeasibleRouteError as err:
            if err.constraint not in _GRID_ERRORS:
                raise
            lv.dead = True  # no path on this grid: the finer ones go on without it
            return start, slope
        return beta, lv.slope(beta) or slope

    def _search(self, lv: Level, aim_s: float, rtol: float, start: float, slope: float | None, budget: int,
                span: float) -> float:
        """Beta (W) for the trip time ``aim_s`` on ``lv``: Newton steps in ``ln T`` from ``start``
        (the level's secant once two passes are far enough apart, else ``slope``), regula falsi
        once bracketed, until a pass is within ``rtol`` of the aim (its beta), the bracket is
        narrower than ``span`` in log beta, or ``budget`` passes are run (the bracket's
        interpolation, or the last Newton step). Raises the grid's dead end."""
        y_aim = math.log(aim_s)
        x = math.log(start)
        lo: tuple[float, float] | None = None  # (x, y) with T above the aim (beta too small)
        hi: tuple[float, float] | None = None  # T at or below it
        for _ in range(budget):
            y = math.log(self.point(lv, math.exp(x))[0]) - y_aim
            if abs(y) <= rtol:
                return math.exp(x)
            if y > 0:
                lo = (x, y) if lo is None or x > lo[0] else lo
            else:
                hi = (x, y) if hi is None or x < hi[0] else hi
            if lo is not None and hi is not None:
                if hi[0] - lo[0] <= span:
                    break
                x = lo[0] - lo[1] * (hi[0] - lo[0]) / (hi[1] - lo[1])
            else:
                k = lv.slope(math.exp(x)) or slope or DEFAULT_LOG_SLOPE
                x = min(max(x - y / k, x - _MAX_STEP), x + _MAX_STEP)
        if lo is not None and hi is not None:
            x = lo[0] - lo[1] * (hi[0] - lo[0]) / (hi[1] - lo[1])
        return math.exp(min(max(x, _LOG_BETA_MIN), _LOG_BETA_MAX))

    def grid_error(self, beta: float, objective_j: float) -> GridError:
        """The grid-error estimate at ``beta`` (:mod:`~solvers.planners.dp.grid_error`): the 2x
        subset's pass at ``beta``, the ladder's own when it ran one there."""
        lv = self.level(COARSENING)
        reused = beta in lv.points and beta not in self._ge_ahead
        if not lv.dead and beta not in lv.points and self._lanes is not None:
            # With the next goals' passes run ahead and met, their grid-error passes in the same lanes.
            later = [b for b in self._ahead_met if b != beta and b not in lv.points]
            if later:
                batch = [beta, *later[: LANES - 1]]
                try:
                    t0 = time.perf_counter()
                    self.points_at(lv, batch)
                    ms = (time.perf_counter() - t0) * 1e3 / len(batch)
                    self._ge_ahead.update(batch[1:])
                    return grid_error_of(lv.stages, lv.points[beta][1], objective_j, ms, reused=False)
                except InfeasibleRouteError as err:
                    if err.constraint not in _GRID_ERRORS:
                        raise
                    lv.dead = True
        if lv.dead:
            return grid_error_of(lv.stages, None, objective_j, 0.0, reused=False,
                                 reason=f"the speed grid of {lv.stages.layout.dv_mps:g} m/s has no path")
        try:
            t0 = time.perf_counter()
            sol = self.point(lv, beta)[1]
            return grid_error_of(lv.stages, sol, objective_j, (time.perf_counter() - t0) * 1e3, reused=reused)
        except InfeasibleRouteError as err:
            if err.constraint not in _GRID_ERRORS:
                raise
            lv.dead = True
            return grid_error_of(lv.stages, None, objective_j, 0.0, reused=False,
                                 reason=f"the speed grid of {lv.stages.layout.dv_mps:g} m/s has no path "
                                        f"({err.constraint})")

    def _dv_key(self, factor: int) -> str:
        return f"{self.levels[factor].stages.layout.dv_mps:g}"
