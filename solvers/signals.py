"""Traffic signals: fixed-time plans and phase-timing forecasts as green windows over time.

A :class:`Signal` stands at ``s_m`` (m from the start) and is green either periodically (fixed
time: green while ``(t - offset_s) mod cycle_s < green_s``, ``t`` in s after departure) or in the
listed ``green_windows_s`` (a signal phase and timing forecast; red before, between and after
them). A plan crosses the stop line only inside a green window shrunk by the margin
(``preferences.signal_margin_s``) at both ends; a vehicle standing at the line leaves at the
start of the next shrunk window (:meth:`Signal.next_green_s`).

SI throughout (m, s). :func:`check_signals` validates a route's signals (locations name the field);
:func:`check_margin` refuses a signal no plan can cross on green with the margin.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError

__all__ = ["MAX_SIGNALS", "Signal", "SignalPassage", "check_margin", "check_signals", "longest_red_s", "refuse_signals",
           "signal_passages", "windows_array"]

FloatArray = npt.NDArray[np.float64]
MAX_SIGNALS = 1000
"""Signals on one route at most (a 100 km urban route has a few hundred)."""
MAX_WINDOWS = 10_000
"""Green windows of one forecast at most."""
MIN_CYCLE_S = 10.0
"""The shortest fixed-time cycle (s): real cycles run 30 to 180 s; a shorter one would only make the
windows over a trip countless."""
_POS_TOL_M = 1e-6


@dataclass(frozen=True, slots=True)
class Signal:
    """A traffic signal at ``s_m`` (m): fixed time (``cycle_s``, ``green_s``, ``offset_s``, s) or a
    forecast (``green_windows_s``: ``(start, end)`` pairs in s after departure, ordered, disjoint)."""

    s_m: float
    cycle_s: float | None = None
    green_s: float | None = None
    offset_s: float = 0.0
    green_windows_s: tuple[tuple[float, float], ...] | None = None

    @property
    def fixed_time(self) -> bool:
        """True for a fixed-time plan, False for a forecast."""
        return self.green_windows_s is None

    def windows(self, t0_s: float, t1_s: float, margin_s: float = 0.0) -> FloatArray:
        """Green windows (``(k, 2)`` array, s) that overlap ``[t0_s, t1_s]``, each shrunk by
        ``margin_s`` at both ends (windows no longer than ``2 margin_s`` dropped), in time order."""
        if self.green_windows_s is not None:
            w = np.asarray(self.green_windows_s, dtype=float).reshape(-1, 2)
        else:
            cyc, green = float(self.cycle_s or 0.0), float(self.green_s or 0.0)
            n0 = math.floor((t0_s - self.offset_s - green) / cyc)
            n1 = math.ceil((t1_s - self.offset_s) / cyc)
            starts = self.offset_s + cyc * np.arange(n0, n1 + 1, dtype=float)
            w = np.column_stack([starts, starts + green])
        w = np.column_stack([w[:, 0] + margin_s, w[:, 1] - margin_s])
        keep = (w[:, 1] > w[:, 0]) & (w[:, 1] >= t0_s) & (w[:, 0] <= t1_s)
        return np.ascontiguousarray(w[keep])

    def is_green(self, t_s: float, margin_s: float = 0.0) -> bool:
        """Whether ``t_s`` lies in a green window shrunk by ``margin_s`` (edges included)."""
        if self.green_windows_s is None:  # the phase in the cycle, without arrays (the baseline asks often)
            phase = (t_s - self.offset_s) % float(self.cycle_s or 1.0)
            return margin_s <= phase <= float(self.green_s or 0.0) - margin_s
        w = self.windows(t_s, t_s, margin_s)
        return bool(np.any((w[:, 0] <= t_s) & (t_s <= w[:, 1])))

    def next_green_s(self, t_s: float, margin_s: float = 0.0) -> float:
        """The earliest time >= ``t_s`` inside a shrunk green window (s); ``inf`` when none follows."""
        if self.green_windows_s is None:
            cyc, green = float(self.cycle_s or 1.0), float(self.green_s or 0.0)
            if green - margin_s < margin_s:
                return math.inf
            phase = (t_s - self.offset_s) % cyc
            if margin_s <= phase <= green - margin_s:
                return t_s
            return t_s + (margin_s - phase if phase < margin_s else cyc - phase + margin_s)
        w = self.windows(t_s, math.inf, margin_s)
        for a, b in w:
            if b >= t_s:
                return float(max(a, t_s))
        return math.inf

    def last_green_end_s(self, margin_s: float = 0.0) -> float:
        """The end of the last shrunk green window (s): ``inf`` for a fixed-time plan."""
        if self.green_windows_s is None:
            return math.inf
        w = self.windows(-math.inf, math.inf, margin_s)
        return float(w[-1, 1]) if w.size else -math.inf


def longest_red_s(signals: Sequence[Signal], cap_s: float = 120.0) -> float:
    """The longest red of the signals (s, at most ``cap_s``): a fixed-time cycle's red, a forecast's
    longest gap between windows."""
    red = 0.0
    for sig in signals:
        if sig.green_windows_s is None:
            red = max(red, float(sig.cycle_s or 0.0) - float(sig.green_s or 0.0))
        else:
            w = sig.green_windows_s
            red = max(red, *(b[0] - a[1] for a, b in itertools.pairwise(w)), 0.0)
    return min(red, cap_s)


def windows_array(signal: Signal, horizon_s: float, margin_s: float) -> FloatArray:
    """The shrunk green windows of ``signal`` over ``[0, horizon_s]`` (``(k, 2)``, s)."""
    return signal.windows(0.0, horizon_s, margin_s)


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and math.isfinite(float(x))


def check_signals(signals: Sequence[Signal], length_m: float, stop_s_m: Sequence[float] = ()) -> tuple[Signal, ...]:
    """The route's signals validated (in route order, increasing ``s_m``); a :class:`ProblemError`
    located at ``signals[i].<field>`` otherwise."""
    if len(signals) > MAX_SIGNALS:
        raise ProblemError(f"at most {MAX_SIGNALS} signals; got {len(signals)}", ("signals",))
    for i, sig in enumerate(signals):
        loc = ("signals", i)
        if not (_finite(sig.s_m) and _POS_TOL_M < sig.s_m < length_m - _POS_TOL_M):
            raise ProblemError(
                f"must lie inside the route, strictly between 0 and {length_m:g} m; got {sig.s_m!r} m", (*loc, "s_m")
            )
        for st in stop_s_m:
            if abs(st - sig.s_m) <= _POS_TOL_M:
                raise ProblemError(
                    f"a stop is given at the same place ({sig.s_m:g} m); give either a stop or a signal there",
                    (*loc, "s_m"),
                )
        fixed = sig.cycle_s is not None or sig.green_s is not None
        if fixed and sig.green_windows_s is not None:
            raise ProblemError("give either cycle_s/green_s/offset_s (fixed time) or green_windows_s (a forecast), "
                               "not both", loc)
        if sig.green_windows_s is None:
            _check_fixed(sig, loc)
        else:
            _check_windows(sig.green_windows_s, loc)
    for i in range(1, len(signals)):
        if signals[i].s_m - signals[i - 1].s_m <= _POS_TOL_M:
            same = abs(signals[i].s_m - signals[i - 1].s_m) <= _POS_TOL_M
            raise ProblemError(
                f"two signals at the same place ({signals[i].s_m:g} m)" if same else
                f"signals are listed in route order (increasing s_m); {signals[i].s_m:g} m follows "
                f"{signals[i - 1].s_m:g} m", ("signals", i, "s_m"),
            )
    return tuple(signals)


def _check_fixed(sig: Signal, loc: tuple[str | int, ...]) -> None:
    if sig.cycle_s is None or sig.green_s is None:
        missing = "cycle_s" if sig.cycle_s is None else "green_s"
        raise ProblemError("a fixed-time signal needs cycle_s and green_s (or give green_windows_s)", (*loc, missing))
    if not (_finite(sig.cycle_s) and MIN_CYCLE_S <= sig.cycle_s <= 86_400):
        raise ProblemError(f"must be in [{MIN_CYCLE_S:g}, 86400] s (a signal's cycle); got {sig.cycle_s!r}",
                           (*loc, "cycle_s"))
    if not (_finite(sig.green_s) and 0 < sig.green_s < sig.cycle_s):
        raise ProblemError(
            f"must be > 0 s and shorter than the cycle ({sig.cycle_s:g} s); got {sig.green_s!r} s", (*loc, "green_s")
        )
    if not (_finite(sig.offset_s) and abs(sig.offset_s) <= 86_400):
        raise ProblemError(f"must be a finite number of seconds within ±86400; got {sig.offset_s!r}",
                           (*loc, "offset_s"))


def _check_windows(windows: Sequence[tuple[float, float]], loc: tuple[str | int, ...]) -> None:
    where = (*loc, "green_windows_s")
    if not windows:
        raise ProblemError("needs at least one [start, end] window", where)
    if len(windows) > MAX_WINDOWS:
        raise ProblemError(f"at most {MAX_WINDOWS} windows; got {len(windows)}", where)
    prev_end = -math.inf
    for j, w in enumerate(windows):
        if len(w) != 2:
            raise ProblemError(f"each window is [start, end]; got {len(w)} numbers", (*where, j))
        a, b = w
        if not (_finite(a) and _finite(b) and a >= 0):
            raise ProblemError(f"start and end must be finite seconds after departure, start >= 0; got [{a}, {b}]",
                               (*where, j))
        if not b > a:
            raise ProblemError(f"end must be after start; got [{a:g}, {b:g}]", (*where, j))
        if not a > prev_end:
            raise ProblemError(
                f"windows must be in time order and disjoint; [{a:g}, {b:g}] starts at or before the previous "
                f"window's end {prev_end:g} s", (*where, j),
            )
        prev_end = b


def check_margin(signals: Sequence[Signal], margin_s: float) -> None:
    """Refuse a signal no plan can cross on green with ``margin_s`` (s) at both window edges: a
    fixed-time green, or every forecast window, no longer than ``2 margin_s``."""
    for i, sig in enumerate(signals):
        if sig.green_windows_s is None:
            if float(sig.green_s or 0.0) <= 2 * margin_s:
                raise ProblemError(
                    f"the signal at {sig.s_m:g} m is green for {sig.green_s:g} s per cycle, not longer than twice "
                    f"preferences.signal_margin_s ({margin_s:g} s): no plan can cross it on green",
                    ("route", "signals", i, "green_s"),
                )
        else:
            longest = max(b - a for a, b in sig.green_windows_s)
            if longest <= 2 * margin_s:
                raise ProblemError(
                    f"the signal at {sig.s_m:g} m has no green window longer than twice "
                    f"preferences.signal_margin_s ({margin_s:g} s; the longest is {longest:g} s): no plan can "
                    "cross it on green",
                    ("route", "signals", i, "green_windows_s"),
                )


def refuse_signals(signals: Sequence[Signal], planner: str) -> None:
    """Raise a :class:`ProblemError` at ``route.signals`` when there are signals: for planners that do
    not plan through them (never ignore a signal silently)."""
    if signals:
        raise ProblemError(
            f"the {planner} planner does not plan through traffic signals yet ({len(signals)} on this route); "
            "use the dp or analytical planner, or give the route without signals",
            ("route", "signals"),
        )


@dataclass(frozen=True, slots=True)
class SignalPassage:
    """How a profile passes one signal: ``arrival_s`` at the stop line and ``departure_s`` from it
    (s after departure; equal when it drives through), whether it ``stopped`` there (speed 0 at the
    line) and how long it waited (``wait_s``); ``green``: the crossing (``departure_s``) is inside a
    green window (edges included, no margin); ``next_green_s``: the next green start after a red
    crossing (``inf`` when none follows, ``nan`` on green)."""

    s_m: float
    arrival_s: float
    departure_s: float
    stopped: bool
    wait_s: float
    green: bool
    next_green_s: float = math.nan


def signal_passages(
    signals: Sequence[Signal],
    s_m: FloatArray,
    speed_mps: FloatArray,
    dwell_after_node_s: FloatArray,
    margin_s: float,
    standstill_mps: float,
) -> tuple[list[SignalPassage], list[tuple[int, float]]]:
    """The passages of the profile ``speed_mps`` at nodes ``s_m`` (constant acceleration between
    nodes, ``dwell_after_node_s`` standing at nodes: the route's stops) and the waits it implies.

    A profile standing (speed <= ``standstill_mps``) at a signal's node waits there until the next
    green window shrunk by ``margin_s`` (:meth:`Signal.next_green_s`); one moving crosses at its
    arrival. Returns the passages (in route order) and ``(node, wait_s)`` for every wait > 0.
    """
    s = np.asarray(s_m, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    ds = np.diff(s)
    dt = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-300)
    # Arrival time at each node without the signals' waits (the stops' dwell included).
    arr = np.concatenate([[0.0], np.cumsum(dt + dwell_after_node_s[:-1])])
    dep = arr + dwell_after_node_s
    extra = 0.0
    out: list[SignalPassage] = []
    waits: list[tuple[int, float]] = []
    for sig in signals:
        x = sig.s_m
        k = int(np.clip(np.searchsorted(s, x - _POS_TOL_M), 0, s.size - 1))
        on_node = abs(s[k] - x) <= _POS_TOL_M
        if on_node:
            t_arr = float(arr[k]) + extra
        else:
            i = max(k - 1, 0)
            a = (v[i + 1] ** 2 - v[i] ** 2) / (2.0 * ds[i])
            vx = math.sqrt(max(v[i] ** 2 + 2.0 * a * (x - s[i]), 0.0))
            t_arr = float(dep[i]) + extra + 2.0 * (x - s[i]) / max(v[i] + vx, 1e-300)
        if on_node and v[k] <= standstill_mps:
            t_dep = sig.next_green_s(t_arr, margin_s)
            if math.isinf(t_dep):  # no green follows: it never leaves on green
                out.append(SignalPassage(x, t_arr, t_arr, True, 0.0, False, math.inf))
                continue
            wait = t_dep - t_arr
            if wait > 0:
                waits.append((k, wait))
                extra += wait
            out.append(SignalPassage(x, t_arr, t_dep, True, wait, True))
        else:
            green = sig.is_green(t_arr)
            nxt = math.nan if green else sig.next_green_s(t_arr)
            out.append(SignalPassage(x, t_arr, t_arr, False, 0.0, green, nxt))
    return out, waits
