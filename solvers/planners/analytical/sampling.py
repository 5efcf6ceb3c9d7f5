"""The eco-cycle sampled onto distance nodes (compiled; docs/analytical.md Sec. 5 and 7).

Each closed-form arc is sampled uniformly in time with at least one node per ``ds_m`` of its
distance; the sub-trip ends are exact nodes. The per-arc loop runs compiled on the arc table
(:func:`_arcs_from_table`); :func:`_arcs_from_solutions` is the same in Python on the arc tuples,
the reference the tests compare it with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
import numpy.typing as npt

from solvers.planners.analytical.cycle import EcoCycle
from solvers.planners.analytical.legs import leg_arrays
from solvers.planners.analytical.modes import Arc
from solvers.problem import PlanningProblem

__all__ = ["arc_lengths_m", "sample_profile", "sampled_trip_time"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def arc_lengths_m(arcs: Sequence[Arc]) -> list[float]:
    """Distance (m) of each arc ``(mode, duration, start speed, start acceleration, jerk)``."""
    return [vs * d + 0.5 * a * d * d + j * d * d * d / 6.0 for _, d, vs, a, j in arcs]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _expand_arcs(
    dur: FloatArray,
    v0s: FloatArray,
    a0s: FloatArray,
    jks: FloatArray,
    counts: IntArray,
    starts: FloatArray,
    scale: FloatArray,
    caps: FloatArray,
    end_arc: IntArray,
    end_s: FloatArray,
    end_v: FloatArray,
    v_start: float,
    s_out: FloatArray,
    v_out: FloatArray,
) -> int:  # pragma: no cover - compiled; the sampling tests cover it
    """Nodes of every arc (``counts[a]`` uniform in time, the last at the arc's end) after a first
    node ``(0, v_start)``; the last node of arc ``end_arc[l]`` is leg ``l``'s end ``(end_s, end_v)``.
    Interior nodes within 1e-7 m of the next are dropped (rounding). Returns the node count."""
    n_tot = s_out.size
    s_tmp = np.empty(n_tot)
    v_tmp = np.empty(n_tot)
    is_end = np.zeros(n_tot, dtype=np.bool_)
    s_tmp[0] = 0.0
    v_tmp[0] = v_start
    o = 1
    leg = 0
    for arc in range(dur.size):
        d, vs, a, j, c = dur[arc], v0s[arc], a0s[arc], jks[arc], counts[arc]
        st, f, cap = starts[arc], scale[arc], caps[arc]
        for i in range(c):
            q = (i + 1) / c
            tau = d * q
            s_tmp[o] = st + f * tau * (vs + tau * (0.5 * a + tau * j / 6.0))
            x = vs + tau * (a + 0.5 * j * tau)
            v_tmp[o] = min(max(x, 0.0), cap)
            o += 1
        if leg < end_arc.size and end_arc[leg] == arc:
            s_tmp[o - 1] = end_s[leg]
            v_tmp[o - 1] = end_v[leg]
            is_end[o - 1] = True
            leg += 1
    n = 0
    for i in range(o):
        # keep the first node, every leg end and each node clear of the next one
        if i == 0 or i == o - 1 or is_end[i] or s_tmp[i + 1] - s_tmp[i] > 1e-7:
            s_out[n] = s_tmp[i]
            v_out[n] = v_tmp[i]
            n += 1
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _arcs_from_table(
    arcs: FloatArray,
    n_arcs: IntArray,
    leg_start: FloatArray,
    leg_length: FloatArray,
    leg_cap: FloatArray,
    ds_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """The per-arc inputs of :func:`_expand_arcs` from the arc table, as ``sample_profile``'s
    Python loop computes them (same expressions, same summation order)."""  # pragma: no cover
    n_tot = 0
    for i in range(n_arcs.size):
        n_tot += n_arcs[i]
    dur, v0s, a0s, jks = np.empty(n_tot), np.empty(n_tot), np.empty(n_tot), np.empty(n_tot)
    counts = np.empty(n_tot, dtype=np.int64)
    starts, scale, caps = np.empty(n_tot), np.empty(n_tot), np.empty(n_tot)
    end_arc = np.empty(n_arcs.size, dtype=np.int64)
    o = 0
    for i in range(n_arcs.size):
        c = n_arcs[i]
        total = 0.0
        for q in range(c):
            d, vs, a, j = arcs[i, q, 0], arcs[i, q, 1], arcs[i, q, 2], arcs[i, q, 3]
            total += vs * d + 0.5 * a * d * d + j * d * d * d / 6.0
        f = leg_length[i] / total if total > 0 else 1.0
        local = 0.0
        for q in range(c):
            d, vs, a, j = arcs[i, q, 0], arcs[i, q, 1], arcs[i, q, 2], arcs[i, q, 3]
            length = vs * d + 0.5 * a * d * d + j * d * d * d / 6.0
            dur[o], v0s[o], a0s[o], jks[o] = d, vs, a, j
            counts[o] = max(1, math.ceil(length / ds_m))
            starts[o] = leg_start[i] + local * f
            scale[o] = f
            caps[o] = leg_cap[i]
            local += length
            o += 1
        end_arc[i] = o - 1
    return dur, v0s, a0s, jks, counts, starts, scale, caps, end_arc


def sample_profile(cycle: EcoCycle, ds_m: float) -> tuple[FloatArray, FloatArray]:
    """Nodes ``(s_m, speed_mps)`` of the closed-form trajectories: each arc is sampled uniformly
    in time with at least one node per ``ds_m`` of its distance; leg ends are exact nodes."""
    legs = leg_arrays(cycle.legs)
    dur_a, v0_a, a0_a, j_a, cnt_a, start_a, scale_a, cap_a, end_a = _arcs_from_table(
        cycle.table.arcs, cycle.table.n_arcs, legs.start_m, legs.length_m, np.array(cycle.cap_mps, dtype=float),
        float(ds_m),
    )
    n_tot = int(cnt_a.sum()) + 1
    s_out = np.empty(n_tot)
    v_out = np.empty(n_tot)
    n = _expand_arcs(
        dur_a, v0_a, a0_a, j_a, cnt_a, start_a, scale_a, cap_a, end_a,
        legs.end_m, np.array(cycle.boundary_speed_mps[1:], dtype=float),
        float(cycle.boundary_speed_mps[0]), s_out, v_out,
    )
    if cycle.climbs:
        return _splice_climbs(cycle, s_out[:n], v_out[:n])
    return s_out[:n], v_out[:n]


def _splice_climbs(cycle: EcoCycle, s: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Replace the nodes inside each climb leg (its table row is a placeholder ``FP`` arc) by the
    full-power arc's nodes; the leg ends stay the exact boundary nodes."""
    pieces_s: list[FloatArray] = []
    pieces_v: list[FloatArray] = []
    cursor = 0
    for k in sorted(cycle.climbs):
        leg, arc = cycle.legs[k], cycle.climbs[k]
        i0 = int(np.searchsorted(s, leg.start_m + 1e-9, side="left"))  # first node after the start
        i1 = int(np.searchsorted(s, leg.end_m - 1e-9, side="left"))  # the leg's end node
        pieces_s += [s[cursor:i0], arc.s_m[1:-1]]
        pieces_v += [v[cursor:i0], arc.speed_mps[1:-1]]
        cursor = i1
    pieces_s.append(s[cursor:])
    pieces_v.append(v[cursor:])
    return np.concatenate(pieces_s), np.concatenate(pieces_v)


def _arcs_from_solutions(
    cycle: EcoCycle, ds_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """The per-arc inputs of :func:`_expand_arcs` from the solutions' arc tuples."""
    dur: list[float] = []
    v0s: list[float] = []
    a0s: list[float] = []
    jks: list[float] = []
    counts: list[int] = []
    starts: list[float] = []
    scale: list[float] = []
    caps: list[float] = []
    end_arc: list[int] = []
    ceil = math.ceil
    for leg, sol, cap in zip(cycle.legs, cycle.solutions, cycle.cap_mps, strict=True):
        arcs = sol.arcs
        arc_len = arc_lengths_m(arcs)
        total = sum(arc_len)
        f = leg.length_m / total if total > 0 else 1.0
        local = 0.0
        start_m = leg.start_m
        for (_, d, vs, a, j), length in zip(arcs, arc_len, strict=True):
            dur.append(d)
            v0s.append(vs)
            a0s.append(a)
            jks.append(j)
            counts.append(max(1, ceil(length / ds_m)))
            starts.append(start_m + local * f)
            local += length
        scale += [f] * len(arcs)
        caps += [cap] * len(arcs)
        end_arc.append(len(dur) - 1)
    return (
        np.array(dur), np.array(v0s), np.array(a0s), np.array(jks), np.array(counts, dtype=np.int64),
        np.array(starts), np.array(scale), np.array(caps), np.array(end_arc, dtype=np.int64),
    )


def sampled_trip_time(problem: PlanningProblem, cycle: EcoCycle, s: FloatArray, v: FloatArray) -> float:
    """Trip time (s) of the sampled profile as the evaluation model computes it."""
    ds = np.diff(s)
    moving = float(np.sum(2.0 * ds / (v[:-1] + v[1:])))
    return moving + problem.route.initial_dwell_s + sum(leg_arrays(cycle.legs).dwell_s)
