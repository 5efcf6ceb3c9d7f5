"""One DP solve: the tables of a grid, a backward pass at a time weight, and the rollout.

:func:`build_stages` evaluates the transition tables of a :class:`~solvers.planners.dp.grid.Layout`
once (they do not depend on the time weight); :func:`backward` runs one pass at ``beta`` over them
in chunks of stages (progress reported and cancellation polled between chunks) and rolls the
optimal path out from the initial speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError
from solvers.plan import CancelCheck
from solvers.planners.dp import fastest, kernel
from solvers.planners.dp.feasibility import dead_end
from solvers.planners.dp.gears import GearSearch
from solvers.planners.dp.grid import Layout
from solvers.problem import PlanningProblem

__all__ = ["PROGRESS_CHUNKS", "CancelledError", "Solution", "Stages", "backward", "build_stages", "gathered_stages",
           "stage_chunks", "trip_time_s"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Bands = list[tuple[IntArray, IntArray]]

PROGRESS_CHUNKS = 100
"""Progress is reported after each of about this many chunks of stages (and cancellation polled)."""


class CancelledError(Exception):
    """Raised inside a solve when ``cancel()`` asks to stop."""


def stage_chunks(n: int, cancel: CancelCheck | None) -> Iterator[tuple[int, int]]:
    """A backward pass's chunks ``(k, k_start)`` from the last of ``n`` stages down, about
    :data:`PROGRESS_CHUNKS` of them; raises :class:`CancelledError` between chunks once ``cancel()``
    says so (each of the DP's passes walks its stages so)."""
    chunk = max(1, math.ceil(n / PROGRESS_CHUNKS))
    k = n
    while k > 0:
        if cancel is not None and cancel():
            raise CancelledError
        k_start = max(0, k - chunk)
        yield k, k_start
        k = k_start


@dataclass(frozen=True, slots=True, eq=False)
class Solution:
    """The optimal speeds per node (m/s), the optimum of energy + beta * moving time (+ comfort;
    J, without the stops' dwell) and the transitions the pass visited."""

    speed_mps: FloatArray
    objective_j: float
    transitions: int


@dataclass(frozen=True, slots=True, eq=False)
class Stages:
    """A grid with its tables and the buffers of a pass; ``memory_bytes`` is what building and
    solving on it hold at most (:func:`~solvers.planners.dp.kernel.memory_bytes`), of which
    ``transient_bytes`` only while the tables are built."""

    layout: Layout
    tables: kernel.TransitionTables
    cost: FloatArray
    policy: npt.NDArray[np.unsignedinteger]
    policy_off: IntArray
    memory_bytes: int
    transient_bytes: int = 0
    chain: fastest.Chain | None = None
    """The fastest profile's extra state per node (:mod:`~solvers.planners.dp.fastest`), or None."""


def stages_bytes(layout: Layout, bands: Bands, *, evaluated: bool = True, chain: bool = True) -> int:
    """Bytes of :class:`Stages` on ``layout`` with tables of ``bands`` (and the fastest profile's
    chain, :func:`~solvers.planners.dp.fastest.chain_bytes`), before allocating them."""
    entries = sum(int(b[1].sum()) for b in bands)
    itemsize = np.dtype(kernel.policy_dtype(layout.speeds.size + 1)).itemsize
    extra = fastest.chain_bytes(layout.stages, layout.dv_mps) if chain else 0
    return extra + kernel.memory_bytes(entries, int(layout.key_rows.sum()), layout.cells, itemsize,
                                       layout.speeds.size, layout.stages + 1, evaluated=evaluated)


def _stages(layout: Layout, tables: kernel.TransitionTables, memory: int, transient: int = 0,
            chain: fastest.Chain | None = None) -> Stages:
    n = layout.stages
    policy_off = np.zeros(n, dtype=np.int64)
    policy_off[1:] = np.cumsum((layout.node_hi - layout.node_lo)[:-2])
    # One index more than the grid: the chain's state (fastest.py).
    policy = np.zeros(layout.cells, dtype=kernel.policy_dtype(layout.speeds.size + 1))
    return Stages(layout, tables, np.empty_like(tables.energy_j), policy, policy_off, memory, transient, chain)


def build_stages(
    problem: PlanningProblem, layout: Layout, bands: Bands, accel_weight: float, gear_search: GearSearch = "table",
    *, chain: bool = True,
) -> Stages:
    """The tables of ``layout`` (the evaluation model per transition; an engine's gear per
    ``gear_search``, see :func:`~solvers.planners.dp.kernel.build_tables`), the fastest profile's
    extra state (``chain``; :mod:`~solvers.planners.dp.fastest`) and the buffers of a pass."""
    keys = layout.keys
    tables = kernel.build_tables(
        problem.vehicle, layout.speeds, keys[:, 0].copy(), keys[:, 1].copy(), keys[:, 2].copy(), bands, accel_weight,
        gear_search,
    )
    chunked = kernel.chunked(problem.vehicle)
    memory = stages_bytes(layout, bands, evaluated=chunked, chain=chain) + tables.fill_bytes
    fast = fastest.build_chain(problem, layout, accel_weight) if chain else None
    return _stages(layout, tables, memory, memory - stages_bytes(layout, bands, evaluated=False, chain=chain), fast)


def gathered_stages(fine: Stages, layout: Layout, sub: IntArray, bands: Bands) -> Stages:
    """Stages on ``layout``, a speed subset ``sub`` of ``fine``'s grid, with tables read from ``fine``;
    grid paths only (no fastest-profile chain: the tuning ladder and the grid-error estimate
    measure the speed grid, whose paths the plan's grid, chain and all, can only better)."""
    tables = kernel.gather_tables(fine.tables, sub, bands)
    return _stages(layout, tables, stages_bytes(layout, bands, evaluated=False, chain=False))


def backward(
    problem: PlanningProblem,
    st: Stages,
    beta: float,
    progress: Callable[[float], None] | None,
    cancel: CancelCheck | None,
) -> Solution:
    """One backward pass at time weight ``beta`` (W) and the rollout from the initial speed.

    Raises :class:`CancelledError` when ``cancel()`` says so, and the
    :func:`~solvers.planners.dp.feasibility.dead_end` error where no speed can go on.
    """
    lay = st.layout
    n = lay.stages
    ch = st.chain
    size = lay.speeds.size + (ch is not None)  # the chain's state is the last index (fastest.py)
    value = np.full(size, np.inf)
    value[lay.node_lo[n]] = 0.0
    scratch = np.full(size, np.inf)
    policy_x = np.full(n, -1, dtype=np.int64)
    kernel.stage_costs(st.tables, beta, st.cost)
    chain_args = kernel.NO_CHAIN if ch is None else fastest.pass_args(ch)
    transitions = 0
    t = st.tables
    for k, k_start in stage_chunks(n, cancel):
        dead, count = kernel.backward_pass(
            k, k_start, lay.stage_key, lay.node_lo, lay.node_hi, t.row_base, t.entry_ptr, t.band_lo, t.band_w,
            st.cost, value, scratch, st.policy, st.policy_off, ch is not None, *chain_args, float(beta), policy_x,
        )
        transitions += int(count)
        if dead >= 0:
            raise dead_end(problem, lay, int(dead), value[: lay.speeds.size])
        if progress is not None:
            progress((n - k_start) / n)
    i0 = int(lay.node_lo[0])
    if not math.isfinite(value[i0]):  # node 0 admits v0 only: a dead end is caught above
        raise PlannerError(f"the DP found no value at the initial speed {problem.v0:g} m/s")
    if ch is None:
        speed = lay.speeds[kernel.rollout(i0, lay.node_lo, st.policy, st.policy_off)]
    else:
        speed = fastest.rollout(i0, lay, st.policy, st.policy_off, policy_x, ch)
    return Solution(speed_mps=speed, objective_j=float(value[i0]), transitions=transitions)


def trip_time_s(layout: Layout, v: FloatArray) -> float:
    """Trip time (s) of speeds ``v`` per node of ``layout``, the stops' dwell included."""
    ds = np.diff(layout.grid.s_m)
    return float(np.sum(2 * ds / (v[:-1] + v[1:])) + layout.grid.dwell_s.sum())
