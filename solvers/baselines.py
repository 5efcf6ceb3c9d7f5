"""Baselines: what a plan's savings are measured against (vehicle-model.md).

- A route built from a reference cycle: the cycle itself, driven as recorded.
- A route given as segments: the heuristic driver of Hamednia et al., eq. (19)-(20): cruise at
  the limit (or ``(1 - tau)`` times it), accelerate as hard as comfort and the powertrain allow,
  brake at the comfortable deceleration, stand at every stop for its dwell.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from solvers._feasibility import decel_infeasible
from solvers.errors import InfeasibleRouteError
from solvers.evaluate import Evaluation, evaluate, evaluate_trace
from solvers.problem import PlanningProblem
from solvers.vehicle import GRAVITY_MPS2, ElectricPowertrain, Vehicle

__all__ = ["baseline", "cycle_baseline", "heuristic_baseline", "heuristic_profile"]

FloatArray = npt.NDArray[np.float64]
# The actuator bound is met on the interval's mean speed, where the power limit is lower than at
# its start; this margin keeps the heuristic inside the envelope after the fixed-point update.
_ACTUATOR_MARGIN = 0.999


def _max_wheel_force(vehicle: Vehicle) -> Callable[[float], float]:
    """``F_max(v)`` (N) as a scalar function; exact for the electric powertrain's envelope."""
    pt = vehicle.powertrain
    if isinstance(pt, ElectricPowertrain):
        d, m = pt.driveline, pt.motor
        k_omega = d.gear_ratio / d.wheel_radius_m
        k_force = m.count * d.gear_ratio * d.efficiency / d.wheel_radius_m
        t_peak, p_peak = m.max_torque_nm, m.max_power_w
        return lambda v: k_force * min(t_peak, p_peak / (v * k_omega))
    return lambda v: float(pt.max_wheel_force_n(np.array([v]))[0])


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
    m_eff = veh.effective_mass_kg
    max_force = _max_wheel_force(veh)
    rl = veh.road_load
    f0, f1, f2, mg = rl.f0_n, rl.f1_n_per_mps, rl.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2
    sin_g, cos_g, ds_l, cap_l = grid.sin_grade.tolist(), grid.cos_grade.tolist(), ds.tolist(), cap.tolist()
    v_l = [0.0] * n
    v_l[0] = problem.v0
    a_comf = pref.max_accel_mps2
    # Plain floats: this loop is sequential, and NumPy scalar calls would cost ~50x more.
    for k in range(n - 1):
        vk = v_l[k]
        v_next = vk
        for _ in range(3):  # fixed point on the interval's mean speed
            vb = 0.5 * (vk + v_next)
            f_max = max_force(max(vb, 1e-3)) * _ACTUATOR_MARGIN
            f_res = f0 * cos_g[k] + vb * (f1 + f2 * vb) + mg * sin_g[k]
            a = min(a_comf, (f_max - f_res) / m_eff)
            sq = vk * vk + 2 * a * ds_l[k]
            v_next = min(cap_l[k + 1], math.sqrt(sq)) if sq > 0 else 0.0
        if v_next <= 0 and cap[k + 1] > 0:
            raise InfeasibleRouteError(
                f"the motors cannot climb the grade at s_m={s[k]:.1f}: the road needs {f_res:.0f} N at "
                f"{vk * 3.6:.1f} km/h, the powertrain gives at most {f_max:.0f} N",
                s_m=float(s[k]),
                constraint="traction_force",
                needed=f_res,
                limit=f_max,
                segment_index=int(grid.segment_index[k]),
            )
        v_l[k + 1] = v_next
    v = np.array(v_l)
    if v[-1] < problem.vf - 1e-9:
        raise InfeasibleRouteError(
            f"the final speed {problem.vf * 3.6:.2f} km/h cannot be reached; the most the comfort and "
            f"powertrain limits give at the end is {v[-1] * 3.6:.2f} km/h",
            s_m=float(s[-1]),
            constraint="final_speed",
            needed=problem.vf,
            limit=float(v[-1]),
        )
    d = pref.max_decel_mps2
    for k in range(n - 2, -1, -1):
        bound = math.sqrt(v_l[k + 1] ** 2 + 2 * d * ds_l[k])
        if v_l[k] > bound:
            if k == 0 and problem.v0 > bound + 1e-9:
                # The fixed point ahead that forces it: the first node the backward pass left alone.
                j = next((i for i in range(1, n) if v_l[i] >= v[i] - 1e-12), n - 1)
                what = "final speed" if j == n - 1 else ("stop" if cap_l[j] <= 0 else "speed limit")
                raise decel_infeasible(
                    v0_mps=problem.v0,
                    target_mps=float(v[j]),
                    s_m=float(s[j]),
                    distance_m=float(s[j] - s[0]),
                    limit_mps2=d,
                    what=what,
                )
            v_l[k] = bound
    v = np.array(v_l)
    v[0] = problem.v0
    return s, v


def heuristic_baseline(problem: PlanningProblem, ds_m: float | None = None) -> Evaluation:
    """The heuristic driver evaluated on the route."""
    s, v = heuristic_profile(problem, ds_m)
    return evaluate(
        problem.vehicle,
        problem.route,
        s,
        v,
        initial_speed_mps=problem.v0,
        final_speed_mps=problem.vf,
    )


def cycle_baseline(problem: PlanningProblem) -> Evaluation:
    """The reference cycle driven as recorded (needs ``problem.reference_*``)."""
    if problem.reference_time_s is None or problem.reference_speed_mps is None:
        raise ValueError("the problem has no reference cycle")
    return evaluate_trace(problem.vehicle, problem.reference_time_s, problem.reference_speed_mps, route=problem.route)


def baseline(problem: PlanningProblem) -> Evaluation:
    """The cycle for cycle routes, the heuristic driver otherwise."""
    if problem.reference_time_s is not None:
        return cycle_baseline(problem)
    return heuristic_baseline(problem)
