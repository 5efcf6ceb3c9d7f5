"""The DP through traffic signals: time becomes part of the state (a time-expanded forward pass).

A signal's constraint is on the time the vehicle crosses its stop line, so the speed alone no
longer makes a Markov state. The state here is ``(node, speed, time bin)``: the speed on the DP's
speed grid and the arrival time in bins of ``time_step_s`` between the earliest time any profile
can be at the node and the latest from which the end can still be reached within the horizon. Each
bin keeps one label, the cheapest path into it, with its exact time (the bin only decides which
labels compete; every window check and the trip time use the exact time, so the plan never crosses
on red however coarse the bins).

Transitions are the speed DP's (:mod:`~solvers.planners.dp.kernel` tables: the evaluation model's
battery energy per transition, inf where forbidden). At a signal's node a moving vehicle must
arrive inside a green window shrunk by the margin; at speed 0 it stands at the line until the next
such window (the auxiliary power over the wait is paid), exactly as
:func:`solvers.evaluate.evaluate` scores a profile standing there. The trip-time goal is read off
the last node's labels (energy against arrival time), no time weight is tuned: the least energy
arriving within the target (or at most the maximum), or the least ``energy + beta * time``.

The result is the optimum over the profiles on the speed grid up to the time bins' dominance (two
paths into one bin: the costlier is dropped although its time differs by < ``time_step_s``); with
bins finer than any two distinct arrival times it is the exact optimum on the grid (tested against
exhaustive search on a small case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import InfeasibleRouteError
from solvers.planners.dp.grid import Layout, key_bands, lay_out
from solvers.planners.dp.solve import Stages
from solvers.planners.trip_time import TRIP_TIME_RTOL, TripTimeGoal
from solvers.problem import PlanningProblem
from solvers.signals import longest_red_s

__all__ = ["TimedSolution", "horizon_s", "time_bounds", "timed_bytes", "timed_cells", "timed_solve"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_INF = np.inf
# Horizon of a plan with a fixed time weight: this multiple of the baseline's trip time.
WEIGHT_HORIZON_FACTOR = 1.5
# A trip-time goal's horizon reaches this much beyond the goal, so that a goal the grid cannot meet
# (the baseline at the highest speeds its grid does not hold exactly) still gives the nearest plan.
GOAL_HORIZON_SLACK = 0.01
_HORIZON_TRIES = 4


@dataclass(frozen=True, slots=True, eq=False)
class TimedSolution:
    """The chosen profile's speeds per node (m/s), its energy (J, waits and dwell included) and
    trip time (s), and the counts of the pass."""

    speed_mps: FloatArray
    energy_j: float
    trip_time_s: float
    cells: int
    transitions: int
    labels: int
    final_times_s: FloatArray
    final_energy_j: FloatArray


def horizon_s(goal: TripTimeGoal, baseline_time_s: float) -> float:
    """The latest trip time the first pass keeps (s): the goal's time plus the matching tolerance and
    ``GOAL_HORIZON_SLACK``, or for a fixed weight ``WEIGHT_HORIZON_FACTOR`` times the baseline's
    (:func:`timed_solve` widens it by one red at a time for a default goal it cannot meet)."""
    if goal.trip_time_s is not None:
        return goal.trip_time_s * (1 + TRIP_TIME_RTOL + GOAL_HORIZON_SLACK)
    return WEIGHT_HORIZON_FACTOR * baseline_time_s


def time_bounds(layout: Layout, horizon: float) -> tuple[FloatArray, FloatArray]:
    """Earliest arrival per node (s: every profile under the upper speed envelope is slower, dwell
    included) and the latest from which the end is still reachable by ``horizon``."""
    grid = layout.grid
    ds = np.diff(grid.s_m)
    hi = np.maximum(layout.hi_mps, 1e-9)
    dt = 2.0 * ds / (hi[:-1] + hi[1:])
    t_lo = np.concatenate([[0.0], np.cumsum(dt + grid.dwell_s[:-1])])
    t_hi = horizon - (t_lo[-1] + grid.dwell_s[-1] - t_lo)
    return t_lo, t_hi


def timed_cells(layout: Layout, horizon: float, time_step_s: float) -> tuple[IntArray, IntArray]:
    """Bins per node and the offset of each node's block of ``speeds x bins`` cells."""
    t_lo, t_hi = time_bounds(layout, horizon)
    nb = np.where(t_hi >= t_lo, np.floor((t_hi - t_lo) / time_step_s).astype(np.int64) + 1, 0)
    per = (layout.node_hi - layout.node_lo) * nb
    off = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
    return nb.astype(np.int64), off


def timed_bytes(cells: int, layout: Layout) -> int:
    """Bytes of the pass beyond the tables: a back-pointer per cell (4) and two label blocks of the
    widest node (energy and time, 8 each)."""
    width = int(cells / max(layout.stages + 1, 1)) * 4 + 1  # a node holds ~ cells / nodes; margin 4x
    return 4 * cells + 32 * width


def _windows(problem: PlanningProblem, layout: Layout, horizon: float) -> tuple[IntArray, IntArray, FloatArray]:
    """Per node the signal index or -1, and the shrunk green windows of every signal (flattened)."""
    n_nodes = layout.grid.s_m.size
    sig_of = np.full(n_nodes, -1, dtype=np.int64)
    margin = problem.preferences.signal_margin_s
    ptr = [0]
    wins = []
    for i, (node, sig) in enumerate(zip(layout.grid.signal_nodes, problem.route.signals, strict=True)):
        sig_of[int(node)] = i
        w = sig.windows(0.0, horizon, margin)
        wins.append(w)
        ptr.append(ptr[-1] + w.shape[0])
    flat = np.concatenate(wins) if wins else np.zeros((0, 2))
    return sig_of, np.asarray(ptr, dtype=np.int64), np.ascontiguousarray(flat, dtype=np.float64)


@numba.njit(cache=True, nogil=True)
def _release(t: float, w: FloatArray, a: int, b: int, moving: bool) -> float:  # pragma: no cover - compiled
    """The crossing time of a vehicle at a signal's line at ``t`` (windows ``w[a:b]``): ``t`` when
    moving inside a window, the next window's start (or ``t``) when standing, ``inf`` otherwise."""
    lo, hi = a, b
    while lo < hi:  # first window whose end >= t
        mid = (lo + hi) // 2
        if w[mid, 1] < t:
            lo = mid + 1
        else:
            hi = mid
    if lo >= b:
        return np.inf
    if w[lo, 0] <= t:
        return t
    return w[lo, 0] if not moving else np.inf


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _forward(
    n: int, stage_key: IntArray, node_lo: IntArray, node_hi: IntArray, nb: IntArray, off: IntArray,
    t_lo: FloatArray, step: float, row_base: IntArray, entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray,
    energy: FloatArray, speeds: FloatArray, key_ds: FloatArray, dwell: FloatArray, aux: float, sig_of: IntArray,
    win_ptr: IntArray, win: FloatArray, beta: float, e_a: FloatArray, t_a: FloatArray, e_b: FloatArray,
    t_b: FloatArray, back: npt.NDArray[np.int32],
) -> tuple[int, int, int]:  # pragma: no cover - compiled; checked against exhaustive search in the tests
    """The forward pass over stages ``0 .. n - 1``; the last node's labels end in ``e_b``/``t_b`` when
    ``n`` is odd, else in ``e_a``/``t_a``. Returns (the first node no label reaches or -1,
    transitions, labels stored)."""
    cur_e, cur_t, nxt_e, nxt_t = e_a, t_a, e_b, t_b
    for c in range(cur_e.size):
        cur_e[c] = np.inf
    t0 = dwell[0]
    m0 = int((t0 - t_lo[0]) / step)
    if nb[0] == 0 or m0 >= nb[0]:
        return 0, 0, 0
    m0 = max(m0, 0)
    cur_e[m0] = aux * dwell[0]
    cur_t[m0] = t0
    transitions = 0
    labels = 1
    for k in range(n):
        nb_k, nb_n = nb[k], nb[k + 1]
        lo_n, hi_n = node_lo[k + 1], node_hi[k + 1]
        size_n = (hi_n - lo_n) * nb_n
        for c in range(size_n):
            nxt_e[c] = np.inf
        q = stage_key[k]
        two_ds = 2.0 * key_ds[q]
        sig = sig_of[k + 1]
        d_n = dwell[k + 1]
        alive = False
        for jl in range(node_hi[k] - node_lo[k]):
            i = node_lo[k] + jl
            g = row_base[q] + i
            j0 = band_lo[g]
            a = max(j0, lo_n)
            b = min(j0 + band_w[g], hi_n)
            e = entry_ptr[g] - j0
            base = jl * nb_k
            for j in range(a, b):
                ej = energy[e + j]
                if ej == np.inf:
                    continue
                dtt = two_ds / (speeds[i] + speeds[j])
                moving = speeds[j] > 0.0
                cbase = (j - lo_n) * nb_n
                for m in range(nb_k):
                    ec = cur_e[base + m]
                    if ec == np.inf:
                        continue
                    transitions += 1
                    t2 = cur_t[base + m] + dtt
                    e2 = ec + ej
                    if sig >= 0:
                        tr = _release(t2, win, win_ptr[sig], win_ptr[sig + 1], moving)
                        if tr == np.inf:
                            continue
                        e2 += aux * (tr - t2)
                        t2 = tr
                    t2 += d_n
                    e2 += aux * d_n
                    mb = int((t2 - t_lo[k + 1]) / step)
                    if mb >= nb_n:
                        continue
                    if mb < 0:
                        mb = 0
                    c2 = cbase + mb
                    old = nxt_e[c2]
                    if old == np.inf:
                        labels += 1
                    elif e2 + beta * t2 >= old + beta * nxt_t[c2]:
                        continue
                    nxt_e[c2] = e2
                    nxt_t[c2] = t2
                    back[off[k + 1] + c2] = base + m
                    alive = True
        if not alive:
            return k + 1, transitions, labels
        cur_e, nxt_e = nxt_e, cur_e
        cur_t, nxt_t = nxt_t, cur_t
    return -1, transitions, labels


@numba.njit(cache=True, nogil=True)
def _backtrack(c_end: int, n: int, nb: IntArray, off: IntArray, node_lo: IntArray,
               back: npt.NDArray[np.int32]) -> IntArray:  # pragma: no cover - compiled
    idx = np.empty(n + 1, dtype=np.int64)
    c = c_end
    for k in range(n, -1, -1):
        idx[k] = node_lo[k] + c // nb[k]
        if k > 0:
            c = back[off[k] + c]
    return idx


def timed_solve(
    problem: PlanningProblem, st: Stages, goal: TripTimeGoal, baseline_time_s: float, time_step_s: float
) -> TimedSolution:
    """The time-expanded pass on ``st`` for ``goal`` (see the module docstring).

    Raises :class:`InfeasibleRouteError` naming the first node no label reaches (a signal no green
    window of which can be met, or a trip time too short) with the numbers.
    """
    horizon = horizon_s(goal, baseline_time_s)
    # A default goal the grid cannot meet through the windows: the horizon grows by one red (or a
    # tenth) at a time, and the nearest plan is taken (the plan tail warns of the miss).
    tries = 1 if goal.user_given or goal.trip_time_s is None else _HORIZON_TRIES
    for attempt in range(tries):
        try:
            return _solve_horizon(problem, st, goal, horizon, time_step_s)
        except InfeasibleRouteError:
            if attempt == tries - 1:
                raise
            horizon += max(longest_red_s(problem.route.signals), 0.1 * horizon)
    raise AssertionError("unreachable")


def _solve_horizon(
    problem: PlanningProblem, st: Stages, goal: TripTimeGoal, horizon: float, time_step_s: float
) -> TimedSolution:
    lay = st.layout
    n = lay.stages
    t_lo, _t_hi = time_bounds(lay, horizon)
    nb, off = timed_cells(lay, horizon, time_step_s)
    if np.any(nb == 0):
        k = int(np.argmax(nb == 0))
        raise InfeasibleRouteError(
            f"no profile reaches the end within {horizon:.1f} s: even at the highest admitted speeds the vehicle is at "
            f"s_m={lay.grid.s_m[k]:.1f} only at t={t_lo[k]:.1f} s", s_m=float(lay.grid.s_m[k]),
            constraint="trip_time", needed=float(t_lo[-1]), limit=horizon, loc=_goal_loc(goal),
        )
    sig_of, ptr, win = _windows(problem, lay, horizon)
    per = (lay.node_hi - lay.node_lo) * nb
    width = int(per.max())
    e_a, t_a = np.empty(width), np.empty(width)
    e_b, t_b = np.empty(width), np.empty(width)
    back = np.zeros(int(off[-1]), dtype=np.int32)
    beta = goal.time_weight_w if goal.time_weight_w is not None else 0.0
    t = st.tables
    aux = float(problem.vehicle.standstill_power_w)  # waiting at a red: auxiliaries (and idling)
    dead, transitions, labels = _forward(
        n, lay.stage_key, lay.node_lo, lay.node_hi, nb, off, t_lo, float(time_step_s), t.row_base, t.entry_ptr,
        t.band_lo, t.band_w, t.energy_j, t.speeds_mps, t.key_ds_m, lay.grid.dwell_s, aux, sig_of, ptr, win,
        float(beta), e_a, t_a, e_b, t_b, back,
    )
    if dead >= 0:
        raise _dead_end(problem, lay, dead, horizon, t_lo)
    size = int(per[-1])
    fe, ft = (e_b[:size].copy(), t_b[:size].copy()) if n % 2 else (e_a[:size].copy(), t_a[:size].copy())
    c_end = _choose(fe, ft, goal)
    if c_end < 0:
        raise InfeasibleRouteError(
            f"no profile reaches the end within {horizon:.1f} s through the signals' green windows",
            s_m=float(lay.grid.s_m[-1]), constraint="trip_time", needed=float(t_lo[-1]), limit=horizon,
        )
    target = goal.trip_time_s
    if goal.user_given and target is not None and ft[c_end] > target * (1 + TRIP_TIME_RTOL):
        raise InfeasibleRouteError(
            f"{goal.source}={target:g} s cannot be met through the signals' green windows on the DP's grid: the "
            f"fastest plan takes {ft[c_end]:.1f} s", s_m=float(lay.grid.s_m[-1]), constraint="trip_time",
            needed=float(ft[c_end]), limit=target, loc=("preferences", goal.source),
        )
    idx = _backtrack(c_end, n, nb, off, lay.node_lo, back)
    ok = np.isfinite(fe)
    return TimedSolution(
        speed_mps=lay.speeds[idx], energy_j=float(fe[c_end]), trip_time_s=float(ft[c_end]), cells=int(off[-1]),
        transitions=int(transitions), labels=int(labels), final_times_s=ft[ok], final_energy_j=fe[ok],
    )


def _goal_loc(goal: TripTimeGoal) -> tuple[str, ...]:
    return ("preferences", goal.source) if goal.user_given and goal.trip_time_s is not None else ("route",)


def _choose(fe: FloatArray, ft: FloatArray, goal: TripTimeGoal) -> int:
    """The last node's label for ``goal``: least ``E + beta T``; least energy within the target's
    band (an exact goal) or at most the goal's time; -1 when none."""
    ok = np.isfinite(fe)
    if not ok.any():
        return -1
    if goal.time_weight_w is not None:
        key = np.where(ok, fe + goal.time_weight_w * np.where(ok, ft, 0.0), np.inf)
        return int(np.argmin(key))
    target = float(goal.trip_time_s or math.inf)
    times = np.where(ok, ft, np.inf)
    if goal.kind == "exact":
        band = ok & (np.abs(ft - target) <= TRIP_TIME_RTOL * target)
        if band.any():
            return int(np.argmin(np.where(band, fe, np.inf)))
        below = ok & (ft < target)
        if below.any():  # the nearest below the target
            return int(np.argmax(np.where(below, ft, -np.inf)))
        return int(np.argmin(times))  # none in time: the fastest
    within = ok & (ft <= target * (1 + TRIP_TIME_RTOL))
    if not within.any():
        return int(np.argmin(times))
    return int(np.argmin(np.where(within, fe, np.inf)))


def _dead_end(
    problem: PlanningProblem, lay: Layout, node: int, horizon: float, t_lo: FloatArray
) -> InfeasibleRouteError:
    """Why no label reaches ``node``: the signal there (its windows against the times one can be
    there), else the time horizon."""
    s = float(lay.grid.s_m[node])
    margin = problem.preferences.signal_margin_s
    nodes = lay.grid.signal_nodes
    hit = np.flatnonzero(nodes == node)
    if hit.size:
        sig = problem.route.signals[int(hit[0])]
        w = sig.windows(float(t_lo[node]), horizon, margin)
        when = (f"its green windows (shrunk by signal_margin_s={margin:g} s) between then and the horizon: "
                f"{', '.join(f'[{a:.1f}, {b:.1f}]' for a, b in w[:4])}" if w.size else
                f"no green window (shrunk by signal_margin_s={margin:g} s) opens between then and the horizon "
                f"{horizon:.1f} s")
        return InfeasibleRouteError(
            f"the signal at s_m={s:.1f} cannot be crossed on green: the vehicle can be there at t >= "
            f"{t_lo[node]:.1f} s; {when}, and none is reachable within the trip time",
            s_m=s, constraint="signal", needed=float(t_lo[node]), limit=float(w[-1, 1]) if w.size else None,
        )
    return InfeasibleRouteError(
        f"no profile on the grid reaches s_m={s:.1f} in time to end within {horizon:.1f} s", s_m=s,
        constraint="trip_time", needed=float(t_lo[-1]), limit=horizon,
    )




# Seconds of a signal request per unit, from CPU times on the development machine under load
# (bench/bench_signals.py; fitted on the two 5 km corridors and the tests' 1.6 km route): a label
# relaxation (the forward pass's transitions) ~12 ns, a table entry ~40 ns, a baseline node ~0.5 us.
_SIGNAL_SETUP_S = 5e-3
_RELAXATION_S = 1.2e-8
_SIGNAL_ENTRY_S = 4e-8
_SIGNAL_BASELINE_NODE_S = 5e-7
# Share of a node's cells a label reaches, measured 0.3 to 0.5 on the corridors: the estimate
# counts them all (an upper bound of the work).


def estimated_horizon_s(problem: PlanningProblem, layout: Layout, t_fast_s: float) -> float:
    """The first pass's horizon (s) without running the baseline: the goal's time, or the stop-at-red
    driver's expected time (the fastest profile, plus at every signal the expected loss of meeting
    it at a random time: the share of red times half the red and the time a stop and a start at the
    comfort limits lose at the limit)."""
    pref = problem.preferences
    target = pref.target_trip_time_s or pref.max_trip_time_s
    if target is not None:
        return target * (1 + TRIP_TIME_RTOL + GOAL_HORIZON_SLACK)
    v = float(np.max(layout.cap_mps))
    per_stop = 0.5 * v * (1 / pref.max_accel_mps2 + 1 / pref.max_decel_mps2)
    base = t_fast_s
    for sig in problem.route.signals:  # the expected loss at a signal met at a random time
        red = longest_red_s((sig,))
        cycle = float(sig.cycle_s) if sig.cycle_s is not None else red + max(b - a for a, b in sig.green_windows_s or
                                                                              ((0.0, 1.0),))
        base += red / max(cycle, 1e-9) * (0.5 * red + per_stop)
    if pref.time_weight_w is not None:
        return WEIGHT_HORIZON_FACTOR * base
    return base * (1 + TRIP_TIME_RTOL + GOAL_HORIZON_SLACK)


def timed_estimate(problem: PlanningProblem, ds_m: float, dv_mps: float, time_step_s: float) -> dict[str, float]:
    """Counts, memory (bytes) and seconds of a signal request: the grid and its bands are laid (node
    arrays only), the cells counted for the first pass's horizon (a default goal the grid cannot meet
    widens it: up to ``_HORIZON_TRIES`` passes, each larger, not counted)."""
    pref = problem.preferences
    layout = lay_out(problem, ds_m, dv_mps)
    bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
    entries = float(sum(int(b[1].sum()) for b in bands))
    rows = float(sum(b[1].size for b in bands))
    t_lo, _ = time_bounds(layout, 0.0)
    horizon = estimated_horizon_s(problem, layout, float(t_lo[-1] + layout.grid.dwell_s[-1]))
    nb, off = timed_cells(layout, horizon, time_step_s)
    cells = float(off[-1])
    band = entries / max(rows, 1.0)
    relaxations = cells * band
    # The heuristic driver's 1 m grid, one pass more per signal it stops at (at most all of them).
    baseline_nodes = (problem.route.length_m + 1) * (1 + len(problem.route.signals))
    seconds = (_SIGNAL_SETUP_S + relaxations * _RELAXATION_S + entries * _SIGNAL_ENTRY_S
               + baseline_nodes * _SIGNAL_BASELINE_NODE_S)
    width = float(((layout.node_hi - layout.node_lo) * nb).max())
    memory = (16.0 * entries + 40.0 * rows + 4.0 * cells + 32.0 * width
              + 300.0 * (layout.stages + problem.route.length_m + 1))
    return {"stages": float(layout.stages), "speeds": float(layout.speeds.size), "cells": cells,
            "transitions": relaxations, "table_entries": entries, "horizon_s": horizon, "memory_bytes": memory,
            "seconds": seconds, "nodes": float(layout.stages + 1)}
