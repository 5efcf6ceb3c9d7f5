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

So every mode sequence of Sec. IV is one member of a one-parameter family (:mod:`.geometry`),
parametrised by the peak speed (for eco-trips through a peak) or by ``j`` (for monotone
accelerations and decelerations), and the free final time comes out of ``s(tf) = s_f`` with
H = 0 built in. The mode sequence is selected by checking the active constraints successively
(:func:`family_parameter`): speed limit first (is the tangential trajectory shorter than the
trip? then CS), then which branch, and the input limits at both ends of the PA arc.

The selection and the root finds are compiled (Numba; scipy's Brent ported in :mod:`.brent`);
``family_parameter.py_func`` with scipy's ``brentq`` is the reference the tests compare with (the
results are bit-identical). ``solve_subtrips_table`` solves a whole eco-cycle's sub-trips in one
call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.planners.analytical.brent import brentq
from solvers.planners.analytical.geometry import (
    FP_MODE,
    MODES,
    build_arcs,
    distance,
    residual,
    saturated_distance,
    stop_to_stop_jerk,
)

__all__ = [
    "FP_MODE",
    "MODES",
    "SubTripInfeasibleError",
    "SubTripSolution",
    "SubTripTable",
    "family_parameter",
    "min_distance_m",
    "solve_subtrip",
    "solve_subtrips_table",
]

# Root tolerance relative to the bracket: the distance comes out to ~1e-10 of the trip, and the
# sampling puts each sub-trip end exactly where the route has it.
XTOL = 1e-11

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


def _arc_tuples(modes: list[int], rows: list[list[float]], count: int) -> tuple[Arc, ...]:
    return tuple([(MODES[m], r[0], r[1], r[2], r[3]) for m, r in zip(modes[:count], rows[:count], strict=True)])


@numba.njit(cache=True, nogil=True)
def family_parameter(
    length_m: float, v0: float, vf: float, vmax: float, amax: float, dmax: float, k: float
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled; the solve_subtrip tests cover it
    """``(j, sign0, signf, cs_s)`` of the optimum (``cs_s`` < 0: no CS arc); inputs checked and
    clipped by :func:`solve_subtrip`. The active constraints are checked successively:

    1. Speed limit: the trajectory touching vmax tangentially; a longer trip cruises (CS).
    2a. Stop to stop: closed form (eq. 16/18 with p, q made explicit).
    2b. Eco-trip through a peak below vmax: the peak speed vp in [max(v0, vf), vmax] fixes j.
    3. Monotone acceleration (vf > v0) or deceleration (vf < v0): j in [-k/(2 vm), inf); j = 0
       (uniform acceleration at sqrt(k), clipped) splits the family: most trips are longer.
    """
    vm = max(v0, vf)
    j_v = -k / (2.0 * vmax)
    s_tan = distance(j_v, 1.0, -1.0, v0, vf, k, amax, dmax)
    if length_m >= s_tan:
        return j_v, 1.0, -1.0, (length_m - s_tan) / vmax
    if vm == 0.0:
        return stop_to_stop_jerk(length_m, k, amax, dmax), 1.0, -1.0, -1.0
    s_turn = distance(-k / (2.0 * vm), 1.0, -1.0, v0, vf, k, amax, dmax) if vm > 0 else 0.0
    if length_m >= s_turn:
        lo = max(vm, 1e-9 * vmax)
        if residual(0, lo, 1.0, v0, vf, k, amax, dmax, length_m) >= 0.0:
            vp = lo
        else:
            vp = brentq(0, lo, vmax, XTOL * vmax, 1e-15, 1.0, v0, vf, k, amax, dmax, length_m)
        return -k / (2.0 * vp), 1.0, -1.0, -1.0
    sign = 1.0 if vf > v0 else -1.0
    j_lo = -k / (2.0 * vm)
    if residual(1, 0.0, sign, v0, vf, k, amax, dmax, length_m) <= 0.0:
        j_hi = 0.0
    else:
        j_lo, j_hi = 0.0, abs(j_lo)
        found = False
        for _ in range(200):
            if residual(1, j_hi, sign, v0, vf, k, amax, dmax, length_m) <= 0.0:
                found = True
                break
            j_lo, j_hi = j_hi, 2.0 * j_hi
        if not found:  # at the minimum-time limit to rounding
            return j_hi, sign, sign, -1.0
    j = brentq(1, j_lo, j_hi, XTOL * abs(j_lo - j_hi), 1e-15, sign, v0, vf, k, amax, dmax, length_m)
    return j, sign, sign, -1.0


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
        if ln < saturated_distance(v0, vf, am, dm) * (1.0 - 1e-9):
            return i
        j, sign0, signf, cs_s = family_parameter(ln, v0, vf, vm, am, dm, kk)
        cnt, total, sq, j_used = build_arcs(j, sign0, signf, v0, vf, kk, am, dm, vm, cs_s, modes[i], arcs[i])
        n_arcs[i] = cnt
        scalars[i, 0], scalars[i, 1], scalars[i, 2], scalars[i, 3] = total, sq, j_used, kk
    return -1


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
            total, sq, j, k = sc_l[i]
            out.append(SubTripSolution(_arc_tuples(modes_l[i], arcs_l[i], cnt_l[i]), length, total, j, k, sq))
        return out


def solve_subtrips_table(
    length_m: Sequence[float] | FloatArray,
    v_start_mps: Sequence[float] | FloatArray,
    v_end_mps: Sequence[float] | FloatArray,
    vmax_mps: Sequence[float] | FloatArray,
    accel_mps2: Sequence[float] | FloatArray,
    decel_mps2: Sequence[float] | FloatArray,
    k_mps4: Sequence[float] | FloatArray,
) -> SubTripTable:
    """:func:`solve_subtrip` for each sub-trip (same units, one value per sub-trip) in one compiled
    pass, as arrays (no Python objects per arc: a time-weight tuning needs only the trip times;
    ``.solutions()`` makes them); raises what :func:`solve_subtrip` raises for the first bad one."""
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
        raise AssertionError("solve_subtrips_table and solve_subtrip disagree on a rejected sub-trip")
    return SubTripTable(lengths, modes, arcs, n_arcs, scalars)


def min_distance_m(v0_mps: float, vf_mps: float, accel_mps2: float, decel_mps2: float) -> float:
    """Shortest distance (m) in which ``v0 -> vf`` is possible at the input limits."""
    return float(saturated_distance(v0_mps, vf_mps, accel_mps2, decel_mps2))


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
    s_min = min_distance_m(v0, vf, amax, dmax)
    if length_m < s_min * (1.0 - 1e-9):
        raise SubTripInfeasibleError(
            f"{v0:.2f} -> {vf:.2f} m/s ({v0 * 3.6:.1f} -> {vf * 3.6:.1f} km/h) needs at least {s_min:.1f} m at "
            f"the input limits; the sub-trip is {length_m:.1f} m",
            needed_m=s_min,
            length_m=length_m,
        )
    j, sign0, signf, cs_s = family_parameter(length_m, v0, vf, vmax, amax, dmax, k)
    modes = np.empty(5, dtype=np.int64)
    arcs = np.empty((5, 4))
    cnt, total, sq, j_used = build_arcs(j, sign0, signf, v0, vf, k, amax, dmax, vmax, cs_s, modes, arcs)
    return SubTripSolution(_arc_tuples(modes.tolist(), arcs.tolist(), cnt), length_m, total, j_used, k, sq)
