"""What a DP request will cost, from its inputs alone: no grid is laid and nothing large allocated.

The route's pieces (between segment ends and stops) give the stages exactly (``ceil(L / ds)`` per
piece, as :meth:`~solvers.route.Route.discretise`) and the speed grid exactly (the caps are the
pieces' limits, the stops and the boundary speeds). The speeds a node admits lie between ``lo(x)``
(braking from v0, accelerating into vf) and ``c(x)``, the lower of the piece's limit and the
envelopes of accelerating out of the previous fixed speed and braking into the next
(``sqrt(F^2 + 2 a x)``, ``sqrt(B^2 + 2 d (L - x))``), sampled at ``_SAMPLES`` points per piece.
Transitions of one stage of step ``ds`` from the speeds ``0 .. c`` on a grid of step ``dv``::

    T(ds, c) = max(A / dv^2, n(c)),
    A = int_0^c [min(sqrt(v^2 + 2 a ds), c) - sqrt(max(0, v^2 - 2 d ds))] dv

(the comfort band of each from-speed, integrated in closed form; ``n(c)`` grid speeds up to
``c``: at least one to-speed per row); a stage admitting ``lo .. c`` has ``T(ds, c) - T(ds, lo)``,
at most ``(n(c) - n(lo))^2``. A table key (stages of the same ``ds`` and grade) holds
``T(ds, c_max)`` entries. From these:

- ``memory_bytes`` = :func:`~solvers.planners.dp.kernel.memory_bytes` of the tables, the policy
  (one small integer per admitted cell) and the buffers; with the grid-error pass, its stages on
  the ``2 dv`` grid held beside the fine tables; a refinement of the speed grid
  (``refine_speed_grid``) counted up to :data:`~solvers.planners.dp.options.REFINE_MEMORY_BYTES`,
  the most the planner refines to by itself. So it bounds the plan's ``peak_memory_bytes``.
- ``work`` = transitions visited by all the passes + table entries.
- ``seconds`` = ``_SETUP_S`` + per node (grid, envelopes, the evaluation of the plan) + per table
  entry (the evaluation model) + per baseline node + passes x (per transition + per admitted
  cell) + the grid-error pass (a gather of its entries and one pass on the ``2 dv`` grid). Passes:
  1 for a fixed ``time_weight_w``, else ``TUNING_PASSES`` (the bracketed root find on beta,
  measured). The constants are fitted to measured CPU times (the comments at ``_SETUP_S``) on the
  WLTC 3b route with the compact EV at the default grid and at ds 4 m / dv 0.02 m/s, a 50 km hilly
  route with the 40 t EV truck and a 1.8 km route with a stop: within 0.73 to 1.55x of the
  measured CPU time of the request (docs/dp.md lists them). A speed-grid refinement is not in
  ``seconds`` (``details["refinement_seconds"]`` bounds it).
- The gear state (``shift_penalty_g``): per-gear tables and one pass over (speed, gear), i.e. the
  gear count times a pass's transitions and cells, and :func:`~solvers.planners.dp.shift.shift_bytes`.

An estimate takes about 1 ms of CPU, also for a 100 km route at ds 0.01 m, dv 0.001 m/s (arithmetic
per piece; the only array of speeds is the speed grid itself). What does not depend on the speed
step (the pieces, the samples of ``lo``/``hi``, the band areas ``A``) is computed once per request;
per speed step only the speed grid and the look-ups of ``n(c)``, each step once (a refinement's
coarse ladder is the plan's grid and its ladder).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.plan import WorkEstimate
from solvers.planners.dp import fastest, gears, kernel
from solvers.planners.dp.gears import GearSearch
from solvers.planners.dp.grid import KEY_DECIMALS_GRADE, KEY_DECIMALS_M, SPEED_SLACK_MPS, uniform_speeds
from solvers.planners.dp.grid_error import COARSENING
from solvers.planners.dp.lanes import LANES
from solvers.planners.dp.options import REFINE_MEMORY_BYTES, DPOptions
from solvers.planners.dp.shift import shift_bytes, shift_options
from solvers.planners.dp.timed import timed_estimate
from solvers.planners.dp.tuning import ladder_factors
from solvers.planners.options import parse_options
from solvers.problem import PlanningProblem

__all__ = ["COARSEST_PASSES_EXPECTED", "GEAR_STATE_PASSES", "LEVEL_PASSES_EXPECTED", "TUNING_PASSES", "estimate"]

FloatArray = npt.NDArray[np.float64]

TUNING_PASSES = 2
"""Passes on the plan's grid a trip-time goal takes after its coarse ladder (measured: 1 to 4,
median 2, on the calibration routes)."""
COARSEST_PASSES_EXPECTED = 5.0
"""Passes on the ladder's coarsest grid (measured 1 to 6; at most ``tuning.COARSEST_PASSES``)."""
LEVEL_PASSES_EXPECTED = 2.5
"""Passes on each finer coarse grid (measured 1 to 3)."""
GEAR_STATE_PASSES = 3.0
"""Passes over (speed, gear) of a trip-time goal with ``shift_penalty_g``: one at the rule's tuned
beta, and where that plan misses the trip time a retuning from there (measured 1 to 6 on the
4 km hilly test route with a stop)."""
# Cap samples per piece (the envelopes out of and into its ends).
_SAMPLES = 8
# Where in a piece (share of its length) the samples are.
_SAMPLE_AT = (np.arange(_SAMPLES) + 0.5) / _SAMPLES
# Tables per graded key (see _keys).
_NOISY_KEY_COPIES = 2
# Positions closer than this are one point (m), as Route.discretise merges them.
_POS_TOL_M = 1e-6
# Minimum speed grid step the planner refines to (m/s): the option's lower bound.
_MIN_DV_MPS = 1e-3

# Seconds per unit, fitted to CPU times measured on the development machine (2 cores, x86_64) in
# a fresh process after one small warm-up plan, as a worker serves requests:
# - a table entry (the evaluation model per transition, in chunks): 41 to 160 ns (the first builds
#   in a process pay page faults for the chunks' temporaries: about 4x the later ones);
# - a pass: 1.2 ns per transition + 6.5 ns per admitted cell (fitted on WLTC, default grid, and
#   the 50 km truck route at ds 1 m; within 1.4x on the others);
# - the grid-error pass: 10 ns per gathered entry + a pass on the coarse grid (0.3 to 0.5 of a pass);
# - per node 0.8 to 2.6 us (grid, envelopes, the plan's evaluation), per baseline node 0.25 to 0.6 us.
_SETUP_S = 2e-3
_NODE_S = 2.5e-6
_ENTRY_S = 1.5e-8
_ENTRY_CHUNKED_S = 8e-8
# A conventional vehicle's table entry: with gear_search "exhaustive" the rule over every gear per
# transition (measured 3.8e-7 to 6.4e-7 s on the shared machine under load, against 2e-8 s for the
# electric truck); with "table" one envelope lookup (2.6e-8 s against the electric truck's 2e-8 in
# the same process), plus per pair of the union bands its ordering (~1.8e-7 s) and per distinct mean
# speed its envelope (~2e-5 to 3e-5 s; the 118 km benchmark grid: 137 k pairs, 2 162 speeds).
_ENTRY_CONVENTIONAL_S = 5e-7
_ENTRY_ENVELOPE_S = 2e-8
_PAIR_S = 2e-7
_SUM_S = 3e-5
_BASELINE_NODE_S = 4e-7
_TRANSITION_S = 1.2e-9
_CELL_S = 6.5e-9
_GATHER_ENTRY_S = 1e-8
# The gear state (shift_penalty_g): its per-gear fill ~440 ns per entry (all 12 gears; as the
# exhaustive rule), its pass ~1.75 rule passes per gear (measured: 10 km with a stop, ds 20 m,
# dv 0.1 m/s, the 12-speed truck: 300 ms against 14 ms, wall time under load).
_GEAR_PASS_FACTOR = 1.75


@dataclass(frozen=True, slots=True)
class _Shape:
    """Counts of one grid (see the module docstring)."""

    stages: int
    speeds: int
    cells: float
    transitions: float
    entries: float
    keys: int
    key_rows: float
    pairs: float
    sums: float
    dv_mps: float

    def memory_bytes(self, *, evaluated: bool = True, chain: bool = False) -> int:
        """Bytes of this grid's stages; ``chain``: with the fastest profile's chain (the plan's grid)."""
        itemsize = _policy_itemsize(self.speeds + 1)
        extra = fastest.chain_bytes(self.stages, self.dv_mps) if chain else 0
        return extra + kernel.memory_bytes(int(self.entries), int(self.key_rows), int(self.cells), itemsize,
                                           self.speeds, self.stages + 1, evaluated=evaluated)


@dataclass(frozen=True, slots=True)
class _Geometry:
    """What does not depend on the speed step: the caps (the speed grid's fixed speeds), and per
    piece its step count, step (m) and the highest and lowest admitted speed at ``_SAMPLES``
    points (m/s); per table key its step, highest cap and copies. With the parts of ``T(ds, c)``
    free of ``dv`` (computed once, for every grid of the request), for the speeds ``c`` = ``hi``
    (flattened), ``lo`` where positive (at the flat indices ``lo_at``) and the keys' caps, in that
    order: the band areas ``A`` (m^2/s^2) and ``c`` plus the slack (looked up as ``n(c)``);
    ``above``: the positive ``lo`` minus the slack (the rows below them)."""

    fixed_mps: FloatArray
    count: npt.NDArray[np.int64]
    ds_m: FloatArray
    hi_mps: FloatArray
    lo_mps: FloatArray
    key_ds_m: FloatArray
    key_cap_mps: FloatArray
    key_copies: FloatArray
    area: FloatArray
    at_most_mps: FloatArray
    above_mps: FloatArray
    fixed_at_most: npt.NDArray[np.intp]  # fixed speeds <= at_most_mps
    fixed_below: npt.NDArray[np.intp]  # fixed speeds < above_mps
    lo_at: npt.NDArray[np.intp]
    share: FloatArray  # stages per sample of each piece, (pieces, 1)
    stages: int
    keys: int


def _geometry(problem: PlanningProblem, ds_m: float) -> _Geometry:
    route, pref = problem.route, problem.preferences
    a, d = pref.max_accel_mps2, pref.max_decel_mps2
    stops = np.array([st.s_m for st in route.stops], dtype=float)
    points = np.unique(np.concatenate([route.breaks_m, stops]))
    points = points[np.concatenate([[True], np.diff(points) > _POS_TOL_M])]
    points[-1] = route.length_m
    length = np.diff(points)
    count = np.maximum(1, np.ceil(length / ds_m - 1e-9)).astype(np.int64)
    seg = route.segment_at(0.5 * (points[:-1] + points[1:]))
    cap = route.effective_speed_limit_mps[seg] * (1.0 - pref.speed_reduction)
    # The cap at each fixed point: the lower neighbour's limit, 0 at a stop, the boundary speeds.
    point_cap = np.empty(points.size)
    point_cap[1:-1] = np.minimum(cap[:-1], cap[1:])
    if stops.size:
        near = np.minimum(np.searchsorted(points, stops), points.size - 1)
        for cand in (near, np.maximum(near - 1, 0)):
            hit = np.abs(points[cand] - stops) <= _POS_TOL_M
            point_cap[cand[hit]] = 0.0
    point_cap[0], point_cap[-1] = problem.v0, problem.vf
    hi, lo = _sampled_bounds(problem, points, cap, point_cap)
    ds = length / count
    grade = route.grade_rad[seg]
    key_ds, key_cap, copies = _keys(ds, np.sin(grade), np.cos(grade), count, hi.max(axis=1))
    fixed = np.unique(np.concatenate([point_cap, cap[count >= 2]]))
    # Only the samples with lo > 0 have rows below lo (none on a cycle from and to a standstill).
    lo_flat = lo.reshape(-1)
    lo_at = np.flatnonzero(lo_flat > 0)
    ds_all = np.concatenate([np.repeat(ds, _SAMPLES), np.repeat(ds, _SAMPLES)[lo_at], key_ds])
    c_all = np.concatenate([hi.reshape(-1), lo_flat[lo_at], key_cap])
    return _Geometry(
        fixed, count, ds, hi, lo, key_ds, key_cap, copies, area=_band_area(ds_all, c_all, a, d),
        at_most_mps=c_all + SPEED_SLACK_MPS, above_mps=lo_flat[lo_at] - SPEED_SLACK_MPS, lo_at=lo_at,
        fixed_at_most=np.searchsorted(fixed, c_all + SPEED_SLACK_MPS, side="right"),
        fixed_below=np.searchsorted(fixed, lo_flat[lo_at] - SPEED_SLACK_MPS, side="left"),
        share=count[:, None] / _SAMPLES,
        stages=int(count.sum()), keys=int(copies.sum()),
    )


def _envelope(bound: FloatArray, gain: FloatArray) -> FloatArray:
    """``e[0] = bound[0]``, ``e[k] = min(bound[k], sqrt(e[k-1]^2 + gain[k-1]))``: in squares a
    running minimum of ``bound^2 - cumsum(gain)``."""
    acc = np.zeros(gain.size + 1)
    np.cumsum(gain, out=acc[1:])
    return np.asarray(np.sqrt(np.maximum(np.minimum.accumulate(bound**2 - acc) + acc, 0.0)), dtype=float)


def _sampled_bounds(
    problem: PlanningProblem, points: FloatArray, cap: FloatArray, point_cap: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Highest and lowest admitted speed (m/s) at ``_SAMPLES`` points of each piece: its cap and the
    envelopes out of its start and into its end; above braking from v0 and accelerating into vf."""
    pref = problem.preferences
    a, d = pref.max_accel_mps2, pref.max_decel_mps2
    length = np.diff(points)
    end_bound, start_bound = point_cap.copy(), point_cap.copy()
    np.minimum(point_cap[1:], cap, out=end_bound[1:])
    np.minimum(point_cap[:-1], cap, out=start_bound[:-1])
    fwd = _envelope(end_bound, 2 * a * length)  # at each point, accelerating from v0 within the caps
    bwd = _envelope(start_bound[::-1], 2 * d * length[::-1])[::-1]  # braking into every later cap
    x = _SAMPLE_AT
    L = length[:, None]
    ends = np.minimum(fwd, bwd)
    hi = np.minimum(np.minimum(cap[:, None], np.sqrt(ends[:-1, None] ** 2 + 2 * a * x * L)),
                    np.sqrt(ends[1:, None] ** 2 + 2 * d * (1 - x) * L))
    if problem.v0 == 0 and problem.vf == 0:  # both terms below are <= 0 (s within the route)
        return hi, np.zeros(hi.shape)
    s = points[:-1, None] + x * L
    total = problem.route.length_m
    lo = np.sqrt(np.maximum(0.0, np.maximum(problem.v0**2 - 2 * d * s, problem.vf**2 - 2 * a * (total - s))))
    return hi, np.minimum(lo, hi)


def _keys(
    ds: FloatArray, sin: FloatArray, cos: FloatArray, count: npt.NDArray[np.int64], piece_cap: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Step (m), highest cap (m/s) and table copies of each (ds, grade) key. On a graded piece the
    mean grade per stage comes from the elevation with ~1e-12 of rounding noise, which splits its
    key in about two (measured: 1.3 to 2.0 per key, at most 3, on a 118 km hilly route)."""
    rounded = (np.round(ds, KEY_DECIMALS_M), np.round(sin, KEY_DECIMALS_GRADE), np.round(cos, KEY_DECIMALS_GRADE))
    # The keys in the order of np.unique(rows, axis=0) (lexicographic), at a fraction of its cost.
    order = np.lexsort(rounded[::-1])
    cols = [r[order] for r in rounded]
    first = np.ones(ds.size, dtype=bool)
    first[1:] = (cols[0][1:] != cols[0][:-1]) | (cols[1][1:] != cols[1][:-1]) | (cols[2][1:] != cols[2][:-1])
    key_of = np.empty(ds.size, dtype=np.int64)
    key_of[order] = np.cumsum(first) - 1
    n_keys = int(key_of.max()) + 1
    key_cap = np.zeros(n_keys)
    np.maximum.at(key_cap, key_of, piece_cap)
    key_ds = np.zeros(n_keys)
    key_ds[key_of] = ds
    stages = np.bincount(key_of, weights=count, minlength=n_keys)
    graded = np.zeros(n_keys, dtype=bool)
    graded[key_of] = sin != 0
    return key_ds, key_cap, np.where(graded, np.minimum(stages, _NOISY_KEY_COPIES), 1.0)


def _band_area(ds: FloatArray, c: FloatArray, a: float, d: float) -> FloatArray:
    """``A`` of the module docstring (m^2/s^2) per (ds, c), in closed form."""
    ka, kd = 2 * (a + kernel.BAND_SLACK_MPS2) * ds, 2 * (d + kernel.BAND_SLACK_MPS2) * ds

    def up_integral(v: FloatArray, k: FloatArray) -> FloatArray:  # int sqrt(v^2 + k) dv
        r = np.sqrt(v * v + k)
        return 0.5 * (v * r + k * np.log((v + r) / np.sqrt(k)))

    def down_integral(v: FloatArray, k: FloatArray) -> FloatArray:  # int_{sqrt k}^v sqrt(u^2 - k) du
        r = np.sqrt(np.maximum(v * v - k, 0.0))
        return 0.5 * (v * r - k * np.log(np.maximum(v + r, np.sqrt(k)) / np.sqrt(k)))

    v_star = np.sqrt(np.maximum(c * c - ka, 0.0))  # above it the band is cut at the cap
    upper = up_integral(v_star, ka) + c * (c - v_star)
    lower = np.where(c * c > kd, down_integral(np.maximum(c, np.sqrt(kd)), kd), 0.0)
    return np.asarray(upper - lower, dtype=float)


def _shape(geo: _Geometry, dv_mps: float) -> _Shape:
    """The counts of the grid of step ``dv_mps`` (m/s): the band areas are the geometry's, so per
    grid only the speed grid and its look-ups (``n(c)``, the rows below ``lo``)."""
    # The speed grid is these and the fixed speeds (none equal): its speeds <= c are the ones of each.
    uniform = uniform_speeds(dv_mps, geo.fixed_mps)
    n_speeds = uniform.size + geo.fixed_mps.size
    shape, size, m = geo.hi_mps.shape, geo.hi_mps.size, geo.lo_at.size
    at_most = np.searchsorted(uniform, geo.at_most_mps, side="right") + geo.fixed_at_most  # n(c)
    per_stage = np.maximum(geo.area / dv_mps**2, at_most)  # T(ds, c)
    hi_n, hi_t, key_n, key_t = at_most[:size], per_stage[:size], at_most[size + m:], per_stage[size + m:]
    # Rows between lo and hi, each band cut to the next node's admitted speeds (below lo = 0: none
    # below, no band to take off).
    if m:
        below = np.zeros(size)
        below[geo.lo_at] = np.searchsorted(uniform, geo.above_mps, side="left") + geo.fixed_below
        lo_t = np.zeros(size)
        lo_t[geo.lo_at] = per_stage[size:size + m]
        admitted = np.maximum(hi_n - below, 1.0).reshape(shape)
        band = np.minimum(hi_t.reshape(shape) - lo_t.reshape(shape), admitted**2)
    else:
        admitted = np.maximum(hi_n, 1.0).reshape(shape)
        band = np.minimum(hi_t.reshape(shape), admitted**2)
    widest = float(key_t.max())
    return _Shape(
        stages=geo.stages,
        speeds=n_speeds,
        cells=float((geo.share * admitted).sum()),
        transitions=float((geo.share * np.maximum(band, 1.0)).sum()),
        entries=float((geo.key_copies * key_t).sum()),
        keys=geo.keys,
        key_rows=float((geo.key_copies * key_n).sum()),
        # An engine's fill: the pairs of the union of the keys' bands (the widest key's, about), and
        # their distinct sums (two per grid step on the uniform grid, and one per speed and cap).
        pairs=widest,
        sums=float(min(widest, n_speeds * (2 + geo.fixed_mps.size))),
        dv_mps=dv_mps,
    )


def _shape_at(geo: _Geometry, shapes: dict[float, _Shape], dv_mps: float) -> _Shape:
    """:func:`_shape` once per speed step: a refinement's ladder is the plan's grid and its ladder."""
    if dv_mps not in shapes:
        shapes[dv_mps] = _shape(geo, dv_mps)
    return shapes[dv_mps]


@functools.lru_cache(maxsize=64)
def _policy_itemsize(n_speeds: int) -> int:
    return np.dtype(kernel.policy_dtype(n_speeds)).itemsize


def _baseline_nodes(problem: PlanningProblem) -> float:
    """Nodes of the baseline's evaluation: the cycle's samples, or the heuristic driver's grid."""
    if problem.reference_time_s is not None:
        return float(len(problem.reference_time_s))
    length = problem.route.length_m
    return length / max(1.0, length / 200_000)


@dataclass(frozen=True, slots=True)
class _Request:
    """The grids of one request and the passes expected on each: the plan's (``fine``), the
    tuning's coarse ladder (``ladder``: shape and expected passes, coarsest first) and the
    grid-error pass's 2x grid (``error``, None without it); ``chunked``: tables in NumPy chunks;
    ``engine``: an engine's ``gear_search`` (None for an electric drive)."""

    fine: _Shape
    fine_passes: float
    ladder: tuple[tuple[_Shape, float], ...]
    error: _Shape | None
    chunked: bool
    engine: GearSearch | None = None
    chain: bool = True  # the fastest profile's chain on the plan's grid (options.fastest_profile)
    gears: int = 0  # the gear state's gear count (options.shift_penalty_g), 0 without it
    gear_passes: float = 0.0  # passes over (speed, gear) expected

    @property
    def coarse(self) -> list[_Shape]:
        """Every coarse grid held beside the plan's (the 2x one once, when it is both)."""
        out = [shape for shape, _ in self.ladder]
        if self.error is not None and all(self.error is not shape for shape in out):
            out.append(self.error)
        return out

    @property
    def passes(self) -> float:
        return self.fine_passes + sum(n for _, n in self.ladder) + (self.error is not None)

    def seconds(self, problem: PlanningProblem) -> float:
        fine = self.fine
        entry_s = _ENTRY_CHUNKED_S if self.chunked else _ENTRY_S
        t = _SETUP_S + _NODE_S * (fine.stages + 1)
        if self.engine == "exhaustive":
            entry_s = _ENTRY_CONVENTIONAL_S
        elif self.engine is not None:
            entry_s = _ENTRY_ENVELOPE_S
            t += _PAIR_S * fine.pairs + _SUM_S * fine.sums
        t += entry_s * fine.entries
        t += _BASELINE_NODE_S * _baseline_nodes(problem)
        t += self.fine_passes * _pass_s(fine)
        t += sum(n * _pass_s(shape) for shape, n in self.ladder)
        t += sum(_GATHER_ENTRY_S * shape.entries for shape in self.coarse)
        if self.error is not None:
            t += _pass_s(self.error)
        if self.gears:  # the per-gear tables (one forced gear each) and the final pass over (speed, gear)
            t += _ENTRY_CONVENTIONAL_S * fine.entries
            t += self.gear_passes * self.gears * _GEAR_PASS_FACTOR * _pass_s(fine)
        return t

    def peak_bytes(self, evaluated_nodes: float) -> int:
        """The most held at once: the tables as they are built, or the tables with the coarse
        grids and the evaluations of ``evaluated_nodes`` (the plan's and the baseline's)."""
        held = self.fine.memory_bytes(evaluated=False, chain=self.chain) + sum(
            c.memory_bytes(evaluated=False) for c in self.coarse)
        held += int(kernel.EVALUATION_BYTES_PER_NODE * evaluated_nodes)
        fill = gears.envelope_bytes(int(self.fine.pairs), int(self.fine.sums)) if self.engine is not None else 0
        if self.gears:  # the gear state's tables, policies and values, held beside the plan's tables
            f = self.fine
            held += shift_bytes(int(f.entries), int(f.cells), f.speeds, self.gears)
        return max(self.fine.memory_bytes(evaluated=self.chunked, chain=self.chain) + fill, held)

    @property
    def work(self) -> float:
        w = self.fine_passes * self.fine.transitions + self.fine.entries
        w += sum(n * shape.transitions for shape, n in self.ladder)
        w += sum(shape.entries for shape in self.coarse)
        w += self.gears * (self.gear_passes * self.fine.transitions + self.fine.entries)
        return w + (self.error.transitions if self.error is not None else 0.0)


def _pass_s(shape: _Shape) -> float:
    return _TRANSITION_S * shape.transitions + _CELL_S * shape.cells


def _request(
    problem: PlanningProblem, geo: _Geometry, opts: DPOptions, fine: _Shape, shapes: dict[float, _Shape], chunked: bool
) -> _Request:
    """The grids of a request on ``fine`` (its ``dv_mps``); ``shapes``: the grids computed so far, by step."""
    dv = fine.dv_mps

    def at(factor: int) -> _Shape:
        return _shape_at(geo, shapes, factor * dv)

    tuned = problem.preferences.time_weight_w is None
    factors = ladder_factors(opts.ds_m, dv) if tuned else []
    ladder = tuple((at(f), COARSEST_PASSES_EXPECTED if i == 0 else LEVEL_PASSES_EXPECTED)
                   for i, f in enumerate(factors))
    engine = None if problem.vehicle.is_electric else opts.gear_search
    n_gears = int(getattr(problem.vehicle.powertrain, "gear_count", 0)) if opts.shift_penalty_g is not None else 0
    return _Request(fine, TUNING_PASSES if tuned else 1, ladder, at(COARSENING) if opts.grid_error else None,
                    chunked, engine=engine, chain=opts.fastest_profile, gears=n_gears,
                    gear_passes=GEAR_STATE_PASSES if tuned else 1.0)


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | DPOptions | None = None) -> WorkEstimate:
    """Memory (bytes), work, seconds and nodes of ``plan(problem, options)``, from the inputs alone
    (see the module docstring for the formulas); validates ``options`` as ``plan`` does."""
    opts = shift_options(problem, parse_options(DPOptions, options))
    if problem.route.signals:  # the time-expanded pass (docs/signals.md)
        return _signals_estimate(problem, opts)
    geo = _geometry(problem, opts.ds_m)
    chunked = kernel.chunked(problem.vehicle)
    shapes: dict[float, _Shape] = {}
    req = _request(problem, geo, opts, _shape_at(geo, shapes, opts.dv_mps), shapes, chunked)
    fine = req.fine
    evaluated = fine.stages + 1 + _baseline_nodes(problem)
    memory = req.peak_bytes(evaluated)
    refine_s = 0.0
    dv = opts.dv_mps / 2
    # A refinement (only after a dead end) goes on while the finer grid fits the planner's own cap.
    fits = fine.memory_bytes(evaluated=chunked, chain=req.chain) <= REFINE_MEMORY_BYTES
    for _ in range(opts.refine_speed_grid if fits else 0):
        if dv < _MIN_DV_MPS:
            break
        finest = _shape_at(geo, shapes, dv)  # its coarse grids only when it fits
        if finest.memory_bytes(evaluated=chunked, chain=req.chain) > REFINE_MEMORY_BYTES:
            break
        finer = _request(problem, geo, opts, finest, shapes, chunked)
        memory = max(memory, finer.peak_bytes(finer.fine.stages + 1 + _baseline_nodes(problem)))
        refine_s += finer.seconds(problem)
        dv /= 2
    coarse_bytes = float(sum(c.memory_bytes(evaluated=False) for c in req.coarse))
    details = {
        "stages": float(fine.stages), "speeds": float(fine.speeds), "cells": fine.cells,
        "transitions_per_pass": fine.transitions, "table_entries": fine.entries, "tables": float(fine.keys),
        "passes": float(req.passes), "passes_fine": float(req.fine_passes),
        "passes_coarse": float(req.passes - req.fine_passes),
        "table_bytes": 16.0 * fine.entries + 40.0 * fine.key_rows,
        "policy_bytes": fine.cells * _policy_itemsize(fine.speeds),
        # A multi-goal request (a trade-off) solves LANES betas per pass: a policy and values per lane.
        "lanes_bytes": float(LANES * (fine.cells * _policy_itemsize(fine.speeds)
                                      + 16 * (fine.speeds + 1) + 8 * fine.stages)),
        "transient_bytes": float(kernel.transient_bytes(int(fine.entries))) if chunked else 0.0,
        "grid_error_bytes": float(req.error.memory_bytes(evaluated=False)) if req.error is not None else 0.0,
        "coarse_bytes": coarse_bytes,
        "gear_state_bytes": float(shift_bytes(int(fine.entries), int(fine.cells), fine.speeds, req.gears))
        if req.gears else 0.0,
        "refinement_seconds": refine_s,
    }
    nodes = fine.stages + 1 + sum(st.dwell_s > 0 for st in problem.route.stops)
    return WorkEstimate(memory_bytes=int(memory), work=float(req.work), seconds=req.seconds(problem), nodes=nodes,
                        details=details)


def _signals_estimate(problem: PlanningProblem, opts: DPOptions) -> WorkEstimate:
    """:func:`~solvers.planners.dp.timed.timed_estimate` as a :class:`WorkEstimate`."""
    d = timed_estimate(problem, opts.signal_ds_m, opts.signal_dv_mps, opts.time_step_s)
    return WorkEstimate(memory_bytes=int(d["memory_bytes"]), work=d["transitions"] + d["table_entries"],
                        seconds=d["seconds"], nodes=int(d["nodes"]), details={**d, "passes": 1.0})
