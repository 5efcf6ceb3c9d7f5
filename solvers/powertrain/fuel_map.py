"""An engine's fuel map: scattered points (speed, torque, fuel rate), linear on their Delaunay triangulation.

This is what VECTO does with its ``.vmap`` files, and what scipy's ``LinearNDInterpolator`` computes
(the reference: :meth:`FuelMap.reference`). The map is never extrapolated: a point outside the
points' convex hull has no fuel rate (NaN), and the engine refuses a map that does not cover its
operating range (:mod:`solvers.powertrain.engine`).

The triangulation is built on axes rescaled to [0, 1] (``rescale=True``), so it does not depend on
the unit of speed (rad/s or rpm). For speed, the compiled :func:`fuel_rate` locates the triangle
through a bucket grid and evaluates the same barycentric weights (scipy's ``transform``) as the
reference; a test proves the two equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay, QhullError

from solvers.errors import ProblemError

__all__ = ["FuelMap", "fuel_rate"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Cells per axis of the bucket grid that locates triangles (a few triangles per cell).
_BUCKETS = 64
# Barycentric tolerance of "inside a triangle" (scipy's find_simplex uses 100 DBL_EPSILON).
_INSIDE_EPS = 100 * np.finfo(float).eps


@dataclass(frozen=True, slots=True)
class FuelMap:
    """Fuel rate (kg/s) at scattered points of engine speed (rad/s) and torque (N m).

    ``loc`` names the field in errors (the file's ``engine.fuel_map``).
    """

    speed_radps: tuple[float, ...]
    torque_nm: tuple[float, ...]
    fuel_kg_per_s: tuple[float, ...]
    loc: tuple[str, ...] = ("engine", "fuel_map")
    # Derived (not compared): the compiled lookup's arrays.
    tables: tuple[FloatArray, ...] = field(init=False, repr=False, compare=False)
    buckets: tuple[IntArray, IntArray] = field(init=False, repr=False, compare=False)
    # The same in one array (:func:`_pack`), what :func:`fuel_rate` reads.
    lookup: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.speed_radps, dtype=float)
        t = np.asarray(self.torque_nm, dtype=float)
        f = np.asarray(self.fuel_kg_per_s, dtype=float)
        if not (w.ndim == 1 and w.size >= 3 and t.shape == w.shape and f.shape == w.shape):
            raise ProblemError(
                f"needs at least 3 points and one speed, torque and fuel value per point; got "
                f"{w.size}, {t.size} and {f.size} values", self.loc)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise ProblemError("must hold finite numbers only", self.loc)
        if np.any(f < 0):
            i = int(np.argmin(f))
            raise ProblemError(f"fuel rates must be >= 0; point {i} has {f[i]:g}", self.loc)
        pts = np.stack([w, t], axis=1)
        if np.unique(pts, axis=0).shape[0] != pts.shape[0]:
            raise ProblemError("has repeated (speed, torque) points", self.loc)
        # scipy's rescaling (mean offset, range scale): the same input to Qhull, the same triangles.
        offset, scale = pts.mean(axis=0), np.ptp(pts, axis=0)
        if np.any(scale <= 0):
            raise ProblemError("points must span a range of speeds and of torques", self.loc)
        try:
            tri = Delaunay((pts - offset) / scale)
        except QhullError as exc:
            raise ProblemError(f"cannot be triangulated (points collinear?): {exc}".splitlines()[0], self.loc) from None
        simplices = np.ascontiguousarray(tri.simplices, dtype=np.int64)
        transform = np.ascontiguousarray(tri.transform, dtype=float)  # (n_tri, 3, 2)
        unit = (pts - pts.min(axis=0)) / scale  # [0, 1]^2, for the bucket grid
        lo = unit[simplices].min(axis=1)
        hi = unit[simplices].max(axis=1)
        # Bucket grid: each cell lists the triangles whose bounding box meets it (CSR arrays).
        c_lo = np.clip(np.floor(lo * _BUCKETS - 1e-9).astype(np.int64), 0, _BUCKETS - 1)
        c_hi = np.clip(np.floor(hi * _BUCKETS + 1e-9).astype(np.int64), 0, _BUCKETS - 1)
        ptr, idx = _build_buckets(c_lo, c_hi)
        # offset holds scipy's offset (x, y) and the bucket grid's origin in those coordinates (x0, y0).
        origin = (pts.min(axis=0) - offset) / scale
        offset4 = np.array([offset[0], offset[1], origin[0], origin[1]], dtype=float)
        object.__setattr__(self, "tables", (offset4, scale.astype(float), transform,
                                            simplices.astype(float), f.copy()))
        object.__setattr__(self, "buckets", (ptr, idx))
        object.__setattr__(self, "lookup", _pack(offset4, scale.astype(float), transform, f[simplices], ptr, idx))

    @property
    def speed_range_radps(self) -> tuple[float, float]:
        """Lowest and highest speed of the points (rad/s)."""
        return min(self.speed_radps), max(self.speed_radps)

    def reference(self) -> LinearNDInterpolator:
        """scipy's interpolant of the same points (NaN outside the hull): the definition the
        compiled lookup is tested against."""
        pts = np.stack([self.speed_radps, self.torque_nm], axis=1)
        return LinearNDInterpolator(pts, np.asarray(self.fuel_kg_per_s), rescale=True)

    def __call__(self, speed_radps: FloatArray | float, torque_nm: FloatArray | float) -> FloatArray:
        """Fuel rate (kg/s) at the points given, NaN outside the map."""
        w, t = np.broadcast_arrays(np.asarray(speed_radps, dtype=float), np.asarray(torque_nm, dtype=float))
        out = np.empty(w.size)
        _fuel_many(np.ascontiguousarray(w.ravel()), np.ascontiguousarray(t.ravel()), self.lookup, out)
        return out.reshape(w.shape)

    def kernel_args(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray, IntArray]:
        """The lookup (:attr:`lookup`, the one array :func:`fuel_rate` takes after the query point;
        its first four entries are the offset and origin) and the tables it packs: scale,
        barycentric transforms, triangles, values, bucket pointers and bucket triangles."""
        _, scale, transform, simplices, values = self.tables
        return self.lookup, scale, transform, simplices, values, self.buckets[0], self.buckets[1]

    def covers(self, speed_radps: FloatArray, torque_nm: FloatArray) -> npt.NDArray[np.bool_]:
        """Whether each point lies inside the map (on its triangulation)."""
        return np.asarray(np.isfinite(self(speed_radps, torque_nm)))


@numba.njit(cache=True, nogil=True)
def _build_buckets(c_lo: IntArray, c_hi: IntArray) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    """CSR lists of the triangles whose cell ranges ``c_lo..c_hi`` (inclusive, per axis) meet each cell."""
    n_cells = _BUCKETS * _BUCKETS
    count = np.zeros(n_cells + 1, dtype=np.int64)
    for k in range(c_lo.shape[0]):
        for i in range(c_lo[k, 0], c_hi[k, 0] + 1):
            for j in range(c_lo[k, 1], c_hi[k, 1] + 1):
                count[i * _BUCKETS + j + 1] += 1
    ptr = np.cumsum(count)
    idx = np.empty(ptr[-1], dtype=np.int64)
    fill = ptr[:-1].copy()
    for k in range(c_lo.shape[0]):
        for i in range(c_lo[k, 0], c_hi[k, 0] + 1):
            for j in range(c_lo[k, 1], c_hi[k, 1] + 1):
                c = i * _BUCKETS + j
                idx[fill[c]] = k
                fill[c] += 1
    return ptr, idx


# The lookup's layout: offset and origin (4), scale (2), where the triangles' rows start (1), the
# bucket pointers (_BUCKETS^2 + 1), a row of 9 per triangle (its transform T00, T01, T10, T11, r0,
# r1 and its vertices' fuel rates), the bucket triangles. One array, not seven: a compiled helper
# inlined with seven array arguments counted references on each per call (2.5x the lookup's time).
_L_ROWS_AT = 6
_L_PTR = 7
_L_TRI = _L_PTR + _BUCKETS * _BUCKETS + 1


def _pack(offset4: FloatArray, scale: FloatArray, transform: FloatArray, vertex_fuel: FloatArray, ptr: IntArray,
          idx: IntArray) -> FloatArray:
    """The lookup array of :func:`fuel_rate` (layout above; indices as floats, exact below 2^53)."""
    n_tri = transform.shape[0]
    rows = np.column_stack([transform[:, 0, 0], transform[:, 0, 1], transform[:, 1, 0], transform[:, 1, 1],
                            transform[:, 2, 0], transform[:, 2, 1], vertex_fuel]).ravel()
    head = np.concatenate([offset4, scale, [float(_L_TRI + 9 * n_tri)]])
    return np.ascontiguousarray(np.concatenate([head, ptr.astype(float), rows, idx.astype(float)]))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def fuel_rate(w: float, t: float, lk: FloatArray) -> float:  # pragma: no cover - compiled; tested
    """Fuel rate (kg/s) at engine speed ``w`` (rad/s) and torque ``t`` (N m) from the map's
    :attr:`FuelMap.lookup` ``lk``; NaN outside the map (equality with LinearNDInterpolator is tested)."""
    x = (w - lk[0]) / lk[4]
    y = (t - lk[1]) / lk[5]
    u = x - lk[2]
    z = y - lk[3]
    if not (-1e-12 <= u <= 1 + 1e-12 and -1e-12 <= z <= 1 + 1e-12):
        return math.nan
    i = min(max(int(u * _BUCKETS), 0), _BUCKETS - 1)  # u >= -1e-12: truncation is floor here
    j = min(max(int(z * _BUCKETS), 0), _BUCKETS - 1)
    cell = _L_PTR + i * _BUCKETS + j
    at = int(lk[_L_ROWS_AT])
    for p in range(int(lk[cell]), int(lk[cell + 1])):
        b = _L_TRI + 9 * int(lk[at + p])
        dx = x - lk[b + 4]
        dy = y - lk[b + 5]
        c0 = lk[b] * dx + lk[b + 1] * dy
        c1 = lk[b + 2] * dx + lk[b + 3] * dy
        c2 = 1.0 - c0 - c1
        if c0 >= -_INSIDE_EPS and c1 >= -_INSIDE_EPS and c2 >= -_INSIDE_EPS:
            value: float = c0 * lk[b + 6] + c1 * lk[b + 7] + c2 * lk[b + 8]
            return value
    return math.nan


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fuel_many(w: FloatArray, t: FloatArray, lk: FloatArray, out: FloatArray) -> None:  # pragma: no cover - compiled
    for q in range(w.size):
        out[q] = fuel_rate(w[q], t[q], lk)
