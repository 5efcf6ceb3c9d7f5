"""Planning models of a conventional (engine + gearbox) vehicle: Hamednia et al., Sec. V-A.

The bottom level of their bi-level program (eq. 36) is the powertrain's optimal-gear rule
(:class:`~solvers.powertrain.conventional.ConventionalPowertrain`): per speed and wheel force the
gear of least fuel rate, while braking the highest gear whose engine brake suffices (else the one
that brakes most), the service brake taking the rest. The top level (the MPC modes) sees:

- eq. (37): the fuel power over that rule, ``P ~ p0 + p1 v^3 + p2 v F + p3 v F^2`` (W; all
  ``p_i >= 0``), fitted by non-negative least squares to ``mdot* LHV`` of the evaluation model for
  traction forces ``F`` in ``[0, F_max(v)]``. The paper keeps the first order in ``F`` and says a
  higher one may be added; NNLS picks ``p3`` (for the VECTO Group 5 engine 7e-7 N^-1, 4 % less
  RMS error than ``p3 = 0``). The form is eq. (40) of the electric fit, so the modes' QPs take it
  unchanged (:class:`~solvers.planners.mpc.fit.BatteryPowerFit`, "the source power");
- eq. (39): the traction limit ``F <= min(F_bar, y0 + y1 / v)`` (N), an inner approximation of the
  gears' full-load envelope found by the linear program of Appendix B over ``[v0, v_max]`` with
  the paper's ``v0 = 8 km/h`` for the CV; ``F_bar`` is the least envelope force below ``v0``, so
  the bound is inside the envelope at every speed of the fit;
- the lower limit (:func:`fuel_cut_limit`): the paper's ``F_gamma_min = 0`` for car following;
  for the long horizon ``F >= max(F_cut, -p0 / (p2 v))``, down to where eq. (37)'s idle and
  load terms cancel, so the fitted fuel power falls towards ``p1 v^3`` when the plan brakes with
  the engine (the evaluation model's fuel cut-off: no fuel at negative engine torque) and is never
  negative (no recuperation). Braking beyond it is one non-negative force ``b`` of the planner;
  the evaluation model splits all braking into engine brake, retarder and service brake
  (:func:`braking_split` reports the split).

The plan that the MPC drives is scored by the evaluation model with the exact rule, so the fit's
error changes the plan's optimality, never its reported fuel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog, nnls

from solvers.errors import PlannerError
from solvers.planners.mpc.fit import BatteryPowerFit, ForceLimit, VehicleFit
from solvers.powertrain import ConventionalPowertrain
from solvers.vehicle import Vehicle

__all__ = [
    "CV_LIMIT_MIN_SPEED_MPS",
    "CV_STARTUP_EPS",
    "BrakingSplit",
    "FuelFitAccuracy",
    "braking_split",
    "conventional_extras",
    "fit_conventional",
    "fit_fuel_power",
    "fit_traction_limit",
    "fuel_cut_limit",
    "fuel_fit_accuracy",
    "gear_distribution",
    "peak_fuel_power_w",
    "time_costate_max_w",
]

FloatArray = npt.NDArray[np.float64]

CV_STARTUP_EPS = 1e-4
"""OSQP's tolerance for an engine's start-up QPs of the long horizon (the electric drive's is 1e-5).
Eq. (37) is nearly affine in ``F`` with ``F >= 0`` and a free brake, so the QP is nearly a linear
program (coast or pull), on which OSQP converges slowly: on the 118 km route at N = 400 the
lambda_t = 0 start-up QP needs more than 20 000 iterations at 1e-5, 10 000 at 1e-4 and 2 400 at
1e-3. At 1e-3 the arrival times are off by up to 1e-4 and on a 6 km hilly road the costate then
started wrong (the plan arrived 2.4 % early); 1e-4 met it (all measured with ``F >= 0``; with the
fuel cut-off limit of :func:`fuel_cut_limit` the 15 start-up QPs of that route take 2.5 s CPU in
all). The updates keep 1e-6 and, warm-started, take 10 iterations (median) on the 118 km route."""
CV_LIMIT_MIN_SPEED_MPS = 8.0 / 3.6  # Appendix B: v0 = 8 km/h for the CV
_FIT_SPEEDS = 80
_FIT_FORCES = 41
_LP_SAMPLES = 3000  # dense: the gears' envelope has a kink at every gear change
_FULL_LOAD_SHARE = 0.999  # the fit's samples stay inside full load (the rule's miss tolerance is 1e-9)


def _conventional(vehicle: Vehicle) -> None:
    if vehicle.powertrain.kind != "conventional":
        raise PlannerError(f"the fuel-power fit needs a conventional powertrain; got {vehicle.powertrain.kind}")


def _samples(vehicle: Vehicle, v_lo_mps: float, v_hi_mps: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Speeds, traction forces in ``[0, F_max(v)]`` and the exact rule's fuel power (W), usable points only."""
    pt = vehicle.powertrain
    v = np.linspace(v_lo_mps, v_hi_mps, _FIT_SPEEDS)
    f_hi = pt.max_wheel_force_n(v) * _FULL_LOAD_SHARE
    frac = np.linspace(0.0, 1.0, _FIT_FORCES)[:, None]
    ff = (frac * f_hi).ravel()
    vv = np.broadcast_to(v, (_FIT_FORCES, v.size)).ravel()
    resp = pt.respond(vv, ff)
    ok = ~resp.miss
    return vv[ok], ff[ok], np.asarray(resp.source_power_w, dtype=float)[ok]


def fit_fuel_power(vehicle: Vehicle, v_lo_mps: float, v_hi_mps: float) -> BatteryPowerFit:
    """Eq. (37) (with the ``v F^2`` term) fitted to the optimal-gear fuel power over ``[v_lo, v_hi]``
    (m/s) and ``F`` in ``[0, F_max(v)]``; ``rmse_w`` is the fit's RMS error there (W)."""
    _conventional(vehicle)
    if not (0 < v_lo_mps < v_hi_mps and math.isfinite(v_hi_mps)):
        raise PlannerError(f"fit speed range must satisfy 0 < v_lo < v_hi; got {v_lo_mps:g}..{v_hi_mps:g} m/s")
    vv, ff, target = _samples(vehicle, v_lo_mps, v_hi_mps)
    if vv.size < 3:
        raise PlannerError(f"no usable operating points between {v_lo_mps:g} and {v_hi_mps:g} m/s to fit")
    cols = np.stack([np.ones_like(vv), vv**3, vv * ff, vv * ff * ff], axis=1)
    scale = np.maximum(np.abs(cols).max(axis=0), 1e-300)  # NNLS on well-conditioned columns
    coef_scaled, _ = nnls(cols / scale, target)
    coef = coef_scaled / scale
    rmse = float(np.sqrt(np.mean((cols @ coef - target) ** 2)))
    return BatteryPowerFit(
        p0_w=float(coef[0]), p1_w_per_mps3=float(coef[1]), p2=float(coef[2]), p3_per_n=float(coef[3]), rmse_w=rmse,
        speed_range_mps=(v_lo_mps, v_hi_mps),
    )


@dataclass(frozen=True, slots=True)
class FuelFitAccuracy:
    """Eq. (37) against the exact rule at points of ``[v_lo, v_hi]`` x ``[0, F_max]``: relative
    error (median, 95th percentile) and the RMS error (W) over the points, and the relative error
    at steady cruise on the flat at ``cruise_speed_mps``."""

    median_rel: float
    p95_rel: float
    rmse_w: float
    cruise_rel: float
    cruise_speed_mps: float
    points: int


def fuel_fit_accuracy(vehicle: Vehicle, fit: BatteryPowerFit, cruise_speed_mps: float,
                      samples: int = 5000, seed: int = 0) -> FuelFitAccuracy:
    """Compare ``fit`` with the exact rule at ``samples`` random points of its range (for the
    tests and the validation report)."""
    _conventional(vehicle)
    pt = vehicle.powertrain
    rng = np.random.default_rng(seed)
    lo, hi = fit.speed_range_mps
    v = rng.uniform(lo, hi, samples)
    f = rng.uniform(0.0, 1.0, samples) * pt.max_wheel_force_n(v) * _FULL_LOAD_SHARE
    r = pt.respond(v, f)
    ok = ~r.miss
    exact = np.asarray(r.source_power_w, dtype=float)[ok]
    approx = fit.power_w(v[ok], f[ok])
    rel = np.abs(approx - exact) / np.maximum(exact, 1e-9)
    vc = np.array([cruise_speed_mps])
    fc = vehicle.resistance_force_n(vc)
    exact_c = float(pt.respond(vc, fc).source_power_w[0])
    cruise = abs(float(fit.power_w(vc, fc)[0]) - exact_c) / exact_c
    return FuelFitAccuracy(float(np.median(rel)), float(np.percentile(rel, 95)),
                           float(np.sqrt(np.mean((approx - exact) ** 2))), cruise, cruise_speed_mps, int(ok.sum()))


def fit_traction_limit(vehicle: Vehicle, v_lo_mps: float, v_hi_mps: float) -> ForceLimit:
    """Eq. (39): ``min(F_bar, y0 + y1 / v)`` inside the gears' envelope over ``[v_lo, v_hi]`` (m/s);
    the hyperbola by Appendix B over ``[max(v_lo, 8 km/h), v_hi]``."""
    _conventional(vehicle)
    if not (0 < v_lo_mps < v_hi_mps and math.isfinite(v_hi_mps)):
        raise PlannerError(f"force-limit speed range must satisfy 0 < v_lo < v_hi; got {v_lo_mps:g}..{v_hi_mps:g} m/s")
    pt = vehicle.powertrain
    v0 = min(max(v_lo_mps, CV_LIMIT_MIN_SPEED_MPS), 0.5 * (v_lo_mps + v_hi_mps))
    v = np.linspace(v0, v_hi_mps, _LP_SAMPLES)
    f_hi = np.asarray(pt.max_wheel_force_n(v), dtype=float)
    area = np.array([v_hi_mps - v0, math.log(v_hi_mps / v0)])
    a_ub = np.stack([np.ones_like(v), 1.0 / v], axis=1)
    # max area s.t. y0 + y1/v <= F_max(v), y1 >= 0 (eq. 56, 59)
    res = linprog(-area, A_ub=a_ub, b_ub=f_hi, bounds=[(None, None), (0.0, None)], method="highs")
    if not res.success:
        raise PlannerError(f"the force-limit linear program failed: {res.message}")
    y0, y1 = (float(x) for x in res.x)
    # F_bar: the least envelope force from v_lo up to v0, where the hyperbola is not fitted.
    v_low = np.linspace(v_lo_mps, v0, 200)
    cap = float(np.min(pt.max_wheel_force_n(v_low)))
    # The envelope dips between the LP's samples at gear changes: check ten times as densely and
    # lower the bound by what pokes out, plus what can hide between two check points (half the
    # largest step of the gap there), so it stays an inner approximation.
    v_chk = np.linspace(v_lo_mps, v_hi_mps, 10 * _LP_SAMPLES)
    f_chk = np.asarray(pt.max_wheel_force_n(v_chk), dtype=float)
    for part in (v_chk >= v0, v_chk < v0):
        if part.sum() < 2:
            continue
        gap = np.minimum(cap, y0 + y1 / v_chk[part]) - f_chk[part]
        shift = max(float(gap.max()) + 0.5 * float(np.abs(np.diff(gap)).max()), 0.0)
        if part[-1]:
            y0 -= shift
        else:
            cap -= shift
    return ForceLimit(cap, y0, y1, True, (v_lo_mps, v_hi_mps))


def fit_conventional(vehicle: Vehicle, fit_min_speed_mps: float, top_speed_mps: float) -> VehicleFit:
    """Eq. (37) over ``[v_lo, top]`` and eq. (39) over ``[min(1, v_lo), top]`` (m/s), ``v_lo =
    min(fit_min_speed_mps, top / 2)`` as for the electric fit; the lower traction limit is 0 N."""
    _conventional(vehicle)
    v_lo = min(fit_min_speed_mps, 0.5 * top_speed_mps)
    pt = vehicle.powertrain
    v_top = min(top_speed_mps, pt.top_speed_mps()) if isinstance(pt, ConventionalPowertrain) else top_speed_mps
    if v_top <= v_lo:
        raise PlannerError(f"the engine's top speed {v_top:.2f} m/s is below the fit's lowest {v_lo:.2f} m/s")
    hi = fit_traction_limit(vehicle, min(1.0, v_lo), v_top)
    lo = ForceLimit(0.0, 0.0, 0.0, False, (min(1.0, v_lo), v_top))
    return VehicleFit(fit_fuel_power(vehicle, v_lo, v_top), lo, hi)


def fuel_cut_limit(power: BatteryPowerFit) -> ForceLimit:
    """The long horizon's lower force limit for an engine (N): ``F >= max(cap, -p0 / (p2 v))``,
    ``cap`` the hyperbola's value at the fit's lowest speed. At the limit eq. (37) gives
    ``p1 v^3 + p3 v F^2 >= 0`` (W), so the fitted fuel power stays non-negative; the 1/v tangent
    of the QP only raises the bound. Why: with ``F >= 0`` every metre of engine braking or coasting
    was charged ``p0 + p1 v^3`` (about 19 kW at 80 km/h for diesel-truck-40t) where the evaluation
    model cuts the fuel off, and the plan burnt 6.8 % more than the DP on the 118 km route at equal
    trip time; with this limit 1.5 % (bench/bench_mpc_long_horizon.py, ``truck_vs_dp``). A lower
    bound a further ``(p1 / p2) v^2`` down (the fuel power 0 there) was measured worse (+0.5 %
    fuel): the fit then undercharges the partial-load range."""
    if power.p2 <= 0:  # no load term: nothing to cancel the idle term against
        return ForceLimit(0.0, 0.0, 0.0, False, power.speed_range_mps)
    c1 = -power.p0_w / power.p2
    return ForceLimit(c1 / power.speed_range_mps[0], 0.0, c1, False, power.speed_range_mps)


def peak_fuel_power_w(vehicle: Vehicle, v_hi_mps: float) -> float:
    """The largest fuel power (W) at full load over speeds up to ``v_hi_mps``: the scale of the
    time costate's bracket (eq. 49) for an engine, as the peak motor power is for a battery."""
    _conventional(vehicle)
    pt = vehicle.powertrain
    v = np.linspace(0.5, max(v_hi_mps, 1.0), 200)
    r = pt.respond(v, pt.max_wheel_force_n(v) * _FULL_LOAD_SHARE)
    p = np.asarray(r.source_power_w, dtype=float)[~r.miss]
    return float(p.max()) if p.size else 0.0


def time_costate_max_w(vehicle: Vehicle, model: Any) -> float:
    """lambda_t^max of eq. (49) when the options give none (W): twice the peak motor power for a
    battery, twice the peak fuel power over the model's speeds for an engine (lambda_t is a price
    of time in the unit of the source power, so the engine's is in fuel watts, about 2.5x the shaft's)."""
    if vehicle.is_electric:
        motor = vehicle.electric("planner 'mpc'")[0].motor
        return 2.0 * motor.count * motor.max_power_w
    return 2.0 * peak_fuel_power_w(vehicle, float(np.max(model.grid.v_max_mps)))


@dataclass(frozen=True, slots=True)
class BrakingSplit:
    """Braking work at the wheel over a plan (J, >= 0): all of it, by the engine brake and the
    retarder (the driveline), by the service brakes; and the norm of the braking force (N) as in
    Table II's ``||F_brk||`` (all braking) and of the service brake alone."""

    total_j: float
    driveline_j: float
    service_j: float
    total_norm_n: float
    service_norm_n: float


def braking_split(wheel_force_n: FloatArray, service_brake_n: FloatArray, ds_m: FloatArray) -> BrakingSplit:
    """The split of an evaluated plan's braking (interval wheel forces, service-brake forces in N
    and lengths in m, from :func:`solvers.evaluate.evaluate`)."""
    braking = np.maximum(-np.asarray(wheel_force_n, dtype=float), 0.0)
    service = np.maximum(np.asarray(service_brake_n, dtype=float), 0.0)
    ds = np.asarray(ds_m, dtype=float)
    total = float(np.sum(braking * ds))
    serv = float(np.sum(service * ds))
    return BrakingSplit(total, total - serv, serv, float(np.linalg.norm(braking)), float(np.linalg.norm(service)))


def gear_distribution(gear: npt.NDArray[np.int64], ds_m: FloatArray, gears: int) -> FloatArray:
    """Share of the distance driven in each gear (index 0 = standing or declutched, then gears
    1..``gears``), from an evaluated plan's interval gears and lengths (m): the paper's Fig. 14b."""
    g = np.asarray(gear, dtype=np.int64)
    w = np.asarray(ds_m, dtype=float)
    dist = np.bincount(g, weights=w, minlength=gears + 1)[: gears + 1]
    total = float(w.sum())
    return np.asarray(dist / total if total > 0 else dist, dtype=float)


def conventional_extras(evaluation: Any, gears: int) -> dict[str, Any]:
    """What an engine's plan adds to the solver block: the braking split (J, N) and the share of
    distance per gear (from the evaluation model, which chose the gears and split the braking)."""
    iv = evaluation.intervals
    split = braking_split(iv.wheel_force_n, iv.brake_force_n, iv.ds_m)
    share = gear_distribution(iv.gear, iv.ds_m, gears) if iv.gear is not None else np.zeros(gears + 1)
    return {
        "braking": {"total_j": split.total_j, "engine_brake_and_retarder_j": split.driveline_j,
                    "service_brake_j": split.service_j, "total_norm_n": split.total_norm_n,
                    "service_norm_n": split.service_norm_n},
        "gear_distance_share": [float(x) for x in share],
    }
