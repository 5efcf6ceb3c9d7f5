"""Several time weights in one backward pass: :data:`LANES` values per speed ("lanes"), one per beta.

A pass's cost is the loop over the stored transitions (the tables are small and shared by the
stages: the WLTC at the default grid has 75 keys and ~1.2e6 entries for ~1.1e8 transitions per
pass), and that loop is latency-bound: each step of a row's argmin waits for the one before. Four
betas side by side give four independent argmin chains per transition read (energy and ``dt``
read once): measured on the WLTC at the default grid, 365 ms of CPU for four betas against 150 ms
for one, 0.6 of a pass per beta (eight lanes gain nothing more). A trade-off's points are planned
so (:meth:`~solvers.planners.dp.tuning.WeightTuner._run_ahead`).

Each lane is bit-identical to :func:`~solvers.planners.dp.solve.backward` at its beta: the stage
cost ``energy + beta * dt`` is formed with the same ``dt = 2 ds / (v_i + v_j)`` in the same order,
and ties keep the lowest speed; the fastest profile's state (:mod:`~solvers.planners.dp.fastest`)
is the extra index ``x`` of every value vector, as there.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError
from solvers.plan import CancelCheck
from solvers.planners.dp import fastest, kernel
from solvers.planners.dp.feasibility import dead_end
from solvers.planners.dp.solve import Solution, Stages, stage_chunks
from solvers.problem import PlanningProblem

__all__ = ["LANES", "backward_lanes", "lanes_bytes"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

LANES = 4
"""Betas per pass (measured: 0.6 of a single pass's CPU per beta at 4, no better at 8)."""


def lanes_bytes(st: Stages) -> int:
    """Bytes a pass of :data:`LANES` betas holds beside ``st``: a policy and two value vectors per
    lane, and the chain's successors."""
    lay = st.layout
    size = lay.speeds.size + 1
    return LANES * (st.policy.nbytes + 16 * size + 8 * lay.stages)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill_dt(entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, row_base: IntArray, key_rows: IntArray,
             speeds: FloatArray, key_ds: FloatArray, out: FloatArray) -> None:  # pragma: no cover - compiled
    """``out`` = each stored transition's ``dt`` (s), as :func:`~solvers.planners.dp.kernel.stage_costs` forms it."""
    for q in range(row_base.size):
        two_ds = 2.0 * key_ds[q]
        for i in range(key_rows[q]):
            g = row_base[q] + i
            e = entry_ptr[g]
            j0 = band_lo[g]
            vi = speeds[i]
            for t in range(band_w[g]):
                out[e + t] = two_ds / (vi + speeds[j0 + t])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pass(
    k_stop: int, k_start: int, stage_key: IntArray, node_lo: IntArray, node_hi: IntArray, row_base: IntArray,
    entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, energy: FloatArray, dt: FloatArray, betas: FloatArray,
    value: FloatArray, scratch: FloatArray, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray,
    chain: bool, on: npt.NDArray[np.bool_], ee_cost: FloatArray, ee_dt: FloatArray, ge_lo: IntArray,
    ge_w: IntArray, ge_ptr: IntArray, eg_lo: IntArray, eg_w: IntArray, eg_ptr: IntArray, x_cost: FloatArray,
    x_dt: FloatArray, policy_x: IntArray,
) -> tuple[int, int]:  # pragma: no cover - compiled; each lane checked equal to the single pass in the tests
    """Stages ``k_stop - 1 .. k_start`` for four betas; ``value[4 i + m]`` is speed ``i``'s value in
    lane ``m`` (node ``k_stop`` in, ``k_start`` out), the chain's state ``x`` the last speed when
    ``chain``. Returns (the first stage with no finite value in any lane or -1, transitions per lane)."""
    b_0, b_1, b_2, b_3 = betas[0], betas[1], betas[2], betas[3]
    x = value.size // 4 - 1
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
        g_lo = ge_lo[k] if chain else 0
        g_hi = g_lo + ge_w[k] if chain else 0
        for i in range(f_lo, f_hi):
            g = base + i
            j0 = band_lo[g]
            a = max(j0, t_lo)
            b = min(j0 + band_w[g], t_hi)
            e = entry_ptr[g] - j0
            v_0 = v_1 = v_2 = v_3 = np.inf
            a_0 = a_1 = a_2 = a_3 = a
            for j in range(a, b):
                ej = energy[e + j]
                dj = dt[e + j]
                w = 4 * j
                c = (ej + b_0 * dj) + nxt[w]
                if c < v_0:  # strict: ties keep the lowest speed; nan never wins
                    v_0 = c
                    a_0 = j
                c = (ej + b_1 * dj) + nxt[w + 1]
                if c < v_1:
                    v_1 = c
                    a_1 = j
                c = (ej + b_2 * dj) + nxt[w + 2]
                if c < v_2:
                    v_2 = c
                    a_2 = j
                c = (ej + b_3 * dj) + nxt[w + 3]
                if c < v_3:
                    v_3 = c
                    a_3 = j
            if b > a:
                transitions += b - a
            w = 4 * i
            cur[w] = v_0
            cur[w + 1] = v_1
            cur[w + 2] = v_2
            cur[w + 3] = v_3
            pw = 4 * (off + i)
            policy[pw] = a_0
            policy[pw + 1] = a_1
            policy[pw + 2] = a_2
            policy[pw + 3] = a_3
            if v_0 < np.inf or v_1 < np.inf or v_2 < np.inf or v_3 < np.inf:
                alive = True
        if chain:  # the grid-to-chain entries (after the row's band, as the single pass takes them)
            for i in range(max(g_lo, f_lo), min(g_hi, f_hi)):
                p = ge_ptr[k] + i - g_lo
                transitions += 1
                for m in range(4):
                    c = (x_cost[p] + betas[m] * x_dt[p]) + nxt[4 * x + m]
                    if c < cur[4 * i + m]:
                        if cur[4 * i + m] == np.inf:
                            alive = True
                        cur[4 * i + m] = c
                        policy[4 * (off + i) + m] = x
        if chain:  # the chain's row: its chain-to-grid columns, then along the chain
            for m in range(4):
                beta = betas[m]
                best = np.inf
                arg = -1
                if on[k]:
                    for t in range(eg_w[k]):
                        p = eg_ptr[k] + t
                        j = eg_lo[k] + t
                        c = (x_cost[p] + beta * x_dt[p]) + nxt[4 * j + m]
                        if c < best:
                            best = c
                            arg = j
                    if on[k + 1]:
                        c = (ee_cost[k] + beta * ee_dt[k]) + nxt[4 * x + m]
                        if c < best:
                            best = c
                            arg = x
                cur[4 * x + m] = best
                policy_x[4 * k + m] = arg
                if best < np.inf:
                    alive = True
            if on[k]:
                transitions += eg_w[k] + (1 if on[k + 1] else 0)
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


@numba.njit(cache=True, nogil=True)
def _rollout(i0: int, node_lo: IntArray, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray,
             policy_x: IntArray, x: int, m: int) -> IntArray:  # pragma: no cover - compiled
    n = node_lo.size
    idx = np.empty(n, dtype=np.int64)
    idx[0] = i0
    for k in range(n - 1):
        i = idx[k]
        idx[k + 1] = policy_x[4 * k + m] if i == x else policy[4 * (policy_off[k] + i - node_lo[k]) + m]
    return idx


def backward_lanes(problem: PlanningProblem, st: Stages, betas: list[float], cancel: CancelCheck | None) -> list[
        Solution]:
    """One pass for up to :data:`LANES` betas (W): the solution of each, equal to
    :func:`~solvers.planners.dp.solve.backward`'s at that beta. Fills ``st.cost`` with each
    transition's ``dt`` (a single pass forms its stage costs there again). Raises as that does."""
    if not 1 <= len(betas) <= LANES:
        raise ValueError(f"1 to {LANES} betas; got {len(betas)}")
    lay = st.layout
    n = lay.stages
    ch = st.chain
    t = st.tables
    size = lay.speeds.size + 1  # the chain's state is the last index (unused without one)
    lanes = np.array(list(betas) + [betas[-1]] * (LANES - len(betas)), dtype=np.float64)
    value = np.full(LANES * size, np.inf)
    end = int(lay.node_lo[n])
    value[LANES * end: LANES * end + LANES] = 0.0
    scratch = np.full(LANES * size, np.inf)
    policy = np.zeros(LANES * st.policy.size, dtype=st.policy.dtype)
    policy_x = np.full(LANES * n, -1, dtype=np.int64)
    _fill_dt(t.entry_ptr, t.band_lo, t.band_w, t.row_base, t.key_rows, t.speeds_mps, t.key_ds_m, st.cost)
    chain_args = kernel.NO_CHAIN if ch is None else fastest.pass_args(ch)
    transitions = 0
    for k, k_start in stage_chunks(n, cancel):
        dead, count = _pass(k, k_start, lay.stage_key, lay.node_lo, lay.node_hi, t.row_base, t.entry_ptr, t.band_lo,
                            t.band_w, t.energy_j, st.cost, lanes, value, scratch, policy, st.policy_off, ch is not None,
                            *chain_args, policy_x)
        transitions += int(count)
        if dead >= 0:
            raise dead_end(problem, lay, int(dead), value[0: LANES * lay.speeds.size: LANES].copy())
    i0 = int(lay.node_lo[0])
    out = []
    for m in range(len(betas)):
        v0 = float(value[LANES * i0 + m])
        if not math.isfinite(v0):
            raise PlannerError(f"the DP found no value at the initial speed {problem.v0:g} m/s")
        idx = np.asarray(_rollout(i0, lay.node_lo, policy, st.policy_off, policy_x, size - 1, m))
        if ch is None:
            speed = lay.speeds[idx]
        else:
            on_chain = idx == size - 1
            speed = lay.speeds[np.where(on_chain, 0, idx)]
            speed[on_chain] = ch.speed_mps[on_chain]
        out.append(Solution(speed_mps=speed, objective_j=v0, transitions=transitions))
    return out

