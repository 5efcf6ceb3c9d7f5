"""The evaluation model: one yardstick for every plan (``shared/design/vehicle-model.md``).

Quasi-static and backward-facing: each interval is driven at constant acceleration; the wheel
force it needs goes through the driveline and the motors to the battery. Two front doors share
one interval kernel (:func:`interval_response`):

- :func:`evaluate` — a distance profile ``v(s)`` on a :class:`~solvers.route.Route` (what planners
  produce): ``dt = 2 ds / (v_k + v_{k+1})``; stops add their dwell as a standing interval.
- :func:`evaluate_trace` — a time trace ``v(t)`` (recorded trips, standard cycles):
  ``ds = v_bar dt``.

Both give ``a = dv/dt`` and ``a ds = (v_{k+1}^2 - v_k^2) / 2`` exactly, so the energy balance of
vehicle-model.md holds to rounding. A demand beyond the torque envelope is never clipped: it is
flagged (policy ``"flag"``) or raised (``"raise"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError, TraceMissError
from solvers.route import Route
from solvers.vehicle import Vehicle

__all__ = [
    "Evaluation",
    "IntervalResponse",
    "Summary",
    "TraceMissPolicy",
    "Violation",
    "evaluate",
    "evaluate_trace",
    "interval_response",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
TraceMissPolicy = Literal["flag", "raise"]
J_PER_KWH = 3.6e6

# Slack in constraint checks: a profile at a limit to rounding is at the limit, not over it.
SPEED_TOL_MPS = 1e-6
ACCEL_TOL_MPS2 = 1e-6
# Below this mean speed an interval is standing still (a trace interpolated across a stop
# creeps at ~1e-9 m/s; that is not driving and must not pay motor losses).
STANDSTILL_MPS = 1e-6


@dataclass(frozen=True, slots=True, eq=False)
class IntervalResponse:
    """Per-interval physics (arrays of one length): the kernel's output."""

    dt_s: FloatArray
    ds_m: FloatArray
    v_bar_mps: FloatArray
    accel_mps2: FloatArray
    resistance_force_n: FloatArray
    wheel_force_n: FloatArray
    brake_force_n: FloatArray
    torque_nm: FloatArray
    omega_radps: FloatArray
    max_torque_nm: FloatArray
    electric_power_w: FloatArray
    battery_power_w: FloatArray
    energy_j: FloatArray
    miss: BoolArray


def interval_response(
    vehicle: Vehicle,
    v_start_mps: FloatArray,
    v_end_mps: FloatArray,
    dt_s: FloatArray,
    ds_m: FloatArray,
    sin_grade: FloatArray | float = 0.0,
    cos_grade: FloatArray | float = 1.0,
) -> IntervalResponse:
    """Battery energy (J) and the powertrain state over intervals of constant acceleration.

    ``v_start``/``v_end`` in m/s, ``dt`` in s, ``ds`` in m (``ds = (v_start + v_end) dt / 2``).
    An interval with ``v_bar <= STANDSTILL_MPS`` is standing still: no traction, only auxiliary power. Planners
    that need the evaluation model's cost of a transition (the DP stage cost) call this.
    """
    v0 = np.asarray(v_start_mps, dtype=float)
    v1 = np.asarray(v_end_mps, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    ds = np.asarray(ds_m, dtype=float)
    v_bar = 0.5 * (v0 + v1)
    moving = v_bar > STANDSTILL_MPS
    safe_dt = np.where(dt > 0, dt, 1.0)
    accel = np.where(dt > 0, (v1 - v0) / safe_dt, 0.0)
    f_res = np.where(moving, vehicle.resistance_force_n(v_bar, sin_grade, cos_grade), 0.0)
    f_w = np.where(moving, vehicle.effective_mass_kg * accel + f_res, 0.0)
    pt = vehicle.powertrain.respond(np.where(moving, v_bar, 0.0), f_w)
    p_batt = pt.electric_power_w + vehicle.battery.auxiliary_power_w
    return IntervalResponse(
        dt_s=dt,
        ds_m=ds,
        v_bar_mps=v_bar,
        accel_mps2=accel,
        resistance_force_n=f_res,
        wheel_force_n=f_w,
        brake_force_n=np.where(moving, pt.brake_force_n, 0.0),
        torque_nm=np.where(moving, pt.torque_nm, 0.0),
        omega_radps=pt.omega_radps,
        max_torque_nm=pt.max_torque_nm,
        electric_power_w=pt.electric_power_w,
        battery_power_w=p_batt,
        energy_j=p_batt * dt,
        miss=pt.miss & moving,
    )


@dataclass(frozen=True, slots=True)
class Violation:
    """A run of consecutive intervals (or nodes) breaking one constraint, with its worst case.

    ``constraint``: ``speed_limit``, ``stop``, ``initial_speed``, ``final_speed``, ``max_accel``,
    ``max_decel``, ``max_jerk``, ``torque_envelope``, ``soc``. ``value``/``limit`` in ``unit``.
    """

    constraint: str
    start_s_m: float
    end_s_m: float
    start_t_s: float
    count: int
    value: float
    limit: float
    unit: str

    def describe(self) -> str:
        where = (
            f"at s={self.start_s_m:.1f} m"
            if self.count == 1
            else f"over s={self.start_s_m:.1f}..{self.end_s_m:.1f} m ({self.count} points)"
        )
        worst = f"worst {self.value:.4g} {self.unit}, limit {self.limit:.4g} {self.unit}"
        return f"{self.constraint} {where} (t={self.start_t_s:.1f} s): {worst}"


@dataclass(frozen=True, slots=True)
class Summary:
    """Totals of one evaluated profile (SI units)."""

    energy_j: float
    distance_m: float
    trip_time_s: float
    regen_j: float
    friction_brake_j: float
    traction_j: float
    auxiliary_j: float
    max_accel_mps2: float
    max_decel_mps2: float
    rms_jerk_mps3: float
    final_soc: float
    min_soc: float

    @property
    def energy_wh_per_km(self) -> float:
        return self.energy_j / 3.6 / self.distance_m if self.distance_m > 0 else math.nan

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / self.trip_time_s if self.trip_time_s > 0 else 0.0


@dataclass(frozen=True, slots=True, eq=False)
class Evaluation:
    """A profile as the evaluation model sees it.

    Node arrays (``s_m``, ``t_s``, ``speed_mps``, ``energy_j`` cumulative, ``soc``) have one more
    entry than interval arrays (``intervals``). At a stop with dwell the node appears twice (arrival
    and departure), so a distance profile reads like a time trace. For output on nodes, interval
    quantities are held from their start node (:meth:`node_values`).
    """

    s_m: FloatArray
    t_s: FloatArray
    speed_mps: FloatArray
    speed_limit_mps: FloatArray
    grade_pct: FloatArray
    jerk_mps3: FloatArray
    energy_j: FloatArray
    soc: FloatArray
    intervals: IntervalResponse
    summary: Summary
    violations: tuple[Violation, ...] = ()
    warnings: tuple[str, ...] = field(default=())

    @property
    def trace_misses(self) -> tuple[Violation, ...]:
        """The runs where the demanded torque exceeded the envelope."""
        return tuple(v for v in self.violations if v.constraint == "torque_envelope")

    @property
    def feasible(self) -> bool:
        return not self.violations

    def node_values(self, interval_values: FloatArray) -> FloatArray:
        """Interval values on nodes: node k carries interval k; the last node repeats the last."""
        x = np.asarray(interval_values, dtype=float)
        return np.concatenate([x, x[-1:]]) if x.size else np.zeros(1)


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """Inclusive index ranges of consecutive True entries."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _violations(
    name: str,
    mask: BoolArray,
    value: FloatArray,
    limit: FloatArray | float,
    unit: str,
    s_m: FloatArray,
    s_end: FloatArray,
    t_s: FloatArray,
    worst: Literal["max", "min"] = "max",
) -> list[Violation]:
    lim = np.broadcast_to(np.asarray(limit, dtype=float), mask.shape)
    out = []
    for a, b in _runs(mask):
        seg = value[a : b + 1]
        k = a + int(np.argmax(seg) if worst == "max" else np.argmin(seg))
        out.append(
            Violation(
                name, float(s_m[a]), float(s_end[b]), float(t_s[a]), b - a + 1, float(value[k]), float(lim[k]), unit
            )
        )
    return out


def _assemble(
    vehicle: Vehicle,
    r: IntervalResponse,
    s_nodes: FloatArray,
    v_nodes: FloatArray,
    limit_nodes: FloatArray,
    grade_pct_nodes: FloatArray,
    extra_violations: list[Violation],
    miss_policy: TraceMissPolicy,
    max_accel_mps2: float | None,
    max_decel_mps2: float | None,
    max_jerk_mps3: float | None,
    warnings: Sequence[str],
) -> Evaluation:
    t = np.concatenate([[0.0], np.cumsum(r.dt_s)])
    e = np.concatenate([[0.0], np.cumsum(r.energy_j)])
    soc = vehicle.battery.initial_soc - e / vehicle.battery.capacity_j
    # Jerk between consecutive intervals, over the time between their midpoints.
    dt_mid = 0.5 * (r.dt_s[1:] + r.dt_s[:-1])
    with np.errstate(divide="ignore", invalid="ignore"):
        jerk = np.where(dt_mid > 0, np.diff(r.accel_mps2) / dt_mid, 0.0)
    total_mid = float(dt_mid.sum())
    rms_jerk = math.sqrt(float(np.sum(jerk**2 * dt_mid)) / total_mid) if total_mid > 0 else 0.0
    moving = r.v_bar_mps > STANDSTILL_MPS
    p_trac = r.electric_power_w
    summary = Summary(
        energy_j=float(e[-1]),
        distance_m=float(r.ds_m.sum()),
        trip_time_s=float(t[-1]),
        regen_j=float(np.sum(np.maximum(-p_trac, 0.0) * r.dt_s)),
        friction_brake_j=float(np.sum(r.brake_force_n * r.ds_m)),
        traction_j=float(np.sum(p_trac * r.dt_s)),
        auxiliary_j=float(vehicle.battery.auxiliary_power_w * t[-1]),
        max_accel_mps2=float(max(0.0, r.accel_mps2[moving].max(initial=0.0))),
        max_decel_mps2=float(max(0.0, -r.accel_mps2[moving].min(initial=0.0))),
        rms_jerk_mps3=rms_jerk,
        final_soc=float(soc[-1]),
        min_soc=float(soc.min()),
    )
    s_a, s_b, t_a = s_nodes[:-1], s_nodes[1:], t[:-1]
    viol = list(extra_violations)
    over = v_nodes > limit_nodes + SPEED_TOL_MPS
    viol += _violations("speed_limit", over, v_nodes * 3.6, limit_nodes * 3.6, "km/h", s_nodes, s_nodes, t)
    viol += _violations("torque_envelope", r.miss, r.torque_nm, r.max_torque_nm, "N m", s_a, s_b, t_a)
    if max_accel_mps2 is not None:
        m = r.accel_mps2 > max_accel_mps2 + ACCEL_TOL_MPS2
        viol += _violations("max_accel", m, r.accel_mps2, max_accel_mps2, "m/s^2", s_a, s_b, t_a)
    if max_decel_mps2 is not None:
        m = -r.accel_mps2 > max_decel_mps2 + ACCEL_TOL_MPS2
        viol += _violations("max_decel", m, -r.accel_mps2, max_decel_mps2, "m/s^2", s_a, s_b, t_a)
    if max_jerk_mps3 is not None and jerk.size:
        m = np.abs(jerk) > max_jerk_mps3 + ACCEL_TOL_MPS2
        viol += _violations("max_jerk", m, np.abs(jerk), max_jerk_mps3, "m/s^3", s_b[:-1], s_b[:-1], t[1:-1])
    low = soc < 0
    viol += _violations("soc", low, soc, 0.0, "(fraction)", s_nodes, s_nodes, t, worst="min")
    if miss_policy == "raise" and r.miss.any():
        first = next(v for v in viol if v.constraint == "torque_envelope")
        raise TraceMissError(
            "the trace demands more torque than the powertrain can give: " + first.describe(),
            ("route",),
            s_m=first.start_s_m,
            needed=first.value,
            limit=first.limit,
        )
    return Evaluation(
        s_m=s_nodes,
        t_s=t,
        speed_mps=v_nodes,
        speed_limit_mps=limit_nodes,
        grade_pct=grade_pct_nodes,
        jerk_mps3=jerk,
        energy_j=e,
        soc=soc,
        intervals=r,
        summary=summary,
        violations=tuple(viol),
        warnings=tuple(warnings),
    )


def _check_policy(policy: str) -> None:
    if policy not in ("flag", "raise"):
        raise ProblemError(f"must be 'flag' or 'raise'; got {policy!r}", ("trace_miss_policy",))


def evaluate(
    vehicle: Vehicle,
    route: Route,
    s_m: Sequence[float] | FloatArray,
    speed_mps: Sequence[float] | FloatArray,
    *,
    initial_speed_mps: float | None = None,
    final_speed_mps: float | None = None,
    max_accel_mps2: float | None = None,
    max_decel_mps2: float | None = None,
    max_jerk_mps3: float | None = None,
    trace_miss_policy: TraceMissPolicy = "flag",
) -> Evaluation:
    """Evaluate a distance profile: speeds ``speed_mps`` (m/s) at positions ``s_m`` (m) on ``route``.

    ``s_m`` must start at 0, end at the route length and increase strictly; every stop of the route
    must be one of its nodes (the speed there must be 0; a stop between nodes is an error). The
    profile is checked against the route's limits, the boundary speeds (the route's, or the
    ones given), the stops, the given comfort limits and the torque envelope; what fails is in
    ``violations``.
    """
    _check_policy(trace_miss_policy)
    s = np.asarray(s_m, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if s.ndim != 1 or s.size < 2 or v.shape != s.shape:
        raise ProblemError("needs at least 2 points and one speed per position", ("profile", "s_m"))
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(v))):
        raise ProblemError("positions and speeds must be finite", ("profile",))
    if np.any(v < 0):
        i = int(np.argmax(v < 0))
        raise ProblemError(f"speeds must be >= 0; point {i} is {v[i] * 3.6:g} km/h", ("profile", "speed_kmh"))
    if np.any(np.diff(s) <= 0):
        i = int(np.argmax(np.diff(s) <= 0)) + 1
        raise ProblemError(f"must increase strictly; point {i} ({s[i]:g} m) follows {s[i - 1]:g} m", ("profile", "s_m"))
    length = route.length_m
    if abs(s[0]) > 1e-6 or abs(s[-1] - length) > 1e-6 * max(1.0, length):
        raise ProblemError(
            f"must run from 0 to the route length {length:g} m; got {s[0]:g} to {s[-1]:g} m", ("profile", "s_m")
        )
    stuck = (v[:-1] + v[1:]) <= 0
    if np.any(stuck):
        i = int(np.argmax(stuck))
        raise ProblemError(
            f"speed is 0 at both ends of the interval {s[i]:g}..{s[i + 1]:g} m: the vehicle cannot cover "
            "distance standing still",
            ("profile", "speed_kmh"),
        )
    # Stops: each must be a node; its dwell becomes a standing interval after that node.
    stop_idx: list[tuple[int, float]] = []
    extra: list[Violation] = []
    stop_s = np.array([st.s_m for st in route.stops])
    nearest = np.clip(np.searchsorted(s, stop_s), 1, s.size - 1) if stop_s.size else np.zeros(0, dtype=np.int64)
    nearest = np.where(np.abs(s[nearest - 1] - stop_s) < np.abs(s[nearest] - stop_s), nearest - 1, nearest)
    for j, st in enumerate(route.stops):
        k = int(nearest[j])
        if abs(s[k] - st.s_m) > 1e-6:
            raise ProblemError(
                f"the route has a stop at {st.s_m:g} m, which is not a node of the profile (nearest {s[k]:g} m)",
                ("profile", "s_m"),
                stop_index=j,
            )
        if v[k] > SPEED_TOL_MPS:
            extra.append(Violation("stop", st.s_m, st.s_m, math.nan, 1, v[k] * 3.6, 0.0, "km/h"))
        stop_idx.append((k, st.dwell_s))
    v0 = route.initial_speed_mps if initial_speed_mps is None else initial_speed_mps
    vf = route.final_speed_mps if final_speed_mps is None else final_speed_mps
    if abs(v[0] - v0) > SPEED_TOL_MPS:
        extra.append(Violation("initial_speed", 0.0, 0.0, 0.0, 1, v[0] * 3.6, v0 * 3.6, "km/h"))
    if abs(v[-1] - vf) > SPEED_TOL_MPS:
        extra.append(Violation("final_speed", length, length, math.nan, 1, v[-1] * 3.6, vf * 3.6, "km/h"))

    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    ds = np.diff(s)
    dt = 2 * ds / (v[:-1] + v[1:])
    # Insert the standing intervals at stops with dwell (node k repeated).
    ins = sorted((k, d) for k, d in stop_idx if d > 0)
    if ins:
        pos = np.array([k for k, _ in ins])
        dwell = np.array([d for _, d in ins])
        v_a = np.insert(v[:-1], pos, 0.0)
        v_b = np.insert(v[1:], pos, 0.0)
        dt = np.insert(dt, pos, dwell)
        ds = np.insert(ds, pos, 0.0)
        sin_g = np.insert(sin_g, pos, 0.0)
        cos_g = np.insert(cos_g, pos, 1.0)
        s_nodes = np.insert(s, pos, s[pos])
        v_nodes = np.insert(v, pos, 0.0)
    else:
        v_a, v_b, s_nodes, v_nodes = v[:-1], v[1:], s, v
    r = interval_response(vehicle, v_a, v_b, dt, ds, sin_g, cos_g)
    seg = route.segment_at(s_nodes)
    limits = route.effective_speed_limit_mps
    # At a boundary both limits apply: the node also belongs to the segment before it.
    at_break = (route.breaks_m[seg] == s_nodes) & (seg > 0)
    limit_nodes = np.where(at_break, np.minimum(limits[seg], limits[np.maximum(seg - 1, 0)]), limits[seg])
    grade_nodes = 100 * np.tan(route.grade_rad[seg])
    return _assemble(
        vehicle,
        r,
        s_nodes,
        v_nodes,
        limit_nodes,
        grade_nodes,
        extra,
        trace_miss_policy,
        max_accel_mps2,
        max_decel_mps2,
        max_jerk_mps3,
        route.warnings,
    )


def evaluate_trace(
    vehicle: Vehicle,
    time_s: Sequence[float] | FloatArray,
    speed_mps: Sequence[float] | FloatArray,
    *,
    route: Route | None = None,
    max_accel_mps2: float | None = None,
    max_decel_mps2: float | None = None,
    max_jerk_mps3: float | None = None,
    trace_miss_policy: TraceMissPolicy = "flag",
) -> Evaluation:
    """Evaluate a time trace: speeds ``speed_mps`` (m/s) at times ``time_s`` (s).

    Grade (and speed limits, for the checks) come from ``route`` when given, at the distance
    driven; otherwise the road is flat and unlimited. A demand beyond the torque envelope is a
    trace miss, flagged in ``violations`` or raised as :class:`TraceMissError`.
    """
    _check_policy(trace_miss_policy)
    from solvers.cycles import DriveCycle  # validation of the trace lives there

    cyc = DriveCycle("trace", np.asarray(time_s, dtype=float), np.asarray(speed_mps, dtype=float))
    t, v = cyc.time_s, cyc.speed_mps
    s = cyc.distance_m
    dt = np.diff(t)
    ds = np.diff(s)
    warnings: list[str] = []
    if route is not None:
        if s[-1] > route.length_m * (1 + 1e-6) + 1e-6:
            warnings.append(
                f"the trace drives {s[-1]:.1f} m, beyond the route's {route.length_m:.1f} m; the last "
                "segment's attributes are used past the end"
            )
        s_clip = np.minimum(s, route.length_m)
        sin_g, cos_g = route.mean_sin_cos(s_clip[:-1], s_clip[1:])
        seg = route.segment_at(s_clip)
        limit_nodes = route.effective_speed_limit_mps[seg]
        grade_nodes = 100 * np.tan(route.grade_rad[seg])
        warnings += route.warnings
    else:
        sin_g, cos_g = np.zeros(dt.size), np.ones(dt.size)
        limit_nodes = np.full(s.size, np.inf)
        grade_nodes = np.zeros(s.size)
    r = interval_response(vehicle, v[:-1], v[1:], dt, ds, sin_g, cos_g)
    return _assemble(
        vehicle,
        r,
        s,
        v,
        limit_nodes,
        grade_nodes,
        [],
        trace_miss_policy,
        max_accel_mps2,
        max_decel_mps2,
        max_jerk_mps3,
        warnings,
    )
