"""The optimal-gear fuel rate at a fixed mean speed, as an exact piecewise-linear function of wheel force.

The fuel map is linear on each triangle of its Delaunay triangulation (:mod:`~solvers.powertrain.fuel_map`),
so at a fixed engine speed it is piecewise linear in torque: the breakpoints are where the line
``omega = const`` crosses the triangulation's edges (a "slice"). At a fixed mean speed ``v`` every
gear turns the engine at a fixed ``omega_g`` and its torque ``T_g`` is affine in the wheel force on
each side of ``F_w = 0`` (:mod:`~solvers.powertrain.conventional`), so gear ``g``'s fuel rate is
piecewise linear in ``F_w``: 0 below the fuel cut-off (``T_g < 0``), the slice above it, and
unusable above full load. The rule's choice (the usable gear of least fuel) is the lower envelope
of these functions; launch (``omega_1 < omega_idle``) is first gear at idle, one such function.

:func:`build_envelopes` computes that envelope for each of a set of mean speeds as a table of
segments (start force, value, slope); :func:`envelope_fuel_rate` looks a force up in it. The
result is the rule's fuel rate (:func:`~solvers.powertrain.conventional.respond_one`, gear free) to
rounding, not an approximation: the same engine speeds, torques and full-load limits (the same
expressions), the map's own linear pieces. What differs, all below the tests' tolerance:

- interpolation rounding (~1e-15 relative measured) and, exactly at a breakpoint, which side's
  expression is used;
- a tie between gears: the rule takes any gear within ``FUEL_TIE_RTOL`` (1e-9 relative) of the least
  fuel, the envelope the least;
- between full load and full load + the rule's 1e-9 slack, where the map's hull may end (the rule
  reads NaN there), the envelope extends the last linear piece.

The DP's stage cost (:mod:`solvers.planners.dp.gears`) takes one lookup per transition instead of
the rule's search over gears; tests hold the two equal at random points and on the DP's tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.powertrain.conventional import ConventionalPowertrain, _engine_torque, _lin

__all__ = ["GearEnvelopes", "build_envelopes", "envelope_fuel_rate", "segment_value"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Slice points closer than this (N m) are one point (the crossings of a vertex's edges).
_SAME_TORQUE_NM = 1e-9
# Envelope breakpoints closer than this (N) are one point.
_SAME_FORCE_N = 1e-9


@dataclass(frozen=True, slots=True, eq=False)
class GearEnvelopes:
    """Envelopes of the speeds ``speed_mps`` (mean speeds, m/s). Speed ``s`` owns segments
    ``seg_ptr[s] .. seg_ptr[s + 1] - 1``: segment ``k`` covers forces ``(start_n[k], start_n[k + 1]]``
    with fuel rate ``value[k] + slope[k] (F - start_n[k])`` (kg/s); the first is constant (slope 0)
    and reaches down to ``-inf``, the last up to ``top_n[s]`` (the highest force a gear can drive,
    ``-inf`` if none), above which the speed is a miss."""

    speed_mps: FloatArray
    top_n: FloatArray
    seg_ptr: IntArray
    start_n: FloatArray
    value: FloatArray
    slope: FloatArray

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays."""
        return int(sum(a.nbytes for a in (self.speed_mps, self.top_n, self.seg_ptr, self.start_n, self.value,
                                          self.slope)))

    def arrays(self) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray]:
        """The arrays :func:`envelope_fuel_rate` takes after the force and the speed's index."""
        return self.top_n, self.seg_ptr, self.start_n, self.value, self.slope

    def fuel_rate(self, speed_index: IntArray, force_n: FloatArray) -> FloatArray:
        """Fuel rate (kg/s; ``inf`` where no gear can drive) at the forces (N) given for the speeds
        ``speed_mps[speed_index]``."""
        s = np.ascontiguousarray(np.broadcast_to(np.asarray(speed_index, dtype=np.int64), np.shape(force_n)).ravel())
        f = np.ascontiguousarray(np.asarray(force_n, dtype=np.float64).ravel())
        out = np.empty(f.size)
        _lookup_many(s, f, *self.arrays(), out)
        return out.reshape(np.shape(force_n))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def segment_value(
    f: float, k: int, start: FloatArray, value: FloatArray, slope: FloatArray
) -> float:  # pragma: no cover - compiled
    """Fuel rate (kg/s) of segment ``k`` at force ``f`` (N)."""
    return float(value[k] + slope[k] * (f - start[k]))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def envelope_fuel_rate(
    f: float, s: int, top: FloatArray, seg_ptr: IntArray, start: FloatArray, value: FloatArray, slope: FloatArray,
) -> float:  # pragma: no cover - compiled; equality with the rule is tested
    """Fuel rate (kg/s) of the rule at the ``s``-th speed and wheel force ``f`` (N); ``inf`` a miss.
    Binary search: a caller with forces in order walks the segments instead (``solvers.planners.dp.gears``)."""
    if f > top[s]:
        return math.inf
    a = seg_ptr[s]
    b = seg_ptr[s + 1]
    while b - a > 1:  # the last segment starting below f, or the first
        mid = (a + b) >> 1
        if start[mid] < f:
            a = mid
        else:
            b = mid
    return segment_value(f, a, start, value, slope)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lookup_many(
    s: IntArray, f: FloatArray, top: FloatArray, seg_ptr: IntArray, start: FloatArray, value: FloatArray,
    slope: FloatArray, out: FloatArray,
) -> None:  # pragma: no cover - compiled
    for q in range(f.size):
        out[q] = envelope_fuel_rate(f[q], s[q], top, seg_ptr, start, value, slope)


def _edges(pt: ConventionalPowertrain) -> FloatArray:
    """The fuel map's triangulation edges as rows ``(omega_a, T_a, fuel_a, omega_b, T_b, fuel_b)``."""
    fm = pt.engine.fuel_map
    w = np.asarray(fm.speed_radps, dtype=float)
    t = np.asarray(fm.torque_nm, dtype=float)
    fu = np.asarray(fm.fuel_kg_per_s, dtype=float)
    tri = fm.tables[3].astype(np.int64)
    pairs = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    a, b = pairs[:, 0], pairs[:, 1]
    return np.ascontiguousarray(np.column_stack([w[a], t[a], fu[a], w[b], t[b], fu[b]]))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _slice(w: float, edges: FloatArray, tq: FloatArray, fu: FloatArray) -> int:  # pragma: no cover - compiled
    """The map at engine speed ``w``: its breakpoints' torques ``tq[:n]`` (increasing) and fuel
    rates ``fu[:n]``, where ``omega = w`` crosses the edges; returns ``n``."""
    n = 0
    for e in range(edges.shape[0]):
        wa, wb = edges[e, 0], edges[e, 3]
        if (wa - w) * (wb - w) > 0.0:
            continue
        if wa == wb:  # an edge along the slice: both ends are breakpoints
            tq[n], fu[n] = edges[e, 1], edges[e, 2]
            tq[n + 1], fu[n + 1] = edges[e, 4], edges[e, 5]
            n += 2
            continue
        lam = (w - wa) / (wb - wa)
        tq[n] = edges[e, 1] + lam * (edges[e, 4] - edges[e, 1])
        fu[n] = edges[e, 2] + lam * (edges[e, 5] - edges[e, 2])
        n += 1
    # Insertion sort (a few dozen points), then merge coincident ones.
    for i in range(1, n):
        x, y = tq[i], fu[i]
        j = i - 1
        while j >= 0 and tq[j] > x:
            tq[j + 1], fu[j + 1] = tq[j], fu[j]
            j -= 1
        tq[j + 1], fu[j + 1] = x, y
    m = 0
    for i in range(n):
        if m == 0 or tq[i] - tq[m - 1] > _SAME_TORQUE_NM:
            tq[m], fu[m] = tq[i], fu[i]
            m += 1
    return m


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _on_slice(t: float, tq: FloatArray, fu: FloatArray, n: int) -> float:  # pragma: no cover - compiled
    """The slice's fuel rate at torque ``t`` (linear between breakpoints, its last piece extended)."""
    if n == 1:
        return float(fu[0])
    k = 0
    while k < n - 2 and tq[k + 1] < t:
        k += 1
    return float(fu[k] + (t - tq[k]) * ((fu[k + 1] - fu[k]) / (tq[k + 1] - tq[k])))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _envelope(
    v: float, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray, edges: FloatArray,
    tq: FloatArray, fu: FloatArray, ns: IntArray, gk: FloatArray, gw: FloatArray, gcut: FloatArray,
    gtop: FloatArray, pts: FloatArray, a_val: FloatArray, b_val: FloatArray, seg: FloatArray,
) -> tuple[int, float]:  # pragma: no cover - compiled; equality with the rule is tested
    """The envelope at mean speed ``v`` > 0 into ``seg[:m]`` (rows start, value, slope; row 0 from
    -inf); returns (m, top force). The other arrays are scratch (``tq``/``fu`` one slice per gear)."""
    r, gfd, eta, idle, wmax, aux = par[0], par[1], par[2], par[3], par[4], par[5]
    n_g = ratios.size
    w1 = v * ratios[0] * gfd / r
    launch = w1 < idle
    # The branches: usable gears (or first gear at idle) with their slices, cut-off and top force.
    nb = 0
    if launch:
        k = r / (ratios[0] * gfd)
        t_full = _lin(idle, fl_w, fl_max)
        ns[0] = _slice(idle, edges, tq[0], fu[0])
        gk[0], gw[0] = k, idle
        gcut[0] = -math.inf
        t_top = t_full * (1 + 1e-9) + 1e-9
        gtop[0] = (t_top - aux / idle) * eta / k if t_top >= aux / idle else -math.inf
        nb = 1
    else:
        for g in range(n_g):
            w = v * ratios[g] * gfd / r
            if w < idle * (1 - 1e-12):
                break
            if w > wmax * (1 + 1e-12):
                continue
            k = r / (ratios[g] * gfd)
            t_full = _lin(w, fl_w, fl_max)
            t_top = t_full + 1e-9 * abs(t_full) + 1e-9
            a = aux / w
            ns[nb] = _slice(w, edges, tq[nb], fu[nb])
            gk[nb], gw[nb] = k, w
            gcut[nb] = -a / (k * eta)  # T_g = 0
            gtop[nb] = (t_top - a) * eta / k if t_top >= a else (t_top - a) / (k * eta)
            nb += 1
    top = -math.inf
    for b in range(nb):
        top = max(top, gtop[b])
    if nb == 0 or top == -math.inf:
        seg[0, 0], seg[0, 1], seg[0, 2] = -math.inf, math.inf, 0.0
        return 1, -math.inf
    # Every branch's breakpoints in force: cut-off, F = 0, its slice's torques, its top.
    npts = 0
    for b in range(nb):
        k, w = gk[b], gw[b]
        a = aux / w
        if gtop[b] == -math.inf:
            continue
        pts[npts] = gtop[b]
        pts[npts + 1] = 0.0
        npts += 2
        if launch:  # full load: the clutch torque is capped there, the fuel rate constant beyond
            pts[npts] = (_lin(idle, fl_w, fl_max) - a) * eta / k
        else:
            pts[npts] = gcut[b]
        npts += 1
        for i in range(ns[b]):
            t = tq[b, i]
            if t <= 0.0 or (t <= a and launch):
                continue
            f = (t - a) * eta / k if t >= a else (t - a) / (k * eta)
            if f < gtop[b]:
                pts[npts] = f
                npts += 1
    pts_s = np.sort(pts[:npts])
    m = 0
    for i in range(npts):  # merge coincident points; nothing above the top
        x = pts_s[i]
        if x > top:
            break
        if m == 0 or x - pts[m - 1] > _SAME_FORCE_N:
            pts[m] = x
            m += 1
    # Left of the first point: every gear cut off (0), or launch braking (the idling engine's rate).
    left = _on_slice(aux / idle, tq[0], fu[0], ns[0]) if launch else 0.0
    seg[0, 0], seg[0, 1], seg[0, 2] = -math.inf, left, 0.0
    n_seg = 1
    for i in range(m - 1):
        a_f, b_f = pts[i], pts[i + 1]
        mid = 0.5 * (a_f + b_f)
        span = b_f - a_f
        # Each branch's line on (a_f, b_f): its values at both ends (inf where it cannot drive).
        best = -1
        for b in range(nb):
            if not mid < gtop[b]:
                a_val[b] = math.inf
                b_val[b] = math.inf
                continue
            if mid < gcut[b]:
                a_val[b] = 0.0
                b_val[b] = 0.0
            else:
                k, w = gk[b], gw[b]
                if launch:
                    t_full = _lin(idle, fl_w, fl_max)
                    ta = min(_engine_torque(max(a_f, 0.0), k, eta, aux, w), t_full)
                    tb = min(_engine_torque(max(b_f, 0.0), k, eta, aux, w), t_full)
                else:
                    ta = _engine_torque(a_f, k, eta, aux, w)
                    tb = _engine_torque(b_f, k, eta, aux, w)
                a_val[b] = _on_slice(ta, tq[b], fu[b], ns[b])
                b_val[b] = _on_slice(tb, tq[b], fu[b], ns[b])
            if best < 0 or a_val[b] < a_val[best] or (a_val[b] == a_val[best] and b_val[b] < b_val[best]):
                best = b
        # The lower envelope of the lines: from the least at a_f, on to each crossing by a line
        # that ends lower.
        x = 0.0  # position on (a_f, b_f) as a fraction
        cur = best
        seg[n_seg, 0] = a_f
        seg[n_seg, 1] = a_val[cur]
        seg[n_seg, 2] = (b_val[cur] - a_val[cur]) / span
        n_seg += 1
        while True:
            # The next line: of those ending lower, the one crossing first (a crossing rounded to
            # before x counts at x), the lowest-ending on a tie; each step ends lower, so <= nb steps.
            nxt = -1
            x_next = 1.0
            for b in range(nb):
                if b == cur or not b_val[b] < b_val[cur]:
                    continue
                da = a_val[b] - a_val[cur]
                lam = max(da / (da - (b_val[b] - b_val[cur])), x)
                if nxt < 0 or lam < x_next or (lam == x_next and b_val[b] < b_val[nxt]):
                    x_next = lam
                    nxt = b
            if nxt < 0:
                break
            cur = nxt
            x = x_next
            seg[n_seg, 0] = a_f + x * span
            seg[n_seg, 1] = a_val[cur] + x * (b_val[cur] - a_val[cur])
            seg[n_seg, 2] = (b_val[cur] - a_val[cur]) / span
            n_seg += 1
    return n_seg, top


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _build(
    speeds: FloatArray, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray,
    edges: FloatArray,
) -> tuple[FloatArray, IntArray, FloatArray]:  # pragma: no cover - compiled
    """The envelopes of ``speeds`` (> 0): top forces, segment pointers and rows (start, value, slope)."""
    n_g = ratios.size
    cap = 2 * edges.shape[0] + 2
    tq = np.empty((n_g, cap))
    fu = np.empty((n_g, cap))
    ns = np.zeros(n_g, dtype=np.int64)
    gk = np.empty(n_g)
    gw = np.empty(n_g)
    gcut = np.empty(n_g)
    gtop = np.empty(n_g)
    pts = np.empty(n_g * (cap + 3))
    a_val = np.empty(n_g)
    b_val = np.empty(n_g)
    seg = np.empty((1 + pts.size * (n_g + 1), 3))
    n = speeds.size
    top = np.empty(n)
    seg_ptr = np.zeros(n + 1, dtype=np.int64)
    rows = np.empty((max(16, 64 * n), 3))
    for s in range(n):
        m, top[s] = _envelope(speeds[s], par, ratios, fl_w, fl_max, edges, tq, fu, ns, gk, gw, gcut, gtop, pts,
                              a_val, b_val, seg)
        # The first segment (constant) starts where the second does: finite, so slope 0 times the
        # distance is 0.
        seg[0, 0] = seg[1, 0] if m > 1 else 0.0
        base = seg_ptr[s]
        if base + m > rows.shape[0]:
            grown = np.empty((2 * (base + m), 3))
            grown[:base] = rows[:base]
            rows = grown
        rows[base:base + m] = seg[:m]
        seg_ptr[s + 1] = base + m
    return top, seg_ptr, rows[:seg_ptr[n]].copy()


def build_envelopes(pt: ConventionalPowertrain, speed_mps: FloatArray) -> GearEnvelopes:
    """The rule's fuel rate as a function of wheel force at each mean speed ``speed_mps`` (m/s, > 0)."""
    v = np.ascontiguousarray(np.asarray(speed_mps, dtype=np.float64).ravel())
    if v.size and not np.all(v > 0):
        raise ValueError("envelopes are built at speeds > 0 (standing still has no wheel force)")
    par, ratios, fl_w, fl_max = pt.kernel_args()[:4]
    top, seg_ptr, rows = _build(v, par, ratios, fl_w, fl_max, _edges(pt))
    return GearEnvelopes(speed_mps=v, top_n=top, seg_ptr=seg_ptr, start_n=np.ascontiguousarray(rows[:, 0]),
                         value=np.ascontiguousarray(rows[:, 1]), slope=np.ascontiguousarray(rows[:, 2]))
