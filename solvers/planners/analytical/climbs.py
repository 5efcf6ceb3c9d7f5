"""Full-power climb arcs (docs/analytical.md Sec. 11): climbs a vehicle cannot hold at the limit.

Where holding the sub-trip's limit ``V`` on a grade needs more traction than the envelope gives
(with :data:`~solvers.planners.analytical.legs.MIN_MOTOR_ACCEL_MPS2` in hand), the state
constraint ``v <= V`` cannot stay active and the input constraint is: the traction force sits at
its speed-dependent maximum and the speed follows the motion equation along the true grade,

    m_eff v dv/ds = F_env(v) - F_res(v, theta(s)),   F_env = traction_margin * F_max(v),

held at ``V`` (or the solve's cap) wherever the grade allows it, until the climb ends; the closed
forms take over from the crest (MA-PA-CS back to the cruise or the limit). :func:`climb_stretches`
finds the stretches, :func:`climb_arc` integrates the arc (RK4 on ``E = v^2 / 2`` in distance,
compiled) and bounds it from above by the braking curve to a required exit speed.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import InfeasibleRouteError
from solvers.problem import PlanningProblem
from solvers.route import Route, SubTrip
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = [
    "ENVELOPE_STEP_MPS",
    "MIN_MOTOR_ACCEL_MPS2",
    "MIN_PIECE_M",
    "ClimbArc",
    "ClimbTrack",
    "Envelope",
    "climb_arc",
    "climb_stretches",
    "climb_track",
    "full_power_profile",
    "grade_pieces",
    "holdable",
    "integrate",
    "split_at_climbs",
]

FloatArray = npt.NDArray[np.float64]

# The least acceleration (m/s^2) the motors must have in hand at a speed the planner cruises at.
MIN_MOTOR_ACCEL_MPS2 = 0.05
ENVELOPE_STEP_MPS = 0.05  # speed step of the tabulated traction envelope
# A stretch the vehicle can hold that is shorter than this (m), between two climbs or between a
# climb and a sub-trip end, joins the climb: the arc holds the cap there; a closed form over a few
# metres would sit at its minimum-time limit.
MIN_PIECE_M = 100.0


@dataclass(frozen=True, slots=True, eq=False)
class Envelope:
    """``traction_margin * F_max(v)`` (N) on a uniform speed grid from 0 (m/s), step ``step_mps``."""

    step_mps: float
    force_n: FloatArray

    @classmethod
    def build(cls, vehicle: Vehicle, v_hi_mps: float, traction_margin: float) -> Envelope:
        """Tabulate the envelope up to ``v_hi_mps`` (one vectorised powertrain call)."""
        n = math.ceil(max(v_hi_mps, 1.0) / ENVELOPE_STEP_MPS) + 2
        v = np.arange(n) * ENVELOPE_STEP_MPS
        f = np.asarray(vehicle.powertrain.max_wheel_force_n(np.maximum(v, 1e-3)), dtype=float) * traction_margin
        return cls(ENVELOPE_STEP_MPS, np.ascontiguousarray(f))

    def force(self, v_mps: FloatArray) -> FloatArray:
        """Interpolated envelope (N) at ``v_mps``."""
        v = np.arange(self.force_n.size) * self.step_mps
        return np.asarray(np.interp(v_mps, v, self.force_n), dtype=float)


@dataclass(frozen=True, slots=True, eq=False)
class ClimbTrack:
    """A climb leg's road: piece breaks (m, absolute, ``n + 1``), ``sin``/``cos`` of each piece's
    grade, and the vehicle's tabulated envelope."""

    breaks_m: FloatArray
    sin: FloatArray
    cos: FloatArray
    envelope: Envelope


@dataclass(frozen=True, slots=True, eq=False)
class ClimbArc:
    """The arc's nodes (m, m/s), its time (s), ``int a^2 dt`` (m^2/s^3) and its lowest speed (m/s)."""

    s_m: FloatArray
    speed_mps: FloatArray
    time_s: float
    accel_sq_integral: float
    min_speed_mps: float

    @property
    def exit_mps(self) -> float:
        return float(self.speed_mps[-1])


def holdable(vehicle: Vehicle, envelope: Envelope, speed_mps: float, sin: FloatArray, cos: FloatArray,
             min_accel_mps2: float) -> npt.NDArray[np.bool_]:
    """Per grade: can the vehicle hold ``speed_mps`` with ``min_accel_mps2`` (m/s^2) in hand?"""
    f_env = float(envelope.force(np.array([speed_mps]))[0])
    f_res = np.asarray(vehicle.resistance_force_n(np.full(np.shape(sin), speed_mps), sin, cos), dtype=float)
    return np.asarray(f_env - f_res >= vehicle.effective_mass_kg * min_accel_mps2)


def climb_stretches(route: Route, sub: SubTrip, ok: npt.NDArray[np.bool_]) -> list[tuple[float, float, bool]]:
    """``sub`` cut into pieces ``(start_m, end_m, is_climb)``: climbs are runs of route segments
    whose flag in ``ok`` (one per route segment: can the limit be held) is False; holdable pieces
    shorter than :data:`MIN_PIECE_M` next to a climb join it."""
    i0 = int(route.segment_at(sub.start_m))
    i1 = int(route.segment_at(max(sub.end_m - 1e-6, sub.start_m)))
    br = route.breaks_m
    raw: list[list[float]] = []  # [start, end, climb]
    for i in range(i0, i1 + 1):
        a, b = max(float(br[i]), sub.start_m), min(float(br[i + 1]), sub.end_m)
        if b <= a:
            continue
        c = 0.0 if ok[i] else 1.0
        if raw and raw[-1][2] == c:
            raw[-1][1] = b
        else:
            raw.append([a, b, c])
    if not any(p[2] for p in raw):
        return [(sub.start_m, sub.end_m, False)]
    # Short holdable pieces next to a climb join it (then neighbouring climbs merge).
    for p in raw:
        if not p[2] and p[1] - p[0] < MIN_PIECE_M:
            p[2] = 1.0
    merged: list[list[float]] = []
    for p in raw:
        if merged and merged[-1][2] == p[2]:
            merged[-1][1] = p[1]
        else:
            merged.append(list(p))
    return [(p[0], p[1], bool(p[2])) for p in merged]


def grade_pieces(route: Route, start_m: float, end_m: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The route's segments clipped to ``[start_m, end_m]``: breaks (m), mean ``sin`` and ``cos``."""
    # Route.segment_at by bisect on the breaks as floats (the same index as searchsorted "right"):
    # an engine's coasts call this ~40 times a profile, and two NumPy scalar searches cost ~8 us.
    br = route.derived("breaks_m_floats", lambda: tuple(route.breaks_m.tolist()))
    last = len(br) - 2
    i0 = min(max(bisect.bisect_right(br, start_m) - 1, 0), last)
    i1 = min(max(bisect.bisect_right(br, max(end_m - 1e-6, start_m)) - 1, 0), last)
    breaks = np.array([start_m, *[x for x in br[i0 + 1 : i1 + 1] if start_m < x < end_m], end_m])
    sin_m, cos_m = route.mean_sin_cos(breaks[:-1], breaks[1:])
    return breaks, np.ascontiguousarray(sin_m), np.ascontiguousarray(cos_m)


def climb_track(route: Route, start_m: float, end_m: float, envelope: Envelope) -> ClimbTrack:
    """The grade pieces of ``[start_m, end_m]`` with the envelope."""
    return ClimbTrack(*grade_pieces(route, start_m, end_m), envelope)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _accel(e: float, sn: float, cs: float, step: float, env: FloatArray, f0: float, f1: float, f2: float,
           mg: float, m_eff: float, amax: float) -> float:  # pragma: no cover - compiled
    """dE/ds = (F_env(v) - F_res(v)) / m_eff at ``E = v^2 / 2``, at most ``amax`` (m/s^2)."""
    v = math.sqrt(2.0 * max(e, 0.0))
    x = v / step
    i = int(x)
    f = env[env.size - 1] if i >= env.size - 1 else env[i] + (x - i) * (env[i + 1] - env[i])
    return float(min((f - (f0 * cs + v * (f1 + f2 * v) + mg * sn)) / m_eff, amax))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def integrate(
    breaks: FloatArray, sinv: FloatArray, cosv: FloatArray, v_in: float, cap: float, step_v: float,
    env: FloatArray, f0: float, f1: float, f2: float, mg: float, m_eff: float, ds: float, amax: float,
    s_out: FloatArray, v_out: FloatArray,
) -> tuple[int, float]:  # pragma: no cover - compiled; the climb tests compare it with scipy
    """RK4 in distance on ``E = v^2/2`` with ``dE/ds = (env(v) - F_res(v)) / m_eff`` (``env`` tabulated
    every ``step_v`` from 0) and at most ``amax`` (the comfort limit), ``E <= cap^2/2``; nodes at
    every piece break and at most ``ds`` apart. Returns (node count, where the vehicle stalls or -1)."""
    e = 0.5 * v_in * v_in
    e_cap = 0.5 * cap * cap
    s_out[0] = breaks[0]
    v_out[0] = v_in
    o = 1
    for k in range(breaks.size - 1):
        length = breaks[k + 1] - breaks[k]
        n = max(1, math.ceil(length / ds - 1e-9))
        h = length / n
        sn, cs = sinv[k], cosv[k]
        for i in range(n):
            k1 = _accel(e, sn, cs, step_v, env, f0, f1, f2, mg, m_eff, amax)
            k2 = _accel(e + 0.5 * h * k1, sn, cs, step_v, env, f0, f1, f2, mg, m_eff, amax)
            k3 = _accel(e + 0.5 * h * k2, sn, cs, step_v, env, f0, f1, f2, mg, m_eff, amax)
            k4 = _accel(e + h * k3, sn, cs, step_v, env, f0, f1, f2, mg, m_eff, amax)
            e = min(e + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0, e_cap)
            if e <= 0.0 or (k1 < 0.0 and e < 1e-6):
                return o, breaks[k] + i * h
            s_out[o] = breaks[k] + (i + 1) * h if i < n - 1 else breaks[k + 1]
            v_out[o] = math.sqrt(2.0 * e)
            o += 1
    return o, -1.0


def full_power_profile(vehicle: Vehicle, track: ClimbTrack, v_in_mps: float, cap_mps: float,
                       ds_m: float, accel_max_mps2: float = math.inf) -> tuple[FloatArray, FloatArray, float]:
    """Nodes ``(s_m, speed_mps)`` of the full-power arc from ``v_in_mps`` under ``cap_mps`` and the
    comfort acceleration ``accel_max_mps2`` (a launch from a stop), and where it stalls (m; -1
    when it climbs the whole track)."""
    br = track.breaks_m
    n_max = int(np.sum(np.maximum(1, np.ceil(np.diff(br) / ds_m - 1e-9)))) + 1
    s_out = np.empty(n_max)
    v_out = np.empty(n_max)
    r = vehicle.road_load
    n, stall = integrate(
        br, track.sin, track.cos, float(min(v_in_mps, cap_mps)), float(cap_mps), track.envelope.step_mps,
        track.envelope.force_n, r.f0_n, r.f1_n_per_mps, r.f2_n_per_mps2, vehicle.mass_kg * GRAVITY_MPS2,
        vehicle.effective_mass_kg, float(ds_m), float(min(accel_max_mps2, 1e9)), s_out, v_out,
    )
    return s_out[:n], v_out[:n], stall


def climb_arc(vehicle: Vehicle, track: ClimbTrack, v_in_mps: float, cap_mps: float, ds_m: float,
              exit_max_mps: float | None = None, decel_mps2: float = 1.0,
              accel_max_mps2: float = math.inf) -> ClimbArc:
    """The full-power arc over ``track`` from ``v_in_mps`` (m/s) under ``cap_mps`` and at most
    ``accel_max_mps2`` (m/s^2; 0.1 % inside it, for the evaluation's check), no faster than the
    braking curve at ``decel_mps2`` to ``exit_max_mps`` (m/s) at its end when one is given.
    Raises :class:`InfeasibleRouteError` where even full power stalls on the grade."""
    s, v, stall = full_power_profile(vehicle, track, v_in_mps, cap_mps, ds_m, accel_max_mps2 * (1.0 - 1e-3))
    if stall >= 0:
        raise InfeasibleRouteError(
            f"the vehicle cannot climb the grade at s_m={stall:.1f}: entering the climb at s_m={track.breaks_m[0]:.1f} "
            f"at {v_in_mps * 3.6:.1f} km/h, full traction stalls there",
            s_m=stall, constraint="traction_force",
        )
    if exit_max_mps is not None and v[-1] > exit_max_mps:
        v = np.minimum(v, np.sqrt(exit_max_mps**2 + 2.0 * decel_mps2 * (s[-1] - s)))
    ds = np.diff(s)
    vsum = v[:-1] + v[1:]
    dt = 2.0 * ds / np.maximum(vsum, 1e-12)
    acc = (v[1:] ** 2 - v[:-1] ** 2) / (2.0 * ds)
    return ClimbArc(s, v, float(np.sum(dt)), float(np.sum(acc * acc * dt)), float(np.min(v)))


def split_at_climbs(
    problem: PlanningProblem, subs: Sequence[SubTrip], traction_margin: float
) -> list[tuple[float, float, SubTrip, ClimbTrack | None, bool]]:
    """Sub-trips cut at the climbs they cannot hold: ``(start, end, sub-trip, climb track or None,
    last piece of its sub-trip)``. One vectorised check first: most routes have no such climb.
    The estimate counts these pieces too, so it is cheap (~0.1 ms without climbs)."""
    route, veh = problem.route, problem.vehicle
    env: Envelope | None = None
    lim = route.effective_speed_limit_mps
    whole: list[tuple[float, float, SubTrip, ClimbTrack | None, bool]] = [
        (sub.start_m, sub.end_m, sub, None, True) for sub in subs
    ]
    if not route.grade_rad.any():
        return whole
    env = Envelope.build(veh, float(np.max(lim)) + 1.0, traction_margin)
    sin_all, cos_all = np.sin(route.grade_rad), np.cos(route.grade_rad)
    f_env = env.force(lim)
    f_res = np.asarray(veh.resistance_force_n(lim, sin_all, cos_all), dtype=float)
    if np.all(f_env - f_res >= veh.effective_mass_kg * MIN_MOTOR_ACCEL_MPS2):
        return whole
    out: list[tuple[float, float, SubTrip, ClimbTrack | None, bool]] = []
    for sub in subs:
        ok = holdable(veh, env, sub.speed_limit_mps, sin_all, cos_all, MIN_MOTOR_ACCEL_MPS2)
        cut = climb_stretches(route, sub, ok)
        for n, (a, b, is_climb) in enumerate(cut):
            track = climb_track(route, a, b, env) if is_climb else None
            out.append((a, b, sub, track, n == len(cut) - 1))
    return out
