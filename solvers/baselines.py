"""Baselines: what a plan's savings are measured against (vehicle-model.md).

- A route built from a reference cycle: the cycle itself, driven as recorded.
- A route given as segments: the heuristic driver of Hamednia et al., eq. (19)-(20): cruise at
  the limit (or ``(1 - tau)`` times it), accelerate as hard as comfort and the powertrain allow,
  brake at the comfortable deceleration, stand at every stop for its dwell. At a traffic signal it
  drives through when it would cross on green (the window shrunk by ``signal_margin_s``), else it
  brakes comfortably to the stop line, waits, and starts at green.

A conventional vehicle's driver shifts by the optimal-gear rule of the evaluation model (the least
fuel among the usable gears, the higher one on a tie, the highest that engine-brakes enough while
slowing down; :mod:`solvers.powertrain.conventional`), launches on a slipping clutch and idles at
stops (or stops the engine with stop-start): the profile here is the driver's speed, the
evaluation model supplies the gear.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from solvers._feasibility import decel_infeasible
from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation, evaluate, evaluate_trace
from solvers.problem import PlanningProblem
from solvers.signals import signal_passages
from solvers.vehicle import GRAVITY_MPS2, ElectricPowertrain

__all__ = ["baseline", "cycle_baseline", "heuristic_baseline", "heuristic_profile"]

FloatArray = npt.NDArray[np.float64]
# The actuator bound is met on the interval's mean speed, where the power limit is lower than at
# its start; this margin keeps the heuristic inside the envelope after the fixed-point update.
_ACTUATOR_MARGIN = 0.999


# The traction envelope F_max(v) for the compiled passes, as parameters: kind 0 is the electric
# envelope, exact, ``(0, k_force, T_peak, P_peak, k_omega)``; kind 1 is any other powertrain's,
# tabulated ``(1, n, v_1..v_n, F_1..F_n)`` every _TABLE_STEP_MPS and interpolated (the evaluation
# model then checks the exact envelope, so an overshoot would be reported, not hidden).
_TABLE_STEP_MPS = 0.01


@numba.njit(cache=True, nogil=True)
def _envelope_force(v: float, p: FloatArray) -> float:
    """``F_max(v)`` (N) from the parameters above."""
    if p[0] == 0.0:
        return float(p[1] * min(p[2], p[3] / (v * p[4])))
    n = int(p[1])
    return float(np.interp(v, p[2 : 2 + n], p[2 + n : 2 + 2 * n]))


def _envelope_params(problem: PlanningProblem, v_max_mps: float) -> FloatArray:
    """The parameters above; a table covers speeds up to ``v_max_mps`` (the highest the passes can reach)."""
    pt = problem.vehicle.powertrain
    if isinstance(pt, ElectricPowertrain):
        d, m = pt.driveline, pt.motor
        return np.array([
            0.0, m.count * d.gear_ratio * d.efficiency / d.wheel_radius_m, m.max_torque_nm, m.max_power_w,
            d.gear_ratio / d.wheel_radius_m,
        ])
    v = np.arange(1e-3, v_max_mps + 1.0 + _TABLE_STEP_MPS, _TABLE_STEP_MPS)
    f = np.asarray(pt.max_wheel_force_n(v), dtype=float)
    return np.concatenate([[1.0, float(v.size)], v, f])


@numba.njit(cache=True, nogil=True)
def _passes(
    v0: float, cap: FloatArray, ds: FloatArray, sin_g: FloatArray, cos_g: FloatArray, road: FloatArray,
    a_comf: float, d_comf: float, env_p: FloatArray,
) -> tuple[FloatArray, FloatArray, int, float, float]:
    """Eq. (19) forward (comfort and envelope, fixed point on the interval's mean speed) and the
    backward braking pass at ``d_comf``. ``road = (f0, f1, f2, m g, m_eff)``. Returns (forward
    speeds, final speeds, the interval where the motors could not go on or -1, its road force
    and envelope force in N)."""
    n = cap.size
    f0, f1, f2, mg, m_eff = road[0], road[1], road[2], road[3], road[4]
    v = np.empty(n)
    v[0] = v0
    for k in range(n - 1):
        vk = v[k]
        v_next = vk
        f_res = 0.0
        f_max = 0.0
        for _ in range(3):  # fixed point on the interval's mean speed
            vb = 0.5 * (vk + v_next)
            f_max = _envelope_force(max(vb, 1e-3), env_p) * _ACTUATOR_MARGIN
            f_res = f0 * cos_g[k] + vb * (f1 + f2 * vb) + mg * sin_g[k]
            a = min(a_comf, (f_max - f_res) / m_eff)
            sq = vk * vk + 2.0 * a * ds[k]
            v_next = min(cap[k + 1], math.sqrt(sq)) if sq > 0 else 0.0
        if v_next <= 0 and cap[k + 1] > 0:
            return v, v, k, f_res, f_max
        v[k + 1] = v_next
    out = v.copy()
    for k in range(n - 2, -1, -1):
        bound = math.sqrt(out[k + 1] ** 2 + 2.0 * d_comf * ds[k])
        if out[k] > bound:
            out[k] = bound
    return v, out, -1, 0.0, 0.0


def _default_step(length_m: float) -> float:
    return max(1.0, length_m / 200_000)


def heuristic_profile(problem: PlanningProblem, ds_m: float | None = None) -> tuple[FloatArray, FloatArray]:
    """The heuristic driver's speed (m/s) on a distance grid (m) of step ``ds_m`` (default 1 m).

    Forward pass (eq. 19): ``v_{k+1}^2 = min(v_cru^2, v_k^2 + 2 a ds)`` with ``a`` the smaller of
    the comfort limit and what the motors can give at that speed and grade; backward pass: brake at
    the comfortable deceleration into lower limits, stops and the final speed. Raises
    :class:`InfeasibleRouteError` (with the place and the numbers) where no such driver exists.
    """
    route, veh, pref = problem.route, problem.vehicle, problem.preferences
    grid = route.discretise(ds_m or _default_step(route.length_m))
    s, n = grid.s_m, grid.s_m.size
    ds = np.diff(s)
    cap = grid.max_speed_mps.copy()
    cap[1:-1] *= 1.0 - pref.speed_reduction
    fixed = np.zeros(n, dtype=bool)
    fixed[[0, -1]] = True
    fixed[grid.stop_nodes] = True
    cap[fixed] = grid.max_speed_mps[fixed]
    cap[0], cap[-1] = problem.v0, problem.vf
    cap[grid.stop_nodes] = 0.0
    rl = veh.road_load
    road = np.array([rl.f0_n, rl.f1_n_per_mps, rl.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2, veh.effective_mass_kg])
    env_p = _envelope_params(problem, float(np.max(cap)))
    args = (ds, grid.sin_grade, grid.cos_grade, road, pref.max_accel_mps2, pref.max_decel_mps2, env_p)
    v_fwd, v, k_fail, f_res, f_max = _passes(problem.v0, cap, *args)
    if route.signals and k_fail < 0:
        v_fwd, v, k_fail, f_res, f_max = _stop_at_red(problem, grid.s_m, grid.signal_nodes, grid.dwell_s, cap, args,
                                                      (v_fwd, v, k_fail, f_res, f_max))
    if k_fail >= 0:
        raise InfeasibleRouteError(
            f"the motors cannot climb the grade at s_m={s[k_fail]:.1f}: the road needs {f_res:.0f} N at "
            f"{v_fwd[k_fail]:.2f} m/s ({v_fwd[k_fail] * 3.6:.1f} km/h), the powertrain gives at most {f_max:.0f} N",
            s_m=float(s[k_fail]),
            constraint="traction_force",
            needed=f_res,
            limit=f_max,
            segment_index=int(grid.segment_index[k_fail]),
        )
    if v_fwd[-1] < problem.vf - 1e-9:
        raise InfeasibleRouteError(
            f"the final speed {problem.vf:.2f} m/s ({problem.vf * 3.6:.2f} km/h) cannot be reached; the most the "
            f"comfort and powertrain limits give at the end is {v_fwd[-1]:.2f} m/s ({v_fwd[-1] * 3.6:.2f} km/h)",
            s_m=float(s[-1]),
            constraint="final_speed",
            needed=problem.vf,
            limit=float(v_fwd[-1]),
        )
    if problem.v0 > v[0] + 1e-9:
        # The fixed point ahead that forces it: the first node the backward pass left alone.
        j = next((i for i in range(1, n) if v[i] >= v_fwd[i] - 1e-12), n - 1)
        what = "final speed" if j == n - 1 else ("stop" if cap[j] <= 0 else "speed limit")
        raise decel_infeasible(
            v0_mps=problem.v0,
            target_mps=float(v_fwd[j]),
            s_m=float(s[j]),
            distance_m=float(s[j] - s[0]),
            limit_mps2=pref.max_decel_mps2,
            what=what,
        )
    v[0] = problem.v0
    return s, v


_PassesResult = tuple[FloatArray, FloatArray, int, float, float]


def _stop_at_red(
    problem: PlanningProblem, s: FloatArray, signal_nodes: npt.NDArray[np.int64], dwell: FloatArray,
    cap: FloatArray, args: tuple[object, ...], first: _PassesResult,
) -> _PassesResult:
    """The passes with a stop at every signal the driver would cross on red: signals in route order,
    the first red crossing becomes a stop (its braking and restart change every later arrival), then
    the passes again, until every signal is crossed on green (with the margin) or stopped at."""
    margin = problem.preferences.signal_margin_s
    signals = problem.route.signals
    out = first
    stop_cap = cap.copy()
    ds, sin_g, cos_g, rest = args[0], args[1], args[2], args[3:]
    for _ in range(len(signals)):
        passages, _ = signal_passages(signals, s, out[1], dwell, margin, 1e-9)
        red = next((i for i, p in enumerate(passages)
                    if not p.stopped and not signals[i].is_green(p.arrival_s, margin)), None)
        if red is None:
            break
        node = int(signal_nodes[red])
        stop_cap[node] = 0.0
        # Nothing before a node where the driver stands depends on what comes after it, and the
        # reverse: the passes again from the last such node before the new stop only.
        standing = np.flatnonzero(stop_cap[:node] <= 0.0)
        k0 = int(standing[-1]) if standing.size else 0
        v_start = 0.0 if standing.size else problem.v0
        part = _passes(v_start, stop_cap[k0:], ds[k0:], sin_g[k0:], cos_g[k0:], *rest)  # type: ignore[arg-type,index]
        if part[2] >= 0:
            return (np.concatenate([out[0][:k0], part[0]]), np.concatenate([out[1][:k0], part[1]]), part[2] + k0,
                    part[3], part[4])
        out = (np.concatenate([out[0][:k0], part[0]]), np.concatenate([out[1][:k0], part[1]]), -1, 0.0, 0.0)
    passages, _ = signal_passages(signals, s, out[1], dwell, margin, 1e-9)
    for sig, p in zip(signals, passages, strict=True):
        if p.stopped and math.isinf(p.next_green_s):
            raise InfeasibleRouteError(
                f"the signal at s_m={sig.s_m:.1f} has no green window (shrunk by signal_margin_s={margin:g} s) after "
                f"the heuristic driver arrives at t={p.arrival_s:.1f} s (its last green ends at "
                f"{sig.last_green_end_s(margin):.1f} s): no plan of this driver crosses it on green",
                s_m=sig.s_m, constraint="signal", needed=p.arrival_s, limit=sig.last_green_end_s(margin),
            )
    return out


def heuristic_baseline(problem: PlanningProblem, ds_m: float | None = None) -> Evaluation:
    """The heuristic driver evaluated on the route (waits at red signals included)."""
    s, v = heuristic_profile(problem, ds_m)
    return evaluate(
        problem.vehicle,
        problem.route,
        s,
        v,
        initial_speed_mps=problem.v0,
        final_speed_mps=problem.vf,
        signal_margin_s=problem.preferences.signal_margin_s,
    )


def cycle_baseline(problem: PlanningProblem) -> Evaluation:
    """The reference cycle driven as recorded (needs ``problem.reference_*``)."""
    if problem.reference_time_s is None or problem.reference_speed_mps is None:
        raise ValueError("the problem has no reference cycle")
    t_s, v_mps = problem.reference_arrays()
    return evaluate_trace(problem.vehicle, t_s, v_mps, route=problem.route)


def baseline(problem: PlanningProblem) -> Evaluation:
    """The cycle for cycle routes, the heuristic driver otherwise."""
    if problem.reference_time_s is not None:
        return cycle_baseline(problem)
    return heuristic_baseline(problem)
