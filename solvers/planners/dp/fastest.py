"""The fastest profile as one more DP state per node: full-power arcs off the speed grid.

One stage of the speed grid changes the speed by a whole grid step, i.e. accelerates by at least
``v dv / ds`` (0.28 m/s^2 at 80 km/h on the default grid). On a climb at full power a 40 t truck
slows by a few hundredths of a m/s per stage: the grid cannot hold that, so a grid path drops a
whole step per stage (faster than the truck) down to the grid speed the motors can hold, and after
the climb it can only gain whole steps. The DP's fastest plan was slower than the heuristic
driver's (issue 17: 173.1 s against 168.3 s on 1.5 km at +6 %, +2.8 %).

So each node ``k`` gets one more speed, ``chain[k]``: the *fastest profile* on the DP's nodes,
forward from the initial speed at the most the comfort limit and the powertrain give (the
traction envelope ``F_max`` at the interval's mean speed, a fixed point as the heuristic driver
does, then checked against the evaluation model itself), never above the node's continuous upper
bound (limits, and the braking envelope into later limits, stops and the final speed:
:attr:`~solvers.planners.dp.grid.Layout.hi_mps`). Every feasible profile is at or below it, so
the extra state is the top of each node's admitted range. Where it is off the grid, the node's
state index ``n_speeds`` (one past the grid) is that speed; the transitions touching it are
evaluated per stage with the evaluation model (:func:`~solvers.evaluate.interval_response`):

* along the chain (``chain[k] -> chain[k + 1]``);
* off the chain, to the grid speeds at most :data:`WINDOW_MPS` below ``chain[k + 1]``;
* onto the chain, from the grid speeds at most :data:`WINDOW_MPS` below ``chain[k]``.

The DP then minimises over the grid's paths and the paths that run along the fastest profile for
any stretch; it stays the exact optimum over that set (a superset of the grid's paths, so never
worse). The chain is on the plan's grid only: the tuning ladder's coarse grids and the grid-error
pass keep the grid's paths, so the grid-error estimate (coarse grid's optimum minus the plan's) also
counts what the chain gained, and stays an upper estimate. The DP's fastest plan is the fastest
profile on its nodes (:func:`fastest_speeds`), no slower than the heuristic driver's. The chain adds
a few entries per stage (13 on the default grid) to the grid's ~10^4: a pass costs the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from solvers.baselines import _envelope_force, _envelope_params
from solvers.evaluate import STANDSTILL_MPS, interval_response
from solvers.planners.dp.grid import SPEED_SLACK_MPS, Layout
from solvers.planners.dp.kernel import ChainArgs
from solvers.problem import PlanningProblem
from solvers.vehicle import GRAVITY_MPS2

__all__ = ["WINDOW_MPS", "Chain", "build_chain", "chain_bytes", "fastest_speeds", "pass_args", "rollout"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

WINDOW_MPS = 0.25
"""The chain is left to, and joined from, the grid speeds at most this far below it (m/s; and the
highest one at or below it, whatever the step). A width in m/s, not a count of grid steps: a
coarser subset of the grid then has a subset of the fine grid's ways on and off the chain, so its
optimum is never lower (the grid-error estimate and the tuning ladder rely on that)."""
# The chain's force is the envelope's times (1 - margin), per interval from _MARGIN_MIN; where the
# evaluation model still finds it beyond the envelope (a tabulated envelope's interpolation, an
# engine's gear change at the mean speed) the interval's margin is raised tenfold, to _MARGIN_MAX.
_MARGIN_MIN = 1e-7
_MARGIN_MAX = 1e-2
# Comfort limits are met to this (m/s^2): the chain brakes along the envelopes, which carry the
# kernel's band slack (1e-9) already, so ten times that (the evaluation model allows 1e-6).
_ACCEL_SLACK_MPS2 = 1e-8


@dataclass(frozen=True, slots=True, eq=False)
class Chain:
    """The fastest profile's extra state on one layout.

    ``speed_mps[k]`` is the chain's speed at node ``k`` and ``on[k]`` whether node ``k`` holds it
    as its extra state (off the grid, inside the node's bounds). Per stage ``k``: ``ee_cost`` /
    ``ee_dt`` along the chain (``inf`` where not), grid-to-chain rows ``ge_lo[k] ..
    ge_lo[k] + ge_w[k] - 1`` with costs from ``ge_ptr[k]``, chain-to-grid columns ``eg_lo[k] ..``
    likewise. Costs are the evaluation model's energy (+ the comfort term), times separate (J, s).
    """

    speed_mps: FloatArray
    on: npt.NDArray[np.bool_]
    ee_cost: FloatArray
    ee_dt: FloatArray
    ge_lo: IntArray
    ge_w: IntArray
    ge_ptr: IntArray
    eg_lo: IntArray
    eg_w: IntArray
    eg_ptr: IntArray
    cost: FloatArray
    dt: FloatArray
    profile_mps: FloatArray
    end: int
    margin: float
    accel_weight: float

    @property
    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in (self.speed_mps, self.on, self.ee_cost, self.ee_dt, self.ge_lo, self.ge_w,
                                          self.ge_ptr, self.eg_lo, self.eg_w, self.eg_ptr, self.cost, self.dt,
                                          self.profile_mps)))


def window_speeds(dv_mps: float) -> int:
    """Grid speeds at most in one stage's window below the chain (the caps in it included)."""
    return int(WINDOW_MPS / dv_mps + 1e-9) + 3


def chain_bytes(stages: int, dv_mps: float) -> int:
    """Bytes a :class:`Chain` on ``stages`` stages at speed step ``dv_mps`` holds at most, with the
    pass's successor array (before building it)."""
    return stages * (8 * 8 + 8 + 2 * window_speeds(dv_mps) * 16) + 17 * (stages + 1)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _forward(
    v0: float, ds: FloatArray, sin_g: FloatArray, cos_g: FloatArray, lo: FloatArray, hi: FloatArray,
    road: FloatArray, a_max: float, env_p: FloatArray, margin: FloatArray,
) -> tuple[FloatArray, int]:  # pragma: no cover - compiled; checked against the evaluation model
    """The fastest speeds per node from ``v0`` (comfort ``a_max``, envelope force times ``1 -
    margin[k]`` at the interval's mean speed, never above ``hi``) and the first node below ``lo``
    (the chain ends there; -1 when none)."""
    n = ds.size
    f0, f1, f2, mg, m_eff = road[0], road[1], road[2], road[3], road[4]
    v = np.zeros(n + 1)
    v[0] = v0
    for k in range(n):
        vk = v[k]
        top = min(hi[k + 1], math.sqrt(vk * vk + 2.0 * a_max * ds[k]))
        nxt = top
        for _ in range(30):  # fixed point on the interval's mean speed
            vb = 0.5 * (vk + nxt)
            f_max = _envelope_force(max(vb, 1e-3), env_p) * (1.0 - margin[k])
            f_res = f0 * cos_g[k] + vb * (f1 + f2 * vb) + mg * sin_g[k]
            sq = vk * vk + 2.0 * ds[k] * (f_max - f_res) / m_eff
            new = min(top, math.sqrt(sq)) if sq > 0 else 0.0
            if abs(new - nxt) <= 1e-13:
                nxt = new
                break
            nxt = new
        v[k + 1] = nxt
        if nxt < lo[k + 1] - SPEED_SLACK_MPS or (nxt <= 0.0 < hi[k + 1]):
            return v, k + 1
    return v, -1


def _fastest(problem: PlanningProblem, layout: Layout) -> tuple[FloatArray, int, float]:
    """The chain's speeds, the node where it ends (-1: it reaches the end) and the largest margin
    used. Each interval's margin starts at ``_MARGIN_MIN`` and is raised tenfold
    where the evaluation model finds the interval beyond its envelope, until none is."""
    veh, pref, grid = problem.vehicle, problem.preferences, layout.grid
    ds = np.diff(grid.s_m)
    rl = veh.road_load
    road = np.array([rl.f0_n, rl.f1_n_per_mps, rl.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2, veh.effective_mass_kg])
    env_p = _envelope_params(problem, float(np.max(layout.hi_mps)))
    sin_g = np.ascontiguousarray(grid.sin_grade, dtype=np.float64)
    cos_g = np.ascontiguousarray(grid.cos_grade, dtype=np.float64)
    lo = np.ascontiguousarray(layout.lo_mps, dtype=np.float64)
    hi = np.ascontiguousarray(layout.hi_mps, dtype=np.float64)
    margin = np.full(ds.size, _MARGIN_MIN)
    while True:
        v, end = _forward(float(problem.v0), ds, sin_g, cos_g, lo, hi, road, float(pref.max_accel_mps2), env_p,
                          margin)
        last = ds.size if end < 0 else end
        va, vb = v[:last], v[1 : last + 1]
        moving = va + vb > 2 * STANDSTILL_MPS
        dt = 2 * ds[:last] / np.where(moving, va + vb, 1.0)
        r = interval_response(veh, va, vb, dt, ds[:last], grid.sin_grade[:last], grid.cos_grade[:last])
        bad = np.flatnonzero(r.miss | ~moving)
        if not bad.size:
            return v, end, float(margin.max())
        stuck = bad[margin[bad] >= _MARGIN_MAX * (1 - 1e-9)]
        if stuck.size:  # beyond the envelope at a 1 % margin: the chain ends after that interval
            return v, int(stuck[0]) + 1, _MARGIN_MAX
        margin[bad] *= 10.0


def build_chain(problem: PlanningProblem, layout: Layout, accel_weight: float) -> Chain:
    """The fastest profile on ``layout``'s nodes and its transitions (module docstring)."""
    v, end, margin = _fastest(problem, layout)
    return chain_on(problem, layout, v, end, margin, accel_weight)


def chain_on(
    problem: PlanningProblem, layout: Layout, v: FloatArray, end: int, margin: float, accel_weight: float
) -> Chain:
    """The chain of speeds ``v`` (valid up to node ``end``, -1: all) on ``layout`` (the plan's grid
    or a coarse subset of it: the same nodes, other speeds)."""
    speeds = layout.speeds
    n = layout.stages
    n_nodes = n + 1
    valid = np.ones(n_nodes, dtype=bool)
    if end >= 0:
        valid[end + 1 :] = False  # node ``end`` keeps its (too low) speed: no grid speed is at or below it
    v = np.where(valid, v, 0.0)
    lo_i, hi_i = layout.node_lo, layout.node_hi
    # The highest admitted grid index at or below the chain's speed per node (lo - 1 when none).
    top = np.searchsorted(speeds, v + SPEED_SLACK_MPS, side="right") - 1
    top = np.minimum(top, hi_i - 1)
    on_grid = (top >= lo_i) & (np.abs(speeds[np.clip(top, 0, speeds.size - 1)] - v) <= SPEED_SLACK_MPS)
    inside = (v >= layout.lo_mps - SPEED_SLACK_MPS) & (v <= layout.hi_mps + SPEED_SLACK_MPS)
    on = valid & inside & ~on_grid
    ds = np.diff(layout.grid.s_m)
    k = np.arange(n)
    # Per stage: grid -> chain rows (node k's speeds in the window below chain[k]), chain -> grid columns.
    low = np.searchsorted(speeds, v - WINDOW_MPS - SPEED_SLACK_MPS, side="left")
    # The highest at or below, at least; at most window_speeds of them (caps crowding the window).
    first = np.maximum(np.maximum(np.minimum(low, top), lo_i), top - window_speeds(layout.dv_mps) + 1)
    ge_hi = top[:-1] + 1
    ge_lo = first[:-1]
    ge_w = np.where(on[1:], np.maximum(ge_hi - ge_lo, 0), 0)
    eg_hi = top[1:] + 1
    eg_lo = first[1:]
    eg_w = np.where(on[:-1], np.maximum(eg_hi - eg_lo, 0), 0)
    ee = on[:-1] & on[1:]
    ge_ptr = np.zeros(n, dtype=np.int64)
    ge_ptr[1:] = np.cumsum(ge_w[:-1])
    eg_ptr = np.zeros(n, dtype=np.int64)
    eg_ptr[1:] = np.cumsum(eg_w[:-1])
    n_ge, n_eg = int(ge_w.sum()), int(eg_w.sum())
    # All pairs in one call of the evaluation model.
    ge_stage = np.repeat(k, ge_w)
    ge_from = np.repeat(ge_lo, ge_w) + (np.arange(n_ge) - np.repeat(ge_ptr, ge_w))
    eg_stage = np.repeat(k, eg_w)
    eg_to = np.repeat(eg_lo, eg_w) + (np.arange(n_eg) - np.repeat(eg_ptr, eg_w))
    ee_stage = np.flatnonzero(ee)
    stage = np.concatenate([ge_stage, eg_stage, ee_stage])
    va = np.concatenate([speeds[ge_from], v[eg_stage], v[ee_stage]])
    vb = np.concatenate([v[ge_stage + 1], speeds[eg_to], v[ee_stage + 1]])
    cost, dt = _costs(problem, layout, stage, va, vb, ds, accel_weight)
    ee_cost = np.full(n, np.inf)
    ee_dt = np.zeros(n)
    ee_cost[ee_stage] = cost[n_ge + n_eg :]
    ee_dt[ee_stage] = dt[n_ge + n_eg :]
    return Chain(
        speed_mps=np.where(on, v, np.nan), on=on, ee_cost=ee_cost, ee_dt=ee_dt,
        ge_lo=ge_lo.astype(np.int64), ge_w=ge_w.astype(np.int64), ge_ptr=ge_ptr,
        eg_lo=eg_lo.astype(np.int64), eg_w=eg_w.astype(np.int64), eg_ptr=eg_ptr + n_ge,  # after the ge entries
        cost=np.ascontiguousarray(cost[: n_ge + n_eg]), dt=np.ascontiguousarray(dt[: n_ge + n_eg]), profile_mps=v,
        end=end, margin=margin, accel_weight=accel_weight,
    )


def _costs(
    problem: PlanningProblem, layout: Layout, stage: IntArray, va: FloatArray, vb: FloatArray, ds: FloatArray,
    accel_weight: float,
) -> tuple[FloatArray, FloatArray]:
    """Stage cost (J) and time (s) of each pair, as the kernel's tables cost a transition: the
    evaluation model's energy (+ the comfort term), ``inf`` beyond the envelope, the comfort
    limits or standing still."""
    pref, grid = problem.preferences, layout.grid
    if not stage.size:
        return np.zeros(0), np.zeros(0)
    d = ds[stage]
    v_sum = va + vb
    standing = 0.5 * v_sum <= STANDSTILL_MPS
    dt = 2.0 * d / np.where(standing, 1.0, v_sum)
    r = interval_response(problem.vehicle, va, vb, dt, d, grid.sin_grade[stage], grid.cos_grade[stage])
    cost = r.energy_j
    if accel_weight > 0:
        cost = cost + accel_weight * r.accel_mps2**2 * dt
    a = (vb * vb - va * va) / (2.0 * d)
    comfort = (a <= pref.max_accel_mps2 + _ACCEL_SLACK_MPS2) & (-a <= pref.max_decel_mps2 + _ACCEL_SLACK_MPS2)
    return np.where(r.miss | standing | ~comfort, np.inf, cost), dt


def pass_args(chain: Chain) -> ChainArgs:
    """The chain's arrays as :func:`solvers.planners.dp.kernel.backward_pass` takes them (after ``chain=True``)."""
    return (chain.on, chain.ee_cost, chain.ee_dt, chain.ge_lo, chain.ge_w, chain.ge_ptr, chain.eg_lo, chain.eg_w,
            chain.eg_ptr, chain.cost, chain.dt)


@numba.njit(cache=True, nogil=True)
def _rollout(i0: int, node_lo: IntArray, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray,
             policy_x: IntArray, x: int) -> IntArray:  # pragma: no cover - compiled
    n = node_lo.size
    idx = np.empty(n, dtype=np.int64)
    idx[0] = i0
    for k in range(n - 1):
        i = idx[k]
        idx[k + 1] = policy_x[k] if i == x else policy[policy_off[k] + i - node_lo[k]]
    return idx


def rollout(i0: int, layout: Layout, policy: npt.NDArray[np.unsignedinteger], policy_off: IntArray,
            policy_x: IntArray, chain: Chain) -> FloatArray:
    """Speeds (m/s) along the optimal path from grid index ``i0`` at node 0, the chain's where it runs on it."""
    x = int(layout.speeds.size)
    idx = np.asarray(_rollout(int(i0), layout.node_lo, policy, policy_off, policy_x, x))
    on_chain = idx == x
    v = layout.speeds[np.where(on_chain, 0, idx)]
    v[on_chain] = chain.speed_mps[on_chain]
    return v


def fastest_speeds(layout: Layout, chain: Chain, vf: float) -> FloatArray | None:
    """The fastest profile itself (m/s per node of ``layout``) when it runs from the initial to the
    final speed (None when it ends before, or misses the final speed): the DP's fastest plan, the
    limit of an infinite time weight (every path of the DP is at or below it at every node, so none
    is faster; a finite weight may trade a little time for energy, e.g. brake more gently)."""
    v = chain.profile_mps
    if chain.end >= 0 or v.size != layout.grid.s_m.size or abs(v[-1] - vf) > SPEED_SLACK_MPS:
        return None
    out = v.copy()
    out[-1] = vf
    return out
