"""Sub-trips as the closed forms see them (Wulf Ribelles et al., Sec. VI; docs/analytical.md Sec. 5).

:func:`prepare_legs` cuts the route at limit changes and stops and gives each piece its input
limits (what the motors give on its steepest grade, one acceleration limit per sub-trip);
:func:`boundary_speeds` puts eq. (20)'s speeds between them and makes every one reachable.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import InfeasibleRouteError
from solvers.planners.analytical.climbs import MIN_MOTOR_ACCEL_MPS2, ClimbTrack, split_at_climbs
from solvers.planners.analytical.fit import SimplifiedModel
from solvers.problem import PlanningProblem
from solvers.route import SubTrip
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = [
    "MIN_MOTOR_ACCEL_MPS2", "REACH_SHARE", "Leg", "LegArrays", "Legs", "boundary_speeds", "boundary_speeds_array",
    "leg_arrays", "prepare_legs",
]

FloatArray = npt.NDArray[np.float64]
# Boundary speeds are made reachable over this share of a sub-trip, so that no sub-trip sits at
# the minimum-time limit (where the family parameter runs to infinity).
REACH_SHARE = 0.995


@dataclass(frozen=True, slots=True)
class Leg:
    """One sub-trip as the closed forms see it: place (m), limit (m/s), input limits as
    accelerations (m/s^2), ``c0`` with the sub-trip's mean grade (m/s^2), stop and dwell (s)."""

    start_m: float
    end_m: float
    limit_mps: float
    accel_mps2: float
    decel_mps2: float
    c0_mps2: float
    ends_at_stop: bool
    dwell_s: float
    # A climb the vehicle cannot hold at the limit: a full-power arc (climbs.py), not a closed form.
    climb: ClimbTrack | None = None

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m


@dataclass(frozen=True, slots=True, eq=False)
class LegArrays:
    """The legs' fields as arrays (m, m/s, m/s^2, s), built once per request: every eco-cycle solve
    of a tuning reads them instead of the :class:`Leg` objects."""

    start_m: FloatArray
    end_m: FloatArray
    length_m: FloatArray
    limit_mps: FloatArray
    accel_mps2: FloatArray
    decel_mps2: FloatArray
    c0_mps2: FloatArray
    ends_at_stop: npt.NDArray[np.bool_]
    dwell_s: tuple[float, ...]
    has_climbs: bool

    @classmethod
    def of(cls, legs: Sequence[Leg]) -> LegArrays:
        """The arrays of ``legs`` (``length_m`` is ``end_m - start_m``, as :attr:`Leg.length_m`)."""
        start = np.array([leg.start_m for leg in legs], dtype=float)
        end = np.array([leg.end_m for leg in legs], dtype=float)
        return cls(
            start, end, end - start, np.array([leg.limit_mps for leg in legs], dtype=float),
            np.array([leg.accel_mps2 for leg in legs], dtype=float),
            np.array([leg.decel_mps2 for leg in legs], dtype=float),
            np.array([leg.c0_mps2 for leg in legs], dtype=float),
            np.array([leg.ends_at_stop for leg in legs], dtype=np.bool_),
            tuple(leg.dwell_s for leg in legs), any(leg.climb is not None for leg in legs),
        )


class Legs(tuple[Leg, ...]):
    """:func:`prepare_legs`' legs: a tuple of :class:`Leg`, with :attr:`arrays` made on first use."""

    @functools.cached_property
    def arrays(self) -> LegArrays:
        """The legs' fields as arrays (:class:`LegArrays`)."""
        return LegArrays.of(self)


def leg_arrays(legs: Sequence[Leg]) -> LegArrays:
    """:class:`LegArrays` of ``legs``: kept on a :class:`Legs`, made afresh for another sequence."""
    return legs.arrays if isinstance(legs, Legs) else LegArrays.of(legs)


@dataclass(frozen=True, slots=True, eq=False)
class _MotorReach:
    """The acceleration (m/s^2) the motors have in hand up to each speed ``v`` (m/s, 64 points up
    to a limit) on a grade, capped at the comfort limit, and what follows from it alone."""

    v: FloatArray
    acc: FloatArray
    f_need: float  # road load at standstill (N)
    f_give: float  # traction at standstill (N)
    ok: npt.NDArray[np.bool_]  # enough acceleration in hand, and moving
    any_ok: bool
    comfort_binds: bool  # at the limit itself the comfort limit binds
    v_top: float
    a_top: float

    @classmethod
    def build_all(
        cls, veh: Vehicle, keys: Sequence[tuple[float, float]], traction_margin: float, max_accel_mps2: float
    ) -> dict[tuple[float, float], _MotorReach]:
        """One vectorised pass for all ``(limit_mps, sin_max)`` keys (row k is what a pass for
        key k alone gives: the same elementwise operations)."""
        m_eff = veh.effective_mass_kg
        lim = np.array([k[0] for k in keys], dtype=float)
        sin_max = np.array([k[1] for k in keys], dtype=float)[:, None]
        v = np.linspace(np.zeros(lim.size), lim, 64, axis=1)
        f_max = veh.powertrain.max_wheel_force_n(np.maximum(v, 1e-3)) * traction_margin
        f_res = veh.resistance_force_n(v, sin_max, np.sqrt(1.0 - sin_max * sin_max))
        acc = np.minimum(np.minimum.accumulate((f_max - f_res) / m_eff, axis=1), max_accel_mps2)
        ok = (acc >= MIN_MOTOR_ACCEL_MPS2) & (v > 0)
        any_ok = [bool(x) for x in np.asarray(ok.any(axis=1)).ravel()]
        binds = [bool(x) for x in ok[:, -1] & (acc[:, -1] >= max_accel_mps2 - 1e-12)]
        f_need, f_give = f_res[:, 0].tolist(), f_max[:, 0].tolist()
        v_top, a_top = v[:, -1].tolist(), acc[:, -1].tolist()
        return {
            key: cls(v[n], acc[n], f_need[n], f_give[n], ok[n], any_ok[n], binds[n], v_top[n], a_top[n])
            for n, key in enumerate(keys)
        }

    def cap_and_accel(self, sub: SubTrip, need: float) -> tuple[float, float]:
        """The speed cap (m/s) and acceleration limit (m/s^2) of ``sub``, which must reach
        ``need`` (m/s, a fixed start or end speed; 0 for none)."""
        v, acc = self.v, self.acc
        ok = self.ok if need <= 0.0 else self.ok & (v >= need - 1e-9)
        any_ok = self.any_ok if need <= 0.0 else bool(ok.any())
        if not any_ok:
            raise self._cannot(sub, need)
        if self.comfort_binds and self.v_top >= need - 1e-9:  # i.e. ok[-1] with the need
            return self.v_top, self.a_top  # the comfort limit binds: nothing to trade
        # One acceleration limit per sub-trip: trade the cap against the acceleration it
        # allows, by the minimum time to cover the sub-trip from rest (accelerate, cruise).
        vc, ac = v[ok], acc[ok]
        length = sub.end_m - sub.start_m
        t_min = np.where(vc * vc / (2 * ac) <= length, vc / (2 * ac) + length / vc, np.sqrt(2 * length / ac))
        n = int(np.argmin(t_min))
        return float(vc[n]), float(ac[n])

    def caps_and_accels(self, lengths_m: Sequence[float]) -> list[tuple[float, float]]:
        """:meth:`cap_and_accel` with no speed to reach, for sub-trips of ``lengths_m`` (m) at once
        (the same elementwise operations, row by row)."""
        if not self.any_ok:
            raise ValueError("no speed with acceleration in hand: cap_and_accel names the sub-trip")
        if self.comfort_binds:
            return [(self.v_top, self.a_top)] * len(lengths_m)
        vc, ac = self.v[self.ok], self.acc[self.ok]
        length = np.asarray(lengths_m, dtype=float)[:, None]
        t_min = np.where(vc * vc / (2 * ac) <= length, vc / (2 * ac) + length / vc, np.sqrt(2 * length / ac))
        n = np.argmin(t_min, axis=1)
        return list(zip(vc[n].tolist(), ac[n].tolist(), strict=True))

    def _cannot(self, sub: SubTrip, need: float) -> InfeasibleRouteError:
        if need > 0 and self.any_ok:
            k_need = min(int(np.searchsorted(self.v, need - 1e-9)), self.acc.size - 1)
            have = float(self.acc[k_need])
            return InfeasibleRouteError(
                f"the boundary speed {need:.2f} m/s ({need * 3.6:.1f} km/h) of the sub-trip "
                f"s_m={sub.start_m:.1f}..{sub.end_m:.1f} cannot be held on its grade: the motors have {have:.3f} "
                f"m/s^2 in hand there; the analytical planner needs {MIN_MOTOR_ACCEL_MPS2:g}",
                s_m=sub.start_m, constraint="traction_force", needed=MIN_MOTOR_ACCEL_MPS2, limit=have,
            )
        return InfeasibleRouteError(
            f"the motors cannot climb the grade between s_m={sub.start_m:.1f} and {sub.end_m:.1f}: at "
            f"standstill the road needs {self.f_need:.0f} N, the powertrain gives {self.f_give:.0f} N",
            s_m=sub.start_m, constraint="traction_force", needed=self.f_need, limit=self.f_give,
        )


def prepare_legs(problem: PlanningProblem, model: SimplifiedModel, traction_margin: float = 0.98) -> tuple[Leg, ...]:
    """The sub-trips with their input limits: ``A`` is the smaller of the comfort limit and what
    the motors give at every speed up to the limit on the steepest grade of the sub-trip;
    ``D`` is the comfort deceleration (the friction brake makes up what regeneration cannot).

    Climbs where the limit cannot be held with :data:`MIN_MOTOR_ACCEL_MPS2` in hand are cut out
    of their sub-trips as legs of their own (``Leg.climb``: a full-power arc, :mod:`.climbs`).

    The legs depend on the route, the vehicle, the comfort limits, the boundary speeds, ``c0``
    and the margin alone: kept on the route (:meth:`~solvers.route.Route.derived`) for a hashable
    vehicle and legs without a climb, so every request on a shipped cycle route shares them (77
    frozen legs on the WLTC, ~0.3 ms to make); a new :class:`Legs` each call (its arrays are the
    caller's own)."""
    pref = problem.preferences
    key = ("analytical.legs", problem.vehicle, float(model.c0_mps2), float(pref.max_accel_mps2),
           float(pref.max_decel_mps2), problem.v0, problem.vf, float(traction_margin))
    try:
        hash(key)
    except TypeError:  # a map loss model's arrays: not hashable, not kept
        return Legs(_prepare_legs(problem, model, traction_margin))
    legs: tuple[Leg, ...] = problem.route.derived(key, lambda: _prepare_legs(problem, model, traction_margin),
                                                  _no_climbs)
    return Legs(legs)


def _no_climbs(legs: tuple[Leg, ...]) -> bool:
    """Whether no leg has a climb track (its arrays are not shared between requests)."""
    return all(leg.climb is None for leg in legs)


def _prepare_legs(problem: PlanningProblem, model: SimplifiedModel, traction_margin: float) -> tuple[Leg, ...]:
    route, veh, pref = problem.route, problem.vehicle, problem.preferences
    subs = route.subtrips()
    pieces = split_at_climbs(problem, subs, traction_margin)
    starts = np.array([p[0] for p in pieces])
    ends = np.array([p[1] for p in pieces])
    sin_mean, _ = route.mean_sin_cos(starts, ends)
    seg_a = route.segment_at(starts)
    seg_b = route.segment_at(np.maximum(ends - 1e-6, starts))
    sin_seg = np.sin(route.grade_rad).tolist()
    seg_a_l, seg_b_l = seg_a.tolist(), seg_b.tolist()
    # Per (limit, steepest grade): the envelope and what does not depend on the sub-trip's length
    # (a WLTC has 77 sub-trips but 5 such keys; the per-sub-trip work is then a few float ops).
    if route.grade_rad.any():
        keys = [(p[2].speed_limit_mps, max(sin_seg[seg_a_l[i] : seg_b_l[i] + 1])) for i, p in enumerate(pieces)]
    else:  # a flat route: every steepest grade is sin(0) = 0
        keys = [(p[2].speed_limit_mps, 0.0) for p in pieces]
    normal_keys = [k for k, p in zip(keys, pieces, strict=True) if p[3] is None]
    motor_acc = _motor_reach(veh, tuple(dict.fromkeys(normal_keys)), traction_margin, pref.max_accel_mps2)
    m_eff = veh.effective_mass_kg
    c0_l = (model.c0_mps2 + GRAVITY_MPS2 * veh.mass_kg * sin_mean / m_eff).tolist()
    n_pieces = len(pieces)
    # The legs that need no speed (all but the first and the last) take their key's cap and
    # acceleration in one vectorised pass per key (row by row what cap_and_accel gives).
    caps: list[tuple[float, float] | None] = [None] * n_pieces
    by_key: dict[tuple[float, float], list[int]] = {}
    for i in range(1, n_pieces - 1):
        if pieces[i][3] is None:
            by_key.setdefault(keys[i], []).append(i)
    for key, idx in by_key.items():
        if not motor_acc[key].any_ok:
            continue  # cap_and_accel below raises, naming the sub-trip
        lengths = [pieces[i][1] - pieces[i][0] for i in idx]
        for i, got in zip(idx, motor_acc[key].caps_and_accels(lengths), strict=True):
            caps[i] = got
    decel = pref.max_decel_mps2
    legs: list[Leg] = []
    for i, (a, b, sub, track, last) in enumerate(pieces):
        va = caps[i]
        if va is not None:
            v_cap, a_cap = va
        elif track is None:
            # Speeds the sub-trip must reach (a fixed start or end speed) bound its cap from below.
            need = max(problem.v0 if i == 0 else 0.0, problem.vf if i == n_pieces - 1 else 0.0)
            piece = sub if (a, b) == (sub.start_m, sub.end_m) else dataclasses.replace(sub, start_m=a, end_m=b)
            v_cap, a_cap = motor_acc[keys[i]].cap_and_accel(piece, need)
        else:
            v_cap, a_cap = sub.speed_limit_mps, pref.max_accel_mps2  # the arc's own envelope applies
        legs.append(Leg(a, b, v_cap, a_cap, decel, c0_l[i], sub.ends_at_stop and last, sub.dwell_s if last else 0.0,
                        track))
    return tuple(legs)


def _motor_reach(
    veh: Vehicle, keys: tuple[tuple[float, float], ...], traction_margin: float, max_accel_mps2: float
) -> dict[tuple[float, float], _MotorReach]:
    """:meth:`_MotorReach.build_all`, memoised for hashable vehicles (it depends on the vehicle and
    the keys alone; ~0.2 ms a request, most of it the powertrain's envelope)."""
    args = (veh, keys, float(traction_margin), float(max_accel_mps2))
    try:
        hash(args)
    except TypeError:
        return _MotorReach.build_all(veh, keys, traction_margin, max_accel_mps2)
    return _motor_reach_memo(*args)


@functools.lru_cache(maxsize=256)
def _motor_reach_memo(
    veh: Vehicle, keys: tuple[tuple[float, float], ...], traction_margin: float, max_accel_mps2: float
) -> dict[tuple[float, float], _MotorReach]:
    return _MotorReach.build_all(veh, keys, traction_margin, max_accel_mps2)


def boundary_speeds(
    problem: PlanningProblem,
    legs: Sequence[Leg],
    caps: Sequence[float],
    climb_exit: Callable[[int, float], float] | None = None,
) -> list[float]:
    """Eq. (20) on the capped limits (m/s per leg), then made reachable at the input limits: the
    speeds (m/s) at the ``len(legs) + 1`` leg ends. A climb leg ends at most at
    ``climb_exit(leg index, entry speed)``, where its full-power arc arrives (needed when a leg
    has a ``climb``)."""
    n = len(legs)
    b = [0.0] * (n + 1)
    fixed = [False] * (n + 1)
    b[0], fixed[0] = problem.v0, True
    for i, leg in enumerate(legs):
        if i == n - 1:
            b[i + 1], fixed[i + 1] = (0.0 if leg.ends_at_stop else problem.vf), True
        elif leg.ends_at_stop:
            b[i + 1], fixed[i + 1] = 0.0, True
        else:
            b[i + 1] = min(caps[i], caps[i + 1])
    _forward(legs, b, fixed, climb_exit)
    _backward(legs, b, fixed)
    if climb_exit is not None and any(leg.climb is not None for leg in legs):
        _forward(legs, b, fixed, climb_exit)  # a climb entered slower leaves slower
    return b


def boundary_speeds_array(problem: PlanningProblem, legs: Sequence[Leg], caps: FloatArray) -> FloatArray:
    """:func:`boundary_speeds` of legs without a ``climb`` in one compiled pass (the same
    operations in the same order, so the same speeds); raises what :func:`boundary_speeds` raises."""
    arr = leg_arrays(legs)
    if arr.has_climbs:
        raise ValueError("a climb leg needs boundary_speeds with climb_exit")
    b = np.empty(arr.length_m.size + 1)
    bad = _boundary_kernel(arr.length_m, arr.accel_mps2, arr.decel_mps2, arr.ends_at_stop,
                           np.ascontiguousarray(caps, dtype=float), float(problem.v0), float(problem.vf), b)
    if bad >= 0:  # raise exactly what the Python passes raise
        boundary_speeds(problem, legs, [float(c) for c in caps])
        raise AssertionError("the compiled and the Python boundary passes disagree")
    return b


@numba.njit(cache=True, nogil=True)
def _boundary_kernel(
    length: FloatArray, accel: FloatArray, decel: FloatArray, stop: npt.NDArray[np.bool_], caps: FloatArray,
    v0: float, vf: float, b: FloatArray,
) -> int:  # pragma: no cover - compiled; the leg tests compare it with boundary_speeds
    """Eq. (20), then :func:`_forward` and :func:`_backward` into ``b``; the leg whose fixed end
    speed cannot be reached, or -1."""
    n = length.size
    fixed = np.zeros(n + 1, dtype=np.bool_)
    b[0] = v0
    fixed[0] = True
    for i in range(n):
        if i == n - 1:
            b[i + 1] = 0.0 if stop[i] else vf
            fixed[i + 1] = True
        elif stop[i]:
            b[i + 1] = 0.0
            fixed[i + 1] = True
        else:
            b[i + 1] = min(caps[i], caps[i + 1])
    for i in range(n):
        reach = math.sqrt(b[i] * b[i] + 2.0 * accel[i] * length[i] * REACH_SHARE)
        if b[i + 1] > reach:
            if fixed[i + 1]:
                return i
            b[i + 1] = reach
    for i in range(n - 1, -1, -1):
        reach = math.sqrt(b[i + 1] * b[i + 1] + 2.0 * decel[i] * length[i] * REACH_SHARE)
        if b[i] > reach:
            if fixed[i]:
                return i
            b[i] = reach
    return -1


def _forward(
    legs: Sequence[Leg], b: list[float], fixed: list[bool], climb_exit: Callable[[int, float], float] | None = None
) -> None:
    """Can the vehicle get that fast? Lower each end speed to what the leg's acceleration reaches
    (a climb's: where its full-power arc arrives)."""
    for i, leg in enumerate(legs):
        if leg.climb is not None:
            if climb_exit is None:
                raise ValueError("a climb leg needs climb_exit")
            reach = climb_exit(i, b[i])
            if b[i + 1] > reach * (1.0 + 1e-9):
                if fixed[i + 1]:
                    raise InfeasibleRouteError(
                        f"the final speed {b[i + 1]:.2f} m/s ({b[i + 1] * 3.6:.2f} km/h) at s_m={leg.end_m:.1f} cannot "
                        f"be reached: at full traction up the climb from s_m={leg.start_m:.1f} the vehicle arrives at "
                        f"{reach:.2f} m/s ({reach * 3.6:.2f} km/h)",
                        s_m=leg.end_m, constraint="final_speed", needed=b[i + 1], limit=reach,
                    )
                b[i + 1] = reach
            continue
        reach = math.sqrt(b[i] * b[i] + 2.0 * leg.accel_mps2 * leg.length_m * REACH_SHARE)
        if b[i + 1] > reach:
            if fixed[i + 1]:
                full = math.sqrt(b[i] * b[i] + 2.0 * leg.accel_mps2 * leg.length_m)
                raise InfeasibleRouteError(
                    f"the final speed {b[i + 1]:.2f} m/s ({b[i + 1] * 3.6:.2f} km/h) at s_m={leg.end_m:.1f} cannot "
                    f"be reached: from {b[i]:.2f} m/s at {leg.accel_mps2:.2f} m/s^2 the most is {full:.2f} m/s "
                    f"({full * 3.6:.2f} km/h)",
                    s_m=leg.end_m, constraint="final_speed", needed=b[i + 1], limit=full,
                )
            b[i + 1] = reach


def _backward(legs: Sequence[Leg], b: list[float], fixed: list[bool]) -> None:
    """Can it slow down in time? Lower each start speed to what the leg's deceleration allows."""
    for i in range(len(legs) - 1, -1, -1):
        leg = legs[i]
        reach = math.sqrt(b[i + 1] * b[i + 1] + 2.0 * leg.decel_mps2 * leg.length_m * REACH_SHARE)
        if b[i] > reach:
            if fixed[i]:
                need = (b[i] ** 2 - b[i + 1] ** 2) / (2.0 * leg.length_m)
                raise InfeasibleRouteError(
                    f"from {b[i]:.2f} m/s ({b[i] * 3.6:.1f} km/h) at s_m={leg.start_m:.1f} the vehicle cannot slow "
                    f"to {b[i + 1]:.2f} m/s by s_m={leg.end_m:.1f}: that needs a deceleration of {need:.2f} m/s^2; "
                    f"max_decel_mps2 is {leg.decel_mps2:g}",
                    s_m=leg.end_m, constraint="max_decel", needed=need, limit=leg.decel_mps2,
                    loc=("preferences", "max_decel_mps2"),
                )
            b[i] = reach
