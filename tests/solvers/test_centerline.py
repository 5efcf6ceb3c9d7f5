"""Centre line to route: smoothed curvature from noisy x, y points (solvers/centerline.py)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.centerline import fit_centreline, route_from_centreline
from solvers.errors import ProblemError
from solvers.tracks import Corner, build_test_track, centreline_xy

# Survey-grade noise on centre-line points (GNSS RTK / map data): a few centimetres.
NOISE_M = 0.05
# Pieces away from the ends: a smoothing spline is less constrained at its free ends.
END_MARGIN_M = 20.0


def _noisy_circle(radius_m: float, spacing_m: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    theta = np.arange(0.0, np.pi, spacing_m / radius_m)
    x = radius_m * np.sin(theta) + rng.normal(0.0, NOISE_M, theta.size)
    y = radius_m * (1 - np.cos(theta)) + rng.normal(0.0, NOISE_M, theta.size)
    return x, y


def test_smoothed_curvature_of_a_noisy_circle_is_close_and_raw_differences_are_not() -> None:
    radius = 50.0
    x, y = _noisy_circle(radius, 1.0, seed=3)
    route = route_from_centreline(x, y, speed_limit_mps=20.0, half_width_m=3.5, step_m=2.0)
    inner = (route.breaks_m[:-1] > END_MARGIN_M) & (route.breaks_m[1:] < route.length_m - END_MARGIN_M)
    rel_err = np.abs(route.curvature_1pm[inner] * radius - 1.0)
    # 10 % of the curvature: a radius read as 45..55 m, well inside what a path follower absorbs.
    assert rel_err.max() < 0.10
    # Arc length of a half circle, to the fit's shrinkage and the noise (0.5 %).
    assert route.length_m == pytest.approx(np.pi * radius, rel=0.005)
    assert np.all(route.half_width_m == 3.5)
    # The same points differenced directly: errors of the order of the curvature itself.
    dx, dy = np.gradient(x), np.gradient(y)
    raw = (dx * np.gradient(dy) - dy * np.gradient(dx)) / (dx**2 + dy**2) ** 1.5
    assert np.max(np.abs(raw[20:-20] * radius - 1.0)) > 1.0


def test_curvature_of_the_test_track_is_recovered_from_its_points() -> None:
    # Two corners of the test track, sampled every metre and perturbed.
    track = build_test_track((Corner(120.0, np.radians(75), True), Corner(50.0, np.radians(90), False)),
                             straight_m=60.0)
    fine = np.diff(track.s_m)
    pieces = np.maximum(1, np.round(fine).astype(int))
    lengths = np.repeat(fine / pieces, pieces)
    kappa = np.repeat(track.curvature_1pm, pieces)
    x, y, _ = centreline_xy(lengths, kappa)
    rng = np.random.default_rng(5)
    x, y = x + rng.normal(0, NOISE_M, x.size), y + rng.normal(0, NOISE_M, y.size)
    fit = fit_centreline(x, y)
    s_true = np.concatenate([[0.0], np.cumsum(lengths)])
    # The fitted arc length matches the track's to 0.2 % (noise adds a little path length).
    assert fit.length_m == pytest.approx(s_true[-1], rel=0.002)
    mid = 0.5 * (s_true[:-1] + s_true[1:])
    inner = (mid > END_MARGIN_M) & (mid < s_true[-1] - END_MARGIN_M)
    got = np.interp(mid[inner], fit.s_m, fit.curvature_1pm)
    # 0.003 1/m: a tenth of the sharpest corner's curvature (1/50 m); the smoothing rounds the
    # corners of the piecewise-linear clothoid curvature by about that.
    assert np.max(np.abs(got - kappa[inner])) < 0.003
    # Turning direction and the peak curvature of each corner survive.
    assert got.max() == pytest.approx(1 / 120.0, abs=0.002)
    assert got.min() == pytest.approx(-1 / 50.0, abs=0.002)


def test_explicit_smoothing_length_and_gcv_both_work() -> None:
    x, y = _noisy_circle(80.0, 1.0, seed=11)
    for length in (None, 3.0, 8.0):
        fit = fit_centreline(x, y, smoothing_length_m=length)
        inner = (fit.s_m > END_MARGIN_M) & (fit.s_m < fit.length_m - END_MARGIN_M)
        # Pointwise (not averaged per piece): within half the curvature even for GCV's choice.
        assert np.max(np.abs(fit.curvature_1pm[inner] * 80.0 - 1.0)) < 0.5


def test_bad_points_are_rejected_with_the_place() -> None:
    x = np.arange(10.0)
    y = np.zeros(10)
    x[4] = x[3]
    with pytest.raises(ProblemError) as err:
        route_from_centreline(x, y, speed_limit_mps=10.0)
    assert err.value.loc == ("centreline", 4)
    with pytest.raises(ProblemError):
        route_from_centreline([0.0, 1.0], [0.0, 0.0], speed_limit_mps=10.0)
    with pytest.raises(ProblemError) as err:
        fit_centreline(np.arange(10.0), np.zeros(10), smoothing_length_m=-1.0)
    assert err.value.loc == ("smoothing_length_m",)
