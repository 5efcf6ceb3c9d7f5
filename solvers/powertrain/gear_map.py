"""The optimal-gear fuel rate tabulated on a (speed, wheel force) grid, once per vehicle.

Hamednia et al. (Sec. IV-A, eq. 36) solve the gear choice offline as a function of speed and force
(the bottom level of their bi-level program) so that the top level sees one smooth-ish map
``mdot*(v, F)`` instead of an integer variable. :func:`gear_map` builds that table from the exact
rule of :class:`~solvers.powertrain.conventional.ConventionalPowertrain` (cached per powertrain);
:meth:`GearMap.fuel_rate` interpolates it bilinearly, and :meth:`GearMap.accuracy` says how far the
table is from the exact rule at points between its nodes.

Cells that straddle a discontinuity of the rule (a gear change's jump, the fuel cut-off at zero
engine torque, the full-load edge) interpolate across it; the accuracy statistics report that.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from solvers.powertrain.conventional import ConventionalPowertrain

__all__ = ["GearMap", "GearMapAccuracy", "gear_map"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

SPEED_STEP_MPS = 0.25
FORCE_STEPS = 241


@dataclass(frozen=True, slots=True)
class GearMapAccuracy:
    """The table against the exact rule at random feasible points: relative error of the fuel rate
    (median, 95th percentile, max) where the exact rate is positive, the share of points whose
    gear at the nearest node differs from the exact choice, and the points compared."""

    median_rel: float
    p95_rel: float
    max_rel: float
    gear_mismatch_share: float
    points: int


@dataclass(frozen=True, slots=True, eq=False)
class GearMap:
    """Exact-rule fuel rate (kg/s, NaN where no gear can drive) and gear at grid nodes
    ``speed_mps`` x ``force_n``."""

    speed_mps: FloatArray
    force_n: FloatArray
    fuel_kg_per_s: FloatArray
    gear: IntArray

    def fuel_rate(self, speed_mps: FloatArray, force_n: FloatArray) -> FloatArray:
        """Bilinear interpolation of the table (kg/s); NaN outside it or next to an infeasible node."""
        v = np.asarray(speed_mps, dtype=float)
        f = np.asarray(force_n, dtype=float)
        sv, sf = self.speed_mps, self.force_n
        i = np.clip(np.searchsorted(sv, v, side="right") - 1, 0, sv.size - 2)
        j = np.clip(np.searchsorted(sf, f, side="right") - 1, 0, sf.size - 2)
        x = (v - sv[i]) / (sv[i + 1] - sv[i])
        y = (f - sf[j]) / (sf[j + 1] - sf[j])
        t = self.fuel_kg_per_s
        out = ((1 - x) * (1 - y) * t[i, j] + x * (1 - y) * t[i + 1, j] + (1 - x) * y * t[i, j + 1]
               + x * y * t[i + 1, j + 1])
        inside = (v >= sv[0]) & (v <= sv[-1]) & (f >= sf[0]) & (f <= sf[-1])
        return np.asarray(np.where(inside, out, np.nan), dtype=float)

    def gear_at(self, speed_mps: FloatArray, force_n: FloatArray) -> IntArray:
        """The tabulated gear at the nearest node."""
        v = np.asarray(speed_mps, dtype=float)
        f = np.asarray(force_n, dtype=float)
        i = np.clip(np.rint(np.interp(v, self.speed_mps, np.arange(self.speed_mps.size))).astype(int), 0, None)
        j = np.clip(np.rint(np.interp(f, self.force_n, np.arange(self.force_n.size))).astype(int), 0, None)
        return np.asarray(self.gear[i, j], dtype=np.int64)

    def accuracy(self, pt: ConventionalPowertrain, samples: int = 20000, seed: int = 0) -> GearMapAccuracy:
        """Compare with the exact rule of ``pt`` at ``samples`` random points inside the table."""
        rng = np.random.default_rng(seed)
        v = rng.uniform(self.speed_mps[0], self.speed_mps[-1], samples)
        f = rng.uniform(self.force_n[0], self.force_n[-1], samples)
        exact = pt.respond(v, f)
        assert exact.fuel_rate_kg_per_s is not None and exact.gear is not None
        approx = self.fuel_rate(v, f)
        ok = ~exact.miss & np.isfinite(approx) & (exact.fuel_rate_kg_per_s > 0)
        rel = np.abs(approx[ok] - exact.fuel_rate_kg_per_s[ok]) / exact.fuel_rate_kg_per_s[ok]
        mismatch = float(np.mean(self.gear_at(v[ok], f[ok]) != exact.gear[ok])) if ok.any() else 0.0
        if not ok.any():
            return GearMapAccuracy(np.nan, np.nan, np.nan, mismatch, 0)
        return GearMapAccuracy(float(np.median(rel)), float(np.percentile(rel, 95)), float(rel.max()), mismatch,
                               int(ok.sum()))


@lru_cache(maxsize=8)
def gear_map(pt: ConventionalPowertrain, speed_step_mps: float = SPEED_STEP_MPS,
             force_steps: int = FORCE_STEPS) -> GearMap:
    """The table of ``pt`` (built once per powertrain and grid): speeds from one step to the top
    speed, forces from minus the largest traction force to plus it (N)."""
    v_top = pt.top_speed_mps()
    v = np.arange(speed_step_mps, v_top + 1e-9, speed_step_mps)
    f_cap = float(np.max(pt.max_wheel_force_n(v)))
    f = np.linspace(-f_cap, f_cap, force_steps)
    vv, ff = np.meshgrid(v, f, indexing="ij")
    r = pt.respond(vv, ff)
    assert r.fuel_rate_kg_per_s is not None and r.gear is not None
    fuel = np.where(r.miss, np.nan, r.fuel_rate_kg_per_s)
    return GearMap(v, f, fuel, np.asarray(r.gear, dtype=np.int64))
