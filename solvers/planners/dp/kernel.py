"""Numerics of the DP planner: transition tables built from the evaluation model, the backward pass.

The state is the speed on one grid shared by every node; node ``k`` admits the contiguous index
range ``[node_lo[k], node_hi[k])`` of it (a single speed at the ends and at stops). A stage is the
interval from node ``k`` to node ``k + 1``. Stages with the same ``(ds, sin, cos)`` share one
transition table ("key"): for each from-speed ``i`` the band of to-speeds the comfort limits allow
(``v_j^2 - v_i^2 = 2 a ds`` with ``-d <= a <= a_max``) and the evaluation model's battery energy of
each transition (:func:`solvers.evaluate.interval_response`), ``inf`` where the transition is
forbidden (torque envelope, standing still over a distance). Tables do not depend on the time
weight, so tuning it re-runs only the backward pass.

Per time weight, energy + ``beta * dt`` is combined once per stored transition; the backward pass
(Numba, serial) then keeps two value vectors and the policy as small unsigned integers (one per node
and admitted speed); values are float64 (float32 flips near-ties). Numba by measurement: on WLTC 3b
at the default grid the same pass in vectorised NumPy (padded bands, one gather and argmin per
stage) takes about 6x as long; ``bench/bench_dp.py`` records both and the paper-grid figures.

The grid-error estimate (:mod:`~solvers.planners.dp.grid_error`) runs one more pass on a subset
of the speeds; :func:`gather_tables` reads its tables out of the fine ones instead of evaluating
the model again.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.evaluate import STANDSTILL_MPS, cv_params, interval_response
from solvers.evaluate import _fused_params as fused_params  # the evaluation model's compiled path
from solvers.evaluate import _one_interval as one_interval
from solvers.planners.dp.gears import GearSearch, fill_conventional
from solvers.powertrain import ConventionalPowertrain
from solvers.vehicle import Vehicle

__all__ = [
    "EVALUATION_BYTES_PER_NODE",
    "NO_CHAIN",
    "ChainArgs",
    "TransitionTables",
    "backward_pass",
    "bands",
    "build_tables",
    "chunked",
    "envelopes",
    "gather_tables",
    "memory_bytes",
    "policy_dtype",
    "rollout",
    "stage_costs",
    "transient_bytes",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Slack on the comfort band (m/s^2): well inside the evaluation model's ACCEL_TOL_MPS2 (1e-6), so a
# transition the band admits is never flagged, and one exactly at the limit is admitted.
BAND_SLACK_MPS2 = 1e-9
# Transitions per interval_response call: bounds the temporaries of building the tables.
PAIRS_PER_CALL = 1 << 16
# Bytes of temporaries per transition in one such call: tracemalloc measures about 320 with the
# quadratic and polynomial loss models and 370 with a map loss; the rest is margin.
TRANSIENT_BYTES_PER_PAIR = 640


@dataclass(frozen=True, slots=True, eq=False)
class TransitionTables:
    """Banded transition tables of all keys, flattened for the kernel.

    Key ``q`` owns rows ``row_base[q] .. row_base[q] + key_rows[q] - 1`` (one per from-speed index);
    row ``g`` admits to-speed indices ``band_lo[g] .. band_lo[g] + band_w[g] - 1`` whose energies
    (J) are ``energy_j[entry_ptr[g] ..]``. ``key_ds_m`` is each key's interval length.
    """

    speeds_mps: FloatArray
    key_ds_m: FloatArray
    row_base: IntArray
    key_rows: IntArray
    entry_ptr: IntArray
    band_lo: IntArray
    band_w: IntArray
    energy_j: FloatArray
    fill_bytes: int = 0
    """Bytes the fill held beside the tables while it ran (an engine's pairs and envelopes)."""


def bands(
    speeds: FloatArray, rows: int, cols: int, ds: float, a_max: float, d_max: float
) -> tuple[IntArray, IntArray]:
    """Band start and width (to-speed indices below ``cols``) of from-speeds ``0 .. rows - 1``:
    the to-speeds reachable over ``ds`` with an acceleration in ``[-d_max, a_max]``."""
    sq = speeds * speeds
    v2 = sq[:rows]
    lo = np.searchsorted(sq, v2 - 2.0 * (d_max + BAND_SLACK_MPS2) * ds, side="left")
    hi = np.searchsorted(sq, v2 + 2.0 * (a_max + BAND_SLACK_MPS2) * ds, side="right")
    hi = np.minimum(hi, cols)
    lo = np.minimum(lo, hi)
    return lo.astype(np.int64), (hi - lo).astype(np.int64)


def _empty_tables(
    speeds: FloatArray, key_ds_m: FloatArray, key_bands: list[tuple[IntArray, IntArray]]
) -> TransitionTables:
    """Tables of the keys' bands (flattened) with their energies still to be filled in."""
    n_keys = len(key_bands)
    rows = np.array([b[0].size for b in key_bands], dtype=np.int64)
    row_base = np.zeros(n_keys, dtype=np.int64)
    if n_keys > 1:
        row_base[1:] = np.cumsum(rows[:-1])
    band_lo = np.concatenate([b[0] for b in key_bands])
    band_w = np.concatenate([b[1] for b in key_bands])
    entry_ptr = np.zeros(band_w.size, dtype=np.int64)
    if band_w.size > 1:
        entry_ptr[1:] = np.cumsum(band_w[:-1])
    return TransitionTables(
        speeds_mps=speeds,
        key_ds_m=np.asarray(key_ds_m, dtype=np.float64),
        row_base=row_base,
        key_rows=rows,
        entry_ptr=entry_ptr,
        band_lo=band_lo,
        band_w=band_w,
        energy_j=np.empty(int(band_w.sum()), dtype=np.float64),
    )


def build_tables(
    vehicle: Vehicle,
    speeds: FloatArray,
    key_ds_m: FloatArray,
    key_sin: FloatArray,
    key_cos: FloatArray,
    key_bands: list[tuple[IntArray, IntArray]],
    accel_weight: float = 0.0,
    gear_search: GearSearch = "table",
) -> TransitionTables:
    """The tables of every key from its :func:`bands` (one ``(lo, width)`` pair per key).

    Stage cost = evaluation-model battery energy + ``accel_weight * a^2 * dt`` (J). Forbidden
    (``inf``): a demand beyond the torque envelope (``miss``) and a standing-still interval.

    A vehicle whose model the evaluation model's compiled kernel mirrors (its ``_fused_params``)
    is filled by one compiled pass over every transition through that kernel's own interval
    function (the same expressions, bit-identical energies, no temporaries: ~20x faster than the
    NumPy chunks, whose ~0.5 MB temporaries are page-faulted again per chunk until the allocator
    keeps them); any other powertrain takes :func:`~solvers.evaluate.interval_response` in chunks.

    A conventional vehicle's gear per transition (:mod:`~solvers.planners.dp.gears`): ``gear_search``
    ``"exhaustive"`` is the evaluation model's rule over every gear per transition; ``"table"`` the
    same rule's fuel rate as an exact piecewise-linear function of wheel force per distinct mean
    speed, one lookup per transition (equal to rounding).
    """
    t = _empty_tables(speeds, key_ds_m, key_bands)
    fused = fused_params(vehicle)
    if fused is not None:
        par, kind, coef = fused
        _fill_fused(t.speeds_mps, np.ascontiguousarray(key_ds_m, dtype=np.float64),
                    np.ascontiguousarray(key_sin, dtype=np.float64), np.ascontiguousarray(key_cos, dtype=np.float64),
                    t.row_base, t.key_rows, t.entry_ptr, t.band_lo, t.band_w, par, kind, coef, float(accel_weight),
                    t.energy_j)
        return t
    cv = cv_params(vehicle)
    if cv is not None:
        # A conventional vehicle: the gear chosen per transition by the evaluation model's rule (the
        # bi-level result: the bottom level is the argmin over gears inside each stage cost).
        road, lhv, _ = cv
        pt = vehicle.powertrain
        assert isinstance(pt, ConventionalPowertrain)
        held = fill_conventional(
            pt, gear_search, t.speeds_mps, np.ascontiguousarray(key_ds_m, dtype=np.float64),
            np.ascontiguousarray(key_sin, dtype=np.float64), np.ascontiguousarray(key_cos, dtype=np.float64),
            t.row_base, t.key_rows, t.entry_ptr, t.band_lo, t.band_w, road, lhv, float(accel_weight), t.energy_j,
        )
        return dataclasses.replace(t, fill_bytes=held)
    for q in range(key_ds_m.size):
        g0, g1 = int(t.row_base[q]), int(t.row_base[q] + t.key_rows[q])
        # Rows in chunks of at most PAIRS_PER_CALL transitions.
        g = g0
        while g < g1:
            csum = np.cumsum(t.band_w[g:g1])
            ge = g + max(1, int(np.searchsorted(csum, PAIRS_PER_CALL, side="right")))
            _fill_rows(t, vehicle, g0, g, ge, float(key_ds_m[q]), float(key_sin[q]), float(key_cos[q]), accel_weight)
            g = ge
    return t


def _fill_rows(
    t: TransitionTables,
    vehicle: Vehicle,
    g0: int,
    g: int,
    ge: int,
    ds: float,
    sin_g: float,
    cos_g: float,
    accel_weight: float,
) -> None:
    """Stage costs of table rows ``g .. ge - 1`` of the key whose first row is ``g0``."""
    w = t.band_w[g:ge]
    n = int(w.sum())
    if not n:
        return
    e0 = int(t.entry_ptr[g])
    i_from = np.repeat(np.arange(g - g0, ge - g0), w)
    starts = np.repeat(t.entry_ptr[g:ge] - e0, w)
    j_to = np.repeat(t.band_lo[g:ge], w) + (np.arange(n) - starts)
    v_a, v_b = t.speeds_mps[i_from], t.speeds_mps[j_to]
    v_sum = v_a + v_b
    standing = 0.5 * v_sum <= STANDSTILL_MPS
    dt = 2.0 * ds / np.where(standing, 1.0, v_sum)
    r = interval_response(vehicle, v_a, v_b, dt, np.full(n, ds), sin_g, cos_g)
    cost = r.energy_j
    if accel_weight > 0:
        cost = cost + accel_weight * r.accel_mps2**2 * dt
    t.energy_j[e0 : e0 + n] = np.where(r.miss | standing, np.inf, cost)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill_fused(
    speeds: FloatArray,
    key_ds: FloatArray,
    key_sin: FloatArray,
    key_cos: FloatArray,
    row_base: IntArray,
    key_rows: IntArray,
    entry_ptr: IntArray,
    band_lo: IntArray,
    band_w: IntArray,
    par: FloatArray,
    loss_kind: int,
    loss_c: FloatArray,
    accel_weight: float,
    out: FloatArray,
) -> None:  # pragma: no cover - compiled; equality with the NumPy path is tested
    """:func:`_fill_rows` for every row of every key, each transition through the evaluation
    model's compiled interval function (``solvers.evaluate``), with the same dt and cost."""
    m_eff, mg, f0, f1, f2 = par[0], par[1], par[2], par[3], par[4]
    omega_per_v, scale, eff, count = par[5], par[6], par[7], par[8]
    t_cap, p_cap, t_regen, p_regen, aux = par[9], par[10], par[11], par[12], par[13]
    res = np.empty((13, 1))
    miss = np.empty(1, dtype=np.bool_)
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
                one_interval(va, vb, dt, ds, sg, cg, m_eff, mg, f0, f1, f2, omega_per_v, scale, eff, count, t_cap,
                             p_cap, t_regen, p_regen, aux, loss_kind, loss_c, res, miss, 0)
                if miss[0]:
                    out[e + t] = np.inf
                elif accel_weight > 0:
                    out[e + t] = res[12, 0] + accel_weight * res[3, 0] ** 2 * dt
                else:
                    out[e + t] = res[12, 0]


@numba.njit(cache=True, nogil=True)
def _gather(
    sub: IntArray,
    f_row_base: IntArray,
    f_entry_ptr: IntArray,
    f_band_lo: IntArray,
    f_energy: FloatArray,
    c_row_base: IntArray,
    c_key_rows: IntArray,
    c_entry_ptr: IntArray,
    c_band_lo: IntArray,
    c_band_w: IntArray,
    out: FloatArray,
) -> None:
    for q in range(c_row_base.size):
        for i in range(c_key_rows[q]):
            g = c_row_base[q] + i
            fg = f_row_base[q] + sub[i]
            src = f_entry_ptr[fg] - f_band_lo[fg]
            e = c_entry_ptr[g]
            j0 = c_band_lo[g]
            for t in range(c_band_w[g]):
                out[e + t] = f_energy[src + sub[j0 + t]]


def gather_tables(
    fine: TransitionTables, sub: IntArray, key_bands: list[tuple[IntArray, IntArray]]
) -> TransitionTables:
    """The tables on the speeds ``fine.speeds_mps[sub]`` (``sub`` increasing), read from ``fine``.

    ``key_bands`` are the :func:`bands` of the subset's speeds for the same keys; each of their
    transitions is one of ``fine``'s (the same comfort band on the same speeds, within rows and
    columns the fine grid admits), so no energy is evaluated again.
    """
    out = _empty_tables(fine.speeds_mps[sub], fine.key_ds_m, key_bands)
    _gather(np.ascontiguousarray(sub, dtype=np.int64), fine.row_base, fine.entry_ptr, fine.band_lo, fine.energy_j,
            out.row_base, out.key_rows, out.entry_ptr, out.band_lo, out.band_w, out.energy_j)
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _combine(
    energy: FloatArray,
    entry_ptr: IntArray,
    band_lo: IntArray,
    band_w: IntArray,
    row_base: IntArray,
    key_rows: IntArray,
    speeds: FloatArray,
    key_ds: FloatArray,
    beta: float,
    out: FloatArray,
) -> None:
    for q in range(row_base.size):
        two_ds = 2.0 * key_ds[q]
        for i in range(key_rows[q]):
            g = row_base[q] + i
            e = entry_ptr[g]
            j0 = band_lo[g]
            vi = speeds[i]
            for t in range(band_w[g]):
                # beta * dt; a forbidden pair stays inf (or nan for 0 * inf: never chosen either).
                out[e + t] = energy[e + t] + beta * (two_ds / (vi + speeds[j0 + t]))


def stage_costs(tables: TransitionTables, beta: float, out: FloatArray) -> None:
    """``out`` = energy + ``beta * dt`` (J) for every stored transition (once per time weight)."""
    t = tables
    _combine(
        t.energy_j, t.entry_ptr, t.band_lo, t.band_w, t.row_base, t.key_rows, t.speeds_mps, t.key_ds_m, float(beta), out
    )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def backward_pass(
    k_stop: int,
    k_start: int,
    stage_key: IntArray,
    node_lo: IntArray,
    node_hi: IntArray,
    row_base: IntArray,
    entry_ptr: IntArray,
    band_lo: IntArray,
    band_w: IntArray,
    cost: FloatArray,
    value: FloatArray,
    scratch: FloatArray,
    policy: npt.NDArray[np.unsignedinteger],
    policy_off: IntArray,
    chain: bool,
    on: npt.NDArray[np.bool_],
    ee_cost: FloatArray,
    ee_dt: FloatArray,
    ge_lo: IntArray,
    ge_w: IntArray,
    ge_ptr: IntArray,
    eg_lo: IntArray,
    eg_w: IntArray,
    eg_ptr: IntArray,
    x_cost: FloatArray,
    x_dt: FloatArray,
    beta: float,
    policy_x: IntArray,
) -> tuple[int, int]:
    """Stages ``k_stop - 1 .. k_start`` with the tables' :func:`stage_costs`; ``value``: node ``k_stop`` in,
    ``k_start`` out. Returns (the first stage ``k`` with no finite value (``value`` then holds node
    ``k + 1``) or -1, transitions).

    With ``chain`` the fastest profile's state (:class:`~solvers.planners.dp.fastest.Chain`'s
    arrays, costs at ``beta``) is index ``x = value.size - 1`` of every value vector: a grid row's
    grid-to-chain entry is taken after its band (ties keep the band's speed), and the chain's own row
    (``policy_x[k]``: its successor) runs over its chain-to-grid columns, then along the chain.
    Without it the chain's arrays are not read (any of length 1 do)."""
    x = value.size - 1
    cur = scratch
    nxt = value
    transitions = 0
    dead = -1
    swapped = False
    for k in range(k_stop - 1, k_start - 1, -1):
        q = stage_key[k]
        f_lo = node_lo[k]
        f_hi = node_hi[k]
        t_lo = node_lo[k + 1]
        t_hi = node_hi[k + 1]
        base = row_base[q]
        off = policy_off[k] - f_lo
        alive = False
        for i in range(f_lo, f_hi):
            g = base + i
            j0 = band_lo[g]
            a = max(j0, t_lo)
            b = min(j0 + band_w[g], t_hi)
            e = entry_ptr[g] - j0
            best = np.inf
            arg = a
            for j in range(a, b):
                c = cost[e + j] + nxt[j]
                if c < best:  # strict: ties keep the lowest speed; nan never wins
                    best = c
                    arg = j
            if b > a:
                transitions += b - a
            cur[i] = best
            policy[off + i] = arg
            if best < np.inf:
                alive = True
        if chain:
            vx = nxt[x]
            g_lo = ge_lo[k]
            for i in range(max(g_lo, f_lo), min(g_lo + ge_w[k], f_hi)):  # grid -> chain, after the band
                p = ge_ptr[k] + i - g_lo
                c = x_cost[p] + beta * x_dt[p] + vx
                transitions += 1
                if c < cur[i]:
                    cur[i] = c
                    policy[off + i] = x
                    alive = True
            best = np.inf
            arg = -1
            if on[k]:
                for t in range(eg_w[k]):
                    p = eg_ptr[k] + t
                    j = eg_lo[k] + t
                    c = x_cost[p] + beta * x_dt[p] + nxt[j]
                    if c < best:
                        best = c
                        arg = j
                transitions += eg_w[k]
                if on[k + 1]:
                    c = ee_cost[k] + beta * ee_dt[k] + vx
                    transitions += 1
                    if c < best:
                        best = c
                        arg = x
            cur[x] = best
            policy_x[k] = arg
            if best < np.inf:
                alive = True
        if not alive:  # stop with node k + 1's values in nxt
            dead = k
            break
        tmp = cur
        cur = nxt
        nxt = tmp
        swapped = not swapped
    if swapped:  # the latest node's values are in scratch
        value[:] = scratch
    return dead, transitions


ChainArgs = tuple[npt.NDArray[np.bool_], FloatArray, FloatArray, IntArray, IntArray, IntArray, IntArray, IntArray,
                  IntArray, FloatArray, FloatArray]
"""The fastest profile's arrays :func:`backward_pass` takes after ``chain``: ``on, ee_cost, ee_dt,
ge_lo, ge_w, ge_ptr, eg_lo, eg_w, eg_ptr, x_cost, x_dt``."""
NO_CHAIN: ChainArgs = (np.zeros(1, dtype=np.bool_), np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros(1))
"""The chain arguments of :func:`backward_pass` without a chain (never read)."""


@numba.njit(cache=True, nogil=True)
def _rollout(i0: int, node_lo: IntArray, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray) -> IntArray:
    n = node_lo.size
    idx = np.empty(n, dtype=np.int64)
    idx[0] = i0
    for k in range(n - 1):
        idx[k + 1] = policy[policy_off[k] + idx[k] - node_lo[k]]
    return idx


def rollout(i0: int, node_lo: IntArray, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray) -> IntArray:
    """Speed indices along the optimal path from index ``i0`` at node 0."""
    return np.asarray(_rollout(int(i0), node_lo, policy, policy_off))


@numba.njit(cache=True, nogil=True)
def _envelopes(
    ds: FloatArray, cap: FloatArray, v0: float, vf: float, a: float, d: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    n = ds.size
    fwd_hi = np.empty(n + 1)
    bwd_hi = np.empty(n + 1)
    fwd_lo = np.empty(n + 1)
    bwd_lo = np.empty(n + 1)
    fwd_hi[0] = v0
    fwd_lo[0] = v0
    for k in range(n):
        fwd_hi[k + 1] = min(cap[k + 1], math.sqrt(fwd_hi[k] ** 2 + 2.0 * a * ds[k]))
        fwd_lo[k + 1] = math.sqrt(max(0.0, fwd_lo[k] ** 2 - 2.0 * d * ds[k]))
    bwd_hi[n] = vf
    bwd_lo[n] = vf
    for k in range(n - 1, -1, -1):
        bwd_hi[k] = min(cap[k], math.sqrt(bwd_hi[k + 1] ** 2 + 2.0 * d * ds[k]))
        bwd_lo[k] = math.sqrt(max(0.0, bwd_lo[k + 1] ** 2 - 2.0 * a * ds[k]))
    return fwd_hi, bwd_hi, fwd_lo, bwd_lo


def envelopes(
    ds: FloatArray, cap: FloatArray, v0: float, vf: float, a_max: float, d_max: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Speed envelopes per node (m/s) that every profile within ``cap`` and the comfort limits
    (with the band's slack) obeys: the highest reachable from ``v0`` accelerating at ``a_max``, the
    highest from which every later cap can be met braking at ``d_max``, and the lowest reachable
    from ``v0`` braking and from which ``vf`` can still be reached accelerating."""
    a, d = a_max + BAND_SLACK_MPS2, d_max + BAND_SLACK_MPS2
    ds_c = np.ascontiguousarray(ds, dtype=np.float64)
    cap_c = np.ascontiguousarray(cap, dtype=np.float64)
    return _envelopes(ds_c, cap_c, float(v0), float(vf), a, d)


def memory_bytes(
    entries: int, rows: int, policy_entries: int, policy_itemsize: int, speeds: int, nodes: int, *,
    evaluated: bool = True,
) -> int:
    """Bytes the DP holds at most: tables (energy, and stage costs, per transition; five ints per
    row, the bands counted twice while the tables are built), the policy, value vectors, node
    arrays and, for tables ``evaluated`` by the model (not gathered), one chunk's temporaries."""
    transient = transient_bytes(entries) if evaluated else 0
    return entries * 16 + rows * 40 + policy_entries * policy_itemsize + speeds * 24 + nodes * 64 + transient


EVALUATION_BYTES_PER_NODE = 220
"""Bytes an evaluation of a profile holds per node, its temporaries included (tracemalloc: about
170 for ``evaluate``, 185 per metre for the heuristic baseline on its 1 m grid); the plan's and the
baseline's evaluations are held beside the tables."""


def chunked(vehicle: Vehicle) -> bool:
    """Whether :func:`build_tables` evaluates ``vehicle``'s tables in NumPy chunks (with
    :func:`transient_bytes` of temporaries) rather than in one compiled pass (none)."""
    return fused_params(vehicle) is None and cv_params(vehicle) is None


def transient_bytes(entries: int) -> int:
    """The part of :func:`memory_bytes` freed once evaluated tables are built."""
    return min(entries, PAIRS_PER_CALL) * TRANSIENT_BYTES_PER_PAIR


def policy_dtype(n_speeds: int) -> type[np.unsignedinteger]:
    """The smallest unsigned integer that indexes ``n_speeds`` speeds."""
    return np.uint16 if n_speeds <= np.iinfo(np.uint16).max else np.uint32
