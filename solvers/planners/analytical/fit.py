"""The analytical planner's simplified model, fitted to the evaluation model (Wulf Ribelles et al.).

- :func:`fit_simplified_model`: ``c0`` of ``v' = u - c0`` and ``b1, b2, b3`` of eq. (4),
  ``P_m(u, v) = b1 v + b2 u v + b3 u^2``, by least squares over the operating region (below).
- Constant-speed consumption: :func:`cruise_power_w` (the evaluation model at ``a = 0``),
  the optimal cruise speed of eq. (22) (:func:`optimal_cruise_speed_mps`), the time weight of
  eq. (21b) from a mean speed (:func:`time_weight_from_mean_speed_w`) and Dehkordi et al.'s
  eq. (17) time penalty for a preferred cruise speed (:func:`cruise_time_weight_w`).

Operating region of the fit (documented in docs/analytical.md): speeds from ``0.5 m/s`` to
``v_top`` (the route's highest planned speed) and traction accelerations ``u = F_w / m_eff`` from
the larger of the regeneration limit and ``-(D + c0)`` to the smaller of the traction limit and
``A + c0`` at each speed, on a regular ``n_speed x n_accel`` grid, flat road. Points where the
friction brake would act are outside it: eq. (4) models the motor, not the brake.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.vehicle import Vehicle

__all__ = [
    "CruiseTable",
    "SimplifiedModel",
    "cruise_power_w",
    "cruise_time_weight_w",
    "fit_simplified_model",
    "mean_speed_from_time_weight_mps",
    "optimal_cruise_speed_mps",
    "time_weight_from_mean_speed_w",
]

FloatArray = npt.NDArray[np.float64]
_V_MIN_FIT_MPS = 0.5  # below this the motor speed is ~0 and eq. (4) has no constant term


@dataclass(frozen=True, slots=True)
class SimplifiedModel:
    """Fitted coefficients: ``c0`` (m/s^2), ``b1`` (W/(m/s)), ``b2`` (W/(m^2/s^3) = kg-like),
    ``b3`` (W/(m/s^2)^2); the fit RMSE (W) and region (speeds m/s, accelerations m/s^2)."""

    c0_mps2: float
    b1: float
    b2: float
    b3: float
    rmse_w: float
    speed_range_mps: tuple[float, float]
    accel_range_mps2: tuple[float, float]
    points: int

    def power_w(self, u_mps2: FloatArray, v_mps: FloatArray) -> FloatArray:
        """Eq. (4): motor power (W) at traction acceleration ``u`` and speed ``v``."""
        u = np.asarray(u_mps2, dtype=float)
        v = np.asarray(v_mps, dtype=float)
        return np.asarray(self.b1 * v + self.b2 * u * v + self.b3 * u * u, dtype=float)


def fit_simplified_model(
    vehicle: Vehicle,
    v_top_mps: float,
    accel_mps2: float,
    decel_mps2: float,
    *,
    n_speed: int = 40,
    n_accel: int = 40,
) -> SimplifiedModel:
    """Least-squares fit of ``c0, b1, b2, b3`` over the operating region (module docstring).

    ``c0`` is the constant that best matches the flat-road resistance ``F_res(v) / m_eff`` over
    the speed range; ``b1, b2, b3`` fit the evaluation model's source power at ``F_w = m_eff u``:
    electric power (motor + inverter + driveline, no auxiliaries), or an engine's fuel power at
    the optimal gear (``F_w >= 0`` only: an engine takes nothing back, docs/analytical.md Sec. 12).
    The fit is a pure function of its arguments and is memoised for hashable vehicles (a map loss
    model's arrays are not).
    """
    args = (vehicle, float(v_top_mps), float(accel_mps2), float(decel_mps2), int(n_speed), int(n_accel))
    try:
        hash(args)
    except TypeError:
        return _fit(*args)
    return _fit_memo(*args)


def _fit(
    vehicle: Vehicle, v_top_mps: float, accel_mps2: float, decel_mps2: float, n_speed: int, n_accel: int
) -> SimplifiedModel:
    m_eff = vehicle.effective_mass_kg
    pt = vehicle.powertrain
    v_hi = max(v_top_mps, 2 * _V_MIN_FIT_MPS)
    v = np.linspace(_V_MIN_FIT_MPS, v_hi, n_speed)
    f_res = np.asarray(vehicle.resistance_force_n(v), dtype=float)
    c0 = float(np.mean(f_res)) / m_eff
    f_max = np.asarray(pt.max_wheel_force_n(v), dtype=float)
    f_min = -np.asarray(pt.max_regen_wheel_force_n(v), dtype=float)
    u_lo = np.maximum(f_min / m_eff, -(decel_mps2 + c0))
    u_hi = np.minimum(f_max / m_eff, accel_mps2 + c0)
    frac = np.linspace(0.0, 1.0, n_accel)
    u = u_lo[:, None] + frac[None, :] * (u_hi - u_lo)[:, None]
    vv = np.broadcast_to(v[:, None], u.shape).ravel()
    uu = u.ravel()
    p = pt.respond(vv, m_eff * uu).source_power_w  # electric power, or fuel power for an engine
    design = np.column_stack([vv, uu * vv, uu * uu])
    coef, *_ = np.linalg.lstsq(design, p, rcond=None)
    resid = design @ coef - p
    rmse = float(math.sqrt(float(np.mean(resid * resid))))
    b3 = float(coef[2])
    if not b3 > 0:
        # Eq. (7) needs b3 > 0 (a convex cost); a loss model with no torque-squared term gives
        # b3 ~ 0 from driveline losses alone. Keep a small positive curvature.
        b3 = max(b3, 1e-3 * m_eff)
    return SimplifiedModel(
        c0_mps2=c0,
        b1=float(coef[0]),
        b2=float(coef[1]),
        b3=b3,
        rmse_w=rmse,
        speed_range_mps=(float(v[0]), float(v[-1])),
        accel_range_mps2=(float(u_lo.min()), float(u_hi.max())),
        points=int(p.size),
    )


# About 0.8 ms a plan saved on short routes; the model is frozen, so sharing it is safe.
_fit_memo = functools.lru_cache(maxsize=64)(_fit)


def cruise_power_w(vehicle: Vehicle, speed_mps: FloatArray) -> FloatArray:
    """Source power (W) to hold ``speed_mps`` on a flat road (evaluation model): electric power
    without the battery's auxiliaries, or an engine's fuel power (its auxiliaries included)."""
    v = np.asarray(speed_mps, dtype=float)
    return np.asarray(vehicle.powertrain.respond(v, vehicle.resistance_force_n(v)).source_power_w, dtype=float)


@dataclass(frozen=True, slots=True)
class CruiseTable:
    """Constant-speed electric power (W) on a fine speed grid (m/s), for eq. (22) and (17)."""

    speed_mps: FloatArray
    power_w: FloatArray

    @classmethod
    def build(
        cls, vehicle: Vehicle, v_lo_mps: float = 1 / 3.6, v_hi_mps: float = 130 / 3.6, step_mps: float = 0.1 / 3.6
    ) -> CruiseTable:
        """The grid of eq. (22): 1 to 130 km/h in steps of 0.1 km/h by default."""
        n = round((v_hi_mps - v_lo_mps) / step_mps) + 1
        v = np.linspace(v_lo_mps, v_hi_mps, max(n, 3))
        return cls(v, cruise_power_w(vehicle, v))


def optimal_cruise_speed_mps(table: CruiseTable, time_weight_w: float, scale: float = 1.0) -> float:
    """Eq. (22): ``argmin_v (P(v) + z beta) / v`` on the table, refined by a parabola (m/s)."""
    v, p = table.speed_mps, table.power_w
    cost = (p + scale * time_weight_w) / v
    i = int(np.argmin(cost))
    if 0 < i < v.size - 1:
        c_l, c_m, c_r = float(cost[i - 1]), float(cost[i]), float(cost[i + 1])
        den = c_l - 2.0 * c_m + c_r
        if den > 0:
            h = float(v[i + 1] - v[i])
            return float(v[i]) + 0.5 * h * (c_l - c_r) / den
    return float(v[i])


def cruise_time_weight_w(table: CruiseTable, cruise_speed_mps: float) -> float:
    """Dehkordi et al., eq. (17): the time penalty psi (W) that makes ``cruise_speed_mps`` the
    minimiser of ``(P(v) + psi) / v``: ``psi = v P'(v) - P(v)`` at ``v = v_c``, >= 0."""
    v, p = table.speed_mps, table.power_w
    vc = float(np.clip(cruise_speed_mps, v[1], v[-2]))
    i = int(np.searchsorted(v, vc))
    i = min(max(i, 1), v.size - 2)
    dp = float((p[i + 1] - p[i - 1]) / (v[i + 1] - v[i - 1]))
    pc = float(np.interp(vc, v, p))
    return max(vc * dp - pc, 0.0)


def time_weight_from_mean_speed_w(vehicle: Vehicle, mean_speed_mps: float) -> float:
    """Eq. (21b): ``beta = v^2 (a1 + 2 a2 v)`` (W) with the road-load coefficients a1, a2."""
    r = vehicle.road_load
    v = max(mean_speed_mps, 0.0)
    return v * v * (r.f1_n_per_mps + 2.0 * r.f2_n_per_mps2 * v)


def mean_speed_from_time_weight_mps(vehicle: Vehicle, time_weight_w: float) -> float:
    """Inverse of eq. (21b): the mean speed (m/s) whose beta is ``time_weight_w`` (bisection)."""
    lo, hi = 0.0, 1.0
    while time_weight_from_mean_speed_w(vehicle, hi) < time_weight_w and hi < 1e4:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):  # adjacent floats: no step changes the bracket any more (~55 steps)
            break
        if time_weight_from_mean_speed_w(vehicle, mid) < time_weight_w:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
