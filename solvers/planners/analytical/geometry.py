"""Arc geometry of the one-parameter family of optimal trajectories (compiled; docs/analytical.md Sec. 2).

Every optimal trajectory of the simplified OCP is the parabola ``a^2 = k + 2 j v`` in the (v, a)
plane, clipped at ``A`` and ``-D``, possibly held at its peak ``(V, 0)`` for a CS arc. Given the
branch signs at both ends, ``j`` fixes the trajectory; these functions give its ends, its
distance and its arcs. They are compiled with Numba (no fast-math: IEEE operations in source
order, so a result is the same bits whether called from Python or from other compiled code).

An arc is ``(mode, duration s, start speed m/s, start acceleration m/s^2, jerk m/s^3)`` with
``a(t) = a_start + jerk t``; modes are indices into ``MODES``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

__all__ = [
    "FP_MODE",
    "J_FLOOR",
    "MODES",
    "TINY_S",
    "arc_sq",
    "build_arcs",
    "distance",
    "ends",
    "pa_duration",
    "residual",
    "saturated_distance",
    "stop_to_stop_jerk",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MODES = ("MA", "PA", "CS", "MD", "FP")  # FP: a climb's full-power arc (climbs.py), never built here
FP_MODE = 4
_MA, _PA, _CS, _MD = 0, 1, 2, 3
TINY_S = 1e-9  # arcs shorter than this (s) are dropped from the sequence
J_FLOOR = 1e-12  # |j| below this (m/s^3) is nudged off 0 to keep the saturation points finite


@numba.njit(cache=True, nogil=True)
def saturated_distance(v0: float, vf: float, amax: float, dmax: float) -> float:  # pragma: no cover - compiled
    """Distance (m) of ``v0 -> vf`` at the input limits: the minimum-time trajectory."""
    return (vf * vf - v0 * v0) / (2.0 * amax) if vf >= v0 else (v0 * v0 - vf * vf) / (2.0 * dmax)


@numba.njit(cache=True, nogil=True)
def pa_duration(v1: float, a1: float, v2: float, a2: float, j: float) -> float:  # pragma: no cover - compiled
    """Duration (s) of a PA arc from (v1, a1) to (v2, a2); the form without cancellation."""
    return (a2 - a1) / j if a1 * a2 < 0.0 or a1 + a2 == 0.0 else 2.0 * (v2 - v1) / (a1 + a2)


@numba.njit(cache=True, nogil=True)
def _end(
    a_unc: float, v: float, k: float, j: float, amax: float, dmax: float
) -> tuple[int, float, float]:  # pragma: no cover - compiled
    """One end of the PA arc: (1, saturation speed, A) past A, (-1, ..., -D) below -D, else (0, v, a)."""
    if a_unc > amax:
        return 1, (amax * amax - k) / (2.0 * j), amax
    if a_unc < -dmax:
        return -1, (dmax * dmax - k) / (2.0 * j), -dmax
    return 0, v, a_unc


@numba.njit(cache=True, nogil=True)
def ends(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float
) -> tuple[int, float, float, int, float, float]:  # pragma: no cover - compiled
    """Start and end of the PA arc: (pre, v1, a1, post, v2, a2); pre/post 0 none, 1 MA, -1 MD.

    An end whose unconstrained acceleration ``+-sqrt(k + 2 j v)`` exceeds ``A`` (is below ``-D``)
    becomes an MA (MD) arc up to the speed where the invariant meets the bound."""
    r0 = k + 2.0 * j * v0
    rf = k + 2.0 * j * vf
    a0u = sign0 * math.sqrt(r0) if r0 > 0.0 else 0.0
    afu = signf * math.sqrt(rf) if rf > 0.0 else 0.0
    pre, v1, a1 = _end(a0u, v0, k, j, amax, dmax)
    post, v2, a2 = _end(afu, vf, k, j, amax, dmax)
    return pre, v1, a1, post, v2, a2


@numba.njit(cache=True, nogil=True)
def distance(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float
) -> float:  # pragma: no cover - compiled
    """Distance (m) of the CS-free trajectory of jerk ``j`` on the given branch."""
    if abs(j) < J_FLOOR:
        j = math.copysign(J_FLOOR, j)
    pre, v1, a1, post, v2, a2 = ends(j, sign0, signf, v0, vf, k, amax, dmax)
    tau = pa_duration(v1, a1, v2, a2, j)
    if tau <= 0.0:
        return saturated_distance(v0, vf, amax, dmax)
    dist = v1 * tau + 0.5 * a1 * tau * tau + j * tau * tau * tau / 6.0
    if pre == 1:
        dist += (v1 * v1 - v0 * v0) / (2.0 * amax)
    elif pre == -1:
        dist += (v0 * v0 - v1 * v1) / (2.0 * dmax)
    if post == 1:
        dist += (vf * vf - v2 * v2) / (2.0 * amax)
    elif post == -1:
        dist += (v2 * v2 - vf * vf) / (2.0 * dmax)
    return dist


@numba.njit(cache=True, nogil=True)
def residual(
    kind: int, x: float, sign: float, v0: float, vf: float, k: float, amax: float, dmax: float, length: float
) -> float:  # pragma: no cover - compiled
    """Distance minus ``length`` (m): kind 0, the eco-trip through the peak speed ``x``; kind 1,
    the monotone trajectory of jerk ``x`` on branch ``(sign, sign)``."""
    if kind == 0:
        return distance(-k / (2.0 * x), 1.0, -1.0, v0, vf, k, amax, dmax) - length
    return distance(x, sign, sign, v0, vf, k, amax, dmax) - length


@numba.njit(cache=True, nogil=True)
def stop_to_stop_jerk(length_m: float, k: float, amax: float, dmax: float) -> float:  # pragma: no cover - compiled
    """``j`` of the stop-to-stop trip (``v0 = vf = 0``) in closed form: which input limits are
    active depends on ``k`` alone, and the distance is ``Q w^2`` with ``w = 1 / (2 |j|)``."""
    a1 = amax if k > amax * amax else math.sqrt(k)
    a2 = -dmax if k > dmax * dmax else -math.sqrt(k)
    q = 2.0 * ((a2 * a2 * a2 - a1 * a1 * a1) / 3.0 - k * (a2 - a1))
    if a1 == amax:
        q += (k - amax * amax) ** 2 / (2.0 * amax)
    if a2 == -dmax:
        q += (k - dmax * dmax) ** 2 / (2.0 * dmax)
    w = math.sqrt(length_m / q)
    return -0.5 / w


@numba.njit(cache=True, nogil=True)
def arc_sq(tau: float, a0: float, jerk: float) -> float:  # pragma: no cover - compiled
    """``int_0^tau (a0 + jerk t)^2 dt`` (m^2/s^3)."""
    return tau * (a0 * a0 + a0 * jerk * tau + jerk * jerk * tau * tau / 3.0)


@numba.njit(cache=True, nogil=True)
def _put(
    modes: IntArray, arcs: FloatArray, n: int, mode: int, dur: float, v: float, a: float, jerk: float
) -> int:  # pragma: no cover - compiled
    """Arc ``n`` := (mode, duration, start speed, start acceleration, jerk); returns ``n + 1``."""
    modes[n] = mode
    arcs[n, 0], arcs[n, 1], arcs[n, 2], arcs[n, 3] = dur, v, a, jerk
    return n + 1


@numba.njit(cache=True, nogil=True)
def _candidates(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float,
    vmax: float, cs_s: float, modes: IntArray, arcs: FloatArray,
) -> int:  # pragma: no cover - compiled
    """Every arc of the trajectory, zero-length ones included, into ``modes``/``arcs``; the count."""
    has_cs = cs_s >= 0.0
    pre, v1, a1, post, v2, a2 = ends(j, sign0, signf, v0, vf, k, amax, dmax)
    tau = pa_duration(v1, a1, v2, a2, j) if not has_cs else 0.0
    if not has_cs and tau <= 0.0:  # the whole trip is one saturated arc (the minimum-time limit)
        if vf >= v0:
            return _put(modes, arcs, 0, _MA, (vf - v0) / amax, v0, amax, 0.0)
        return _put(modes, arcs, 0, _MD, (v0 - vf) / dmax, v0, -dmax, 0.0)
    n = 0
    if pre == 1:
        n = _put(modes, arcs, n, _MA, (v1 - v0) / amax, v0, amax, 0.0)
    elif pre == -1:
        n = _put(modes, arcs, n, _MD, (v0 - v1) / dmax, v0, -dmax, 0.0)
    if not has_cs:
        n = _put(modes, arcs, n, _PA, tau, v1, a1, j)
    else:
        n = _put(modes, arcs, n, _PA, -a1 / j, v1, a1, j)  # up to the peak (a = 0 at v = vmax)
        n = _put(modes, arcs, n, _CS, cs_s, vmax, 0.0, 0.0)
        n = _put(modes, arcs, n, _PA, a2 / j, vmax, 0.0, j)
    if post == 1:
        n = _put(modes, arcs, n, _MA, (vf - v2) / amax, v2, amax, 0.0)
    elif post == -1:
        n = _put(modes, arcs, n, _MD, (v2 - vf) / dmax, v2, -dmax, 0.0)
    return n


@numba.njit(cache=True, nogil=True)
def build_arcs(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float,
    vmax: float, cs_s: float, modes: IntArray, arcs: FloatArray,
) -> tuple[int, float, float, float]:  # pragma: no cover - compiled
    """The arcs of the trajectory into ``modes`` (indices into MODES) and ``arcs`` (rows: duration,
    start speed, start acceleration, jerk), arcs under ``TINY_S`` dropped; ``cs_s`` is the CS
    duration (s), < 0 for no CS arc. Returns (arcs kept, trip time s, int a^2 dt, the jerk used)."""
    if abs(j) < J_FLOOR:
        j = math.copysign(J_FLOOR, j)
    cand_m = np.empty(5, dtype=np.int64)
    cand = np.empty((5, 4))
    n = _candidates(j, sign0, signf, v0, vf, k, amax, dmax, vmax, cs_s, cand_m, cand)
    kept = 0
    total = 0.0
    sq = 0.0
    for q in range(n):
        d = cand[q, 0]
        if d > TINY_S:
            kept = _put(modes, arcs, kept, cand_m[q], d, cand[q, 1], cand[q, 2], cand[q, 3])
            total += d
            sq += arc_sq(d, cand[q, 2], cand[q, 3])
    if kept == 0:  # v0 == vf == vmax over a vanishing distance
        d = max(cs_s, 0.0) if cs_s >= 0.0 else 0.0
        kept = _put(modes, arcs, 0, _CS, d, v0, 0.0, 0.0)
        total = d
    return kept, total, sq, j
