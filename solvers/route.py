"""Route model: piecewise-constant road attributes along distance, stops, and a distance grid.

A :class:`Route` is the continuous description (segment boundaries with a speed limit, grade,
curvature and optional track half-width each; stops with dwell times; boundary speeds). Planners
and the evaluation model read it through :meth:`Route.discretise`, which lays a grid of any step
whose nodes include every segment boundary and every stop, so limits and stops fall on nodes.

SI throughout: m, m/s, rad, 1/m, s, in arguments, results and error locations (``grade_rad``,
``speed_limit_mps``); message text adds km/h and % where that helps the reader.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.signals import Signal, check_signals

__all__ = [
    "MAX_GRADE_RAD",
    "MAX_SPEED_LIMIT_MPS",
    "Route",
    "RouteGrid",
    "Segment",
    "Signal",
    "Stop",
    "SubTrip",
]

FloatArray = npt.NDArray[np.float64]
_T = TypeVar("_T")
_MAX_DERIVED = 32  # values kept by Route.derived (a few per vehicle and preferences)

# Steepest public roads are about 35 %; sustained grades on highways stay under 10 %. A grade
# beyond 30 % (tan) is almost always a unit mix-up (degrees, or a fraction given as percent).
_MAX_GRADE_PERCENT = 30.0
MAX_GRADE_RAD = math.atan(_MAX_GRADE_PERCENT / 100)
MAX_SPEED_LIMIT_MPS = 300 / 3.6
KMH_PER_MPS = 3.6  # for the reader of messages only
_POS_TOL_M = 1e-6  # positions closer than this are the same point


def _mps(v: float) -> str:
    """A speed for a message: m/s, and km/h beside it."""
    return f"{v:.2f} m/s ({v * KMH_PER_MPS:.2f} km/h)"


@dataclass(frozen=True, slots=True)
class Segment:
    """A stretch of road with constant attributes. Length in m, limit in m/s, grade in rad
    (a grade of p % is ``atan(p / 100)``), curvature in 1/m (signed), half-width in m or None."""

    length_m: float
    speed_limit_mps: float
    grade_rad: float = 0.0
    curvature_1pm: float = 0.0
    half_width_m: float | None = None


@dataclass(frozen=True, slots=True)
class Stop:
    """A point where the vehicle must stand still (a stop sign, a red light, a station), at
    ``s_m`` (m from the start), for ``dwell_s`` seconds."""

    s_m: float
    dwell_s: float = 0.0


@dataclass(frozen=True, slots=True)
class SubTrip:
    """One piece between breakpoints (limit changes, stops), with its boundary speeds (m/s) from
    the final-speed rule of Wulf Ribelles et al., eq. (20)."""

    start_m: float
    end_m: float
    speed_limit_mps: float
    initial_speed_mps: float
    final_speed_mps: float
    ends_at_stop: bool
    dwell_s: float

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m


@dataclass(frozen=True, slots=True, eq=False)
class RouteGrid:
    """A route laid on distance nodes ``s_m[0..N]``.

    Interval arrays (length N) hold what is constant on ``[s_k, s_{k+1}]``: the mean ``sin`` and
    ``cos`` of the grade (exact for piecewise-constant grade), the speed limit, curvature and
    half-width (NaN where none). Node arrays (length N+1): ``max_speed_mps`` (the lower of the
    adjacent limits, 0 at stops, the boundary speeds at both ends when they are fixed), and
    ``dwell_s`` (standing time at that node, 0 where there is no stop). ``signal_nodes``: the node of
    each traffic signal (the route's order).
    """

    s_m: FloatArray
    sin_grade: FloatArray
    cos_grade: FloatArray
    speed_limit_mps: FloatArray
    curvature_1pm: FloatArray
    half_width_m: FloatArray
    max_speed_mps: FloatArray
    dwell_s: FloatArray
    stop_nodes: npt.NDArray[np.int64]
    segment_index: npt.NDArray[np.int64]
    signal_nodes: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def ds_m(self) -> FloatArray:
        """Interval lengths (m)."""
        return np.diff(self.s_m)

    @property
    def grade_rad(self) -> FloatArray:
        """Mean grade of each interval (rad): the angle of the mean rise over the mean run."""
        return np.asarray(np.arctan2(self.sin_grade, self.cos_grade), dtype=float)


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """A road from ``s = 0`` to ``length_m``.

    ``breaks_m`` (K+1 values, from 0 to the length) bound K segments with the per-segment arrays.
    Build with :meth:`from_segments`, :meth:`from_elevation` or ``solvers.cycles.route_from_cycle``.
    ``max_lateral_accel_mps2`` caps each segment's limit at ``sqrt(a_y,max / |kappa|)`` (Rocha et
    al., eq. 10). ``signals`` (:class:`~solvers.signals.Signal`, in route order) are nodes of
    every grid; a plan crosses each only on green.
    """

    breaks_m: FloatArray
    speed_limit_mps: FloatArray
    grade_rad: FloatArray
    curvature_1pm: FloatArray
    half_width_m: FloatArray
    stops: tuple[Stop, ...] = ()
    initial_speed_mps: float = 0.0
    final_speed_mps: float = 0.0
    max_lateral_accel_mps2: float | None = None
    name: str = "route"
    warnings: tuple[str, ...] = ()
    signals: tuple[Signal, ...] = ()
    _elevation_m: FloatArray = field(init=False, repr=False)
    _horizontal_m: FloatArray = field(init=False, repr=False)
    _subtrips: tuple[SubTrip, ...] | None = field(init=False, repr=False, default=None)
    _initial_dwell_s: float = field(init=False, repr=False, default=0.0)
    # Route.derived's values; a shallow copy (each request's copy of a shipped cycle route) shares them.
    _derived: dict[Hashable, Any] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        b = np.asarray(self.breaks_m, dtype=float)
        k = b.size - 1
        if k < 1 or b[0] != 0 or np.any(np.diff(b) <= 0) or not np.all(np.isfinite(b)):
            raise ProblemError("segments must have positive, finite lengths", ("segments",))
        for name in ("speed_limit_mps", "grade_rad", "curvature_1pm", "half_width_m"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (k,):
                raise ProblemError(f"{name} needs one value per segment ({k}); got shape {arr.shape}", ("segments",))
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "breaks_m", b)
        for i, v in enumerate(self.speed_limit_mps):
            if not (math.isfinite(v) and 0 < v <= MAX_SPEED_LIMIT_MPS):
                raise ProblemError(
                    f"must be in (0, {MAX_SPEED_LIMIT_MPS:.2f}] m/s (300 km/h); got {v:g} m/s "
                    f"({v * KMH_PER_MPS:g} km/h)",
                    ("segments", i, "speed_limit_mps"),
                )
        for i, g in enumerate(self.grade_rad):
            if not (math.isfinite(g) and abs(g) <= MAX_GRADE_RAD):
                pct = f" ({100 * math.tan(g):.4g} %)" if math.isfinite(g) and abs(g) < math.pi / 2 else ""
                raise ProblemError(
                    f"must be within ±{MAX_GRADE_RAD:.4f} rad (a {_MAX_GRADE_PERCENT:g} % grade); got {g:.4g} rad{pct} "
                    "(a grade in degrees, or a percentage taken for a fraction, looks like this)",
                    ("segments", i, "grade_rad"),
                )
        for i, c in enumerate(self.curvature_1pm):
            if not (math.isfinite(c) and abs(c) <= 1.0):
                raise ProblemError(
                    f"must be within ±1 1/m (a radius of at least 1 m); got {c!r}", ("segments", i, "curvature_1pm")
                )
        for i, w in enumerate(self.half_width_m):
            if not (math.isnan(w) or (math.isfinite(w) and w > 0)):
                raise ProblemError(f"must be > 0 m; got {w!r}", ("segments", i, "half_width_m"))
        length = float(b[-1])
        for name, v in (("initial_speed_mps", self.initial_speed_mps), ("final_speed_mps", self.final_speed_mps)):
            if not (math.isfinite(v) and v >= 0):
                raise ProblemError(f"must be >= 0 m/s; got {v:g}", (name,))
        if self.max_lateral_accel_mps2 is not None and not (
            math.isfinite(self.max_lateral_accel_mps2) and self.max_lateral_accel_mps2 > 0
        ):
            raise ProblemError(
                f"must be > 0 m/s^2; got {self.max_lateral_accel_mps2!r}", ("route", "max_lateral_accel_mps2")
            )
        limits = self.effective_speed_limit_mps
        if self.initial_speed_mps > limits[0] + 1e-9:
            raise ProblemError(
                f"{_mps(self.initial_speed_mps)} exceeds the first segment's limit {_mps(limits[0])}",
                ("initial_speed_mps",),
            )
        if self.final_speed_mps > limits[-1] + 1e-9:
            raise ProblemError(
                f"{_mps(self.final_speed_mps)} exceeds the last segment's limit {_mps(limits[-1])}",
                ("final_speed_mps",),
            )
        stops = sorted(self.stops, key=lambda st: st.s_m)
        for i, st in enumerate(stops):
            if not (math.isfinite(st.s_m) and -_POS_TOL_M <= st.s_m <= length + _POS_TOL_M):
                raise ProblemError(f"must lie on the route, 0 to {length:g} m; got {st.s_m!r} m", ("stops", i, "s_m"))
            if not (math.isfinite(st.dwell_s) and st.dwell_s >= 0):
                raise ProblemError(f"must be >= 0 s; got {st.dwell_s!r}", ("stops", i, "dwell_s"))
            if i and st.s_m - stops[i - 1].s_m < _POS_TOL_M:
                raise ProblemError(
                    f"two stops at the same place ({st.s_m:g} m); give one stop with the summed dwell",
                    ("stops", i, "s_m"),
                )
        if stops and stops[0].s_m <= _POS_TOL_M and self.initial_speed_mps > 0:
            raise ProblemError("a stop at s_m = 0 needs initial_speed_mps = 0", ("initial_speed_mps",))
        if stops and stops[-1].s_m >= length - _POS_TOL_M and self.final_speed_mps > 0:
            raise ProblemError("a stop at the route end needs final_speed_mps = 0", ("final_speed_mps",))
        clamped = tuple(Stop(min(max(st.s_m, 0.0), length), st.dwell_s) for st in stops)
        object.__setattr__(self, "stops", clamped)
        object.__setattr__(self, "_initial_dwell_s", sum(st.dwell_s for st in clamped if st.s_m <= _POS_TOL_M))
        object.__setattr__(self, "signals", check_signals(tuple(self.signals), length, [st.s_m for st in clamped]))
        elevation = np.concatenate([[0.0], np.cumsum(np.diff(b) * np.sin(self.grade_rad))])
        object.__setattr__(self, "_elevation_m", elevation)
        horizontal = np.concatenate([[0.0], np.cumsum(np.diff(b) * np.cos(self.grade_rad))])
        object.__setattr__(self, "_horizontal_m", horizontal)

    # --- builders --------------------------------------------------------------------------

    @classmethod
    def from_segments(
        cls,
        segments: Sequence[Segment],
        stops: Sequence[Stop] = (),
        *,
        initial_speed_mps: float = 0.0,
        final_speed_mps: float = 0.0,
        max_lateral_accel_mps2: float | None = None,
        name: str = "route",
        warnings: Sequence[str] = (),
        signals: Sequence[Signal] = (),
    ) -> Route:
        """A route from consecutive segments (see :class:`Segment`); ``warnings`` travel with it to every
        evaluation on it."""
        if not segments:
            raise ProblemError("needs at least one segment", ("segments",))
        for i, seg in enumerate(segments):
            if not (math.isfinite(seg.length_m) and seg.length_m > 0):
                raise ProblemError(f"must be > 0 m; got {seg.length_m!r}", ("segments", i, "length_m"))
        breaks = np.concatenate([[0.0], np.cumsum([s.length_m for s in segments])])
        return cls(
            breaks_m=breaks,
            speed_limit_mps=np.array([s.speed_limit_mps for s in segments], dtype=float),
            grade_rad=np.array([s.grade_rad for s in segments], dtype=float),
            curvature_1pm=np.array([s.curvature_1pm for s in segments], dtype=float),
            half_width_m=np.array([np.nan if s.half_width_m is None else s.half_width_m for s in segments]),
            stops=tuple(stops),
            initial_speed_mps=initial_speed_mps,
            final_speed_mps=final_speed_mps,
            max_lateral_accel_mps2=max_lateral_accel_mps2,
            name=name,
            warnings=tuple(warnings),
            signals=tuple(signals),
        )

    @classmethod
    def from_elevation(
        cls,
        s_m: Sequence[float] | FloatArray,
        elevation_m: Sequence[float] | FloatArray,
        speed_limit_mps: float | Sequence[float] | FloatArray,
        stops: Sequence[Stop] = (),
        *,
        initial_speed_mps: float = 0.0,
        final_speed_mps: float = 0.0,
        name: str = "route",
        warnings: Sequence[str] = (),
    ) -> Route:
        """A route through points ``(s_m, elevation_m)`` (distance along the road, m; height, m).

        The grade between two points is ``asin(dz / ds)`` (``s`` is measured along the road).
        ``speed_limit_mps`` is one value or one per piece between points.
        """
        s = np.asarray(s_m, dtype=float)
        z = np.asarray(elevation_m, dtype=float)
        if s.ndim != 1 or s.size < 2 or z.shape != s.shape:
            raise ProblemError("needs at least 2 points, with one elevation per distance", ("points",))
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(z))):
            raise ProblemError("distances and elevations must be finite numbers", ("points",))
        if np.any(np.diff(s) <= 0):
            i = int(np.argmax(np.diff(s) <= 0)) + 1
            raise ProblemError(
                f"distances must increase strictly; point {i} ({s[i]:g} m) follows {s[i - 1]:g} m",
                ("points", i, "s_m"),
            )
        ds, dz = np.diff(s), np.diff(z)
        ratio = dz / ds
        steep = np.abs(ratio) >= 1.0
        with np.errstate(invalid="ignore"):
            pct = np.where(steep, np.inf, 100 * np.tan(np.arcsin(np.clip(ratio, -1, 1))))
        bad = np.abs(pct) > _MAX_GRADE_PERCENT
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ProblemError(
                f"the elevation change {dz[i]:.4g} m over {ds[i]:.4g} m implies a grade of {pct[i]:.4g} %, "
                f"beyond ±{_MAX_GRADE_PERCENT:g} %; elevation_m is expected in metres and s_m in metres along "
                "the road (feet, or kilometres for distance, look like this)",
                ("points", i + 1, "elevation_m"),
            )
        limits = np.broadcast_to(np.asarray(speed_limit_mps, dtype=float), ds.shape)
        return cls(
            breaks_m=s - s[0],
            speed_limit_mps=np.array(limits, dtype=float),
            grade_rad=np.arcsin(ratio),
            curvature_1pm=np.zeros(ds.size),
            half_width_m=np.full(ds.size, np.nan),
            stops=tuple(Stop(st.s_m - float(s[0]), st.dwell_s) for st in stops),
            initial_speed_mps=initial_speed_mps,
            final_speed_mps=final_speed_mps,
            name=name,
            warnings=tuple(warnings),
        )

    # --- queries ---------------------------------------------------------------------------

    @property
    def length_m(self) -> float:
        """Route length (m)."""
        return float(self.breaks_m[-1])

    @property
    def effective_speed_limit_mps(self) -> FloatArray:
        """Per-segment limit after the lateral-acceleration cap (m/s)."""
        lim = self.speed_limit_mps
        if self.max_lateral_accel_mps2 is None:
            return lim
        kappa = np.abs(self.curvature_1pm)
        with np.errstate(divide="ignore"):
            cap = np.where(kappa > 0, np.sqrt(self.max_lateral_accel_mps2 / np.maximum(kappa, 1e-300)), np.inf)
        return np.asarray(np.minimum(lim, cap), dtype=float)

    def elevation_m(self, s_m: FloatArray | float) -> FloatArray:
        """Height above the start (m) at distance ``s_m``; linear between segment boundaries."""
        return np.asarray(np.interp(s_m, self.breaks_m, self._elevation_m), dtype=float)

    def horizontal_m(self, s_m: FloatArray | float) -> FloatArray:
        """Horizontal distance covered (m) at road distance ``s_m``."""
        return np.asarray(np.interp(s_m, self.breaks_m, self._horizontal_m), dtype=float)

    def segment_at(self, s_m: FloatArray | float) -> npt.NDArray[np.int64]:
        """Index of the segment holding ``s_m`` (the later one at a boundary)."""
        idx = np.searchsorted(self.breaks_m, s_m, side="right") - 1
        # np.minimum/np.maximum: np.clip's integers at a third of its overhead (a call per evaluated trace).
        return np.asarray(np.minimum(np.maximum(idx, 0), self.breaks_m.size - 2), dtype=np.int64)

    def mean_sin_cos(self, s_a: FloatArray, s_b: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean ``sin`` and ``cos`` of the grade over ``[s_a, s_b]`` (exact: elevation over length)."""
        s_a = np.asarray(s_a, dtype=float)
        s_b = np.asarray(s_b, dtype=float)
        if not self.grade_rad.any():  # flat road (every standard cycle): nothing to integrate
            return np.zeros(s_a.shape), np.ones(s_a.shape)
        ds = s_b - s_a
        safe = np.where(ds > 0, ds, 1.0)
        seg = self.segment_at(s_a)
        sin_mean = np.where(ds > 0, (self.elevation_m(s_b) - self.elevation_m(s_a)) / safe, np.sin(self.grade_rad[seg]))
        cos_mean = np.where(
            ds > 0, (self.horizontal_m(s_b) - self.horizontal_m(s_a)) / safe, np.cos(self.grade_rad[seg])
        )
        return np.asarray(sin_mean, dtype=float), np.asarray(cos_mean, dtype=float)

    def discretise(self, ds_m: float) -> RouteGrid:
        """Lay a grid of step at most ``ds_m`` (m) on the route.

        Every segment boundary, stop and signal is a node; each piece between them is split evenly.
        """
        if not (math.isfinite(ds_m) and ds_m > 0):
            raise ProblemError(f"must be > 0 m; got {ds_m!r}", ("ds_m",))
        fixed = np.unique(np.concatenate([self.breaks_m, [st.s_m for st in self.stops],
                                          [sg.s_m for sg in self.signals]]))
        # Merge points closer than the tolerance (a stop right at a boundary).
        keep = np.concatenate([[True], np.diff(fixed) > _POS_TOL_M])
        fixed = fixed[keep]
        fixed[-1] = self.length_m
        pieces = np.diff(fixed)
        counts = np.maximum(1, np.ceil(pieces / ds_m - 1e-9)).astype(np.int64)
        if int(counts.sum()) > 20_000_000:
            raise ProblemError(
                f"a step of {ds_m:g} m on a {self.length_m:g} m route gives {int(counts.sum())} intervals; "
                "the limit is 20 000 000",
                ("ds_m",),
            )
        offsets = np.concatenate([[0], np.cumsum(counts)])
        piece_of = np.repeat(np.arange(pieces.size), counts)
        local = np.arange(int(counts.sum())) - offsets[piece_of]
        s = np.empty(int(counts.sum()) + 1)
        s[:-1] = fixed[piece_of] + pieces[piece_of] * local / counts[piece_of]
        s[-1] = self.length_m
        s[offsets[:-1]] = fixed[:-1]  # exact at fixed nodes
        sin_g, cos_g = self.mean_sin_cos(s[:-1], s[1:])
        seg = self.segment_at(0.5 * (s[:-1] + s[1:]))
        lim = self.effective_speed_limit_mps[seg]
        node_max = np.empty(s.size)
        node_max[1:-1] = np.minimum(lim[:-1], lim[1:])
        node_max[0] = self.initial_speed_mps
        node_max[-1] = self.final_speed_mps
        dwell = np.zeros(s.size)
        stop_nodes = np.searchsorted(s, [st.s_m - _POS_TOL_M for st in self.stops])
        stop_nodes = np.asarray(stop_nodes, dtype=np.int64)
        for node, st in zip(stop_nodes, self.stops, strict=True):
            node_max[node] = 0.0
            dwell[node] += st.dwell_s
        return RouteGrid(
            s_m=s,
            sin_grade=sin_g,
            cos_grade=cos_g,
            speed_limit_mps=lim,
            curvature_1pm=self.curvature_1pm[seg],
            half_width_m=self.half_width_m[seg],
            max_speed_mps=node_max,
            dwell_s=dwell,
            stop_nodes=stop_nodes,
            segment_index=seg,
            signal_nodes=np.asarray(np.searchsorted(s, [sg.s_m - _POS_TOL_M for sg in self.signals]), dtype=np.int64),
        )

    def speed_limit_at(self, s_m: FloatArray | float) -> FloatArray:
        """Effective speed limit (m/s) at ``s_m`` (the later segment's at a boundary)."""
        return np.asarray(self.effective_speed_limit_mps[self.segment_at(s_m)], dtype=float)

    def subtrips(self) -> list[SubTrip]:
        """Pieces between breakpoints (limit changes and stops) with their boundary speeds.

        Final speed of piece i (Wulf Ribelles et al., eq. 20): 0 at a stop; else its own limit when
        the next limit is not lower; else the next (lower) limit. The last piece ends at the route's
        final speed; each piece starts at the previous one's final speed.
        """
        if self._subtrips is not None:  # the route is frozen: compute once
            return list(self._subtrips)
        lim = self.effective_speed_limit_mps
        # Adjacent segments with equal limits are one sub-trip.
        change = np.concatenate([[True], lim[1:] != lim[:-1], [True]])
        points = set(self.breaks_m[change].tolist())
        stop_at = {st.s_m: st.dwell_s for st in self.stops}
        points |= set(stop_at)
        b = np.array(sorted(points))
        b = b[np.concatenate([[True], np.diff(b) > _POS_TOL_M])]
        b[-1] = self.length_m
        mid = 0.5 * (b[:-1] + b[1:])
        vmax = lim[self.segment_at(mid)]
        out: list[SubTrip] = []
        v_start = self.initial_speed_mps
        stop_s = np.array(sorted(stop_at)) if stop_at else np.zeros(0)
        stop_dwell = np.array([stop_at[x] for x in sorted(stop_at)]) if stop_at else np.zeros(0)
        near = np.clip(np.searchsorted(stop_s, b - _POS_TOL_M), 0, max(stop_s.size - 1, 0))
        is_stop = (np.abs(stop_s[near] - b) <= _POS_TOL_M) if stop_s.size else np.zeros(b.size, dtype=bool)
        # The loop on Python lists (the same floats; NumPy scalars cost ~1 us an access: a WLTC's 77
        # sub-trips took 0.36 ms, most of it indexing).
        b_l, vmax_l, stop_l = b.tolist(), vmax.tolist(), is_stop.tolist()
        dwell_l = stop_dwell[near].tolist() if stop_s.size else [0.0] * b.size
        last = b.size - 2
        for i in range(b.size - 1):
            at_stop = stop_l[i + 1]
            if i == last:
                v_end = 0.0 if at_stop else self.final_speed_mps
            elif at_stop:
                v_end = 0.0
            elif vmax_l[i] <= vmax_l[i + 1]:
                v_end = vmax_l[i]
            else:
                v_end = vmax_l[i + 1]
            out.append(SubTrip(b_l[i], b_l[i + 1], vmax_l[i], v_start, v_end, at_stop,
                               dwell_l[i + 1] if at_stop else 0.0))
            v_start = v_end
        object.__setattr__(self, "_subtrips", tuple(out))
        return out

    @property
    def initial_dwell_s(self) -> float:
        """Standing time at the start (a stop at s = 0), s."""
        return self._initial_dwell_s

    def derived(self, key: Hashable, make: Callable[[], _T], keep: Callable[[_T], bool] | None = None) -> _T:
        """``make()``, kept on the route under ``key`` (hashable) unless ``keep(value)`` is False: for a
        value that depends on the route and what the key names alone, and that nobody changes
        (immutable objects, no arrays). A shallow copy of the route shares them (every request's
        copy of a shipped cycle route: a planner's per-request set-up is made once per process).
        An error is not kept."""
        memo = self._derived
        try:
            return memo[key]  # type: ignore[no-any-return]
        except KeyError:
            pass
        value = make()
        if keep is not None and not keep(value):
            return value
        if len(memo) >= _MAX_DERIVED:
            memo.clear()
        memo[key] = value
        return value
