"""The planning problem as data: what a planner is asked, validated once, never changed by it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from solvers.cycles import DriveCycle, load_cycle, route_from_cycle
from solvers.errors import ProblemError
from solvers.route import Route
from solvers.signals import check_margin
from solvers.vehicle import Vehicle

FloatArray = npt.NDArray[np.float64]

__all__ = ["MAX_EXTRA_TIME", "TIME_PREFERENCES", "PlanningProblem", "Preferences"]

TIME_PREFERENCES = ("time_weight_w", "target_trip_time_s", "max_trip_time_s", "extra_time")
"""The preferences that each set the trip time: at most one per problem."""
MAX_EXTRA_TIME = 10.0
"""Largest ``extra_time`` (a fraction: ten times the baseline's trip time on top of it)."""


# Reference tuples converted to arrays, by tuple object: a shipped cycle's tuples are one object
# shared by every request on it (app.convert.route.shipped_cycle_reference), converted once
# (~0.07 ms for a WLTC's two). Short tuples only, a few of them: a user's trace is converted per problem.
_ARRAYS_OF_TUPLES: dict[int, tuple[tuple[float, ...], FloatArray]] = {}
_ARRAYS_OF_TUPLES_MAX = 8
_ARRAYS_OF_TUPLES_MAX_LEN = 20_000


def _tuple_array(values: tuple[float, ...]) -> FloatArray:
    """``values`` as a new float array, or the array already made from this very tuple object (the
    caller hands out copies only)."""
    hit = _ARRAYS_OF_TUPLES.get(id(values))
    if hit is not None and hit[0] is values:  # the entry keeps its tuple alive: the id is not reused
        return hit[1]
    arr = np.fromiter(values, dtype=float, count=len(values))  # fromiter: ~2x np.asarray on a tuple
    if len(values) <= _ARRAYS_OF_TUPLES_MAX_LEN:
        if len(_ARRAYS_OF_TUPLES) >= _ARRAYS_OF_TUPLES_MAX:
            _ARRAYS_OF_TUPLES.clear()
        _ARRAYS_OF_TUPLES[id(values)] = (values, arr)
    return arr


def _opt_positive(value: float | None, name: str, unit: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ProblemError(f"must be > 0 {unit}; got {value!r}", ("preferences", name))


@dataclass(frozen=True, slots=True)
class Preferences:
    """The driver's or operator's wishes (SI units).

    Trip time is set by at most one of ``time_weight_w`` (beta: J of energy worth one second),
    ``target_trip_time_s`` (beta tuned to meet it within 0.2 %), ``max_trip_time_s`` or
    ``extra_time`` (a fraction: the baseline's trip time times ``1 + extra_time``, met within 0.2 %).
    ``speed_reduction`` (tau): cruise at ``(1 - tau)`` times the limit. Comfort limits in m/s^2 and
    m/s^3. ``signal_margin_s``: a plan crosses a traffic signal only inside a green window shrunk by
    this (s) at both ends. (Prices are not the planners' business: the service prices energy in its report.)
    """

    time_weight_w: float | None = None
    target_trip_time_s: float | None = None
    max_trip_time_s: float | None = None
    extra_time: float | None = None
    speed_reduction: float = 0.0
    max_accel_mps2: float = 1.5
    max_decel_mps2: float = 2.5
    max_jerk_mps3: float | None = None
    jerk_weight: float = 0.0
    signal_margin_s: float = 1.0

    def __post_init__(self) -> None:
        set_ = [n for n in TIME_PREFERENCES if getattr(self, n) is not None]
        if len(set_) > 1:
            raise ProblemError(
                f"give at most one of {', '.join(TIME_PREFERENCES)}; got {' and '.join(set_)}", ("preferences",)
            )
        if self.time_weight_w is not None and not (math.isfinite(self.time_weight_w) and self.time_weight_w >= 0):
            raise ProblemError(f"must be >= 0 W; got {self.time_weight_w!r}", ("preferences", "time_weight_w"))
        _opt_positive(self.target_trip_time_s, "target_trip_time_s", "s")
        _opt_positive(self.max_trip_time_s, "max_trip_time_s", "s")
        extra = self.extra_time
        if extra is not None and not (math.isfinite(extra) and 0 <= extra <= MAX_EXTRA_TIME):
            raise ProblemError(f"must be a fraction in [0, {MAX_EXTRA_TIME:g}]; got {self.extra_time!r}",
                               ("preferences", "extra_time"))
        if not (math.isfinite(self.speed_reduction) and 0 <= self.speed_reduction < 1):
            raise ProblemError(
                f"must be a fraction in [0, 1); got {self.speed_reduction!r}", ("preferences", "speed_reduction")
            )
        for name in ("max_accel_mps2", "max_decel_mps2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= 10):
                raise ProblemError(f"must be in (0, 10] m/s^2; got {v!r}", ("preferences", name))
        _opt_positive(self.max_jerk_mps3, "max_jerk_mps3", "m/s^3")
        if not (math.isfinite(self.jerk_weight) and self.jerk_weight >= 0):
            raise ProblemError(f"must be >= 0; got {self.jerk_weight!r}", ("preferences", "jerk_weight"))
        if not (math.isfinite(self.signal_margin_s) and 0 <= self.signal_margin_s <= 60):
            raise ProblemError(
                f"must be in [0, 60] s; got {self.signal_margin_s!r}", ("preferences", "signal_margin_s")
            )


@dataclass(frozen=True, slots=True, eq=False)
class PlanningProblem:
    """Vehicle, route, boundary speeds (m/s) and preferences.

    The boundary speeds default to the route's. ``reference_time_s``/``reference_speed_mps`` hold
    the reference cycle when the route came from one (the baseline and the trip-time target of
    the eco-cycle studies).
    """

    vehicle: Vehicle
    route: Route
    preferences: Preferences = field(default_factory=Preferences)
    initial_speed_mps: float | None = None
    final_speed_mps: float | None = None
    reference_time_s: tuple[float, ...] | None = None
    reference_speed_mps: tuple[float, ...] | None = None
    # The reference tuples as arrays, made on first use (a WLTC's two tuples take ~0.15 ms to convert,
    # and a plan read them several times); ``dataclasses.replace`` starts a new problem without them.
    _reference_arrays: tuple[FloatArray, FloatArray] | None = field(default=None, init=False, repr=False,
                                                                     compare=False)

    def __post_init__(self) -> None:
        v0 = self.route.initial_speed_mps if self.initial_speed_mps is None else self.initial_speed_mps
        vf = self.route.final_speed_mps if self.final_speed_mps is None else self.final_speed_mps
        lim = self.route.effective_speed_limit_mps
        for name, v, cap in (("initial_speed_mps", v0, lim[0]), ("final_speed_mps", vf, lim[-1])):
            if not (math.isfinite(v) and 0 <= v <= cap + 1e-9):
                raise ProblemError(
                    f"must be in [0, {cap:.2f}] m/s ({cap * 3.6:.2f} km/h, the limit there); got {v:.2f} m/s "
                    f"({v * 3.6:.2f} km/h)",
                    (name,),
                )
        object.__setattr__(self, "initial_speed_mps", float(v0))
        object.__setattr__(self, "final_speed_mps", float(vf))
        check_margin(self.route.signals, self.preferences.signal_margin_s)
        if (self.reference_time_s is None) != (self.reference_speed_mps is None):
            raise ProblemError("give both reference_time_s and reference_speed_mps, or neither", ("route",))

    @classmethod
    def from_cycle(
        cls, cycle: DriveCycle | str, vehicle: Vehicle, preferences: Preferences | None = None
    ) -> PlanningProblem:
        """The eco-cycle problem of a drive cycle (or a shipped cycle's name): the route built from
        it (``route_from_cycle``) and its trace (s, m/s) as the reference."""
        cyc = load_cycle(cycle) if isinstance(cycle, str) else cycle
        return cls(
            vehicle,
            route_from_cycle(cyc),
            Preferences() if preferences is None else preferences,
            reference_time_s=tuple(cyc.time_s.tolist()),
            reference_speed_mps=tuple(cyc.speed_mps.tolist()),
        )

    def reference_arrays(self) -> tuple[FloatArray, FloatArray]:
        """The reference cycle as new float arrays: times (s) and speeds (m/s), converted from the
        tuples once per problem, or once per tuple object (copies handed out: the caller may keep or
        change them).
        ValueError without a reference cycle."""
        if self.reference_time_s is None or self.reference_speed_mps is None:
            raise ValueError("the problem has no reference cycle")
        if self._reference_arrays is None:
            arrays = (_tuple_array(self.reference_time_s), _tuple_array(self.reference_speed_mps))
            object.__setattr__(self, "_reference_arrays", arrays)
        assert self._reference_arrays is not None
        t, v = self._reference_arrays
        return t.copy(), v.copy()

    @property
    def v0(self) -> float:
        """Initial speed (m/s)."""
        return float(self.initial_speed_mps or 0.0)

    @property
    def vf(self) -> float:
        """Final speed (m/s)."""
        return float(self.final_speed_mps or 0.0)
