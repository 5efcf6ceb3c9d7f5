"""Planner ``dp``: distance-based dynamic programming, the global benchmark every planner is measured against.

The state is the speed on a grid, stage by stage along the route's distance grid
(:meth:`~solvers.route.Route.discretise`; segment ends and stops are nodes, a stop admits only
``v = 0``). The stage cost is exactly the evaluation model's battery energy for the interval
(:func:`~solvers.evaluate.interval_response`, the same constant-acceleration discretisation), plus
``beta * dt`` and an optional comfort term, so the DP optimum is the evaluation model's optimum over
profiles on that grid (Dehkordi et al., Sec. IV, use DP with 5 m steps as the benchmark; Wulf
Ribelles et al., Sec. VII, use ds = 4 m, dv = 0.02 m/s).

Constraints: speed limits (times ``1 - speed_reduction``), stops with their dwell, the comfort
acceleration and deceleration limits (``v1^2 - v0^2 = 2 a ds``, which also keeps each stage's band
of transitions small) and the torque envelope (a transition the motors cannot give is forbidden;
braking beyond regeneration goes to the friction brake, as the model says). The time weight is
``time_weight_w`` or tuned to ``target_trip_time_s`` / ``max_trip_time_s``; with none given, to the
baseline's trip time (equal-time comparison, design/vehicle-model.md). Jerk is not in the state:
``max_jerk_mps3`` and ``jerk_weight`` are not honoured (a warning says so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers._feasibility import decel_infeasible
from solvers.baselines import baseline as baseline_evaluation
from solvers.errors import InfeasibleRouteError, PlannerError, ProblemError
from solvers.evaluate import Evaluation, evaluate, interval_response
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners import _dp_kernel as kernel
from solvers.planners._options import parse_options
from solvers.planners._time_weight import tune_time_weight
from solvers.problem import PlanningProblem
from solvers.route import RouteGrid
from solvers.status import Status

NAME = "dp"

__all__ = ["NAME", "DPOptions", "plan"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Progress is reported after each of about this many chunks of stages (and cancellation polled).
PROGRESS_CHUNKS = 100
# Stage keys: ds to 1e-9 m and sin/cos of the grade to 1e-12 (the noise is ~1e-12 relative; the
# energy of a stage changes by ~1e-10 relative at most, far below any tolerance downstream).
_KEY_DECIMALS_M = 9
_KEY_DECIMALS_GRADE = 12
# A speed above a continuous bound by less than this is at the bound (m/s).
_SPEED_SLACK_MPS = 1e-9


@dataclass(frozen=True, slots=True)
class DPOptions:
    """Options of the DP planner (SI units); each field's ``description`` (metadata) says more."""

    ds_m: float = field(
        default=4.0,
        metadata={"description": "Distance step (m): the route's nodes are at most this far apart (segment ends "
                  "and stops are always nodes). Wulf Ribelles et al. use 4 m, Dehkordi et al. 5 m."},
    )
    dv_mps: float = field(
        default=0.05,
        metadata={"description": "Speed grid step (m/s); every speed limit and both boundary speeds are on the "
                  "grid exactly. 0.02 reproduces Wulf Ribelles et al."},
    )
    accel_weight: float = field(
        default=0.0,
        metadata={"description": "Comfort term: accel_weight * a^2 * dt is added to each stage cost (J s^3/m^2, "
                  "i.e. J per (m/s^2)^2 per second); 0 plans for energy and time only."},
    )
    memory_limit_mb: float = field(
        default=1024.0,
        metadata={"description": "Refuse grids whose transition tables and policy would need more than this (MB)."},
    )
    refine_speed_grid: int = field(
        default=3,
        metadata={"description": "When the speed grid alone leaves no path (a band of feasible speeds narrower "
                  "than a few grid steps, e.g. a stop close to the shortest braking distance), halve dv_mps and "
                  "solve again, at most this many times (a warning names the step used); 0 reports the dead end."},
    )

    def __post_init__(self) -> None:
        checks = (
            ("ds_m", self.ds_m, 0.01, 1000.0, "m"),
            ("dv_mps", self.dv_mps, 1e-3, 5.0, "m/s"),
            ("memory_limit_mb", self.memory_limit_mb, 1.0, 1e6, "MB"),
        )
        for name, value, lo, hi, unit in checks:
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise ProblemError(f"must be in [{lo:g}, {hi:g}] {unit}; got {value!r}", (name,))
        w = self.accel_weight
        if not (isinstance(w, int | float) and math.isfinite(w) and w >= 0):
            raise ProblemError(f"must be >= 0 J s^3/m^2; got {self.accel_weight!r}", ("accel_weight",))
        r = self.refine_speed_grid
        if isinstance(r, bool) or not (isinstance(r, int) and 0 <= r <= 6):
            raise ProblemError(f"must be an integer in [0, 6]; got {r!r}", ("refine_speed_grid",))


class _CancelledError(Exception):
    """Raised inside a solve when ``cancel()`` asks to stop."""


@dataclass(frozen=True, slots=True, eq=False)
class _Solution:
    speed_mps: FloatArray
    objective_j: float
    transitions: int


@dataclass(slots=True, eq=False)
class _Stages:
    """The DP's grid: nodes, admitted speed ranges, stage keys and the tables."""

    memory_mb: float
    grid: RouteGrid
    speeds: FloatArray
    node_lo: IntArray
    node_hi: IntArray
    stage_key: IntArray
    tables: kernel.TransitionTables
    cost: FloatArray
    policy: npt.NDArray[np.unsignedinteger]
    policy_off: IntArray


def _caps(problem: PlanningProblem, grid: RouteGrid) -> FloatArray:
    """Highest admitted speed per node (m/s): limits times ``1 - tau``, 0 at stops, the boundary speeds."""
    cap = grid.max_speed_mps.copy()
    cap[1:-1] *= 1.0 - problem.preferences.speed_reduction
    cap[grid.stop_nodes] = 0.0
    cap[0], cap[-1] = problem.v0, problem.vf
    return cap


def _check_feasible(
    problem: PlanningProblem, grid: RouteGrid, cap: FloatArray, env: tuple[FloatArray, ...], v_min: float, ds_m: float
) -> None:
    """Raise :class:`InfeasibleRouteError` (place, constraint, numbers) for what no profile can do.

    ``env`` is :func:`~solvers.planners._dp_kernel.envelopes` of ``cap``.
    """
    s, ds = grid.s_m, np.diff(grid.s_m)
    n = ds.size
    veh, pref = problem.vehicle, problem.preferences
    fwd_hi, bwd_hi, _, _ = env
    # Two nodes that must both stand still, one interval apart: the vehicle cannot cover it.
    both = (cap[:-1] <= 0) & (cap[1:] <= 0)
    if both.any():
        k = int(np.argmax(both))
        raise InfeasibleRouteError(
            f"the vehicle must stand at s_m={s[k]:.2f} and at s_m={s[k + 1]:.2f} with no node between: "
            f"use ds_m <= {ds[k] / 2:.3g} so the DP can move between them",
            s_m=float(s[k]),
            constraint="stop",
            needed=float(ds[k] / 2),
            limit=ds_m,
            loc=("options", "ds_m"),
        )
    # A grade the motors cannot climb even at the lowest speed on the grid.
    v = np.full(n, v_min)
    f_res = veh.resistance_force_n(v, grid.sin_grade, grid.cos_grade)
    f_max = veh.powertrain.max_wheel_force_n(v)
    steep = f_res > f_max
    if steep.any():
        k = int(np.argmax(steep))
        raise InfeasibleRouteError(
            f"the motors cannot climb the {grid.grade_pct[k]:.1f} % grade at s_m={s[k]:.1f}: at "
            f"{v_min * 3.6:.2f} km/h the road needs {f_res[k]:.0f} N, the powertrain gives at most {f_max[k]:.0f} N",
            s_m=float(s[k]),
            constraint="traction_force",
            needed=float(f_res[k]),
            limit=float(f_max[k]),
            segment_index=int(grid.segment_index[k]),
        )
    d, a = pref.max_decel_mps2, pref.max_accel_mps2
    # From v0, braking at d, every later cap must be met: bwd_hi is the highest speed that can.
    if problem.v0 > math.sqrt(bwd_hi[1] ** 2 + 2 * d * ds[0]) + _SPEED_SLACK_MPS:
        j = 1  # the cap that binds: the first node whose envelope is its own cap
        while j < n and bwd_hi[j] < cap[j] - _SPEED_SLACK_MPS:
            j += 1
        what = "final speed" if j == n else ("stop" if cap[j] <= 0 else "speed limit")
        raise decel_infeasible(
            v0_mps=problem.v0, target_mps=float(cap[j]), s_m=float(s[j]), distance_m=float(s[j] - s[0]),
            limit_mps2=d, what=what,
        )
    # Accelerating at a from v0 within the caps (fwd_hi), the final speed must be reachable.
    if problem.vf > math.sqrt(fwd_hi[n - 1] ** 2 + 2 * a * ds[n - 1]) + _SPEED_SLACK_MPS:
        j = n - 1  # the cap that binds: the last node whose envelope is its own cap
        while j > 0 and fwd_hi[j] < cap[j] - _SPEED_SLACK_MPS:
            j -= 1
        need = (problem.vf**2 - fwd_hi[j] ** 2) / (2 * float(s[n] - s[j]))
        raise InfeasibleRouteError(
            f"the final speed {problem.vf * 3.6:.1f} km/h cannot be reached from {fwd_hi[j] * 3.6:.1f} km/h at "
            f"s_m={s[j]:.1f}: that needs an acceleration of {need:.2f} m/s^2; max_accel_mps2 is {a:g}",
            s_m=float(s[n]),
            constraint="max_accel",
            needed=need,
            limit=a,
            loc=("preferences", "max_accel_mps2"),
        )


def _build(problem: PlanningProblem, opts: DPOptions) -> _Stages:
    route, pref = problem.route, problem.preferences
    grid = route.discretise(opts.ds_m)
    cap = _caps(problem, grid)
    speeds = kernel.speed_grid(opts.dv_mps, cap)
    v_min = float(speeds[1]) if speeds.size > 1 else opts.dv_mps
    ds = np.diff(grid.s_m)
    env = kernel.envelopes(ds, cap, problem.v0, problem.vf, pref.max_accel_mps2, pref.max_decel_mps2)
    _check_feasible(problem, grid, cap, env, v_min, opts.ds_m)
    n = ds.size
    # Each node admits the grid speeds between the envelopes: no feasible profile leaves them.
    fwd_hi, bwd_hi, fwd_lo, bwd_lo = env
    hi = np.minimum(cap, np.minimum(fwd_hi, bwd_hi))
    lo = np.maximum(fwd_lo, bwd_lo)
    node_hi = np.searchsorted(speeds, hi + _SPEED_SLACK_MPS, side="right").astype(np.int64)
    node_lo = np.minimum(np.searchsorted(speeds, lo - _SPEED_SLACK_MPS, side="left"), node_hi).astype(np.int64)
    # Stages sharing (ds, sin, cos) share one table, sized for the largest speeds they admit. The
    # grid's ds and mean grade carry rounding noise (~1e-12 relative) from the node positions and
    # elevations; stages equal to KEY_DECIMALS share the table of the first of them.
    exact = np.column_stack([ds, grid.sin_grade, grid.cos_grade])
    rounded = np.column_stack([np.round(ds, _KEY_DECIMALS_M), np.round(exact[:, 1:], _KEY_DECIMALS_GRADE)])
    _, first, stage_key = np.unique(rounded, axis=0, return_index=True, return_inverse=True)
    keys = exact[first]
    stage_key = stage_key.reshape(-1).astype(np.int64)
    rows = np.zeros(keys.shape[0], dtype=np.int64)
    cols = np.zeros(keys.shape[0], dtype=np.int64)
    np.maximum.at(rows, stage_key, node_hi[:-1])
    np.maximum.at(cols, stage_key, node_hi[1:])
    a_max, d_max = pref.max_accel_mps2, pref.max_decel_mps2
    key_bands = [
        kernel.bands(speeds, int(rows[q]), int(cols[q]), float(keys[q, 0]), a_max, d_max) for q in range(keys.shape[0])
    ]
    # Memory, bounded before anything large is allocated (kernel.memory_bytes says what counts).
    pol_dtype = kernel.policy_dtype(speeds.size)
    entries = sum(int(b[1].sum()) for b in key_bands)
    policy_size = int((node_hi - node_lo)[:-1].sum())
    need_mb = kernel.memory_bytes(
        entries, int(rows.sum()), policy_size, np.dtype(pol_dtype).itemsize, speeds.size, n + 1
    ) / 2**20
    if need_mb > opts.memory_limit_mb:
        raise ProblemError(
            f"the grid (ds_m={opts.ds_m:g}, dv_mps={opts.dv_mps:g}: {n} stages, {speeds.size} speeds, "
            f"{entries} transitions in its tables) needs about {need_mb:.0f} MB; memory_limit_mb is "
            f"{opts.memory_limit_mb:g}: use a coarser dv_mps or ds_m",
            ("options", "dv_mps"),
            needed=need_mb,
            limit=opts.memory_limit_mb,
        )
    tables = kernel.build_tables(
        problem.vehicle, speeds, keys[:, 0].copy(), keys[:, 1].copy(), keys[:, 2].copy(), key_bands, opts.accel_weight
    )
    policy_off = np.zeros(n, dtype=np.int64)
    policy_off[1:] = np.cumsum((node_hi - node_lo)[:-2])
    return _Stages(
        memory_mb=need_mb,
        grid=grid,
        speeds=speeds,
        node_lo=node_lo,
        node_hi=node_hi,
        stage_key=stage_key,
        tables=tables,
        cost=np.empty_like(tables.energy_j),
        policy=np.zeros(policy_size, dtype=pol_dtype),
        policy_off=policy_off,
    )


def _dead_end(problem: PlanningProblem, st: _Stages, k: int, value_next: FloatArray) -> InfeasibleRouteError:
    """Why no speed at node ``k`` can go on to a speed at node ``k + 1`` that can finish (finite in
    ``value_next``): the torque envelope, or the speed grid."""
    s = st.grid.s_m
    ds = float(s[k + 1] - s[k])
    i = np.arange(st.node_lo[k], st.node_hi[k])
    j = np.arange(st.node_lo[k + 1], st.node_hi[k + 1])
    j = j[np.isfinite(value_next[j])]
    va2, vb2 = np.meshgrid(st.speeds[i], st.speeds[j], indexing="ij")
    va, vb = va2.ravel(), vb2.ravel()
    a = (vb**2 - va**2) / (2 * ds)
    pref = problem.preferences
    ok = (a <= pref.max_accel_mps2 + 1e-9) & (-a <= pref.max_decel_mps2 + 1e-9) & (va + vb > 0)
    if ok.any():
        va, vb = va[ok], vb[ok]
        r = interval_response(
            problem.vehicle, va, vb, 2 * ds / (va + vb), np.full(va.size, ds),
            float(st.grid.sin_grade[k]), float(st.grid.cos_grade[k]),
        )
        m = int(np.argmin(r.torque_nm - r.max_torque_nm))
        if r.miss[m]:
            return InfeasibleRouteError(
                f"at s_m={s[k]:.1f} every transition the comfort limits allow needs more torque than the "
                f"motors give: at least {r.torque_nm[m]:.0f} N m at {r.v_bar_mps[m] * 3.6:.1f} km/h, the "
                f"envelope is {r.max_torque_nm[m]:.0f} N m",
                s_m=float(s[k]),
                constraint="torque_envelope",
                needed=float(r.torque_nm[m]),
                limit=float(r.max_torque_nm[m]),
                segment_index=int(st.grid.segment_index[k]),
            )
    dv = float(np.max(np.diff(st.speeds))) if st.speeds.size > 1 else 0.0
    return InfeasibleRouteError(
        f"at s_m={s[k]:.1f} no speed on the DP grid (step {dv:g} m/s) can go on within the comfort and "
        "torque limits; use a finer dv_mps",
        s_m=float(s[k]),
        constraint="speed_grid",
        needed=None,
        limit=dv,
        loc=("options", "dv_mps"),
        segment_index=int(st.grid.segment_index[k]),
    )


def _solve(
    problem: PlanningProblem,
    st: _Stages,
    beta: float,
    progress: Callable[[float], None] | None,
    cancel: CancelCheck | None,
) -> _Solution:
    """One backward pass at time weight ``beta`` (W) and the rollout from the initial speed."""
    n = st.stage_key.size
    value = np.full(st.speeds.size, np.inf)
    value[st.node_lo[n]] = 0.0
    scratch = np.full(st.speeds.size, np.inf)
    kernel.stage_costs(st.tables, beta, st.cost)
    chunk = max(1, math.ceil(n / PROGRESS_CHUNKS))
    transitions = 0
    k = n
    while k > 0:
        if cancel is not None and cancel():
            raise _CancelledError
        k_start = max(0, k - chunk)
        dead, count = kernel.backward_pass(
            k, k_start, st.stage_key, st.node_lo, st.node_hi, st.tables, st.cost, value, scratch,
            st.policy, st.policy_off,
        )
        transitions += count
        if dead >= 0:
            raise _dead_end(problem, st, dead, value)
        k = k_start
        if progress is not None:
            progress((n - k) / n)
    i0 = int(st.node_lo[0])
    if not math.isfinite(value[i0]):  # node 0 admits v0 only: a dead end is caught above
        raise PlannerError(f"the DP found no value at the initial speed {problem.v0:g} m/s")
    idx = kernel.rollout(i0, st.node_lo, st.policy, st.policy_off)
    return _Solution(speed_mps=st.speeds[idx], objective_j=float(value[i0]), transitions=transitions)


def _trip_time_s(st: _Stages, v: FloatArray) -> float:
    ds = np.diff(st.grid.s_m)
    return float(np.sum(2 * ds / (v[:-1] + v[1:])) + st.grid.dwell_s.sum())


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | DPOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """The DP plan of ``problem`` (see the module docstring); ``progress`` gets the fraction of
    stages done, ``cancel`` is polled between chunks of stages."""
    opts = parse_options(DPOptions, options, NAME)
    t_start = time.perf_counter()
    notes: list[str] = []
    first = opts
    dead_end: InfeasibleRouteError | None = None
    refinements = 0
    while True:
        try:
            return _plan_on_grid(problem, opts, progress, cancel, t_start, notes)
        except InfeasibleRouteError as err:
            finer = opts.dv_mps / 2
            if err.constraint != "speed_grid" or refinements >= first.refine_speed_grid or finer < 1e-3:
                raise
            dead_end = dead_end or err
            refinements += 1
            opts = replace(opts, dv_mps=finer)
            notes[:] = [f"dv_mps={first.dv_mps:g} left no path ({dead_end}); solved on a finer speed grid, "
                        f"dv_mps={finer:g}"]
        except ProblemError:
            if dead_end is not None:  # the finer grid does not fit in memory: the dead end is the answer
                raise dead_end from None
            raise


def _plan_on_grid(
    problem: PlanningProblem,
    opts: DPOptions,
    progress: ProgressCallback | None,
    cancel: CancelCheck | None,
    t_start: float,
    notes: list[str],
) -> Plan:
    pref = problem.preferences
    warnings: list[str] = list(notes)
    if pref.max_jerk_mps3 is not None or pref.jerk_weight > 0:
        warnings.append("the dp planner's state is the speed only: max_jerk_mps3 and jerk_weight are not honoured")
    solves = 0
    backward_s = 0.0
    base: Evaluation | None = None
    extras: dict[str, Any] = {}

    def stats() -> SolverStats:
        extras["solves"] = solves
        extras["backward_ms"] = round(backward_s * 1e3, 2)
        return SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, solves, extras)

    try:
        t_build = time.perf_counter()
        st = _build(problem, opts)
        extras["peak_memory_mb"] = round(st.memory_mb, 2)
        extras["grid"] = {
            "ds_m": opts.ds_m,
            "dv_mps": opts.dv_mps,
            "stages": int(st.stage_key.size),
            "speeds": int(st.speeds.size),
        }
        extras["tables"] = int(st.tables.key_ds_m.size)
        extras["tables_ms"] = round((time.perf_counter() - t_build) * 1e3, 2)
        if cancel is not None and cancel():
            raise _CancelledError
        seen: dict[float, _Solution] = {}

        def solve(beta: float, report: Callable[[float], None] | None) -> _Solution:
            nonlocal solves, backward_s
            t0 = time.perf_counter()
            sol = _solve(problem, st, beta, report, cancel)
            backward_s += time.perf_counter() - t0
            solves += 1
            seen[beta] = sol
            return sol

        def tuned(target: float, at_most: bool) -> tuple[float, _Solution]:
            def f(beta: float) -> tuple[float, _Solution]:
                # Progress over an unknown number of solves: solve i covers [1 - 2^-i, 1 - 2^-(i+1)].
                report = None
                if progress is not None:
                    lo, width, cb = 1.0 - 0.5**solves, 0.5 ** (solves + 1), progress
                    report = lambda x: cb(lo + width * x)  # noqa: E731
                sol = solve(beta, report)
                return _trip_time_s(st, sol.speed_mps), sol

            res = tune_time_weight(f, target, at_most=at_most)
            return res.time_weight_w, res.result

        if pref.time_weight_w is not None:
            beta = pref.time_weight_w
            sol = solve(beta, progress)
        elif pref.target_trip_time_s is not None:
            beta, sol = tuned(pref.target_trip_time_s, at_most=False)
        elif pref.max_trip_time_s is not None:
            beta, sol = tuned(pref.max_trip_time_s, at_most=True)
        else:
            base = baseline_evaluation(problem)
            target = base.summary.trip_time_s
            try:
                beta, sol = tuned(target, at_most=False)
            except InfeasibleRouteError as err:
                if err.constraint != "trip_time":
                    raise
                # Out of the grid's range (usually: the heuristic driver is faster than the speed grid
                # allows): the solve nearest the target.
                beta = min(seen, key=lambda b: abs(_trip_time_s(st, seen[b].speed_mps) - target))
                sol = seen[beta]
                warnings.append(
                    f"the baseline's trip time {target:.1f} s cannot be matched on the DP grid; the plan takes the "
                    f"nearest it allows, {_trip_time_s(st, sol.speed_mps):.1f} s"
                )
        if progress is not None:
            progress(1.0)
    except _CancelledError:
        return Plan(NAME, Status.CANCELLED, None, stats(), baseline=base, warnings=tuple(warnings))

    grid = st.grid
    evaluation = evaluate(
        problem.vehicle, problem.route, grid.s_m, sol.speed_mps,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2,
    )
    dwell = float(grid.dwell_s.sum())
    extras["transitions"] = sol.transitions
    extras["time_weight_w"] = beta
    extras["objective_j"] = sol.objective_j + (problem.vehicle.battery.auxiliary_power_w + beta) * dwell
    extras["backend"] = "numba"
    status, detail = Status.OPTIMAL, ""
    if not evaluation.feasible:
        status = Status.INFEASIBLE
        detail = "; ".join(v.describe() for v in evaluation.violations)
    return Plan(NAME, status, evaluation, stats(), baseline=base, warnings=tuple(warnings), detail=detail)
