"""An engine's stage cost: the evaluation model's fuel energy per transition, the gear by the rule.

The evaluation model takes a transition's engine speeds from its mean speed ``(v_i + v_j) / 2``
(vehicle-model.md, "Conventional powertrain": ``omega_g = v_bar G_g G_fd / r``), and a speed grid
has few distinct mean speeds (2 160 on the 118 km benchmark's grid, against 157 M table entries).
At a fixed mean speed the rule's fuel rate (the least over the usable gears) is an exact
piecewise-linear function of the wheel force (:mod:`~solvers.powertrain.gear_envelope`: the fuel map
is linear on its triangles). So with ``gear_search`` ``"table"`` (the default) the fill builds that
function once per distinct mean speed of the tables (the exact float ``v_i + v_j`` the fill
computes) and each transition costs one lookup: the same stage cost as the rule to rounding (tested
against ``"exhaustive"``: relative 1e-15; ties between gears within the rule's 1e-9 may differ by
that), the same forbidden transitions. ``"exhaustive"`` runs the rule over every gear per transition
(:func:`~solvers.powertrain.conventional.respond_one`, bit-identical to ``interval_response``).

Measured (CPU, shared machine under load; ``bench/bench_dp.py``): the rule ~500 to 640 ns per table
entry, the lookup ~30 ns, an electric drive's entry ~20 ns.
"""

from __future__ import annotations

from typing import Any, Literal

import numba
import numpy as np
import numpy.typing as npt

from solvers.evaluate import STANDSTILL_MPS, interval_forces
from solvers.powertrain import ConventionalPowertrain
from solvers.powertrain.conventional import respond_one
from solvers.powertrain.gear_envelope import build_envelopes, segment_value

__all__ = ["GEAR_SEARCHES", "GearSearch", "envelope_bytes", "fill_conventional", "transition_speeds"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

GearSearch = Literal["table", "exhaustive"]
GEAR_SEARCHES: tuple[GearSearch, ...] = ("table", "exhaustive")


def transition_speeds(
    speeds: FloatArray, row_base: IntArray, key_rows: IntArray, band_lo: IntArray, band_w: IntArray
) -> tuple[FloatArray, IntArray, npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """The distinct sums ``v_i + v_j`` (m/s; exact floats, the fill's own sum) over the union of
    every key's bands, and those pairs ``(pair_i, pair_j)`` grouped by sum (sum ``s`` owns pairs
    ``ptr[s] .. ptr[s + 1] - 1``), by increasing ``v_j`` within a sum: at one mean speed the wheel
    force increases with the to-speed, so a fill in this order walks each envelope once.
    Returns ``(sums, ptr, pair_i, pair_j)``."""
    rows = int(key_rows.max()) if key_rows.size else 0
    ulo = np.full(rows, np.iinfo(np.int64).max, dtype=np.int64)
    uhi = np.zeros(rows, dtype=np.int64)
    for q in range(row_base.size):
        g = slice(int(row_base[q]), int(row_base[q] + key_rows[q]))
        n = int(key_rows[q])
        np.minimum(ulo[:n], band_lo[g], out=ulo[:n])
        np.maximum(uhi[:n], band_lo[g] + band_w[g], out=uhi[:n])
    width = np.maximum(uhi - ulo, 0)
    i_of = np.repeat(np.arange(rows), width)
    j_of = np.repeat(ulo, width) + (np.arange(int(width.sum())) - np.repeat(np.cumsum(width) - width, width))
    sums, sid = np.unique(speeds[i_of] + speeds[j_of], return_inverse=True)
    sid = sid.reshape(-1)
    order = np.lexsort((j_of, sid))
    ptr = np.zeros(sums.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(sid, minlength=sums.size), out=ptr[1:])
    return sums, ptr, i_of[order].astype(np.int32), j_of[order].astype(np.int32)


def envelope_bytes(pairs: int, sums: int) -> int:
    """An upper estimate of the bytes an engine's fill holds while it runs, for ``pairs`` (the union
    bands' entries) and ``sums`` distinct mean speeds: the pairs (``PAIR_BYTES`` each) and the
    envelopes (measured 58 segments per speed on average, 105 at most, on the preset truck; 24 bytes
    each; 128 allowed)."""
    return PAIR_BYTES * pairs + sums * (24 + 128 * 24)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill(
    speeds: FloatArray, key_ds: FloatArray, key_sin: FloatArray, key_cos: FloatArray, row_base: IntArray,
    key_rows: IntArray, entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, road: FloatArray, lhv: float,
    accel_weight: float, exhaustive: bool, kargs: tuple[Any, ...], ptr: IntArray, pair_i: npt.NDArray[np.int32],
    pair_j: npt.NDArray[np.int32], env: tuple[Any, ...], out: FloatArray,
) -> None:  # pragma: no cover - compiled; equality with the NumPy path is tested
    """The stage costs of every key's transitions, pair by pair in :func:`transition_speeds`' order:
    ``solvers.evaluate.interval_forces``' force and energy, the fuel rate from the rule (``exhaustive``) or from
    the envelope of the pair's mean speed (walked in increasing force)."""
    m_eff, mg, f0, f1, f2 = road[0], road[1], road[2], road[3], road[4]
    par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform, simplices, values, fptr, fidx = kargs
    e_top, e_seg, e_start, e_value, e_slope = env
    res = np.empty(7)
    for q in range(row_base.size):
        ds, sg, cg = key_ds[q], key_sin[q], key_cos[q]
        rows = key_rows[q]
        base = row_base[q]
        for s in range(ptr.size - 1):
            k0 = e_seg[s] if not exhaustive else 0
            k = k0
            for p in range(ptr[s], ptr[s + 1]):
                i = pair_i[p]
                if i >= rows:
                    continue
                g = base + i
                j0 = band_lo[g]
                j = pair_j[p]
                if j < j0 or j >= j0 + band_w[g]:
                    continue
                o = entry_ptr[g] + j - j0
                va = speeds[i]
                vb = speeds[j]
                v_sum = va + vb
                if 0.5 * v_sum <= STANDSTILL_MPS:
                    out[o] = np.inf
                    continue
                dt = 2.0 * ds / v_sum
                v_bar, accel, _, f_w, _ = interval_forces(va, vb, dt, sg, cg, m_eff, mg, f0, f1, f2)
                if exhaustive:
                    _, miss = respond_one(v_bar, f_w, 0, par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform,
                                          simplices, values, fptr, fidx, res)
                    if miss:
                        out[o] = np.inf
                        continue
                    fuel = res[4]
                else:
                    if f_w > e_top[s]:
                        out[o] = np.inf
                        continue
                    # Forces increase along the pairs of one sum: walk on (and back, should rounding
                    # ever break the order).
                    while k + 1 < e_seg[s + 1] and e_start[k + 1] < f_w:
                        k += 1
                    while k > k0 and not e_start[k] < f_w:
                        k -= 1
                    fuel = segment_value(f_w, k, e_start, e_value, e_slope)
                p_batt = fuel * lhv + 0.0
                if accel_weight > 0:
                    out[o] = p_batt * dt + accel_weight * accel**2 * dt
                else:
                    out[o] = p_batt * dt


def fill_conventional(
    pt: ConventionalPowertrain, gear_search: GearSearch, speeds: FloatArray, key_ds: FloatArray,
    key_sin: FloatArray, key_cos: FloatArray, row_base: IntArray, key_rows: IntArray, entry_ptr: IntArray,
    band_lo: IntArray, band_w: IntArray, road: FloatArray, lhv: float, accel_weight: float, out: FloatArray,
) -> int:
    """Fill ``out`` (J per entry; ``inf`` forbidden) with the stage costs of ``pt`` (road ``(m_eff kg,
    m g N, f0 N, f1 N s/m, f2 N s^2/m^2)``, lower heating value J/kg) by ``gear_search``. Returns the
    bytes it held meanwhile (:func:`envelope_bytes` of its pairs, its envelopes' own size)."""
    if gear_search not in GEAR_SEARCHES:
        raise ValueError(f"gear_search must be one of {GEAR_SEARCHES}; got {gear_search!r}")
    exhaustive = gear_search == "exhaustive"
    sums, ptr, pair_i, pair_j = transition_speeds(speeds, row_base, key_rows, band_lo, band_w)
    # Standing pairs are inf before any lookup; their envelopes are never read (built at 1 m/s).
    at = np.zeros(0) if exhaustive else np.where(0.5 * sums > STANDSTILL_MPS, 0.5 * sums, 1.0)
    env = build_envelopes(pt, at)
    _fill(speeds, key_ds, key_sin, key_cos, row_base, key_rows, entry_ptr, band_lo, band_w, road, lhv,
          float(accel_weight), exhaustive, pt.kernel_args(), ptr, pair_i, pair_j, env.arrays(), out)
    return PAIR_BYTES * int(pair_i.size) + env.nbytes


PAIR_BYTES = 48
"""Bytes per pair while :func:`transition_speeds` orders them (six int64/float64 arrays of pairs at
its peak; eight bytes of them are kept)."""
