"""A route from a centre line given as x, y points: smoothed curvature and a track half-width.

Curvature is a second derivative, so differencing measured points amplifies their noise by the
square of the point density (5 cm of noise at 1 m spacing gives curvature errors of about
0.1 1/m, a 10 m radius on a straight road). Here each coordinate is fitted with a cubic
smoothing spline over the chord-length parameter (``scipy.interpolate.make_smoothing_spline``;
the smoothing is set by ``smoothing_length_m``, default 5 m, or chosen by generalised
cross-validation when it is None; GCV tends to under-smooth for curvature),
and the route's piecewise-constant curvature is the heading change of the fitted curve over each
piece divided by the piece's arc length, which averages what noise remains.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.interpolate import make_smoothing_spline

from solvers.errors import ProblemError
from solvers.route import Route

__all__ = ["DEFAULT_SMOOTHING_LENGTH_M", "CentrelineFit", "fit_centreline", "route_from_centreline"]

FloatArray = npt.NDArray[np.float64]
# Default smoothing: on a noisy 50 m circle (5 cm noise, 1 m spacing) 5 m halves GCV's curvature
# error; longer lengths start to shrink tight corners (the penalty acts on x'' and y'').
DEFAULT_SMOOTHING_LENGTH_M = 5.0
_DENSE_PER_M = 4  # evaluation points of the fitted curve per metre of arc (for arc length and heading)


@dataclass(frozen=True, slots=True, eq=False)
class CentrelineFit:
    """The smoothed centre line on a dense arc-length grid: ``s_m``, ``x_m``, ``y_m`` (m),
    ``heading_rad`` (unwrapped) and ``curvature_1pm`` (1/m, positive turning left)."""

    s_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    curvature_1pm: FloatArray

    @property
    def length_m(self) -> float:
        """Arc length of the fitted centre line (m)."""
        return float(self.s_m[-1])

    def mean_curvature_1pm(self, s_a: FloatArray, s_b: FloatArray) -> FloatArray:
        """Mean curvature (1/m) over each ``[s_a, s_b]``: heading change over arc length."""
        h_a = np.interp(s_a, self.s_m, self.heading_rad)
        h_b = np.interp(s_b, self.s_m, self.heading_rad)
        return np.asarray((h_b - h_a) / (np.asarray(s_b) - np.asarray(s_a)), dtype=float)


def _points(x_m: Sequence[float] | FloatArray, y_m: Sequence[float] | FloatArray) -> tuple[FloatArray, FloatArray]:
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 5:
        raise ProblemError("needs at least 5 points, with one y per x", ("centreline",))
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ProblemError("coordinates must be finite numbers (m)", ("centreline",))
    step = np.hypot(np.diff(x), np.diff(y))
    if np.any(step <= 1e-6):
        i = int(np.argmax(step <= 1e-6)) + 1
        raise ProblemError(f"point {i} repeats point {i - 1}; points must be distinct and in driving order",
                           ("centreline", i))
    return x, y


def fit_centreline(
    x_m: Sequence[float] | FloatArray,
    y_m: Sequence[float] | FloatArray,
    *,
    smoothing_length_m: float | None = DEFAULT_SMOOTHING_LENGTH_M,
) -> CentrelineFit:
    """Fit a smooth curve through centre-line points (m, in driving order).

    ``smoothing_length_m`` (m): roughly the length over which wiggles are smoothed out (the spline's
    penalty is ``lambda = L^4 / spacing``), default 5 m; None picks it by generalised cross-validation.
    """
    x, y = _points(x_m, y_m)
    u = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    lam: float | None = None
    if smoothing_length_m is not None:
        if not (math.isfinite(smoothing_length_m) and smoothing_length_m > 0):
            raise ProblemError(f"must be > 0 m; got {smoothing_length_m!r}", ("smoothing_length_m",))
        lam = smoothing_length_m**4 / (u[-1] / (u.size - 1))
    sx = make_smoothing_spline(u, x, lam=lam)
    sy = make_smoothing_spline(u, y, lam=lam)
    uu = np.linspace(0.0, u[-1], max(int(u[-1] * _DENSE_PER_M), 50) + 1)
    dx, dy = sx.derivative(1)(uu), sy.derivative(1)(uu)
    ddx, ddy = sx.derivative(2)(uu), sy.derivative(2)(uu)
    speed = np.hypot(dx, dy)
    if np.any(speed <= 1e-9):
        raise ProblemError("the fitted centre line has a cusp; give points in driving order", ("centreline",))
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(uu))])
    heading = np.unwrap(np.arctan2(dy, dx))
    kappa = (dx * ddy - dy * ddx) / speed**3
    return CentrelineFit(s, sx(uu), sy(uu), heading, kappa)


def route_from_centreline(
    x_m: Sequence[float] | FloatArray,
    y_m: Sequence[float] | FloatArray,
    *,
    speed_limit_mps: float,
    half_width_m: float | None = None,
    step_m: float = 2.0,
    smoothing_length_m: float | None = DEFAULT_SMOOTHING_LENGTH_M,
    initial_speed_mps: float = 0.0,
    final_speed_mps: float = 0.0,
    max_lateral_accel_mps2: float | None = None,
    name: str = "centre line",
) -> Route:
    """A flat :class:`Route` along the fitted centre line, in pieces of at most ``step_m`` (m).

    Each piece carries its mean curvature (1/m), the speed limit (m/s) and the half-width (m, or
    None for no track limit); boundary speeds in m/s. See :func:`fit_centreline` for the smoothing.
    """
    if not (math.isfinite(step_m) and step_m > 0):
        raise ProblemError(f"must be > 0 m; got {step_m!r}", ("step_m",))
    fit = fit_centreline(x_m, y_m, smoothing_length_m=smoothing_length_m)
    length = fit.length_m
    pieces = max(1, math.ceil(length / step_m - 1e-9))
    breaks = np.linspace(0.0, length, pieces + 1)
    kappa = fit.mean_curvature_1pm(breaks[:-1], breaks[1:])
    hw = np.full(pieces, np.nan if half_width_m is None else float(half_width_m))
    return Route(
        breaks_m=breaks,
        speed_limit_mps=np.full(pieces, float(speed_limit_mps)),
        grade_rad=np.zeros(pieces),
        curvature_1pm=kappa,
        half_width_m=hw,
        initial_speed_mps=initial_speed_mps,
        final_speed_mps=final_speed_mps,
        max_lateral_accel_mps2=max_lateral_accel_mps2,
        name=name,
    )
