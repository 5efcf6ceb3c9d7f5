"""Planning models of the MPC modes, fitted to the vehicle's evaluation model.

Hamednia et al. (2022) plan with two simplified models of the electric powertrain (the
long-horizon and the car-following modes both use them, through :func:`fit_vehicle`):

- eq. (40): the battery power ``P(v, F) ~ p0 + p1 v^3 + p2 v F + p3 v F^2`` (W) with all
  ``p_i >= 0``, here fitted by non-negative least squares to what :meth:`ElectricPowertrain.respond`
  plus the auxiliary load give over the operating region (speed range x traction envelope);
- eq. (42)-(43): the traction-force limits ``F >= max(F_low, x0 + x1 / v)`` and
  ``F <= min(F_bar, y0 + y1 / v)`` (N), inner approximations found by the linear program of
  Appendix B (maximise the area under the approximation while staying inside the envelope).

``F`` is the force the motors put on the wheels (negative while regenerating); the friction
brake is a separate input of the planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog, nnls

from solvers.errors import PlannerError
from solvers.vehicle import Vehicle

__all__ = ["BatteryPowerFit", "ForceLimit", "VehicleFit", "fit_battery_power", "fit_force_limits", "fit_vehicle"]

FloatArray = npt.NDArray[np.float64]

_FIT_SPEEDS = 60  # samples of speed over the operating region
_FIT_FORCES = 41  # samples of force between the envelope's bounds
_LP_SAMPLES = 400  # speed samples of the Appendix B constraints


@dataclass(frozen=True, slots=True)
class BatteryPowerFit:
    """Eq. (40): ``P = p0 + p1 v^3 + p2 v F + p3 v F^2`` (W; v in m/s, F in N), all ``p_i >= 0``.

    ``rmse_w``: root-mean-square error of the fit over the sampled operating region (W).
    ``speed_range_mps``: the speeds the fit was made over.
    """

    p0_w: float
    p1_w_per_mps3: float
    p2: float
    p3_per_n: float
    rmse_w: float
    speed_range_mps: tuple[float, float]

    def power_w(self, speed_mps: FloatArray, force_n: FloatArray) -> FloatArray:
        """Modelled battery power (W) at speed (m/s) and wheel traction force (N)."""
        v = np.asarray(speed_mps, dtype=float)
        f = np.asarray(force_n, dtype=float)
        return np.asarray(self.p0_w + v * (self.p1_w_per_mps3 * v * v + self.p2 * f + self.p3_per_n * f * f))


@dataclass(frozen=True, slots=True)
class ForceLimit:
    """One bound of eq. (42)/(43): ``cap`` combined with ``c0_n + c1_nmps / v``.

    For the upper bound (``upper=True``): ``F <= min(cap_n, c0 + c1 / v)`` with ``c1 >= 0``;
    for the lower bound: ``F >= max(cap_n, c0 + c1 / v)`` with ``c1 <= 0``. Forces in N,
    ``c1`` in N m/s (a power). The hyperbola was fitted over ``speed_range_mps``.
    """

    cap_n: float
    c0_n: float
    c1_nmps: float
    upper: bool
    speed_range_mps: tuple[float, float]

    def value_n(self, speed_mps: FloatArray) -> FloatArray:
        """The approximated limit (N) at speed (m/s > 0)."""
        v = np.maximum(np.asarray(speed_mps, dtype=float), 1e-6)
        hyp = self.c0_n + self.c1_nmps / v
        return np.asarray(np.minimum(self.cap_n, hyp) if self.upper else np.maximum(self.cap_n, hyp))


def _envelope(vehicle: Vehicle, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    pt = vehicle.powertrain
    return pt.max_wheel_force_n(v), -pt.max_regen_wheel_force_n(v)


def fit_battery_power(vehicle: Vehicle, v_lo_mps: float, v_hi_mps: float) -> BatteryPowerFit:
    """Fit eq. (40) to the evaluation model over ``[v_lo, v_hi]`` (m/s) and the whole envelope.

    The target is ``P_elec + P_aux`` from the vehicle's powertrain, sampled on a grid of speeds and
    of wheel forces between the regeneration and traction limits at each speed.
    """
    if not (0 < v_lo_mps < v_hi_mps and math.isfinite(v_hi_mps)):
        raise PlannerError(f"fit speed range must satisfy 0 < v_lo < v_hi; got {v_lo_mps:g}..{v_hi_mps:g} m/s")
    v = np.linspace(v_lo_mps, v_hi_mps, _FIT_SPEEDS)
    f_hi, f_lo = _envelope(vehicle, v)
    frac = np.linspace(0.0, 1.0, _FIT_FORCES)[:, None]
    ff = (f_lo + frac * (f_hi - f_lo)).ravel()
    vv = np.broadcast_to(v, (_FIT_FORCES, v.size)).ravel()
    _, battery = vehicle.electric("the battery-power fit")
    resp = vehicle.powertrain.respond(vv, ff)
    target = resp.electric_power_w + battery.auxiliary_power_w
    cols = np.stack([np.ones_like(vv), vv**3, vv * ff, vv * ff * ff], axis=1)
    # Scale the columns so NNLS sees a well-conditioned problem.
    scale = np.maximum(np.abs(cols).max(axis=0), 1e-300)
    coef_scaled, _ = nnls(cols / scale, target)
    coef = coef_scaled / scale
    rmse = float(np.sqrt(np.mean((cols @ coef - target) ** 2)))
    return BatteryPowerFit(
        p0_w=float(coef[0]),
        p1_w_per_mps3=float(coef[1]),
        p2=float(coef[2]),
        p3_per_n=float(coef[3]),
        rmse_w=rmse,
        speed_range_mps=(v_lo_mps, v_hi_mps),
    )


def _corner_speed(vehicle: Vehicle, upper: bool) -> float:
    """Speed (m/s) above which the envelope is power-limited (torque cap below it)."""
    pt, _ = vehicle.electric("the force-limit fit")
    m, d = pt.motor, pt.driveline
    torque, power = (m.max_torque_nm, m.max_power_w) if upper else (m.max_regen_torque_nm, m.max_regen_power_w)
    if torque <= 0:
        return math.inf
    omega = power / torque
    return float(omega * d.wheel_radius_m / d.gear_ratio)


def _lp_limit(vehicle: Vehicle, upper: bool, v_lo_mps: float, v_hi_mps: float) -> ForceLimit:
    """Appendix B, eq. (54)-(59), for one bound."""
    pt = vehicle.powertrain
    v_small = np.array([max(v_lo_mps, 1e-3)])
    cap = float(pt.max_wheel_force_n(v_small)[0]) if upper else -float(pt.max_regen_wheel_force_n(v_small)[0])
    v0 = min(max(_corner_speed(vehicle, upper), v_lo_mps), v_hi_mps)
    if v_hi_mps - v0 < 1e-6:
        # The torque cap alone bounds the whole range: the hyperbola is not needed.
        return ForceLimit(cap, cap, 0.0, upper, (v_lo_mps, v_hi_mps))
    v = np.linspace(v0, v_hi_mps, _LP_SAMPLES)
    f_hi, f_lo = _envelope(vehicle, v)
    # Area under c0 + c1/v over [v0, v_hi]: c0 (v_hi - v0) + c1 ln(v_hi / v0).
    area = np.array([v_hi_mps - v0, math.log(v_hi_mps / v0)])
    a_ub = np.stack([np.ones_like(v), 1.0 / v], axis=1)
    if upper:
        # max area s.t. c0 + c1/v <= F_max(v), c1 >= 0 (eq. 56, 59).
        res = linprog(-area, A_ub=a_ub, b_ub=f_hi, bounds=[(None, None), (0.0, None)], method="highs")
    else:
        # min area s.t. c0 + c1/v >= F_min(v), c1 <= 0 (eq. 55, 58).
        res = linprog(area, A_ub=-a_ub, b_ub=-f_lo, bounds=[(None, None), (None, 0.0)], method="highs")
    if not res.success:
        raise PlannerError(f"the force-limit linear program failed: {res.message}")
    c0, c1 = (float(x) for x in res.x)
    return ForceLimit(cap, c0, c1, upper, (v_lo_mps, v_hi_mps))


def fit_force_limits(vehicle: Vehicle, v_lo_mps: float, v_hi_mps: float) -> tuple[ForceLimit, ForceLimit]:
    """Inner approximations ``(lower, upper)`` of the traction envelope over ``[v_lo, v_hi]`` (m/s)."""
    if not (0 < v_lo_mps < v_hi_mps and math.isfinite(v_hi_mps)):
        raise PlannerError(f"force-limit speed range must satisfy 0 < v_lo < v_hi; got {v_lo_mps:g}..{v_hi_mps:g} m/s")
    return _lp_limit(vehicle, False, v_lo_mps, v_hi_mps), _lp_limit(vehicle, True, v_lo_mps, v_hi_mps)


@dataclass(frozen=True, slots=True)
class VehicleFit:
    """The planning models of one vehicle over one speed range: eq. (40) and both force limits."""

    power: BatteryPowerFit
    force_lo: ForceLimit
    force_hi: ForceLimit


def fit_vehicle(vehicle: Vehicle, fit_min_speed_mps: float, top_speed_mps: float) -> VehicleFit:
    """Eq. (40) over ``[v_lo, top]`` and the force limits over ``[min(1, v_lo), top]`` (m/s), with
    ``v_lo = min(fit_min_speed_mps, top / 2)``: the fit starts low enough to cover most of the
    driving, but not at standstill, where ``v F`` and ``1/v`` carry no information."""
    v_lo = min(fit_min_speed_mps, 0.5 * top_speed_mps)
    lo, hi = fit_force_limits(vehicle, min(1.0, v_lo), top_speed_mps)
    return VehicleFit(fit_battery_power(vehicle, v_lo, top_speed_mps), lo, hi)
