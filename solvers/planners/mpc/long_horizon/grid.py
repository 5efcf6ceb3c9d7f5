"""The distance grid of the long-horizon MPC: nodes, interval grades, node speed bounds, stops.

Speed-limit changes, stops, traffic signals and the route's ends are always nodes; between them the pieces are cut
into equal intervals no longer than ``length / intervals``. Interval ``i`` runs from node ``i`` to
``i + 1`` at constant acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from solvers.problem import PlanningProblem
from solvers.route import Route

__all__ = ["Grid", "grid_intervals", "make_grid"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class Grid:
    """Nodes ``s_m`` (m) and interval lengths; per interval the mean sine and cosine of the grade;
    per node the speed bounds (m/s), whether the speed is fixed (ends, stops) and the standing
    time there (s); ``signal_nodes``: the node of each traffic signal (route order)."""

    s_m: FloatArray
    ds_m: FloatArray
    sin_grade: FloatArray
    cos_grade: FloatArray
    v_max_mps: FloatArray
    v_min_mps: FloatArray
    fixed: npt.NDArray[np.bool_]
    dwell_s: FloatArray
    signal_nodes: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _pieces(route: Route, intervals: int) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """The fixed nodes (m) and how many intervals each piece between them gets."""
    length = route.length_m
    lim = route.effective_speed_limit_mps
    change = np.concatenate([[False], lim[1:] != lim[:-1], [False]])
    fixed_pts = np.unique(np.concatenate([[0.0, length], route.breaks_m[change], [st.s_m for st in route.stops],
                                          [sg.s_m for sg in route.signals]]))
    fixed_pts = fixed_pts[np.concatenate([[True], np.diff(fixed_pts) > 1e-3])]
    fixed_pts[-1] = length
    step = length / intervals
    pieces = np.diff(fixed_pts)
    counts = np.maximum(1, np.ceil(pieces / step - 1e-9)).astype(np.int64)
    # A piece between two stops needs a node where the vehicle moves (one interval with the speed
    # 0 at both ends covers no distance: Artemis urban from its cycle has stops 3 m apart).
    stops = np.array([st.s_m for st in route.stops], dtype=float)
    if stops.size:
        at_stop = np.min(np.abs(fixed_pts[:, None] - stops[None, :]), axis=1) <= 1e-3
        counts = np.where(at_stop[:-1] & at_stop[1:], np.maximum(counts, 2), counts)
    return fixed_pts, counts


def grid_intervals(route: Route, intervals: int) -> int:
    """How many intervals :func:`make_grid` makes for ``intervals`` (without making the grid)."""
    return int(_pieces(route, intervals)[1].sum())


def make_grid(problem: PlanningProblem, intervals: int, min_speed_mps: float) -> Grid:
    """The grid of ``problem`` with about ``intervals`` intervals; ``min_speed_mps`` is the lower
    speed bound away from the ends and the stops."""
    route = problem.route
    length = route.length_m
    fixed_pts, counts = _pieces(route, intervals)
    pieces = np.diff(fixed_pts)
    s = np.concatenate([fixed_pts[i] + pieces[i] * np.arange(counts[i]) / counts[i] for i in range(pieces.size)])
    s = np.concatenate([s, [length]])
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    here = route.speed_limit_at(s)
    before = route.speed_limit_at(np.maximum(s - 1e-6, 0.0))
    vmax = np.minimum(here, before)
    fixed = np.zeros(s.size, dtype=bool)
    fixed[[0, -1]] = True
    vmax[0], vmax[-1] = problem.v0, problem.vf
    dwell = np.zeros(s.size)
    for st in route.stops:
        k = int(np.argmin(np.abs(s - st.s_m)))
        fixed[k] = True
        vmax[k] = 0.0
        dwell[k] += st.dwell_s
    vmin = np.where(fixed, vmax, np.minimum(min_speed_mps, vmax))
    sig = np.array([int(np.argmin(np.abs(s - sg.s_m))) for sg in route.signals], dtype=np.int64)
    return Grid(s, np.diff(s), sin_g, cos_g, vmax, vmin, fixed, dwell, sig)
