"""The analytical planner through traffic signals: a crossing time per signal, then fixed-time legs.

1. :func:`choose_crossings`: a small DP over the signals' green windows. The state at signal ``i``
   is its crossing time on a 1 s grid inside the windows shrunk by the margin (and a guard for the
   legs' trip-time tolerance); a leg of length ``L`` driven in ``T`` costs the cruise energy at its
   mean speed, ``(P_cruise(L / T) + P_aux) T`` (the evaluation model's flat-road power, no
   auxiliaries, :func:`~solvers.planners.analytical.fit.cruise_power_w`), admitted when ``L / T``
   is below the leg's lowest limit with the time a start or a stop loses at the comfort limits. The
   end must be reached by the trip-time goal's time; the path of least summed cost is the crossing
   plan (every crossing moving: no planned stop at a signal).
2. :func:`plan_legs`: each leg between crossings is a route of its own (the segments and stops in
   it) with the crossing speeds as boundary speeds, planned by the closed forms at that leg's fixed
   time (``target_trip_time_s``: Wulf Ribelles et al., eq. 16 family with fixed final time, the
   time weight tuned to it). Each leg's time is the time left to its crossing, so the legs'
   tolerances do not add up.

A crossing speed is the lower of the two adjacent legs' mean speeds (and limits): a leg then starts
and ends at most at its own cruise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import InfeasibleRouteError
from solvers.planners.analytical.fit import cruise_power_w
from solvers.planners.trip_time import TRIP_TIME_RTOL
from solvers.problem import PlanningProblem, Preferences
from solvers.route import Route, Segment, Stop

__all__ = ["Crossings", "LegPlanner", "choose_crossings", "leg_route", "plan_legs"]

FloatArray = npt.NDArray[np.float64]
TIME_GRID_S = 1.0
"""Step of the candidate crossing times (s), coarser on long routes (``MAX_CANDIDATES``)."""
MAX_CANDIDATES = 1000
"""Candidate crossing times per signal at most about this many (the pass is dense in them)."""
GUARD_S = 0.5
"""Candidates stay this far inside the shrunk windows (s): each leg meets its time within 0.2 %."""
_POS_TOL_M = 1e-6
# The closed forms' fastest leg is a little slower than cruising at the cap with ideal starts.
_T_MIN_FACTOR = 1.02


@dataclass(frozen=True, slots=True)
class Crossings:
    """The crossing plan: times (s) and speeds (m/s) at each signal, the legs' bounds (m), the end
    time (s) and the summed cruise cost (J) of the choice."""

    times_s: FloatArray
    speeds_mps: FloatArray
    bounds_m: FloatArray
    end_s: float
    cost_j: float


def _leg_limits(route: Route, bounds: FloatArray) -> FloatArray:
    """Lowest effective limit of each leg (m/s)."""
    lim = route.effective_speed_limit_mps
    seg_a = route.segment_at(bounds[:-1]).tolist()
    seg_b = route.segment_at(np.maximum(bounds[1:] - _POS_TOL_M, bounds[:-1])).tolist()
    return np.array([float(lim[int(a) : int(b) + 1].min()) for a, b in zip(seg_a, seg_b, strict=True)])


def _start_loss_s(problem: PlanningProblem, v_top_mps: float) -> float:
    """Time (s) a start from rest to ``v_top_mps`` loses against cruising at it, at the lower of the
    comfort acceleration and what the powertrain gives on the flat (a heavy truck's motors)."""
    veh, a_comf = problem.vehicle, problem.preferences.max_accel_mps2
    v = np.linspace(0.05, v_top_mps, 200)
    f_max = np.asarray(veh.powertrain.max_wheel_force_n(v), dtype=float)
    a = np.minimum(a_comf, (f_max - np.asarray(veh.resistance_force_n(v), dtype=float)) / veh.effective_mass_kg)
    a = np.maximum(a, 1e-3)
    t = float(np.trapezoid(1.0 / a, v))
    x = float(np.trapezoid(v / a, v))
    return t - x / max(v_top_mps, 1e-9)


def choose_crossings(problem: PlanningProblem, end_time_s: float, min_leg_s: FloatArray | None = None) -> Crossings:
    """The crossing times of least summed leg cost that reach the end by ``end_time_s`` (s);
    ``min_leg_s``: per leg a shortest time learnt from the closed forms (s, NaN for none).

    Raises :class:`InfeasibleRouteError` naming the first signal no candidate reaches.
    """
    route, pref, veh = problem.route, problem.preferences, problem.vehicle
    sigs = route.signals
    bounds = np.array([0.0, *(sg.s_m for sg in sigs), route.length_m])
    lengths = np.diff(bounds)
    v_cap = _leg_limits(route, bounds) * (1.0 - pref.speed_reduction)
    dwell = np.array([sum(st.dwell_s for st in route.stops if bounds[i] < st.s_m <= bounds[i + 1] or
                          (i == 0 and st.s_m <= _POS_TOL_M)) for i in range(lengths.size)])
    # Time a start from rest and a stop lose against cruising at the cap (s), and one per stop.
    losses = {v: _start_loss_s(problem, v) for v in dict.fromkeys(v_cap.tolist())}  # a few distinct limits
    start = np.array([losses[v] for v in v_cap.tolist()])
    halt = 0.5 * v_cap / pref.max_decel_mps2
    n_stops = np.array([sum(bounds[i] < st.s_m < bounds[i + 1] for st in route.stops) for i in range(lengths.size)])
    t_min = _T_MIN_FACTOR * lengths / v_cap + dwell + n_stops * (start + halt)
    t_min[0] += start[0] if problem.v0 < v_cap[0] else 0.0
    t_min[-1] += halt[-1] if problem.vf < v_cap[-1] else 0.0
    lost = t_min - _T_MIN_FACTOR * lengths / v_cap - dwell  # what the starts and stops cost (s)
    if min_leg_s is not None:
        t_min = np.fmax(t_min, min_leg_s)
    aux = veh.source_auxiliary_power_w
    v_tab = np.linspace(0.5, float(v_cap.max()) + 0.5, 400)
    p_tab = cruise_power_w(veh, v_tab) + aux

    def cost(leg: int, t: FloatArray) -> FloatArray:
        moving = np.maximum(t - dwell[leg], 1e-9)
        v = lengths[leg] / moving
        ok = t >= t_min[leg] * (1 - 1e-12)
        return np.where(ok, np.interp(v, v_tab, p_tab) * moving + aux * dwell[leg], np.inf)

    margin = pref.signal_margin_s + GUARD_S
    # At most about MAX_CANDIDATES times per signal (a long route's horizon coarsens the grid), and
    # only those the legs' shortest times leave reachable before and after.
    step = max(TIME_GRID_S, end_time_s / MAX_CANDIDATES)
    earliest = np.cumsum(t_min)
    latest = end_time_s - (np.cumsum(t_min[::-1])[::-1][1:])
    times = [np.zeros(1)]
    values = [np.zeros(1)]
    back: list[npt.NDArray[np.int64]] = []
    for i, sg in enumerate(sigs):
        w = sg.windows(float(earliest[i]), float(latest[i]), margin)
        cand = np.concatenate([np.arange(math.ceil(max(a, earliest[i]) / step),
                                         math.floor(min(b, latest[i]) / step) + 1) * step
                               for a, b in w]) if w.size else np.zeros(0)
        prev_t, prev_v = times[-1], values[-1]
        dt = cand[None, :] - prev_t[:, None]
        total = prev_v[:, None] + np.where(dt > 0, cost(i, np.maximum(dt, 1e-9)), np.inf)
        arg = np.argmin(total, axis=0) if cand.size else np.zeros(0, dtype=np.int64)
        best = total[arg, np.arange(cand.size)] if cand.size else np.zeros(0)
        keep = np.isfinite(best)
        if not keep.any():
            raise InfeasibleRouteError(
                f"the signal at s_m={sg.s_m:.1f} has no green window (shrunk by signal_margin_s="
                f"{pref.signal_margin_s:g} s and a {GUARD_S:g} s guard) the analytical legs can reach by "
                f"t={end_time_s:.1f} s", s_m=sg.s_m, constraint="signal", needed=float(prev_t.min() + t_min[i]),
                limit=end_time_s,
            )
        times.append(cand[keep])
        values.append(best[keep])
        back.append(arg[keep].astype(np.int64))
    last = len(sigs)
    # The last leg: the end by end_time_s, the least cost (a later end is never cheaper here).
    prev_t, prev_v = times[-1], values[-1]
    t_end = np.maximum(end_time_s - prev_t, 1e-9)
    total = prev_v + cost(last, t_end)
    j = int(np.argmin(total))
    if not math.isfinite(float(total[j])):
        raise InfeasibleRouteError(
            f"the analytical legs cannot reach the end by t={end_time_s:.1f} s through the signals' green windows",
            s_m=route.length_m, constraint="trip_time", needed=float(prev_t.min() + t_min[last]), limit=end_time_s,
        )
    chosen = np.empty(len(sigs))
    k = j
    for i in range(len(sigs) - 1, -1, -1):
        chosen[i] = times[i + 1][k]
        k = int(back[i][k])
    legs_t = np.diff(np.concatenate([[0.0], chosen, [end_time_s]]))
    v_mean = lengths / np.maximum(legs_t - dwell, 1e-9)
    if not veh.is_electric:
        # An engine brakes away all the speed a leg sheds at its crossing (no recuperation). A leg
        # that starts from rest or stops cruises faster than its mean speed (by how much depends on
        # its closed-form accelerations), so a crossing at that mean speed brakes, then pulls, for
        # nothing: such a leg does not bound the crossing speed; its neighbour does.
        v_mean = np.where(lost > 1e-9, np.inf, v_mean)
    v_cross = np.minimum(np.minimum(v_mean[:-1], v_mean[1:]), np.minimum(v_cap[:-1], v_cap[1:]))
    return Crossings(chosen, v_cross, bounds, end_time_s, float(total[j]))


def leg_route(route: Route, a_m: float, b_m: float) -> Route:
    """The piece ``[a_m, b_m]`` of ``route`` as a route of its own (segments cut, stops inside kept,
    positions from 0)."""
    br = route.breaks_m
    segs = []
    for k in range(br.size - 1):
        lo, hi = max(a_m, float(br[k])), min(b_m, float(br[k + 1]))
        if hi - lo > _POS_TOL_M:
            hw = float(route.half_width_m[k])
            segs.append(Segment(hi - lo, float(route.speed_limit_mps[k]), float(route.grade_rad[k]),
                                float(route.curvature_1pm[k]), None if math.isnan(hw) else hw))
    stops = [Stop(st.s_m - a_m, st.dwell_s) for st in route.stops if a_m - _POS_TOL_M <= st.s_m <= b_m + _POS_TOL_M]
    return Route.from_segments(segs, stops, initial_speed_mps=0.0, final_speed_mps=0.0,
                               max_lateral_accel_mps2=route.max_lateral_accel_mps2, name=f"{route.name} leg")


LegPlanner = Callable[[PlanningProblem], tuple[FloatArray, FloatArray, float]]
"""A leg's plan: its nodes (m from the leg's start), speeds (m/s) and trip time (s)."""


def plan_legs(problem: PlanningProblem, crossings: Crossings, plan_leg: LegPlanner) -> tuple[FloatArray, FloatArray]:
    """Each leg planned by ``plan_leg`` at its fixed time (``target_trip_time_s``); the joined
    profile (positions m, speeds m/s). Each leg's time is the time left to its crossing."""
    pref = problem.preferences
    b = crossings.bounds_m
    targets = np.concatenate([crossings.times_s, [crossings.end_s]])
    speeds = np.concatenate([[problem.v0], crossings.speeds_mps, [problem.vf]])
    s_out: list[FloatArray] = []
    v_out: list[FloatArray] = []
    t_now = 0.0
    for i in range(b.size - 1):
        route = leg_route(problem.route, float(b[i]), float(b[i + 1]))
        leg_pref = Preferences(
            target_trip_time_s=float(targets[i] - t_now), speed_reduction=pref.speed_reduction,
            max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2,
            max_jerk_mps3=pref.max_jerk_mps3, jerk_weight=pref.jerk_weight,
        )
        sub = PlanningProblem(problem.vehicle, route, leg_pref, initial_speed_mps=float(speeds[i]),
                              final_speed_mps=float(speeds[i + 1]))
        try:
            s_leg, v_leg, t_leg = plan_leg(sub)
        except InfeasibleRouteError as err:
            if err.constraint != "trip_time" or err.limit is None:
                raise
            # The closed forms' fastest leg is slower than the window choice assumed: say so, with
            # the leg and its fastest time, so that the choice can be made again.
            raise InfeasibleRouteError(
                f"the leg {b[i]:.1f}..{b[i + 1]:.1f} m cannot be driven in {targets[i] - t_now:.1f} s by the closed "
                f"forms (the fastest takes {err.limit:.1f} s)", s_m=float(b[i]), constraint="leg_time",
                needed=float(targets[i] - t_now), limit=float(err.limit), leg=i,
            ) from None
        s_leg = s_leg + b[i]
        if s_out:
            s_leg, v_leg = s_leg[1:], v_leg[1:]
        s_out.append(s_leg)
        v_out.append(v_leg)
        t_now += t_leg
        if t_now - targets[i] > max(TRIP_TIME_RTOL * targets[i], 1.0):
            # Late: the closed forms' fastest leg is slower than the window choice assumed (an
            # engine's coasting decelerations lengthen the sampled time past the closed forms'
            # fastest); its time is a floor for the next choice, as for a leg out of reach.
            raise InfeasibleRouteError(
                f"the leg {b[i]:.1f}..{b[i + 1]:.1f} m takes {t_leg:.1f} s, not the {targets[i] - t_now + t_leg:.1f} s "
                f"to its crossing time {targets[i]:.1f} s", s_m=float(b[i]), constraint="leg_time",
                needed=float(targets[i] - t_now + t_leg), limit=float(t_leg), leg=i,
            )
        if abs(t_now - targets[i]) > max(TRIP_TIME_RTOL * targets[i], 1.0):
            raise InfeasibleRouteError(
                f"the leg ending at {b[i + 1]:.1f} m arrives at {t_now:.1f} s, not at its crossing time "
                f"{targets[i]:.1f} s", s_m=float(b[i + 1]), constraint="signal", needed=t_now,
                limit=float(targets[i]),
            )
    s = np.concatenate(s_out)
    s[-1] = problem.route.length_m
    return s, np.concatenate(v_out)
