"""The gear of an engine's stage cost, guided by the tabulated gear map (``options.gear_search``).

The evaluation model's rule (:func:`~solvers.powertrain.conventional.respond_one`) searches every
gear per interval. With ``"table"`` the DP looks up the cell of the powertrain's gear map
(:func:`~solvers.powertrain.gear_map.gear_map`, built once per powertrain) around the interval's
(mean speed, wheel force): when the tabulated gears at the cell's four corners agree (and all four
can be driven), it evaluates the rule's equations in that gear only (the same compiled
``respond_one``, the gear forced), so the stage cost is the evaluation model's exact fuel in a
usable gear: bit-identical to the exhaustive search when that gear is the rule's choice (99.8 % of
the finite entries on the 118 km benchmark, see docs/dp.md), otherwise above it, never below. Cells
whose corners disagree (a gear change inside) or include an undrivable node, points outside the
table, launch (the first gear's clutch slipping) and a gear that cannot drive the point take the
exhaustive rule, so no transition is forbidden that a gear could drive. ``"exhaustive"`` searches every gear always.

Measured (shared machine, under load): the exhaustive rule ~390 ns per interval, one forced gear
~190 ns, of which the fuel map's triangle lookup (:func:`~solvers.powertrain.fuel_map.fuel_rate`)
is ~90 ns: the exact fuel alone costs several times an electric drive's whole table entry (16 ns).
"""

from __future__ import annotations

from typing import Any, Literal

import numba
import numpy as np
import numpy.typing as npt

from solvers.evaluate import STANDSTILL_MPS
from solvers.powertrain import ConventionalPowertrain
from solvers.powertrain.conventional import respond_one
from solvers.powertrain.gear_map import gear_map

__all__ = ["CANDIDATE_SPREAD", "GEAR_SEARCHES", "GearSearch", "fill_conventional_table", "table_args"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

GearSearch = Literal["table", "exhaustive"]
GEAR_SEARCHES: tuple[GearSearch, ...] = ("table", "exhaustive")
CANDIDATE_SPREAD = 0
"""Neighbouring gears (either side) added to the cell's corner gears: none (a cell whose corners
agree on one gear takes it; any other cell searches every gear)."""


def table_args(pt: ConventionalPowertrain) -> tuple[FloatArray, IntArray]:
    """The gear map's grid ``(v0, dv, nv, f0, df, nf)`` (SI; counts as floats) and its cells'
    candidate masks (see :meth:`~solvers.powertrain.gear_map.GearMap.candidate_masks`)."""
    gm = gear_map(pt)
    v, f = gm.speed_mps, gm.force_n
    grid = np.array([v[0], (v[-1] - v[0]) / (v.size - 1), v.size, f[0], (f[-1] - f[0]) / (f.size - 1), f.size],
                    dtype=np.float64)
    masks = gm.candidate_masks(pt.gear_count, CANDIDATE_SPREAD)
    # A cell with a node no gear can drive is near the full-load edge: the exhaustive rule decides
    # there at once (a forced gear would mostly miss and pay twice).
    ok = np.isfinite(gm.fuel_kg_per_s)
    masks[~(ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:])] = 0
    return grid, np.ascontiguousarray(masks)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cell(v: float, f: float, grid: FloatArray) -> tuple[int, int]:  # pragma: no cover - compiled
    """The gear map's cell holding (v, f), or (-1, -1) outside the table."""
    x = (v - grid[0]) / grid[1]
    y = (f - grid[3]) / grid[4]
    nv, nf = grid[2], grid[5]
    if not (0.0 <= x <= nv - 1 and 0.0 <= y <= nf - 1):
        return -1, -1
    return min(int(x), int(nv) - 2), min(int(y), int(nf) - 2)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def guided_fuel_rate(
    v: float, f: float, grid: FloatArray, masks: IntArray, par: FloatArray, ratios: FloatArray, fl_w: FloatArray,
    fl_max: FloatArray, fl_mot: FloatArray, offset: FloatArray, scale: FloatArray, transform: FloatArray,
    simplices: FloatArray, values: FloatArray, ptr: IntArray, idx: IntArray, res: FloatArray,
) -> tuple[int, bool, float]:  # pragma: no cover - compiled; equality with the exhaustive rule is tested
    """(gear, miss, fuel rate kg/s) at mean speed ``v`` > 0 (m/s) and wheel force ``f`` (N): the
    rule over the cell's candidate gears, the exhaustive rule where the table cannot tell."""
    i, j = _cell(v, f, grid)
    launch = v * ratios[0] * par[1] / par[0] < par[3]
    if i >= 0 and not launch:
        m = masks[i, j]
        if m != 0 and m & (m - 1) == 0:  # one gear at all four corners: the rule's choice inside the cell
            g = 0
            while not (m >> g) & 1:
                g += 1
            gg, miss = respond_one(v, f, g + 1, par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform,
                                   simplices, values, ptr, idx, res)
            if not miss:
                return gg, False, res[4]
    gg, miss = respond_one(v, f, 0, par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform, simplices, values,
                           ptr, idx, res)
    return gg, miss, res[4]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill(
    speeds: FloatArray, key_ds: FloatArray, key_sin: FloatArray, key_cos: FloatArray, row_base: IntArray,
    key_rows: IntArray, entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, road: FloatArray, lhv: float,
    grid: FloatArray, masks: IntArray, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray,
    fl_mot: FloatArray, offset: FloatArray, scale: FloatArray, transform: FloatArray, simplices: FloatArray,
    values: FloatArray, ptr: IntArray, idx: IntArray, accel_weight: float, out: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The stage costs of every row of every key: ``cv_one_interval``'s force and energy with the
    gear from :func:`guided_fuel_rate`."""
    m_eff, mg, f0, f1, f2 = road[0], road[1], road[2], road[3], road[4]
    res = np.empty(7)
    for q in range(row_base.size):
        ds, sg, cg = key_ds[q], key_sin[q], key_cos[q]
        for i in range(key_rows[q]):
            g = row_base[q] + i
            e = entry_ptr[g]
            j0 = band_lo[g]
            va = speeds[i]
            for t in range(band_w[g]):
                vb = speeds[j0 + t]
                v_sum = va + vb
                if 0.5 * v_sum <= STANDSTILL_MPS:
                    out[e + t] = np.inf
                    continue
                dt = 2.0 * ds / v_sum
                # The expressions of solvers.evaluate.cv_one_interval, so the energies match it bit for bit.
                v_bar = 0.5 * (va + vb)
                accel = (vb - va) / dt
                f_res = f0 * cg + v_bar * (f1 + f2 * v_bar) + mg * sg
                f_w = m_eff * accel + f_res
                _, miss, fuel = guided_fuel_rate(v_bar, f_w, grid, masks, par, ratios, fl_w, fl_max, fl_mot, offset,
                                                 scale, transform, simplices, values, ptr, idx, res)
                if miss:
                    out[e + t] = np.inf
                    continue
                p_batt = fuel * lhv + 0.0
                if accel_weight > 0:
                    out[e + t] = p_batt * dt + accel_weight * accel**2 * dt
                else:
                    out[e + t] = p_batt * dt


def fill_conventional_table(
    pt: ConventionalPowertrain, speeds: FloatArray, key_ds: FloatArray, key_sin: FloatArray, key_cos: FloatArray,
    row_base: IntArray, key_rows: IntArray, entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray,
    road: FloatArray, lhv: float, kernel_args: tuple[npt.NDArray[Any], ...], accel_weight: float, out: FloatArray,
) -> None:
    """Fill ``out`` (J per entry; ``inf`` forbidden) with the table-guided stage costs of ``pt``
    (road ``(m_eff kg, m g N, f0 N, f1 N s/m, f2 N s^2/m^2)``, lower heating value J/kg)."""
    grid, masks = table_args(pt)
    par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform, simplices, values, ptr, idx = kernel_args
    _fill(speeds, key_ds, key_sin, key_cos, row_base, key_rows, entry_ptr, band_lo, band_w, road, lhv, grid, masks,
          par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform, simplices, values, ptr, idx, accel_weight, out)
