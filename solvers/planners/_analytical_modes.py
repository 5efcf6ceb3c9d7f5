"""Closed-form PMP solutions of the simplified eco-driving OCP (Wulf Ribelles et al., Sec. IV).

The OCP (eq. 7) with ``a = v' = u - c0``::

    min  int_0^tf  b3 a^2 + beta' dt,    beta' = beta + b3 c0^2,
    s' = v, v' = a, s(0)=0, s(tf)=s_f, v(0)=v0, v(tf)=vf, v <= V, -D <= a <= A, tf free.

PMP facts used here (derived in ``docs/analytical.md``):

- ``lambda_s`` is constant, so on every PA arc the acceleration is linear in time with one jerk
  ``j = lambda_s / (2 b3)`` shared by all PA arcs of the trip.
- The Hamiltonian is 0 along the whole trajectory (free final time, autonomous problem). On PA
  arcs this is the invariant ``a^2 = k + 2 j v`` with ``k = beta' / b3`` (m^2/s^4).
- Input constraints are entered where the unconstrained acceleration crosses the bound, so an
  MA arc ends at ``v = (A^2 - k) / (2 j)`` and an MD arc starts at ``v = (D^2 - k) / (2 j)``.
- The speed constraint is met tangentially (a = 0 at v = V): then ``j = -k / (2 V)`` exactly and
  the CS duration follows linearly from the distance condition (Sec. IV-E).

So every mode sequence of Sec. IV is one member of a one-parameter family, parametrised by the
peak speed (for eco-trips through a peak) or by ``j`` (for monotone accelerations and
decelerations), and the free final time comes out of ``s(tf) = s_f`` with H = 0 built in. The
mode sequence is selected by checking the active constraints successively: speed limit first
(is the tangential trajectory shorter than the trip? then CS), then which branch, and the input
limits at both ends of the PA arc.

Everything here is plain floats and ``math``. The hot path is compiled (Numba): the mode
selection and scipy's Brent ported line by line (``_family_parameter``; the Python original,
``_solve_subtrip_py``, is the tested reference: the results are bit-identical), and
``solve_subtrips_table`` solves a whole eco-cycle's sub-trips in one call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

__all__ = [
    "MODES",
    "SubTripInfeasibleError",
    "SubTripSolution",
    "SubTripTable",
    "min_distance_m",
    "solve_subtrip",
    "solve_subtrips",
    "solve_subtrips_table",
]

MODES = ("MA", "PA", "CS", "MD")
_TINY_S = 1e-9  # arcs shorter than this (s) are dropped from the sequence
_J_FLOOR = 1e-12
# Root tolerance relative to the bracket: the distance comes out to ~1e-10 of the trip, and the
# sampling puts each sub-trip end exactly where the route has it.
_XTOL = 1e-11  # |j| below this (m/s^3) is nudged off 0 to keep the saturation points finite

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
# An arc: (mode, duration_s, start_speed_mps, start_accel_mps2, jerk_mps3)
Arc = tuple[str, float, float, float, float]


class SubTripInfeasibleError(ValueError):
    """The distance is shorter than the minimum-time (bang-bang) trajectory allows."""

    def __init__(self, msg: str, needed_m: float, length_m: float) -> None:
        super().__init__(msg)
        self.needed_m = needed_m
        self.length_m = length_m


@dataclass(frozen=True, slots=True)
class SubTripSolution:
    """One sub-trip's closed-form solution.

    ``arcs``: ``(mode, duration_s, start_speed_mps, start_accel_mps2, jerk_mps3)`` per arc (every
    arc has ``a(t) = a_start + jerk t``; MA/MD/CS arcs have jerk 0). ``jerk_mps3`` is the PA jerk
    ``j``, ``k_mps4 = beta'/b3``, ``accel_sq_integral`` is ``int a^2 dt`` (m^2/s^3).
    """

    arcs: tuple[Arc, ...]
    length_m: float
    trip_time_s: float
    jerk_mps3: float
    k_mps4: float
    accel_sq_integral: float

    @property
    def sequence(self) -> str:
        """Mode sequence, e.g. ``MA-PA-CS-PA-MD``."""
        return "-".join(a[0] for a in self.arcs)

    @property
    def switching_times_s(self) -> tuple[float, ...]:
        """Times (s from the sub-trip start) where one mode ends and the next begins."""
        out: list[float] = []
        t = 0.0
        for arc in self.arcs[:-1]:
            t += arc[1]
            out.append(t)
        return tuple(out)

    def cost_j(self, b3: float, beta_prime_w: float) -> float:
        """Value of the simplified cost (7): ``b3 int a^2 dt + beta' tf`` (J)."""
        return b3 * self.accel_sq_integral + beta_prime_w * self.trip_time_s


# --- arc geometry --------------------------------------------------------------------------


def _sat_speed(bound: float, k: float, j: float) -> float:
    """Speed where the PA invariant ``a^2 = k + 2 j v`` meets ``|a| = bound`` (m/s)."""
    return (bound * bound - k) / (2.0 * j)


def _pa_duration(v1: float, a1: float, v2: float, a2: float, j: float) -> float:
    """Duration of a PA arc from (v1, a1) to (v2, a2); the form without cancellation."""
    if a1 * a2 < 0.0 or a1 + a2 == 0.0:
        return (a2 - a1) / j
    return 2.0 * (v2 - v1) / (a1 + a2)


def _ends(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float
) -> tuple[int, float, float, int, float, float]:
    """Start and end of the PA arc: (pre, v1, a1, post, v2, a2); pre/post 0 none, 1 MA, -1 MD."""
    r0 = k + 2.0 * j * v0
    rf = k + 2.0 * j * vf
    a0u = sign0 * math.sqrt(r0) if r0 > 0.0 else 0.0
    afu = signf * math.sqrt(rf) if rf > 0.0 else 0.0
    if a0u > amax:
        pre, v1, a1 = 1, _sat_speed(amax, k, j), amax
    elif a0u < -dmax:
        pre, v1, a1 = -1, _sat_speed(dmax, k, j), -dmax
    else:
        pre, v1, a1 = 0, v0, a0u
    if afu > amax:
        post, v2, a2 = 1, _sat_speed(amax, k, j), amax
    elif afu < -dmax:
        post, v2, a2 = -1, _sat_speed(dmax, k, j), -dmax
    else:
        post, v2, a2 = 0, vf, afu
    return pre, v1, a1, post, v2, a2


def _saturated_distance(v0: float, vf: float, amax: float, dmax: float) -> float:
    return (vf * vf - v0 * v0) / (2.0 * amax) if vf >= v0 else (v0 * v0 - vf * vf) / (2.0 * dmax)


def _distance(j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float) -> float:
    """Distance (m) of the CS-free trajectory of jerk ``j`` on the given branch."""
    if abs(j) < _J_FLOOR:
        j = math.copysign(_J_FLOOR, j)
    pre, v1, a1, post, v2, a2 = _ends(j, sign0, signf, v0, vf, k, amax, dmax)
    tau = _pa_duration(v1, a1, v2, a2, j)
    if tau <= 0.0:
        return _saturated_distance(v0, vf, amax, dmax)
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


def _arc_sq(tau: float, a0: float, jerk: float) -> float:
    """``int_0^tau (a0 + jerk t)^2 dt``."""
    return tau * (a0 * a0 + a0 * jerk * tau + jerk * jerk * tau * tau / 3.0)


def _build(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float,
    vmax: float, cs_s: float | None, length_m: float,
) -> SubTripSolution:
    """The arcs of the trajectory (``cs_s``: CS duration, s, or None for no CS arc)."""
    if abs(j) < _J_FLOOR:
        j = math.copysign(_J_FLOOR, j)
    pre, v1, a1, post, v2, a2 = _ends(j, sign0, signf, v0, vf, k, amax, dmax)
    arcs: list[Arc] = []
    tau = _pa_duration(v1, a1, v2, a2, j) if cs_s is None else 0.0
    if cs_s is None and tau <= 0.0:
        # The whole trip is one saturated arc (the minimum-time limit).
        if vf >= v0:
            arcs.append(("MA", (vf - v0) / amax, v0, amax, 0.0))
        else:
            arcs.append(("MD", (v0 - vf) / dmax, v0, -dmax, 0.0))
    else:
        if pre == 1:
            arcs.append(("MA", (v1 - v0) / amax, v0, amax, 0.0))
        elif pre == -1:
            arcs.append(("MD", (v0 - v1) / dmax, v0, -dmax, 0.0))
        if cs_s is None:
            arcs.append(("PA", tau, v1, a1, j))
        else:
            arcs.append(("PA", -a1 / j, v1, a1, j))  # up to the peak (a = 0 at v = vmax)
            arcs.append(("CS", cs_s, vmax, 0.0, 0.0))
            arcs.append(("PA", a2 / j, vmax, 0.0, j))
        if post == 1:
            arcs.append(("MA", (vf - v2) / amax, v2, amax, 0.0))
        elif post == -1:
            arcs.append(("MD", (v2 - vf) / dmax, v2, -dmax, 0.0))
    kept: list[Arc] = []
    total = sq = 0.0
    for arc in arcs:
        d = arc[1]
        if d > _TINY_S:
            kept.append(arc)
            total += d
            sq += _arc_sq(d, arc[3], arc[4])
    if not kept:  # v0 == vf == vmax over a vanishing distance
        kept.append(("CS", max(cs_s or 0.0, 0.0), v0, 0.0, 0.0))
        total = kept[0][1]
    return SubTripSolution(tuple(kept), length_m, total, j, k, sq)


# --- compiled core --------------------------------------------------------------------------
# The same geometry compiled (Numba, no fast-math: the same IEEE operations in the same order as
# the Python functions above), with scipy's Brent (``brentq.c``) ported line by line, so the
# family parameter comes out bit-identical while a root find costs ~1 us instead of ~30 us of
# Python callbacks. ``_build`` stays Python: it makes the result objects.


@numba.njit(cache=True, nogil=True)
def _ends_c(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float
) -> tuple[int, float, float, int, float, float]:  # pragma: no cover - compiled; mirrors _ends
    """:func:`_ends`, compiled (the same operations, so the same bits)."""
    r0 = k + 2.0 * j * v0
    rf = k + 2.0 * j * vf
    a0u = sign0 * math.sqrt(r0) if r0 > 0.0 else 0.0
    afu = signf * math.sqrt(rf) if rf > 0.0 else 0.0
    if a0u > amax:
        pre, v1, a1 = 1, (amax * amax - k) / (2.0 * j), amax
    elif a0u < -dmax:
        pre, v1, a1 = -1, (dmax * dmax - k) / (2.0 * j), -dmax
    else:
        pre, v1, a1 = 0, v0, a0u
    if afu > amax:
        post, v2, a2 = 1, (amax * amax - k) / (2.0 * j), amax
    elif afu < -dmax:
        post, v2, a2 = -1, (dmax * dmax - k) / (2.0 * j), -dmax
    else:
        post, v2, a2 = 0, vf, afu
    return pre, v1, a1, post, v2, a2


@numba.njit(cache=True, nogil=True)
def _distance_c(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float
) -> float:  # pragma: no cover - compiled; mirrors _distance
    if abs(j) < _J_FLOOR:
        j = math.copysign(_J_FLOOR, j)
    pre, v1, a1, post, v2, a2 = _ends_c(j, sign0, signf, v0, vf, k, amax, dmax)
    tau = (a2 - a1) / j if a1 * a2 < 0.0 or a1 + a2 == 0.0 else 2.0 * (v2 - v1) / (a1 + a2)
    if tau <= 0.0:
        return (vf * vf - v0 * v0) / (2.0 * amax) if vf >= v0 else (v0 * v0 - vf * vf) / (2.0 * dmax)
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
def _residual(
    kind: int, x: float, sign: float, v0: float, vf: float, k: float, amax: float, dmax: float, length: float
) -> float:  # pragma: no cover - compiled
    """kind 0: f_peak(vp) of the eco-trip through a peak; kind 1: f_mono(j)."""
    if kind == 0:
        return _distance_c(-k / (2.0 * x), 1.0, -1.0, v0, vf, k, amax, dmax) - length
    return _distance_c(x, sign, sign, v0, vf, k, amax, dmax) - length


@numba.njit(cache=True, nogil=True)
def _brentq_c(
    kind: int, xa: float, xb: float, xtol: float, rtol: float, sign: float, v0: float, vf: float, k: float,
    amax: float, dmax: float, length: float,
) -> float:  # pragma: no cover - compiled; scipy/optimize/Zeros/brentq.c, maxiter 100
    xpre, xcur = xa, xb
    xblk = fblk = spre = scur = 0.0
    fpre = _residual(kind, xpre, sign, v0, vf, k, amax, dmax, length)
    fcur = _residual(kind, xcur, sign, v0, vf, k, amax, dmax, length)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if (fpre < 0.0) == (fcur < 0.0):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and ((fpre < 0.0) != (fcur < 0.0)):
            xblk = xpre
            fblk = fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)  # interpolate
            else:
                dpre = (fpre - fcur) / (xpre - xcur)  # extrapolate
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre = scur  # good short step
                scur = stry
            else:
                spre = sbis
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = _residual(kind, xcur, sign, v0, vf, k, amax, dmax, length)
    raise ValueError("brentq: no convergence in 100 iterations")


@numba.njit(cache=True, nogil=True)
def _family_parameter(
    length_m: float, v0: float, vf: float, vmax: float, amax: float, dmax: float, k: float
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled; the solve_subtrip tests cover it
    """``(j, sign0, signf, cs_s)`` of the optimum (``cs_s`` < 0: no CS arc); inputs checked and
    clipped by :func:`solve_subtrip`, whose steps 1 to 3 this follows."""
    vm = max(v0, vf)
    j_v = -k / (2.0 * vmax)
    s_tan = _distance_c(j_v, 1.0, -1.0, v0, vf, k, amax, dmax)
    if length_m >= s_tan:
        return j_v, 1.0, -1.0, (length_m - s_tan) / vmax
    if vm == 0.0:
        a1 = amax if k > amax * amax else math.sqrt(k)
        a2 = -dmax if k > dmax * dmax else -math.sqrt(k)
        q = 2.0 * ((a2 * a2 * a2 - a1 * a1 * a1) / 3.0 - k * (a2 - a1))
        if a1 == amax:
            q += (k - amax * amax) ** 2 / (2.0 * amax)
        if a2 == -dmax:
            q += (k - dmax * dmax) ** 2 / (2.0 * dmax)
        w = math.sqrt(length_m / q)
        return -0.5 / w, 1.0, -1.0, -1.0
    s_turn = _distance_c(-k / (2.0 * vm), 1.0, -1.0, v0, vf, k, amax, dmax) if vm > 0 else 0.0
    if length_m >= s_turn:
        lo = max(vm, 1e-9 * vmax)
        if _residual(0, lo, 1.0, v0, vf, k, amax, dmax, length_m) >= 0.0:
            vp = lo
        else:
            vp = _brentq_c(0, lo, vmax, _XTOL * vmax, 1e-15, 1.0, v0, vf, k, amax, dmax, length_m)
        return -k / (2.0 * vp), 1.0, -1.0, -1.0
    sign = 1.0 if vf > v0 else -1.0
    j_lo = -k / (2.0 * vm)
    if _residual(1, 0.0, sign, v0, vf, k, amax, dmax, length_m) <= 0.0:
        j_hi = 0.0
    else:
        j_lo, j_hi = 0.0, abs(j_lo)
        found = False
        for _ in range(200):
            if _residual(1, j_hi, sign, v0, vf, k, amax, dmax, length_m) <= 0.0:
                found = True
                break
            j_lo, j_hi = j_hi, 2.0 * j_hi
        if not found:  # at the minimum-time limit to rounding
            return j_hi, sign, sign, -1.0
    j = _brentq_c(1, j_lo, j_hi, _XTOL * abs(j_lo - j_hi), 1e-15, sign, v0, vf, k, amax, dmax, length_m)
    return j, sign, sign, -1.0


@numba.njit(cache=True, nogil=True)
def _arc_sq_c(tau: float, a0: float, jerk: float) -> float:  # pragma: no cover - compiled; mirrors _arc_sq
    return tau * (a0 * a0 + a0 * jerk * tau + jerk * jerk * tau * tau / 3.0)


@numba.njit(cache=True, nogil=True)
def _build_c(
    j: float, sign0: float, signf: float, v0: float, vf: float, k: float, amax: float, dmax: float,
    vmax: float, cs_s: float, modes: IntArray, arcs: FloatArray,
) -> tuple[int, float, float, float]:  # pragma: no cover - compiled; mirrors _build
    """:func:`_build` into ``modes`` (indices into MODES) and ``arcs`` (rows: duration, start
    speed, start acceleration, jerk); ``cs_s < 0``: no CS arc. Returns (arcs kept, trip time,
    int a^2 dt, the jerk used)."""
    if abs(j) < _J_FLOOR:
        j = math.copysign(_J_FLOOR, j)
    has_cs = cs_s >= 0.0
    pre, v1, a1, post, v2, a2 = _ends_c(j, sign0, signf, v0, vf, k, amax, dmax)
    tau = 0.0
    if not has_cs:
        tau = (a2 - a1) / j if a1 * a2 < 0.0 or a1 + a2 == 0.0 else 2.0 * (v2 - v1) / (a1 + a2)
    cand_m = np.empty(5, dtype=np.int64)
    cand = np.empty((5, 4))
    n = 0
    if not has_cs and tau <= 0.0:
        if vf >= v0:
            cand_m[0], cand[0, 0], cand[0, 1], cand[0, 2], cand[0, 3] = 0, (vf - v0) / amax, v0, amax, 0.0
        else:
            cand_m[0], cand[0, 0], cand[0, 1], cand[0, 2], cand[0, 3] = 3, (v0 - vf) / dmax, v0, -dmax, 0.0
        n = 1
    else:
        if pre == 1:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 0, (v1 - v0) / amax, v0, amax, 0.0
            n += 1
        elif pre == -1:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 3, (v0 - v1) / dmax, v0, -dmax, 0.0
            n += 1
        if not has_cs:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 1, tau, v1, a1, j
            n += 1
        else:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 1, -a1 / j, v1, a1, j
            cand_m[n + 1], cand[n + 1, 0], cand[n + 1, 1], cand[n + 1, 2], cand[n + 1, 3] = 2, cs_s, vmax, 0.0, 0.0
            cand_m[n + 2], cand[n + 2, 0], cand[n + 2, 1], cand[n + 2, 2], cand[n + 2, 3] = 1, a2 / j, vmax, 0.0, j
            n += 3
        if post == 1:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 0, (vf - v2) / amax, v2, amax, 0.0
            n += 1
        elif post == -1:
            cand_m[n], cand[n, 0], cand[n, 1], cand[n, 2], cand[n, 3] = 3, (v2 - vf) / dmax, v2, -dmax, 0.0
            n += 1
    kept = 0
    total = 0.0
    sq = 0.0
    for q in range(n):
        d = cand[q, 0]
        if d > _TINY_S:
            modes[kept] = cand_m[q]
            for c in range(4):
                arcs[kept, c] = cand[q, c]
            kept += 1
            total += d
            sq += _arc_sq_c(d, cand[q, 2], cand[q, 3])
    if kept == 0:  # v0 == vf == vmax over a vanishing distance
        d = max(cs_s, 0.0) if has_cs else 0.0
        modes[0] = 2
        arcs[0, 0], arcs[0, 1], arcs[0, 2], arcs[0, 3] = d, v0, 0.0, 0.0
        kept = 1
        total = d
    return kept, total, sq, j


@numba.njit(cache=True, nogil=True)
def _solve_legs(
    length_m: FloatArray, v_start: FloatArray, v_end: FloatArray, vmax: FloatArray, amax: FloatArray,
    dmax: FloatArray, k: FloatArray, modes: IntArray, arcs: FloatArray, n_arcs: IntArray, scalars: FloatArray,
) -> int:  # pragma: no cover - compiled; tested against solve_subtrip leg by leg
    """:func:`solve_subtrip` for many sub-trips: leg i's arcs in ``modes[i]``/``arcs[i]`` (up to 5),
    ``n_arcs[i]``, ``scalars[i]`` = (trip time, int a^2 dt, jerk, k). Returns the index of the
    first leg :func:`solve_subtrip` would reject (then nothing after it is solved), or -1."""
    for i in range(length_m.size):
        ln, vm, am, dm, kk = length_m[i], vmax[i], amax[i], dmax[i], k[i]
        if not (ln > 0 and vm > 0 and am > 0 and dm > 0 and kk > 0):
            return i
        v0 = min(max(v_start[i], 0.0), vm)
        vf = min(max(v_end[i], 0.0), vm)
        s_min = (vf * vf - v0 * v0) / (2.0 * am) if vf >= v0 else (v0 * v0 - vf * vf) / (2.0 * dm)
        if ln < s_min * (1.0 - 1e-9):
            return i
        j, sign0, signf, cs_s = _family_parameter(ln, v0, vf, vm, am, dm, kk)
        cnt, total, sq, j_used = _build_c(j, sign0, signf, v0, vf, kk, am, dm, vm, cs_s, modes[i], arcs[i])
        n_arcs[i] = cnt
        scalars[i, 0], scalars[i, 1], scalars[i, 2], scalars[i, 3] = total, sq, j_used, kk
    return -1


def solve_subtrips(
    length_m: Sequence[float],
    v_start_mps: Sequence[float],
    v_end_mps: Sequence[float],
    vmax_mps: Sequence[float],
    accel_mps2: Sequence[float],
    decel_mps2: Sequence[float],
    k_mps4: Sequence[float],
) -> list[SubTripSolution]:
    """:func:`solve_subtrip` for each sub-trip (same units, one value per sub-trip), in one
    compiled pass; the same results, and the same errors for the first sub-trip it rejects."""
    table = solve_subtrips_table(length_m, v_start_mps, v_end_mps, vmax_mps, accel_mps2, decel_mps2, k_mps4)
    return table.solutions()


@dataclass(frozen=True, slots=True, eq=False)
class SubTripTable:
    """Many sub-trips' solutions as arrays: arc q of sub-trip i is ``MODES[modes[i, q]]`` with
    ``arcs[i, q]`` = (duration s, start speed m/s, start acceleration m/s^2, jerk m/s^3), for
    ``q < n_arcs[i]``; ``scalars[i]`` = (trip time s, int a^2 dt m^2/s^3, jerk m/s^3, k m^2/s^4)."""

    length_m: FloatArray
    modes: IntArray
    arcs: FloatArray
    n_arcs: IntArray
    scalars: FloatArray

    def solutions(self) -> list[SubTripSolution]:
        """The :class:`SubTripSolution` objects (what :func:`solve_subtrip` returns, one each)."""
        out: list[SubTripSolution] = []
        modes_l, arcs_l = self.modes.tolist(), self.arcs.tolist()
        cnt_l, sc_l = self.n_arcs.tolist(), self.scalars.tolist()
        for i, length in enumerate(self.length_m.tolist()):
            c = cnt_l[i]
            arc_t = tuple(
                [(MODES[m], r[0], r[1], r[2], r[3]) for m, r in zip(modes_l[i][:c], arcs_l[i][:c], strict=True)]
            )
            total, sq, j, k = sc_l[i]
            out.append(SubTripSolution(arc_t, length, total, j, k, sq))
        return out


def solve_subtrips_table(
    length_m: Sequence[float],
    v_start_mps: Sequence[float],
    v_end_mps: Sequence[float],
    vmax_mps: Sequence[float],
    accel_mps2: Sequence[float],
    decel_mps2: Sequence[float],
    k_mps4: Sequence[float],
) -> SubTripTable:
    """:func:`solve_subtrips` as arrays (no Python objects per arc: a time-weight tuning needs
    only the trip times); raises what :func:`solve_subtrip` raises for the first bad sub-trip."""
    n = len(length_m)
    modes = np.empty((n, 5), dtype=np.int64)
    arcs = np.empty((n, 5, 4))
    n_arcs = np.zeros(n, dtype=np.int64)
    scalars = np.empty((n, 4))
    f = np.asarray
    lengths = f(length_m, dtype=float)
    bad = _solve_legs(
        lengths, f(v_start_mps, dtype=float), f(v_end_mps, dtype=float), f(vmax_mps, dtype=float),
        f(accel_mps2, dtype=float), f(decel_mps2, dtype=float), f(k_mps4, dtype=float), modes, arcs, n_arcs, scalars,
    )
    if bad >= 0:  # raise exactly what solve_subtrip raises
        solve_subtrip(
            float(length_m[bad]), float(v_start_mps[bad]), float(v_end_mps[bad]), float(vmax_mps[bad]),
            float(accel_mps2[bad]), float(decel_mps2[bad]), float(k_mps4[bad]),
        )
        raise AssertionError("solve_subtrips and solve_subtrip disagree on a rejected sub-trip")
    return SubTripTable(lengths, modes, arcs, n_arcs, scalars)


# --- the solver ----------------------------------------------------------------------------


def min_distance_m(v0_mps: float, vf_mps: float, accel_mps2: float, decel_mps2: float) -> float:
    """Shortest distance (m) in which ``v0 -> vf`` is possible at the input limits."""
    return _saturated_distance(v0_mps, vf_mps, accel_mps2, decel_mps2)


def solve_subtrip(
    length_m: float,
    v0_mps: float,
    vf_mps: float,
    vmax_mps: float,
    accel_mps2: float,
    decel_mps2: float,
    k_mps4: float,
) -> SubTripSolution:
    """Free-final-time optimum of the simplified OCP on one sub-trip.

    ``length_m`` > 0; ``0 <= v0, vf <= vmax`` (m/s); ``accel``/``decel`` > 0 the input limits
    as accelerations ``A = u_max - c0``, ``D = u_min + c0`` (m/s^2); ``k = (beta + b3 c0^2)/b3``
    (m^2/s^4). Raises :class:`SubTripInfeasibleError` when the distance is shorter than the
    minimum-time trajectory needs.
    """
    v0, vf, vmax, amax, dmax, k = v0_mps, vf_mps, vmax_mps, accel_mps2, decel_mps2, k_mps4
    if not (length_m > 0 and vmax > 0 and amax > 0 and dmax > 0 and k > 0):
        raise ValueError("length, vmax, accel, decel and k must be > 0")
    v0 = min(max(v0, 0.0), vmax)
    vf = min(max(vf, 0.0), vmax)
    s_min = _saturated_distance(v0, vf, amax, dmax)
    if length_m < s_min * (1.0 - 1e-9):
        raise SubTripInfeasibleError(
            f"{v0 * 3.6:.1f} -> {vf * 3.6:.1f} km/h needs at least {s_min:.1f} m at the input limits; "
            f"the sub-trip is {length_m:.1f} m",
            needed_m=s_min,
            length_m=length_m,
        )
    # 1. Speed limit: the trajectory touching vmax tangentially; a longer trip cruises (CS).
    # 2a. Stop to stop: which input limits are active depends on k alone, and the distance is
    # Q w^2 with w = 1 / (2 |j|): t_f in closed form (eq. 16/18 with p, q made explicit).
    # 2b. Eco-trip through a peak below vmax: the peak speed vp in [max(v0, vf), vmax] fixes j.
    # 3. Monotone acceleration (vf > v0) or deceleration (vf < v0): j in [-k/(2 vm), inf); j = 0
    # (uniform acceleration at sqrt(k), clipped) splits the family: most trips are longer.
    # (compiled: _family_parameter; _solve_subtrip_py is the same in Python, kept as the reference)
    j, sign0, signf, cs_s = _family_parameter(length_m, v0, vf, vmax, amax, dmax, k)
    modes = np.empty(5, dtype=np.int64)
    arcs = np.empty((5, 4))
    cnt, total, sq, j_used = _build_c(j, sign0, signf, v0, vf, k, amax, dmax, vmax, cs_s, modes, arcs)
    arc_rows = arcs.tolist()
    mode_idx = modes.tolist()
    arc_t = tuple([(MODES[m], r[0], r[1], r[2], r[3]) for m, r in zip(mode_idx[:cnt], arc_rows[:cnt], strict=True)])
    return SubTripSolution(arc_t, length_m, total, j_used, k, sq)


def _solve_subtrip_py(
    length_m: float, v0: float, vf: float, vmax: float, amax: float, dmax: float, k: float
) -> SubTripSolution:
    """Steps 1 to 3 of :func:`solve_subtrip` in Python with scipy's ``brentq`` (inputs already
    checked and clipped): the reference the compiled core is tested against."""
    vm = max(v0, vf)
    j_v = -k / (2.0 * vmax)
    # 1. Speed limit: the trajectory touching vmax tangentially; a longer trip cruises (CS).
    s_tan = _distance(j_v, 1.0, -1.0, v0, vf, k, amax, dmax)
    if length_m >= s_tan:
        return _build(j_v, 1.0, -1.0, v0, vf, k, amax, dmax, vmax, (length_m - s_tan) / vmax, length_m)
    # 2a. Stop to stop: which input limits are active depends on k alone, and the distance is
    # Q w^2 with w = 1 / (2 |j|): t_f in closed form (eq. 16/18 with p, q made explicit).
    if vm == 0.0:
        a1 = amax if k > amax * amax else math.sqrt(k)
        a2 = -dmax if k > dmax * dmax else -math.sqrt(k)
        q = 2.0 * ((a2 * a2 * a2 - a1 * a1 * a1) / 3.0 - k * (a2 - a1))
        if a1 == amax:
            q += (k - amax * amax) ** 2 / (2.0 * amax)
        if a2 == -dmax:
            q += (k - dmax * dmax) ** 2 / (2.0 * dmax)
        w = math.sqrt(length_m / q)
        return _build(-0.5 / w, 1.0, -1.0, v0, vf, k, amax, dmax, vmax, None, length_m)
    # 2b. Eco-trip through a peak below vmax: the peak speed vp in [max(v0, vf), vmax] fixes j.
    s_turn = _distance(-k / (2.0 * vm), 1.0, -1.0, v0, vf, k, amax, dmax) if vm > 0 else 0.0
    if length_m >= s_turn:
        lo = max(vm, 1e-9 * vmax)

        def f_peak(vp: float) -> float:
            return _distance(-k / (2.0 * vp), 1.0, -1.0, v0, vf, k, amax, dmax) - length_m

        vp = lo if f_peak(lo) >= 0.0 else brentq(f_peak, lo, vmax, xtol=_XTOL * vmax, rtol=1e-15)
        return _build(-k / (2.0 * vp), 1.0, -1.0, v0, vf, k, amax, dmax, vmax, None, length_m)
    # 3. Monotone acceleration (vf > v0) or deceleration (vf < v0): j in [-k/(2 vm), inf).
    sign = 1.0 if vf > v0 else -1.0
    j_lo = -k / (2.0 * vm)

    def f_mono(j: float) -> float:
        return _distance(j, sign, sign, v0, vf, k, amax, dmax) - length_m

    # j = 0 (uniform acceleration at sqrt(k), clipped) splits the family: most trips are longer.
    if f_mono(0.0) <= 0.0:
        j_hi = 0.0
    else:
        j_lo, j_hi = 0.0, abs(j_lo)
        for _ in range(200):
            if f_mono(j_hi) <= 0.0:
                break
            j_lo, j_hi = j_hi, 2.0 * j_hi
        else:  # at the minimum-time limit to rounding
            return _build(j_hi, sign, sign, v0, vf, k, amax, dmax, vmax, None, length_m)
    j = brentq(f_mono, j_lo, j_hi, xtol=_XTOL * abs(j_lo - j_hi), rtol=1e-15)
    return _build(j, sign, sign, v0, vf, k, amax, dmax, vmax, None, length_m)
