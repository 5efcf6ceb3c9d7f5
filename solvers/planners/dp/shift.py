"""The gear as a DP state with a shift cost (``options.shift_penalty_g``; issue 15, item 3).

Without it an engine's stage cost takes the optimal-gear rule's gear per transition
(:mod:`~solvers.planners.dp.gears`): the plan may shift at every node. With it the state is
(speed, gear of the interval before the node) and a change of gear costs ``shift_penalty_g``
grams of fuel (as fuel energy: grams * 1e-3 * the fuel's lower heating value, J). Per gear ``g``
the stage cost is the evaluation model's fuel energy of the transition in that gear
(:func:`~solvers.powertrain.conventional.respond_one` with the gear forced: a gear that cannot
deliver the force is forbidden, never clipped) + ``beta * dt`` (+ the comfort term). Per node and
speed the pass takes, for each gear, the best to-speed in that gear (``W[g]``, one band scan per
gear), then for each previous gear ``h`` either staying (``W[h]``) or the best gear with the penalty
(``min_g W[g] + P``): about ``gear_count`` times the rule's pass, ``gear_count`` times its policy.
The first interval has no previous gear (no penalty); a stop's standing interval is not an interval
of the grid, so the gear carries over it (a launch is in first gear, as is arriving at low speed).

With penalty 0 the optimum over (speed, gear) paths equals the rule's (the rule is the least fuel
over the usable gears, transition by transition); the tests hold the plan's fuel to that and the
pass against an exhaustive search over speeds and gears.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError, ProblemError
from solvers.evaluate import STANDSTILL_MPS, cv_params, interval_forces
from solvers.plan import CancelCheck
from solvers.planners.dp.feasibility import dead_end
from solvers.planners.dp.options import DPOptions
from solvers.planners.dp.solve import Stages, stage_chunks
from solvers.powertrain.conventional import respond_one
from solvers.problem import PlanningProblem

__all__ = ["GearSolution", "gear_tables", "penalty_j", "shift_bytes", "shift_options", "solve_gears"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True, eq=False)
class GearSolution:
    """Speeds per node (m/s), the gear per interval (1-based), the optimum (J, without the
    stops' dwell) and the transitions the pass visited (per gear)."""

    speed_mps: FloatArray
    gears: IntArray
    objective_j: float
    transitions: int


def penalty_j(problem: PlanningProblem, shift_penalty_g: float) -> float:
    """The shift penalty as fuel energy (J): grams * 1e-3 * the fuel's lower heating value (J/kg)."""
    cv = cv_params(problem.vehicle)
    assert cv is not None  # the planner refuses other vehicles first
    return float(shift_penalty_g) * 1e-3 * cv[1]


def shift_bytes(entries: int, cells: int, speeds: int, gears: int) -> int:
    """Bytes the gear state adds to a pass on tables of ``entries`` transitions: the per-gear
    energies (8 per entry and gear), the policies (to-speed: 4, gear: 1 per cell and gear) and
    the value vectors (3 per speed and gear, 8 bytes each)."""
    return gears * (8 * entries + 5 * cells + 24 * speeds)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fill_gears(
    speeds: FloatArray, key_ds: FloatArray, key_sin: FloatArray, key_cos: FloatArray, row_base: IntArray,
    key_rows: IntArray, entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, road: FloatArray, lhv: float,
    accel_weight: float, kargs: tuple[Any, ...], out: FloatArray,
) -> None:  # pragma: no cover - compiled; tested against evaluate(gears=)
    """``out[g, entry]``: the stage cost (J; ``inf`` forbidden) of every transition in gear ``g + 1``,
    the expressions of ``solvers.planners.dp.gears._fill`` with the gear forced."""
    m_eff, mg, f0, f1, f2 = road[0], road[1], road[2], road[3], road[4]
    par, ratios, fl_w, fl_max, fl_mot, offset, scale, transform, simplices, values, fptr, fidx = kargs
    n_g = ratios.size
    res = np.empty(7)
    for q in range(row_base.size):
        ds, sg, cg = key_ds[q], key_sin[q], key_cos[q]
        for i in range(key_rows[q]):
            row = row_base[q] + i
            e0 = entry_ptr[row]
            j0 = band_lo[row]
            va = speeds[i]
            for t in range(band_w[row]):
                vb = speeds[j0 + t]
                v_sum = va + vb
                if 0.5 * v_sum <= STANDSTILL_MPS:
                    for g in range(n_g):
                        out[g, e0 + t] = np.inf
                    continue
                dt = 2.0 * ds / v_sum
                v_bar, accel, _, f_w, _ = interval_forces(va, vb, dt, sg, cg, m_eff, mg, f0, f1, f2)
                for g in range(n_g):
                    _, miss = respond_one(v_bar, f_w, g + 1, par, ratios, fl_w, fl_max, fl_mot, offset, scale,
                                          transform, simplices, values, fptr, fidx, res)
                    if miss:
                        out[g, e0 + t] = np.inf
                        continue
                    p_batt = res[4] * lhv + 0.0
                    if accel_weight > 0:
                        out[g, e0 + t] = p_batt * dt + accel_weight * accel**2 * dt
                    else:
                        out[g, e0 + t] = p_batt * dt


def gear_tables(problem: PlanningProblem, st: Stages, accel_weight: float) -> FloatArray:
    """The stage costs (J) of ``st``'s transitions per gear, shape ``(gear_count, entries)``."""
    cv = cv_params(problem.vehicle)
    assert cv is not None
    road, lhv, kargs = cv
    t = st.tables
    keys = st.layout.keys
    c = np.ascontiguousarray
    out = np.empty((kargs[1].size, t.energy_j.size))
    _fill_gears(t.speeds_mps, c(keys[:, 0], dtype=np.float64), c(keys[:, 1], dtype=np.float64),
                c(keys[:, 2], dtype=np.float64), t.row_base, t.key_rows, t.entry_ptr, t.band_lo, t.band_w, road, lhv,
                float(accel_weight), kargs, out)
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _gear_pass(
    k_stop: int, k_start: int, stage_key: IntArray, node_lo: IntArray, node_hi: IntArray, row_base: IntArray,
    entry_ptr: IntArray, band_lo: IntArray, band_w: IntArray, speeds: FloatArray, key_ds: FloatArray,
    energy: FloatArray, beta: float, penalty: float, value: FloatArray, scratch: FloatArray,
    pol_j: npt.NDArray[np.int32], pol_g: npt.NDArray[np.int8], policy_off: IntArray, w: FloatArray,
) -> tuple[int, int]:  # pragma: no cover - compiled; tested against an exhaustive search
    """Stages ``k_stop - 1 .. k_start``; ``value[h, i]`` (node ``k_stop`` in, ``k_start`` out): the
    best cost to go from speed ``i`` with the gear ``h`` (0-based) on the interval before. Returns
    (the first stage with no finite value, ``value`` then node ``k + 1``'s, or -1; transitions)."""
    n_g = energy.shape[0]
    cur = scratch
    nxt = value
    transitions = 0
    swapped = False
    for k in range(k_stop - 1, k_start - 1, -1):
        q = stage_key[k]
        f_lo, f_hi = node_lo[k], node_hi[k]
        t_lo, t_hi = node_lo[k + 1], node_hi[k + 1]
        two_ds = 2.0 * key_ds[q]
        off = policy_off[k] - f_lo
        alive = False
        for i in range(f_lo, f_hi):
            row = row_base[q] + i
            j0 = band_lo[row]
            a = max(j0, t_lo)
            b = min(j0 + band_w[row], t_hi)
            e = entry_ptr[row] - j0
            vi = speeds[i]
            m = np.inf
            gm = 0
            for g in range(n_g):
                best = np.inf
                arg = a
                for j in range(a, b):
                    # The expression of kernel._combine: energy + beta * dt.
                    c = energy[g, e + j] + beta * (two_ds / (vi + speeds[j])) + nxt[g, j]
                    if c < best:  # strict: ties keep the lowest speed
                        best = c
                        arg = j
                w[g] = best
                pol_j[g, off + i] = arg
                if best < m:  # strict: ties keep the lowest gear
                    m = best
                    gm = g
            if b > a:
                transitions += n_g * (b - a)
            shifted = m + penalty
            for h in range(n_g):
                if w[h] <= shifted:  # staying in gear wins a tie
                    cur[h, i] = w[h]
                    pol_g[h, off + i] = h
                else:
                    cur[h, i] = shifted
                    pol_g[h, off + i] = gm
            if m < np.inf:
                alive = True
        if not alive:
            if swapped:
                value[:, :] = scratch
            return k, transitions
        tmp = cur
        cur = nxt
        nxt = tmp
        swapped = not swapped
    if swapped:
        value[:, :] = scratch
    return -1, transitions


@numba.njit(cache=True, nogil=True)
def _gear_rollout(
    i0: int, h0: int, node_lo: IntArray, pol_j: npt.NDArray[np.int32], pol_g: npt.NDArray[np.int8],
    policy_off: IntArray,
) -> tuple[IntArray, IntArray]:  # pragma: no cover - compiled
    n = node_lo.size
    idx = np.empty(n, dtype=np.int64)
    gears = np.empty(n - 1, dtype=np.int64)
    idx[0] = i0
    h = h0
    for k in range(n - 1):
        p = policy_off[k] + idx[k] - node_lo[k]
        g = pol_g[h, p]
        idx[k + 1] = pol_j[g, p]
        gears[k] = g + 1
        h = g
    return idx, gears


def solve_gears(
    problem: PlanningProblem, st: Stages, energy: FloatArray, beta: float, penalty: float,
    cancel: CancelCheck | None = None,
) -> GearSolution:
    """One backward pass over (speed, gear) at time weight ``beta`` (W) with the shift penalty
    ``penalty`` (J) on the per-gear costs ``energy`` (:func:`gear_tables`), and the rollout.

    Raises :class:`~solvers.planners.dp.solve.CancelledError` when ``cancel()`` says so, and the
    :func:`~solvers.planners.dp.feasibility.dead_end` error where no speed can go on in any gear."""
    lay = st.layout
    n = lay.stages
    n_g = energy.shape[0]
    size = lay.speeds.size
    value = np.full((n_g, size), np.inf)
    value[:, lay.node_lo[n]] = 0.0
    scratch = np.full((n_g, size), np.inf)
    pol_j = np.zeros((n_g, lay.cells), dtype=np.int32)
    pol_g = np.zeros((n_g, lay.cells), dtype=np.int8)
    w = np.empty(n_g)
    t = st.tables
    transitions = 0
    for k, k_start in stage_chunks(n, cancel):
        dead, count = _gear_pass(k, k_start, lay.stage_key, lay.node_lo, lay.node_hi, t.row_base, t.entry_ptr,
                                 t.band_lo, t.band_w, t.speeds_mps, t.key_ds_m, energy, float(beta), float(penalty),
                                 value, scratch, pol_j, pol_g, st.policy_off, w)
        transitions += int(count)
        if dead >= 0:
            raise dead_end(problem, lay, int(dead), value.min(axis=0))
    i0 = int(lay.node_lo[0])
    h0 = int(np.argmin(value[:, i0]))  # no gear before the first interval: no penalty
    if not math.isfinite(value[h0, i0]):
        raise PlannerError(f"the DP found no value at the initial speed {problem.v0:g} m/s")
    idx, gears = _gear_rollout(i0, h0, lay.node_lo, pol_j, pol_g, st.policy_off)
    return GearSolution(speed_mps=lay.speeds[idx], gears=gears, objective_j=float(value[h0, i0]),
                        transitions=transitions)


def shift_options(problem: PlanningProblem, opts: DPOptions) -> DPOptions:
    """``opts`` checked for the gear state: ``shift_penalty_g`` only for a conventional vehicle on a
    route without signals (a :class:`~solvers.errors.ProblemError` at ``options.shift_penalty_g``
    otherwise); with it the fastest profile's state and the grid-error estimate are off (both are
    passes over the speed alone)."""
    if opts.shift_penalty_g is None:
        return opts
    loc = ("options", "shift_penalty_g")
    if cv_params(problem.vehicle) is None:
        raise ProblemError("only a conventional (engine) vehicle has gears to shift; leave it null for this vehicle",
                           loc)
    if problem.route.signals:
        raise ProblemError("the gear state is not supported on routes with traffic signals (the time-expanded "
                           "pass has the speed and time as its state); leave it null there", loc)
    return dataclasses.replace(opts, fastest_profile=False, grid_error=False)
