"""Traffic signals in car following: the ego's stop-line crossings inside green windows.

Each step, for every signal ahead within the horizon's reach, the step problem gets position
bounds on the step ends (positions relative to the ego, m):

- the **nearest** signal: a green window ``[a, b]`` (shrunk by ``preferences.signal_margin_s``) is
  chosen, the first one that has not ended. Every step that starts before ``a`` ends behind the
  line (``s' <= d - guard``); when ``b`` falls inside the horizon, the last step ending by ``b`` ends
  past it (``s' >= d + guard``). As positions never decrease, the crossing then lies in ``[a, b]``.
  When that plan is not found (the QP fails, or it needs TIV/TTC slack: the lead in the way), the
  next window is tried, which means stopping at the line for the red in between;
- a **farther** signal within reach: the ego stays behind it over every step that starts before
  the first window that outlasts the horizon (conservative; decided again once it is the nearest).

The vehicle ahead is traffic: its trace is what it is, whatever the lights show (a lead that
crosses on red does not let the ego cross on red). The gap rules hold to it as without signals.
After the run, :func:`trace_passages` finds each crossing on the executed trace (constant
acceleration within a step) and whether it was inside a shrunk green window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.signals import Signal, SignalPassage

__all__ = ["GUARD_M", "SignalBounds", "red_crossings", "signal_bounds", "trace_passages"]

FloatArray = npt.NDArray[np.float64]

GUARD_M = 0.05
"""The step problem keeps 5 cm from the line on the side it must be (the QP meets bounds to ~1e-5 m)."""
_STOP_ROOM_M = 0.5  # a crossing this close behind a standstill counts as a stop at the line


@dataclass(frozen=True, slots=True)
class SignalBounds:
    """Per-step position bounds (relative to the ego, m; ``inf`` / ``-inf`` where free), and which
    window of the nearest signal they follow (its start and end, s)."""

    s_hi: FloatArray
    s_lo: FloatArray
    window_s: tuple[float, float] | None


def signal_bounds(signals: tuple[Signal, ...], s_e: float, t: float, step_s: float, steps: int, reach_m: float,
                  margin_s: float, skip: int = 0) -> SignalBounds:
    """The bounds for a step at time ``t`` (s) from position ``s_e`` (m): the signals ahead within
    ``reach_m``; the nearest one's ``skip``-th window that has not ended (0 = the first)."""
    t_end = t + step_s * np.arange(1, steps + 1)  # each step's end
    t_start = t_end - step_s
    horizon_end = float(t_end[-1])
    s_hi = np.full(steps, np.inf)
    s_lo = np.full(steps, -np.inf)
    chosen: tuple[float, float] | None = None
    nearest = True
    for sig in signals:
        d = sig.s_m - s_e
        if d <= 0.0:
            continue  # crossed
        if d > reach_m:
            break
        w = sig.windows(t, math.inf, margin_s) if sig.green_windows_s is not None else sig.windows(
            t, horizon_end + 10.0 * float(sig.cycle_s or 0.0), margin_s)
        w = w[w[:, 1] > t] if w.size else w
        if nearest:
            if w.shape[0] > skip:
                a, b = float(w[skip, 0]), float(w[skip, 1])
            else:  # no green left in the forecast: stay behind it
                a, b = math.inf, math.inf
            chosen = (a, b)
            s_hi = np.where(t_start < a, np.minimum(s_hi, d - GUARD_M), s_hi)
            by_b = np.flatnonzero(t_end <= b)
            if math.isfinite(b) and b <= horizon_end and by_b.size:
                k = int(by_b[-1])
                s_lo[k] = max(s_lo[k], d + GUARD_M)
            nearest = False
        else:
            outlast = w[w[:, 1] > horizon_end] if w.size else w
            a = float(outlast[0, 0]) if outlast.size else math.inf
            s_hi = np.where(t_start < a, np.minimum(s_hi, d - GUARD_M), s_hi)
    return SignalBounds(s_hi, s_lo, chosen)


def trace_passages(signals: tuple[Signal, ...], t_s: FloatArray, s_m: FloatArray,
                   speed_mps: FloatArray) -> list[SignalPassage]:
    """Each signal's passage on a time trace (constant acceleration between samples): the crossing
    time (``departure_s``), when the ego reached the line's standstill spot (``arrival_s``: the
    start of a standstill within 0.5 m behind the line, else the crossing), ``green`` inside a
    green window (no margin, as :class:`~solvers.signals.SignalPassage`; :func:`red_crossings`
    checks the margin). Signals not reached are left out."""
    out: list[SignalPassage] = []
    t, s, v = (np.asarray(x, dtype=float) for x in (t_s, s_m, speed_mps))
    for sig in signals:
        k = int(np.searchsorted(s, sig.s_m, side="left"))  # first sample at or past the line
        if k >= s.size or k == 0:
            continue
        ds_need = sig.s_m - s[k - 1]
        dt = t[k] - t[k - 1]
        acc = (v[k] - v[k - 1]) / dt if dt > 0 else 0.0
        if abs(acc) > 1e-12:
            disc = max(v[k - 1] ** 2 + 2.0 * acc * ds_need, 0.0)
            tau = (math.sqrt(disc) - v[k - 1]) / acc
        else:
            tau = ds_need / max(v[k - 1], 1e-12)
        t_cross = float(t[k - 1] + min(max(tau, 0.0), dt))
        standing = np.flatnonzero((s <= sig.s_m) & (s >= sig.s_m - _STOP_ROOM_M) & (v <= 1e-6))
        arrival = float(t[standing[0]]) if standing.size else t_cross
        green = sig.is_green(t_cross)
        out.append(SignalPassage(sig.s_m, arrival, t_cross, bool(standing.size), t_cross - arrival, green,
                                 math.nan if green else sig.next_green_s(t_cross)))
    return out


def red_crossings(signals: tuple[Signal, ...], passages: list[SignalPassage], margin_s: float) -> list[str]:
    """What each passage outside its green windows shrunk by ``margin_s`` (1e-6 s of rounding) was, in words."""
    by_s = {sig.s_m: sig for sig in signals}
    out = []
    for p in passages:
        sig = by_s[p.s_m]
        if not sig.is_green(p.departure_s, max(margin_s - 1e-6, 0.0)):
            nxt = sig.next_green_s(p.departure_s, margin_s)
            out.append(f"the ego crossed the signal at s_m={p.s_m:g} at t={p.departure_s:.2f} s, outside its green "
                       f"windows shrunk by signal_margin_s={margin_s:g} s (next such green at {nxt:.2f} s)")
    return out
