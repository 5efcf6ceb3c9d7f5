"""The shipped test routes: two path-following test tracks (Rocha et al., Fig. 2; named in
:data:`TRACK_NAMES`, built by :func:`named_track`) and the 118 km hilly route of the long-horizon
studies (Hamednia et al.; :func:`load_hilly_route`).

The paper's track is a planar path of constant width "with multiple corners of increasing
curvature"; its geometry is not published, so this one is ours and documented here (and in
``docs/path_following.md``). Each corner is a clothoid (curvature rising linearly from 0), a
circular arc, and a mirrored clothoid; corners alternate left and right and are joined by
straights:

=========  ========  ==========  ===========
corner     radius m  turn deg    direction
=========  ========  ==========  ===========
1          200       60          left
2          120       75          right
3          80        90          left
4          50        90          right
5          30        120         left
=========  ========  ==========  ===========

Straights of 120 m lead in, join the corners and lead out; clothoids are 30 m long. The road is
7 m wide (half-width 3.5 m) with a 70 km/h limit. Route segments are piecewise constant in
curvature (clothoids sampled at ``step_m``, curvature taken at each piece's midpoint); the x-y
centre line is integrated exactly for that piecewise-constant curvature. Its name is
``"rocha_open"`` (an open path: it does not close on itself).

The second track, ``"rocha_circuit"`` (:func:`build_circuit_track`), is a planar **closed circuit**
of constant width (half-width 3.5 m, 70 km/h limit) with five left-hand corners of increasing
curvature, each a clothoid-arc-clothoid whose two clothoids take 30 % of its turn:

=========  ========  ==========  ===================
corner     radius m  turn deg    v_ref = sqrt(3/k)
=========  ========  ==========  ===================
1          60        60          48 km/h
2          40        90          39 km/h
3          30        60          34 km/h
4          20        60          28 km/h
5          15        90          23 km/h
=========  ========  ==========  ===================

Straights of 30 m join them, except the straights after corners 3 and 4, whose lengths (74.7 m and
69.1 m) are solved so that the path closes (end point = start point, heading +360 deg); 526 m in
all. It is sized so that a lap under the paper's limits (|a_x|, |a_y| <= 3 m/s^2) against a
70 km/h reference averages 40-50 km/h like the paper's laps (44-45 km/h): eq. (10) braked and
accelerated at 3 m/s^2 (sampled every 0.5 m) averages 44.4 km/h over the lap. The lap starts and
ends on the start straight at 50 km/h.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.route import Route, Segment

__all__ = [
    "CIRCUIT_CORNERS",
    "DEFAULT_CORNERS",
    "TRACK_NAMES",
    "Corner",
    "Track",
    "build_circuit_track",
    "build_test_track",
    "centreline_xy",
    "load_hilly_route",
    "named_track",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Corner:
    """A clothoid-arc-clothoid corner: arc radius (m), total turn (rad, > 0), ``left`` or right,
    and the length of each clothoid (m; None: the track's ``clothoid_m``)."""

    radius_m: float
    turn_rad: float
    left: bool
    clothoid_m: float | None = None


DEFAULT_CORNERS: tuple[Corner, ...] = (
    Corner(200.0, math.radians(60), True),
    Corner(120.0, math.radians(75), False),
    Corner(80.0, math.radians(90), True),
    Corner(50.0, math.radians(90), False),
    Corner(30.0, math.radians(120), True),
)


_CIRCUIT_CLOTHOID_SHARE = 0.3  # of each corner's turn, taken by its two clothoids


def _circuit_corner(radius_m: float, turn_deg: float) -> Corner:
    turn = math.radians(turn_deg)
    return Corner(radius_m, turn, True, clothoid_m=_CIRCUIT_CLOTHOID_SHARE * turn * radius_m)


CIRCUIT_CORNERS: tuple[Corner, ...] = (
    _circuit_corner(60.0, 60.0),
    _circuit_corner(40.0, 90.0),
    _circuit_corner(30.0, 60.0),
    _circuit_corner(20.0, 60.0),
    _circuit_corner(15.0, 90.0),
)


@dataclass(frozen=True, slots=True, eq=False)
class Track:
    """A test track: its :class:`Route` and the centre line sampled at every segment boundary.

    ``s_m``, ``x_m``, ``y_m``, ``heading_rad`` are node arrays (m, m, m, rad);
    ``curvature_1pm`` is per segment (1/m, positive turning left).
    """

    route: Route
    s_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    curvature_1pm: FloatArray


def centreline_xy(lengths_m: FloatArray, curvature_1pm: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact x, y (m) and heading (rad) at the boundaries of pieces of constant curvature.

    Starts at the origin with heading 0; ``lengths_m`` (m) and ``curvature_1pm`` (1/m) per piece.
    """
    n = lengths_m.size
    x, y, h = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
    for i in range(n):
        ell, k = float(lengths_m[i]), float(curvature_1pm[i])
        dh = k * ell
        if abs(dh) < 1e-9:
            dx, dy = ell * math.cos(h[i]), ell * math.sin(h[i])
        else:
            dx = (math.sin(h[i] + dh) - math.sin(h[i])) / k
            dy = (math.cos(h[i]) - math.cos(h[i] + dh)) / k
        x[i + 1], y[i + 1], h[i + 1] = x[i] + dx, y[i] + dy, h[i] + dh
    return x, y, h


def _pieces(corners: Sequence[Corner], straights_m: Sequence[float], clothoid_m: float,
            step_m: float) -> tuple[list[float], list[float]]:
    """Piece lengths (m) and curvatures (1/m): ``straights_m[0]``, then each corner followed by
    ``straights_m[i + 1]``."""
    if not corners:
        raise ProblemError("needs at least one corner", ("corners",))
    for name, value in (("clothoid_m", clothoid_m), ("step_m", step_m)):
        if not (math.isfinite(value) and value > 0):
            raise ProblemError(f"must be > 0 m; got {value!r}", (name,))
    for i, st in enumerate(straights_m):
        if not (math.isfinite(st) and st > 0):
            raise ProblemError(f"straight {i} must be > 0 m; got {st!r}", ("straight_m",))
    lengths: list[float] = [float(straights_m[0])]
    kappas: list[float] = [0.0]
    for i, c in enumerate(corners):
        if not (math.isfinite(c.radius_m) and c.radius_m > 0 and math.isfinite(c.turn_rad) and c.turn_rad > 0):
            raise ProblemError(f"corner {i}: radius and turn must be > 0; got {c.radius_m!r} m, {c.turn_rad!r} rad",
                               ("corners", i))
        cl = clothoid_m if c.clothoid_m is None else c.clothoid_m
        if not (math.isfinite(cl) and cl > 0):
            raise ProblemError(f"corner {i}: clothoid_m must be > 0 m; got {cl!r}", ("corners", i))
        k_c = (1.0 if c.left else -1.0) / c.radius_m
        arc_rad = c.turn_rad - cl / c.radius_m  # each clothoid turns k_c L / 2
        if arc_rad <= 0:
            raise ProblemError(
                f"corner {i}: a turn of {math.degrees(c.turn_rad):.1f} deg at radius {c.radius_m:g} m is too "
                f"small for two {cl:g} m clothoids "
                f"(they alone turn {math.degrees(cl / c.radius_m):.1f} deg)",
                ("corners", i),
            )
        pieces = max(1, math.ceil(cl / step_m))
        ell = cl / pieces
        ramp = [(j + 0.5) / pieces for j in range(pieces)]
        lengths += [ell] * pieces + [arc_rad * c.radius_m] + [ell] * pieces
        kappas += [k_c * f for f in ramp] + [k_c] + [k_c * f for f in reversed(ramp)]
        lengths.append(float(straights_m[i + 1]))
        kappas.append(0.0)
    return lengths, kappas


def _track(lengths: list[float], kappas: list[float], half_width_m: float, speed_limit_mps: float,
           end_speed_mps: float, name: str) -> Track:
    route = Route.from_segments(
        [Segment(ell, speed_limit_mps, curvature_1pm=k, half_width_m=half_width_m)
         for ell, k in zip(lengths, kappas, strict=True)],
        initial_speed_mps=end_speed_mps,
        final_speed_mps=end_speed_mps,
        name=name,
    )
    length_arr, kappa_arr = np.array(lengths), np.array(kappas)
    x, y, h = centreline_xy(length_arr, kappa_arr)
    return Track(route=route, s_m=route.breaks_m.copy(), x_m=x, y_m=y, heading_rad=h, curvature_1pm=kappa_arr)


def build_test_track(
    corners: Sequence[Corner] = DEFAULT_CORNERS,
    *,
    straight_m: float = 120.0,
    clothoid_m: float = 30.0,
    half_width_m: float = 3.5,
    speed_limit_mps: float = 70 / 3.6,
    step_m: float = 2.0,
) -> Track:
    """The documented open test track ``rocha_open`` (module docstring); ``corners`` picks a subset
    or another layout.

    Lengths in m, speed in m/s. The route starts and ends at ``speed_limit_mps`` on a straight.
    """
    lengths, kappas = _pieces(corners, [straight_m] * (len(corners) + 1), clothoid_m, step_m)
    return _track(lengths, kappas, half_width_m, speed_limit_mps, speed_limit_mps, "path-following test track")


def build_circuit_track(
    corners: Sequence[Corner] = CIRCUIT_CORNERS,
    *,
    straight_m: float = 30.0,
    closing_straights: tuple[int, int] = (3, 4),
    clothoid_m: float = 20.0,
    half_width_m: float = 3.5,
    speed_limit_mps: float = 70 / 3.6,
    end_speed_mps: float = 50 / 3.6,
    step_m: float = 2.0,
    name: str = "path-following circuit",
) -> Track:
    """A closed circuit (module docstring): ``corners`` joined by ``straight_m`` straights (m), the
    two straights ``closing_straights`` (indices after the start straight 0) solved so that the
    centre line ends where it starts. Their turns must add up to +-360 deg.

    Raises :class:`ProblemError` when the turns do not make a loop or the solved straights are not
    positive (another layout, or other closing straights, are needed).
    """
    net = sum(c.turn_rad if c.left else -c.turn_rad for c in corners)
    if abs(abs(net) - 2 * math.pi) > 1e-6:
        raise ProblemError(f"the corners turn {math.degrees(net):.2f} deg in all; a circuit needs +-360",
                           ("corners",))
    i, j = closing_straights
    n = len(corners)
    if not (0 <= i <= n and 0 <= j <= n and i != j):
        raise ProblemError(f"must be two different straights in 0..{n}; got {closing_straights!r}",
                           ("closing_straights",))
    straights = [straight_m] * (n + 1)
    # The end point is linear in the straights' lengths: solve the two for a zero gap.
    base_len, base_k = _pieces(corners, [max(straight_m, 1e-3) if k not in (i, j) else 1e-3 for k in range(n + 1)],
                               clothoid_m, step_m)
    x0, y0, _ = centreline_xy(np.array(base_len), np.array(base_k))
    headings = [0.0]
    for c in corners:
        headings.append(headings[-1] + (c.turn_rad if c.left else -c.turn_rad))
    a = np.array([[math.cos(headings[i]), math.cos(headings[j])], [math.sin(headings[i]), math.sin(headings[j])]])
    if abs(np.linalg.det(a)) < 1e-6:
        raise ProblemError("the two closing straights are parallel; pick others", ("closing_straights",))
    extra = np.linalg.solve(a, -np.array([x0[-1], y0[-1]]))
    for k, add in zip((i, j), extra, strict=True):
        straights[k] = 1e-3 + float(add)
        if straights[k] <= 1.0:
            raise ProblemError(f"closing straight {k} would be {straights[k]:.1f} m long; the layout cannot close "
                               "with positive straights there", ("closing_straights",))
    lengths, kappas = _pieces(corners, straights, clothoid_m, step_m)
    return _track(lengths, kappas, half_width_m, speed_limit_mps, end_speed_mps, name)


# The named test tracks (the API's ``route.track``): builders with their defaults.
TRACK_NAMES = ("rocha_open", "rocha_circuit")


def named_track(name: str) -> Track:
    """The test track called ``name`` (one of :data:`TRACK_NAMES`); :class:`ProblemError` otherwise."""
    if name == "rocha_open":
        return build_test_track()
    if name == "rocha_circuit":
        return build_circuit_track()
    raise ProblemError(f"unknown track {name!r}; known: {', '.join(TRACK_NAMES)}", ("track",))


def load_hilly_route() -> Route:
    """The 118 km hilly test route (``solvers/data/routes/hilly_118km.json``; how it was made is in
    the file's ``description`` and in docs/mpc.md). The file keeps its speeds in km/h, as written."""
    import json
    from importlib import resources

    data = json.loads(resources.files("solvers").joinpath("data/routes/hilly_118km.json").read_text())
    return Route.from_elevation(
        data["s_m"],
        data["elevation_m"],
        np.asarray(data["speed_limit_kmh"], dtype=float) / 3.6,
        initial_speed_mps=float(data["initial_speed_kmh"]) / 3.6,
        final_speed_mps=float(data["final_speed_kmh"]) / 3.6,
        name=str(data["name"]),
    )
