"""The DP's grid: stages along the route, the speed grid, and the speeds each node admits.

Stages are the intervals of :meth:`~solvers.route.Route.discretise` (segment ends and stops are
nodes; a stop admits only ``v = 0``). The speed grid is ``0, dv, 2 dv, ...`` with every cap (speed
limits times ``1 - speed_reduction``, both boundary speeds) put in exactly. Node ``k`` admits the
contiguous index range ``[node_lo[k], node_hi[k])``: the grid speeds between the envelopes that
every profile within the caps and the comfort limits obeys. Stages with the same ``(ds, sin, cos)``
share one transition table (a "key").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.planners.dp import kernel
from solvers.planners.dp.feasibility import check_feasible
from solvers.problem import PlanningProblem
from solvers.route import RouteGrid

__all__ = ["SPEED_SLACK_MPS", "Layout", "caps", "key_bands", "lay_out", "speed_grid", "subset", "uniform_speeds"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Stage keys: ds to 1e-9 m and sin/cos of the grade to 1e-12 (the noise is ~1e-12 relative; the
# energy of a stage changes by ~1e-10 relative at most, far below any tolerance downstream).
KEY_DECIMALS_M = 9
KEY_DECIMALS_GRADE = 12
SPEED_SLACK_MPS = 1e-9
"""A speed above a continuous bound by less than this is at the bound (m/s)."""
# A uniform speed node this close to a cap gives way to it (m/s).
_FIXED_SNAP_MPS = 1e-9


@dataclass(frozen=True, slots=True, eq=False)
class Layout:
    """Stages, speeds and admitted ranges of one DP grid (no tables yet).

    ``cap_mps`` are the caps per node (:func:`caps`, all on the speed grid); ``lo_mps``/``hi_mps``
    the continuous speed bounds per node the admitted ranges come from;
    ``keys`` holds ``(ds, sin, cos)`` per table key; ``key_rows``/``key_cols`` the from/to speed
    indices a key's table must cover (the largest ``node_hi`` of its stages' start/end nodes).
    """

    grid: RouteGrid
    ds_m: float
    dv_mps: float
    speeds: FloatArray
    cap_mps: FloatArray
    lo_mps: FloatArray
    hi_mps: FloatArray
    node_lo: IntArray
    node_hi: IntArray
    stage_key: IntArray
    keys: FloatArray
    key_rows: IntArray
    key_cols: IntArray

    @property
    def stages(self) -> int:
        return int(self.stage_key.size)

    @property
    def cells(self) -> int:
        """Admitted (node, speed) pairs before the last node: the policy's size."""
        return int((self.node_hi - self.node_lo)[:-1].sum())


def caps(problem: PlanningProblem, grid: RouteGrid) -> FloatArray:
    """Highest admitted speed per node (m/s): limits times ``1 - tau``, 0 at stops, the boundary speeds."""
    cap = grid.max_speed_mps.copy()
    cap[1:-1] *= 1.0 - problem.preferences.speed_reduction
    cap[grid.stop_nodes] = 0.0
    cap[0], cap[-1] = problem.v0, problem.vf
    return cap


def speed_grid(dv_mps: float, fixed_mps: FloatArray) -> FloatArray:
    """``0, dv, 2 dv, ...`` up to the largest fixed speed, with every fixed speed (limits, boundary
    speeds) put in exactly; a uniform node within 1e-9 m/s of a fixed one gives way to it."""
    fixed = np.unique(np.asarray(fixed_mps, dtype=float))
    kept = uniform_speeds(dv_mps, fixed)
    if not fixed.size:
        return kept
    # Both sorted and no fixed speed equals a kept node (it would be within the snap): a merge.
    out = np.empty(kept.size + fixed.size)
    at = np.searchsorted(kept, fixed) + np.arange(fixed.size)
    is_fixed = np.zeros(out.size, dtype=bool)
    is_fixed[at] = True
    out[at] = fixed
    out[~is_fixed] = kept
    return out


def uniform_speeds(dv_mps: float, fixed: FloatArray) -> FloatArray:
    """The uniform nodes of :func:`speed_grid` (m/s): those no fixed speed displaces; ``fixed``
    sorted and distinct (``np.unique``'s). The grid is these and ``fixed``, none of them equal."""
    top = float(fixed[-1]) if fixed.size else 0.0
    n = math.floor(top / dv_mps + 1e-9) + 1
    uniform = np.asarray(dv_mps * np.arange(n), dtype=float)
    if not fixed.size:
        return uniform
    # Only the uniform nodes next to a fixed speed can be within the snap of it: a few per fixed
    # speed (node k is dv * k, as in ``uniform``), not a search per uniform node (there are thousands).
    reach = 1 + math.ceil(_FIXED_SNAP_MPS / dv_mps)
    cand = (np.rint(fixed / dv_mps).astype(np.int64)[:, None] + np.arange(-reach, reach + 1)).reshape(-1)
    ok = (cand >= 0) & (cand < n)
    cand = cand[ok]
    near = cand[np.abs(np.repeat(fixed, 2 * reach + 1)[ok] - uniform[cand]) <= _FIXED_SNAP_MPS]
    if not near.size:
        return uniform
    keep = np.ones(n, dtype=bool)
    keep[near] = False
    return uniform[keep]


def lay_out(problem: PlanningProblem, ds_m: float, dv_mps: float) -> Layout:
    """The grid of ``problem`` at steps ``ds_m`` (m) and ``dv_mps`` (m/s).

    Raises :class:`~solvers.errors.InfeasibleRouteError` for what no profile can do
    (:func:`~solvers.planners.dp.feasibility.check_feasible`).
    """
    pref = problem.preferences
    try:
        grid = problem.route.discretise(ds_m)
    except ProblemError as err:  # about the step: the client's option
        raise err.prefixed("options") from None
    cap = caps(problem, grid)
    speeds = speed_grid(dv_mps, cap)
    ds = np.diff(grid.s_m)
    env = kernel.envelopes(ds, cap, problem.v0, problem.vf, pref.max_accel_mps2, pref.max_decel_mps2)
    v_min = float(speeds[1]) if speeds.size > 1 else dv_mps
    check_feasible(problem, grid, cap, env, v_min, ds_m)
    # Each node admits the grid speeds between the envelopes: no feasible profile leaves them.
    fwd_hi, bwd_hi, fwd_lo, bwd_lo = env
    hi = np.minimum(cap, np.minimum(fwd_hi, bwd_hi))
    lo = np.maximum(fwd_lo, bwd_lo)
    stage_key, keys = _stage_keys(grid, ds)
    return _with_speeds(grid, ds_m, dv_mps, speeds, cap, lo, hi, stage_key, keys)


def _stage_keys(grid: RouteGrid, ds: FloatArray) -> tuple[IntArray, FloatArray]:
    """Key per stage and ``(ds, sin, cos)`` per key. The grid's ds and mean grade carry rounding
    noise (~1e-12 relative) from the node positions and elevations; stages equal to the key
    decimals share the table of the first of them."""
    exact = np.column_stack([ds, grid.sin_grade, grid.cos_grade])
    rounded = np.column_stack([np.round(ds, KEY_DECIMALS_M), np.round(exact[:, 1:], KEY_DECIMALS_GRADE)])
    _, first, stage_key = np.unique(rounded, axis=0, return_index=True, return_inverse=True)
    return stage_key.reshape(-1).astype(np.int64), exact[first]


def _with_speeds(
    grid: RouteGrid,
    ds_m: float,
    dv_mps: float,
    speeds: FloatArray,
    cap: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    stage_key: IntArray,
    keys: FloatArray,
) -> Layout:
    node_hi = np.searchsorted(speeds, hi + SPEED_SLACK_MPS, side="right").astype(np.int64)
    node_lo = np.minimum(np.searchsorted(speeds, lo - SPEED_SLACK_MPS, side="left"), node_hi).astype(np.int64)
    # Each table is sized for the largest speeds its stages admit.
    rows = np.zeros(keys.shape[0], dtype=np.int64)
    cols = np.zeros(keys.shape[0], dtype=np.int64)
    np.maximum.at(rows, stage_key, node_hi[:-1])
    np.maximum.at(cols, stage_key, node_hi[1:])
    return Layout(grid, ds_m, dv_mps, speeds, cap, lo, hi, node_lo, node_hi, stage_key, keys, rows, cols)


def key_bands(layout: Layout, a_max: float, d_max: float) -> list[tuple[IntArray, IntArray]]:
    """:func:`~solvers.planners.dp.kernel.bands` of every key of ``layout``."""
    return [
        kernel.bands(layout.speeds, int(layout.key_rows[q]), int(layout.key_cols[q]), float(layout.keys[q, 0]),
                     a_max, d_max)
        for q in range(layout.keys.shape[0])
    ]


def subset(layout: Layout, factor: int = 2) -> tuple[Layout, IntArray]:
    """The same stages on a speed grid ``factor`` times coarser: every ``factor``-th uniform speed
    and every cap, as :func:`speed_grid` would lay them at ``factor * dv``. Returns the layout and
    the indices of its speeds in ``layout.speeds``; every path of the coarse grid is one of the fine
    grid's, so its optimum is never lower."""
    speeds = layout.speeds
    fixed = np.isin(speeds, layout.cap_mps)
    on_grid = np.round(speeds / layout.dv_mps).astype(np.int64) % factor == 0
    sub = np.flatnonzero(fixed | on_grid).astype(np.int64)
    coarse = _with_speeds(layout.grid, layout.ds_m, factor * layout.dv_mps, speeds[sub], layout.cap_mps,
                          layout.lo_mps, layout.hi_mps, layout.stage_key, layout.keys)
    return coarse, sub

