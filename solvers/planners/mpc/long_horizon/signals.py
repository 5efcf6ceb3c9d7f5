"""The long-horizon MPC through traffic signals: a green window per signal, a time bound in the QP.

1. The crossing times: :func:`solvers.planners.analytical.signals.choose_crossings` (a small DP
   over the green windows shrunk by ``preferences.signal_margin_s`` on each leg's cruise energy)
   picks, for the trip-time goal's end time, one window per signal. A default goal whose windows no
   leg can reach takes the nearest later end time, as the analytical planner does; a user's goal
   is an error at its field, with the numbers.
2. The QP (:mod:`.rti_qp`, ``TimeWindows``) bounds the time state at each signal's node to the
   whole chosen window, shrunk by the margin and :data:`GUARD_S` at both ends: the MPC places the
   crossing inside it (the chosen time is only the guess). The guard absorbs the one interval whose
   time the fixed past decides (its linearised time is exact only at the linearisation point).
3. The first linearisation point drives each leg no faster than its mean speed to the chosen
   crossing (:func:`timed_guess`), so the first QPs are linearised near times that meet the windows.

The plan tail checks every crossing from the evaluated profile's own times against the window
shrunk by the margin (:func:`red_crossings`); a miss is a status with the numbers, never a success.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation
from solvers.planners.analytical.signals import Crossings, choose_crossings
from solvers.planners.mpc.long_horizon.grid import Grid
from solvers.planners.mpc.long_horizon.rti_qp import TimeWindows
from solvers.planners.trip_time import TripTimeGoal
from solvers.problem import PlanningProblem
from solvers.signals import longest_red_s

__all__ = ["GUARD_S", "SignalPlan", "plan_windows", "red_crossings", "timed_guess"]

FloatArray = npt.NDArray[np.float64]
GUARD_S = 0.5
"""Each QP window is shrunk by this much (s) inside the margin: the plant's last interval before a
signal is decided one update ahead, on a linearisation (measured misses below 0.05 s)."""
_WIDEN_STEPS = 41  # a default goal: 0.25 % steps up to 10 %, then one red at a time
_WIDEN_REDS = 4


@dataclass(frozen=True, slots=True, eq=False)
class SignalPlan:
    """The chosen crossings (:class:`~solvers.planners.analytical.signals.Crossings`), the QP's
    time windows, the end time they were chosen for (s) and a note when it is not the goal's."""

    crossings: Crossings
    windows: TimeWindows
    end_s: float
    note: str | None


def _windows(problem: PlanningProblem, grid: Grid, cr: Crossings) -> TimeWindows:
    """The green window (shrunk by the margin and the guard) that holds each chosen crossing."""
    margin = problem.preferences.signal_margin_s
    lo, hi = np.empty(cr.times_s.size), np.empty(cr.times_s.size)
    for j, (sig, t) in enumerate(zip(problem.route.signals, cr.times_s, strict=True)):
        w = sig.windows(float(t), float(t), margin)
        a, b = w[0] if w.size else (t, t)
        # choose_crossings keeps its choice a guard inside the shrunk window; never wider than that.
        lo[j] = min(a + GUARD_S, t)
        hi[j] = max(b - GUARD_S, t)
    return TimeWindows(grid.signal_nodes.copy(), lo, hi)


def plan_windows(problem: PlanningProblem, grid: Grid, goal: TripTimeGoal, end_s: float) -> SignalPlan:
    """The crossing windows for an arrival at ``end_s`` (s): the goal's time, or for a default goal
    that the windows do not let any leg meet, the nearest later one (with a note).

    Raises :class:`InfeasibleRouteError` at the goal's field for a user's goal, with the signal and
    the times, and for a default goal when no later end time helps either."""
    ends = [end_s] if goal.user_given else [end_s * (1 + 0.0025 * k) for k in range(_WIDEN_STEPS)] + [
        end_s * 1.1 + longest_red_s(problem.route.signals) * k for k in range(1, _WIDEN_REDS + 1)]
    for i, end in enumerate(ends):
        try:
            cr = choose_crossings(problem, end)
        except InfeasibleRouteError as err:
            if goal.user_given and goal.trip_time_s is not None:
                raise InfeasibleRouteError(f"{goal.source}={end:g} s: {err.msg}", s_m=err.s_m,
                                           constraint=err.constraint, needed=err.needed, limit=err.limit,
                                           loc=goal.loc) from None
            if i == len(ends) - 1:
                raise
            continue
        note = None if i == 0 else (f"the signals' green windows cannot be met by {end_s:.1f} s; the plan aims at "
                                    f"{end:.1f} s (+{100 * (end / end_s - 1):.2f} %)")
        return SignalPlan(cr, _windows(problem, grid, cr), end, note)
    raise AssertionError("unreachable")  # the last end either returns or raises


def timed_guess(grid: Grid, speed_mps: FloatArray, cr: Crossings) -> FloatArray:
    """Node speeds (m/s): ``speed_mps`` (the heuristic driver without signals) held at most at each
    leg's mean speed to its chosen crossing, within the grid's bounds."""
    t_leg = np.diff(np.concatenate([[0.0], cr.times_s, [cr.end_s]]))
    dwell = np.add.reduceat(grid.dwell_s, np.searchsorted(grid.s_m, cr.bounds_m[:-1] - 1e-6))
    v_mean = np.diff(cr.bounds_m) / np.maximum(t_leg - dwell, 1e-9)
    leg = np.clip(np.searchsorted(cr.bounds_m, grid.s_m, side="right") - 1, 0, v_mean.size - 1)
    cap = v_mean[leg]
    # A signal's node belongs to the slower of its two legs (the crossing speed of choose_crossings).
    cap[grid.signal_nodes] = np.minimum(v_mean[:-1], v_mean[1:])
    v = np.minimum(speed_mps, cap)
    return np.asarray(np.clip(v, grid.v_min_mps, grid.v_max_mps))


def red_crossings(problem: PlanningProblem, ev: Evaluation, tol_s: float = 1e-6) -> list[str]:
    """Each crossing of ``ev`` (its own times) outside the green windows shrunk by the margin, with
    the numbers; a stop at the line that leaves on a shrunk green is not a miss."""
    margin = problem.preferences.signal_margin_s
    out: list[str] = []
    for sig, p in zip(problem.route.signals, ev.signals, strict=True):
        if sig.is_green(p.departure_s, max(margin - tol_s, 0.0)):
            continue
        nxt = sig.next_green_s(p.departure_s, margin)
        w = sig.windows(p.departure_s - 1e6, p.departure_s, margin)
        prev_end = float(w[-1, 1]) if w.size else -math.inf
        out.append(f"the signal at s_m={sig.s_m:.1f} is crossed at t={p.departure_s:.2f} s, outside its green "
                   f"windows shrunk by signal_margin_s={margin:g} s (the last ended at {prev_end:.2f} s, the next "
                   f"starts at {nxt:.2f} s)")
    return out
