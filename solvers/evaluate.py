"""The evaluation model: one yardstick for every plan (``shared/design/vehicle-model.md``).

Quasi-static and backward-facing: each interval is driven at constant acceleration; the wheel
force it needs goes through the driveline and the motors to the battery. Two front doors share
one interval kernel (:func:`interval_response`):

- :func:`evaluate` — a distance profile ``v(s)`` on a :class:`~solvers.route.Route` (what planners
  produce): ``dt = 2 ds / (v_k + v_{k+1})``; stops add their dwell as a standing interval.
- :func:`evaluate_trace` — a time trace ``v(t)`` (recorded trips, standard cycles):
  ``ds = v_bar dt``.

Both give ``a = dv/dt`` and ``a ds = (v_{k+1}^2 - v_k^2) / 2`` exactly, so the energy balance of
vehicle-model.md holds to rounding. A demand beyond the torque envelope is never clipped: it is
flagged (policy ``"flag"``) or raised (``"raise"``).

Speed: for the single-gear electric powertrain with a quadratic or polynomial loss and for the
conventional powertrain, both front doors run one fused compiled pass (Numba) that mirrors
``interval_response`` operation for operation (bit-identical interval arrays; see "fused kernel"
below); other models take the NumPy path.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError, TraceMissError
from solvers.powertrain.conventional import ConventionalPowertrain, respond_fast
from solvers.route import Route
from solvers.signals import SignalPassage, signal_passages
from solvers.vehicle import GRAVITY_MPS2, ElectricPowertrain, PolynomialLoss, QuadraticLoss, Vehicle

__all__ = [
    "Evaluation",
    "IntervalResponse",
    "Summary",
    "TraceMissPolicy",
    "Violation",
    "evaluate",
    "evaluate_trace",
    "interval_forces",
    "interval_response",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
TraceMissPolicy = Literal["flag", "raise"]
KMH_PER_MPS = 3.6  # for the reader of messages only: every field is SI

# The one tolerance of the constraint checks: a value within LIMIT_RTOL of its limit (relative,
# plus LIMIT_ATOL in the limit's SI unit) is at the limit, not over it. Planners meet their
# constraints to a solver tolerance (OSQP, HPIPM, IPOPT: about 1e-6 relative); a limit met to
# that is met. Profile ends and stops are checked to SPEED_TOL_MPS absolute.
LIMIT_RTOL = 1e-5
LIMIT_ATOL = 1e-6
SPEED_TOL_MPS = LIMIT_ATOL
# Below this mean speed an interval is standing still (a trace interpolated across a stop
# creeps at ~1e-9 m/s; that is not driving and must not pay motor losses).
STANDSTILL_MPS = 1e-6
# Violations that are trace misses: more torque than the envelope gives, or an engine driven
# beyond its maximum speed in every gear.
MISS_CONSTRAINTS = ("torque_envelope", "engine_speed")


@dataclass(frozen=True, slots=True, eq=False)
class IntervalResponse:
    """Per-interval physics (arrays of one length): the kernel's output."""

    dt_s: FloatArray
    ds_m: FloatArray
    v_bar_mps: FloatArray
    accel_mps2: FloatArray
    resistance_force_n: FloatArray
    wheel_force_n: FloatArray
    brake_force_n: FloatArray
    torque_nm: FloatArray
    omega_radps: FloatArray
    max_torque_nm: FloatArray
    electric_power_w: FloatArray
    battery_power_w: FloatArray
    energy_j: FloatArray
    miss: BoolArray
    # Conventional powertrain only (None otherwise): gear (1-based, 0 standing still) and fuel rate.
    gear: IntArray | None = None
    fuel_rate_kg_per_s: FloatArray | None = None


def interval_response(
    vehicle: Vehicle,
    v_start_mps: FloatArray,
    v_end_mps: FloatArray,
    dt_s: FloatArray,
    ds_m: FloatArray,
    sin_grade: FloatArray | float = 0.0,
    cos_grade: FloatArray | float = 1.0,
    gears: IntArray | None = None,
) -> IntervalResponse:
    """Battery energy (J) and the powertrain state over intervals of constant acceleration.

    ``v_start``/``v_end`` in m/s, ``dt`` in s, ``ds`` in m (``ds = (v_start + v_end) dt / 2``).
    An interval with ``v_bar <= STANDSTILL_MPS`` is standing still: no traction, only auxiliary power. Planners
    that need the evaluation model's cost of a transition (the DP stage cost) call this. ``gears``
    (conventional powertrain only): the gear of each interval (1-based; 0 = the optimal-gear rule's);
    a gear that cannot deliver is a miss (:func:`_gears_for`).
    """
    v0 = np.asarray(v_start_mps, dtype=float)
    v1 = np.asarray(v_end_mps, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    ds = np.asarray(ds_m, dtype=float)
    v_bar = 0.5 * (v0 + v1)
    moving = v_bar > STANDSTILL_MPS
    safe_dt = np.where(dt > 0, dt, 1.0)
    accel = np.where(dt > 0, (v1 - v0) / safe_dt, 0.0)
    f_res = np.where(moving, vehicle.resistance_force_n(v_bar, sin_grade, cos_grade), 0.0)
    f_w = np.where(moving, vehicle.effective_mass_kg * accel + f_res, 0.0)
    if gears is None:
        pt = vehicle.powertrain.respond(np.where(moving, v_bar, 0.0), f_w)
    else:
        cvp = vehicle.powertrain
        assert isinstance(cvp, ConventionalPowertrain)  # _gears_for refuses the others
        pt = cvp.respond_in_gears(np.where(moving, v_bar, 0.0), f_w, gears)
    # The energy source's power: the battery's (motors + its auxiliaries), or the engine's fuel power.
    p_batt = pt.source_power_w + vehicle.source_auxiliary_power_w
    engine = pt.gear is not None  # an idling engine has a torque (its auxiliaries) standing still
    return IntervalResponse(
        dt_s=dt,
        ds_m=ds,
        v_bar_mps=v_bar,
        accel_mps2=accel,
        resistance_force_n=f_res,
        wheel_force_n=f_w,
        brake_force_n=np.where(moving, pt.brake_force_n, 0.0),
        torque_nm=pt.torque_nm if engine else np.where(moving, pt.torque_nm, 0.0),
        omega_radps=pt.omega_radps,
        max_torque_nm=pt.max_torque_nm,
        electric_power_w=pt.electric_power_w,
        battery_power_w=p_batt,
        energy_j=p_batt * dt,
        miss=pt.miss & moving,
        gear=pt.gear,
        fuel_rate_kg_per_s=pt.fuel_rate_kg_per_s,
    )


# --- fused kernel --------------------------------------------------------------------------
# ``evaluate``/``evaluate_trace`` on a single-gear electric powertrain with a quadratic or
# polynomial loss run one compiled pass instead of ~60 NumPy passes (a 23 000-node WLTC profile:
# ~0.3 ms instead of ~6 ms CPU). The pass evaluates the very expressions of
# ``interval_response``, ``Vehicle.resistance_force_n``, ``ElectricPowertrain.respond`` and the
# loss models in the same order (no fast-math, so no reassociation or FMA contraction): the
# interval arrays are bit-identical; only the totals of ``Summary`` are summed in order instead of
# NumPy's pairwise order (~1e-15 relative). Any other powertrain or loss model takes the NumPy path.
_NO_STOPS = np.zeros(0, dtype=np.int64)
# The engine arguments of the fused pass for an electric drive (never read; the types of
# ConventionalPowertrain.kernel_args, so both powertrains share one compiled specialisation).
_NO_ENGINE = (np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0),
              np.zeros((0, 3, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64),
              np.zeros(0, dtype=np.int64))
_NO_FUEL = np.zeros(0)
_NO_GEAR = np.zeros(0, dtype=np.int64)
_NO_LOSS = np.zeros(4)
_LOSS_QUADRATIC = 0
_LOSS_POLYNOMIAL = 1
# Rows of the kernel's float output block, one per IntervalResponse field (the kernel writes
# them by these numbers; the parameter vector's order is _fused_params').
(_R_DT, _R_DS, _R_VBAR, _R_ACC, _R_FRES, _R_FW, _R_BRAKE, _R_TORQUE, _R_OMEGA, _R_TMAX, _R_PEL, _R_PBATT,
 _R_E) = range(13)
_N_ROWS = 13


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def interval_forces(
    x0: float, x1: float, dt: float, sg: float, cg: float, m_eff: float, mg: float, f0: float, f1: float, f2: float,
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """``interval_response``'s first expressions, for both fused kernels and the DP's engine stage
    costs (so their energies match bit for bit): (v_bar, accel, resistance,
    wheel force, the powertrain's speed: v_bar moving, else 0); ``m_eff`` kg, ``mg`` N, road load
    ``f0 + f1 v + f2 v^2`` (N)."""
    v_bar = 0.5 * (x0 + x1)
    moving = v_bar > STANDSTILL_MPS
    accel = (x1 - x0) / dt if dt > 0 else 0.0
    f_res = (f0 * cg + v_bar * (f1 + f2 * v_bar) + mg * sg) if moving else 0.0
    f_w = (m_eff * accel + f_res) if moving else 0.0
    return v_bar, accel, f_res, f_w, (v_bar if moving else 0.0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fused_intervals(
    v: FloatArray, s_nodes: FloatArray, dt_in: FloatArray, ds_in: FloatArray, sin_in: FloatArray, cos_in: FloatArray,
    from_nodes: bool, flat: bool, ins_pos: IntArray, ins_dwell: FloatArray, par: FloatArray, loss_kind: int,
    loss_c: FloatArray, engine: bool, lhv: float, cv: tuple[npt.NDArray[Any], ...], out: FloatArray,
    miss: BoolArray, fuel: FloatArray, gear: IntArray, forced: IntArray,
) -> None:  # pragma: no cover - compiled; equality with the NumPy path is tested
    """Interval physics of the node speeds ``v`` into ``out`` (rows ``_R_*``) and ``miss`` (and, for
    an ``engine``, ``fuel`` and ``gear``); a standing interval of ``ins_dwell[q]`` s is put before
    original interval ``ins_pos[q]`` (``np.insert`` order). ``from_nodes``: ``ds = diff(s_nodes)``,
    ``dt = 2 ds / (v_k + v_k+1)`` (as ``evaluate`` computes them) instead of ``dt_in``/``ds_in``;
    ``flat``: sin 0, cos 1. ``par``: the electric drive's parameters (:func:`_fused_params`), or an
    engine's road ``(m_eff, m g, f0, f1, f2)`` with ``cv`` its powertrain's kernel arrays. ``forced``
    (an engine only; empty: the rule everywhere): the gear of each original interval (0: the rule's);
    a standing interval takes the rule's (neutral)."""
    n = v.size - 1
    m = ins_pos.size
    m_eff, mg, f0, f1, f2 = par[0], par[1], par[2], par[3], par[4]
    cv_par, ratios, fl_w, fl_max, fl_mot, lookup = cv[0], cv[1], cv[2], cv[3], cv[4], cv[5]
    res = np.empty(7)
    q = 0
    i = 0
    has_forced = forced.size > 0
    last_v, last_f, last_g = math.nan, math.nan, -1  # the last respond_fast call's inputs (none yet)
    g, over = 0, False
    # One walk for both powertrains: output o is either the next standing interval (inserted before
    # original interval ins_pos[q]) or original interval i.
    for o in range(n + m):
        g_in = 0
        if q < m and ins_pos[q] == i:
            # A standing interval: the same expressions with v = 0, ds = 0, flat.
            x0, x1, dt, ds, sg, cg = 0.0, 0.0, ins_dwell[q], 0.0, 0.0, 1.0
            q += 1
        else:
            if has_forced:
                g_in = forced[i]
            x0 = v[i]
            x1 = v[i + 1]
            if from_nodes:
                ds = s_nodes[i + 1] - s_nodes[i]
                dt = 2 * ds / (x0 + x1)
            else:
                ds = ds_in[i]
                dt = dt_in[i]
            if flat:
                sg, cg = 0.0, 1.0
            else:
                sg, cg = sin_in[i], cos_in[i]
            i += 1
        if not engine:
            _one_interval(x0, x1, dt, ds, sg, cg, m_eff, mg, f0, f1, f2, par[5], par[6], par[7], par[8], par[9],
                          par[10], par[11], par[12], par[13], loss_kind, loss_c, out, miss, o)
            continue
        # An engine's interval is written here, not in an inlined helper: one taking the output
        # arrays made Numba count references on each of them per interval (~0.2 us, 40 % of the pass).
        v_bar, accel, f_res, f_w, vm = interval_forces(x0, x1, dt, sg, cg, m_eff, mg, f0, f1, f2)
        # respond_fast is a pure function of (speed, force, gear): an interval repeating the last
        # one's (a cruise: ~80 % of a planned WLTC) reuses its result in ``res`` (the sign of a
        # zero force is compared too: it can reach the torque's sign).
        if not (vm == last_v and f_w == last_f and g_in == last_g
                and math.copysign(1.0, f_w) == math.copysign(1.0, last_f)):
            g, over = respond_fast(vm, f_w, g_in, cv_par, ratios, fl_w, fl_max, fl_mot, lookup, res)
            last_v, last_f, last_g = vm, f_w, g_in
        moving = vm > 0.0
        p_batt = res[4] * lhv + 0.0
        row = (dt, ds, v_bar, accel, f_res, f_w, res[2] if moving else 0.0, res[0], res[1], res[3], 0.0, p_batt,
               p_batt * dt)
        for r in range(_N_ROWS):
            out[r, o] = row[r]
        fuel[o] = res[4]
        gear[o] = g
        miss[o] = over and moving


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _one_interval(
    x0: float, x1: float, dt: float, ds: float, sg: float, cg: float, m_eff: float, mg: float, f0: float,
    f1: float, f2: float, omega_per_v: float, scale: float, eff: float, count: float, t_cap: float,
    p_cap: float, t_regen: float, p_regen: float, aux: float, loss_kind: int, loss_c: FloatArray,
    out: FloatArray, miss: BoolArray, o: int,
) -> None:  # pragma: no cover - compiled
    v_bar, accel, f_res, f_w, v = interval_forces(x0, x1, dt, sg, cg, m_eff, mg, f0, f1, f2)
    moving = v > 0.0
    omega = v * omega_per_v
    t_req = f_w * scale / eff if f_w >= 0 else f_w * scale * eff
    w = max(omega, 1e-12)
    t_max = count * min(t_cap, p_cap / w)
    t_min = -count * min(t_regen, p_regen / w)
    over = t_req > t_max * (1 + 1e-9) + 1e-9
    torque = max(t_req, t_min)
    brake = (torque - t_req) / (scale * eff)
    if v > 0:
        tq = torque / count
        if loss_kind == 0:
            lw = loss_c[0] + omega * (loss_c[1] + loss_c[2] * omega) + loss_c[3] * tq * tq
        else:
            # np.polynomial.polynomial.polyval's Horner order, per power of T (rows of 6 x 3).
            b0 = loss_c[15] + omega * 0.0
            b1 = loss_c[16] + omega * 0.0
            b2 = loss_c[17] + omega * 0.0
            for r in range(4, -1, -1):
                b0 = loss_c[3 * r] + b0 * omega
                b1 = loss_c[3 * r + 1] + b1 * omega
                b2 = loss_c[3 * r + 2] + b2 * omega
            lw = b0 + tq * (b1 + tq * b2)
        loss = count * lw
        p_el = omega * torque + loss
    else:
        p_el = 0.0 + 0.0
    p_batt = p_el + aux
    row = (dt, ds, v_bar, accel, f_res, f_w, brake if moving else 0.0, torque if moving else 0.0, omega, t_max, p_el,
           p_batt, p_batt * dt)  # the rows _R_DT .. _R_E
    for r in range(_N_ROWS):
        out[r, o] = row[r]
    miss[o] = over and moving


def _fused_params(vehicle: Vehicle) -> tuple[FloatArray, int, FloatArray] | None:
    """Kernel parameters of ``vehicle``, or None when its model is not one the kernel mirrors."""
    pt = vehicle.powertrain
    if type(vehicle) is not Vehicle or type(pt) is not ElectricPowertrain or vehicle.battery is None:
        return None
    loss = pt.motor.loss
    if type(loss) is QuadraticLoss:
        kind = _LOSS_QUADRATIC
        coef = np.array([loss.k0_w, loss.k1_w_per_radps, loss.k2_w_per_radps2, loss.kt_w_per_nm2])
    elif type(loss) is PolynomialLoss:
        kind, coef = _LOSS_POLYNOMIAL, np.ascontiguousarray(loss.coefficients, dtype=float).ravel()
    else:
        return None
    d, m, r = pt.driveline, pt.motor, vehicle.road_load
    par = np.array(
        [
            vehicle.effective_mass_kg,
            vehicle.mass_kg * GRAVITY_MPS2,
            r.f0_n,
            r.f1_n_per_mps,
            r.f2_n_per_mps2,
            d.gear_ratio / d.wheel_radius_m,
            d.wheel_radius_m / d.gear_ratio,
            d.efficiency,
            float(m.count),
            m.max_torque_nm,
            m.max_power_w,
            m.max_regen_torque_nm,
            m.max_regen_power_w,
            vehicle.battery.auxiliary_power_w,
        ]
    )
    return par, kind, coef


# --- fused kernel, conventional powertrain ---------------------------------------------------
# The same pass (``engine=True``) with the engine's response from the one compiled definition of
# the conventional powertrain (``respond_fast``): bit-identical interval arrays to the NumPy path,
# one pass instead of ~30 NumPy passes plus the powertrain's own.


def cv_params(vehicle: Vehicle) -> tuple[FloatArray, float, tuple[npt.NDArray[Any], ...]] | None:
    """Road parameters, lower heating value and the powertrain's kernel arrays of a conventional
    vehicle, or None for any other vehicle."""
    pt = vehicle.powertrain
    if type(vehicle) is not Vehicle or type(pt) is not ConventionalPowertrain:
        return None
    r = vehicle.road_load
    road = np.array([vehicle.effective_mass_kg, vehicle.mass_kg * GRAVITY_MPS2, r.f0_n, r.f1_n_per_mps,
                     r.f2_n_per_mps2])
    return road, pt.engine.fuel.lower_heating_value_j_per_kg, pt.kernel_args()


@dataclass(frozen=True, slots=True, eq=False)
class _NodeArrays:
    """Output arrays on nodes (``n + 1``) and the jerk (``n - 1``), filled by the callers."""

    t_s: FloatArray
    energy_j: FloatArray
    soc: FloatArray
    speed_limit_mps: FloatArray
    grade_rad: FloatArray
    jerk_mps3: FloatArray


def _response_rows(out: FloatArray, miss: BoolArray) -> IntervalResponse:
    return IntervalResponse(
        dt_s=out[_R_DT],
        ds_m=out[_R_DS],
        v_bar_mps=out[_R_VBAR],
        accel_mps2=out[_R_ACC],
        resistance_force_n=out[_R_FRES],
        wheel_force_n=out[_R_FW],
        brake_force_n=out[_R_BRAKE],
        torque_nm=out[_R_TORQUE],
        omega_radps=out[_R_OMEGA],
        max_torque_nm=out[_R_TMAX],
        electric_power_w=out[_R_PEL],
        battery_power_w=out[_R_PBATT],
        energy_j=out[_R_E],
        miss=miss,
    )


def _per_interval(x: FloatArray, n: int) -> FloatArray:
    """``x`` as a writable contiguous float64 array of ``n`` (a read-only broadcast view is another
    Numba type: a second compiled specialisation of the fused pass to load)."""
    if x.shape == (n,):
        return np.ascontiguousarray(x, dtype=np.float64)
    return np.array(np.broadcast_to(x, (n,)), dtype=np.float64)


def _responses(
    vehicle: Vehicle,
    v: FloatArray,
    s_nodes: FloatArray | None,
    dt: FloatArray | None,
    ds: FloatArray | None,
    sin_g: FloatArray | None,
    cos_g: FloatArray | None,
    ins_pos: IntArray,
    ins_dwell: FloatArray,
    gears: IntArray | None = None,
) -> tuple[IntervalResponse, _NodeArrays]:
    """:func:`interval_response` over the intervals between the node speeds ``v`` (m/s), with
    standing intervals of ``ins_dwell`` (s) inserted before ``ins_pos`` (sorted), through the
    fused kernel when the vehicle's model allows it, and the node output arrays to fill.
    ``gears``: the forced gear of each original interval (:func:`_gears_for`), None the rule's.

    ``dt``/``ds`` None: derived from ``s_nodes`` as :func:`evaluate` does; ``sin_g``/``cos_g``
    None: a flat road. All outputs share one allocation: a 23 000-node profile needs ~4 MB of
    output, and one block (instead of ~20) is recycled by the allocator from call to call
    instead of being returned to the OS and faulted in again (that cost ~2 ms per WLTC pass).
    """
    n = v.size - 1 + ins_pos.size
    j = max(n - 1, 0)
    buf = np.empty(_N_ROWS * n + 5 * (n + 1) + j)
    k = _N_ROWS * n
    rows = [buf[k + r * (n + 1) : k + (r + 1) * (n + 1)] for r in range(5)]
    nodes = _NodeArrays(rows[0], rows[1], rows[2], rows[3], rows[4], buf[k + 5 * (n + 1) :])
    fused = _fused_params(vehicle)
    cv = cv_params(vehicle) if fused is None else None
    if fused is None and cv is None:
        if ds is None or dt is None:
            assert s_nodes is not None
            ds = np.diff(s_nodes)
            dt = 2 * ds / (v[:-1] + v[1:])
        if sin_g is None or cos_g is None:
            sin_g, cos_g = np.zeros(ds.size), np.ones(ds.size)
        v_a, v_b = v[:-1], v[1:]
        g_all = gears
        if ins_pos.size:
            v_a = np.insert(v_a, ins_pos, 0.0)
            v_b = np.insert(v_b, ins_pos, 0.0)
            dt = np.insert(dt, ins_pos, ins_dwell)
            ds = np.insert(ds, ins_pos, 0.0)
            sin_g = np.insert(sin_g, ins_pos, 0.0)
            cos_g = np.insert(cos_g, ins_pos, 1.0)
            g_all = None if gears is None else np.insert(gears, ins_pos, 0)
        return interval_response(vehicle, v_a, v_b, dt, ds, sin_g, cos_g, g_all), nodes
    out = buf[:k].reshape(_N_ROWS, n)
    miss = np.empty(n, dtype=np.bool_)
    if cv is not None:
        par, lhv, cv_arrays = cv
        kind, coef = _LOSS_QUADRATIC, _NO_LOSS
        fuel, gear = np.empty(n), np.empty(n, dtype=np.int64)
    else:
        assert fused is not None
        par, kind, coef = fused
        lhv, cv_arrays, fuel, gear = 0.0, _NO_ENGINE, _NO_FUEL, _NO_GEAR
    f64 = np.float64
    c = np.ascontiguousarray
    empty = np.zeros(0)
    from_nodes = dt is None or ds is None
    flat = sin_g is None or cos_g is None
    _fused_intervals(
        c(v, dtype=f64),
        c(s_nodes, dtype=f64) if s_nodes is not None else empty,
        empty if from_nodes else c(dt, dtype=f64),
        empty if from_nodes else c(ds, dtype=f64),
        empty if sin_g is None or cos_g is None else _per_interval(sin_g, v.size - 1),
        empty if sin_g is None or cos_g is None else _per_interval(cos_g, v.size - 1),
        from_nodes, flat, c(ins_pos, dtype=np.int64), c(ins_dwell, dtype=f64),
        par, kind, coef, cv is not None, lhv, cv_arrays, out, miss, fuel, gear,
        _NO_GEAR if gears is None else c(gears, dtype=np.int64),
    )
    r = _response_rows(out, miss)
    return r if cv is None else dataclasses.replace(r, gear=gear, fuel_rate_kg_per_s=fuel), nodes


@dataclass(frozen=True, slots=True)
class Violation:
    """A run of consecutive intervals (or nodes) breaking one constraint, with its worst case.

    ``constraint``: ``speed_limit``, ``stop``, ``initial_speed``, ``final_speed``, ``max_accel``,
    ``max_decel``, ``max_jerk``, ``torque_envelope``, ``engine_speed`` (an engine beyond its maximum
    speed in every gear, or in the gear given), ``soc``. ``value``/``limit`` in ``unit``, an
    SI unit (speeds in m/s).
    """

    constraint: str
    start_s_m: float
    end_s_m: float
    start_t_s: float
    count: int
    value: float
    limit: float
    unit: str

    def describe(self) -> str:
        """One line for people: where, the worst value and the limit (speeds also in km/h)."""
        where = (
            f"at s={self.start_s_m:.1f} m"
            if self.count == 1
            else f"over s={self.start_s_m:.1f}..{self.end_s_m:.1f} m ({self.count} points)"
        )
        worst = f"worst {self._show(self.value)}, limit {self._show(self.limit)}"
        return f"{self.constraint} {where} (t={self.start_t_s:.1f} s): {worst}"

    def _show(self, x: float) -> str:
        if self.unit == "m/s":
            return f"{x:.4g} m/s ({x * KMH_PER_MPS:.4g} km/h)"
        return f"{x:.4g} {self.unit}"


@dataclass(frozen=True, slots=True)
class Summary:
    """Totals of one evaluated profile (SI units; energy per distance is ``energy_j / distance_m``, J/m)."""

    energy_j: float
    distance_m: float
    trip_time_s: float
    regen_j: float
    friction_brake_j: float
    traction_j: float
    auxiliary_j: float
    max_accel_mps2: float
    max_decel_mps2: float
    rms_jerk_mps3: float
    final_soc: float
    min_soc: float
    # Conventional powertrain only (None otherwise): fuel burnt (kg, l) and the CO2 it makes (kg).
    fuel_kg: float | None = None
    fuel_l: float | None = None
    co2_kg: float | None = None

    @property
    def fuel_l_per_100km(self) -> float | None:
        """Fuel volume per 100 km (l), None without an engine or a distance."""
        if self.fuel_l is None or self.distance_m <= 0:
            return None
        return self.fuel_l / self.distance_m * 1e5

    @property
    def mean_speed_mps(self) -> float:
        return self.distance_m / self.trip_time_s if self.trip_time_s > 0 else 0.0


@dataclass(frozen=True, slots=True, eq=False)
class Evaluation:
    """A profile as the evaluation model sees it.

    Node arrays (``s_m``, ``t_s``, ``speed_mps``, ``energy_j`` cumulative, ``soc``) have one more
    entry than interval arrays (``intervals``). At a stop with dwell the node appears twice (arrival
    and departure), so a distance profile reads like a time trace. For output on nodes, interval
    quantities are held from their start node (:meth:`node_values`). ``speed_limit_mps`` and
    ``grade_rad`` are the route's at each node (the lower limit at a segment boundary). ``signals``:
    how the profile passes each traffic signal of the route (a wait at a red is a standing interval,
    like a stop's dwell).
    """

    s_m: FloatArray
    t_s: FloatArray
    speed_mps: FloatArray
    speed_limit_mps: FloatArray
    grade_rad: FloatArray
    jerk_mps3: FloatArray
    energy_j: FloatArray
    soc: FloatArray
    intervals: IntervalResponse
    summary: Summary
    violations: tuple[Violation, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    signals: tuple[SignalPassage, ...] = ()
    # Conventional powertrain only: cumulative fuel on nodes, mass (kg) and volume (l).
    fuel_kg: FloatArray | None = None
    fuel_l: FloatArray | None = None

    @property
    def trace_misses(self) -> tuple[Violation, ...]:
        """The runs where the demand exceeded the envelope (torque, or an engine's speed range)."""
        return tuple(v for v in self.violations if v.constraint in MISS_CONSTRAINTS)

    @property
    def feasible(self) -> bool:
        return not self.violations

    def node_values(self, interval_values: FloatArray) -> FloatArray:
        """Interval values on nodes: node k carries interval k; the last node repeats the last."""
        x = np.asarray(interval_values, dtype=float)
        return np.concatenate([x, x[-1:]]) if x.size else np.zeros(1)


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """Inclusive index ranges of consecutive True entries."""
    # From the hits' indices (few): a run ends where the next hit is not the next index. Padding
    # and differencing the whole mask cost ~4 passes over it and 6 temporaries.
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) != 1)
    starts = [int(idx[0]), *idx[cut + 1].tolist()]
    ends = [*idx[cut].tolist(), int(idx[-1])]
    return list(zip(starts, ends, strict=True))


def _violations(
    name: str,
    mask: BoolArray,
    value: FloatArray,
    limit: FloatArray | float,
    unit: str,
    s_m: FloatArray,
    s_end: FloatArray,
    t_s: FloatArray,
    worst: Literal["max", "min"] = "max",
) -> list[Violation]:
    lim = np.asarray(limit, dtype=float)  # one limit, or one per entry (np.broadcast_to cost ~5 us)
    out = []
    for a, b in _runs(mask):
        seg = value[a : b + 1]
        k = a + int(np.argmax(seg) if worst == "max" else np.argmin(seg))
        out.append(
            Violation(
                name, float(s_m[a]), float(s_end[b]), float(t_s[a]), b - a + 1, float(value[k]),
                float(lim[k] if lim.ndim else lim), unit,
            )
        )
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _totals(
    dt: FloatArray,
    energy: FloatArray,
    accel: FloatArray,
    v_bar: FloatArray,
    p_trac: FloatArray,
    brake: FloatArray,
    ds: FloatArray,
    initial_soc: float,
    capacity_j: float,
    t: FloatArray,
    e: FloatArray,
    soc: FloatArray,
    jerk: FloatArray,
    sums: FloatArray,
) -> None:  # pragma: no cover - compiled; equality with the NumPy formulas is tested
    """One pass for the node series (``t``, ``e``, ``soc``: running sums in ``np.cumsum``'s order),
    the jerk and the totals ``sums`` = (sum dt_mid, sum jerk^2 dt_mid, distance, regen, friction,
    traction, max accel, max decel while moving, min soc)."""
    n = dt.size
    # One loop: its dozen independent running sums overlap in the CPU (four loops ran them one after
    # another); each sum still adds in index order, as np.cumsum and the loops before did.
    # The running t and e in registers (through t[i], e[i] each add waited for a store to reload).
    tt = ee = 0.0
    t[0] = tt
    e[0] = ee
    soc[0] = initial_soc - ee / capacity_j
    min_soc = min(np.inf, soc[0])
    total_mid = 0.0
    jerk_sq = 0.0
    dist = regen = fric = trac = 0.0
    a_max = d_max = 0.0
    for i in range(n):
        tt += dt[i]
        ee += energy[i]
        t[i + 1] = tt
        e[i + 1] = ee
        soc[i + 1] = initial_soc - ee / capacity_j
        min_soc = min(min_soc, soc[i + 1])
        if i + 1 < n:
            dm = 0.5 * (dt[i + 1] + dt[i])
            jk = (accel[i + 1] - accel[i]) / dm if dm > 0 else 0.0
            jerk[i] = jk
            total_mid += dm
            jerk_sq += jk**2 * dm
        dist += ds[i]
        regen += max(-p_trac[i], 0.0) * dt[i]
        fric += brake[i] * ds[i]
        trac += p_trac[i] * dt[i]
        if v_bar[i] > STANDSTILL_MPS:
            a_max = max(a_max, accel[i])
            d_max = max(d_max, -accel[i])
    sums[0], sums[1], sums[2], sums[3], sums[4] = total_mid, jerk_sq, dist, regen, fric
    sums[5], sums[6], sums[7], sums[8] = trac, a_max, d_max, min_soc


def _auxiliary_power_w(vehicle: Vehicle) -> float:
    """The vehicle's auxiliary load (W): the battery's, or the engine-driven one of an engine."""
    if vehicle.battery is not None:
        return vehicle.battery.auxiliary_power_w
    return float(getattr(vehicle.powertrain, "auxiliary_power_w", 0.0))


def _litres_per_kg(vehicle: Vehicle) -> float:
    fuel = getattr(vehicle.powertrain, "fuel", None)
    return 1.0 / fuel.density_kg_per_l if fuel is not None else math.nan


def _fuel_totals(vehicle: Vehicle, r: IntervalResponse, t: FloatArray) -> tuple[FloatArray | None, dict[str, float]]:
    """Cumulative fuel on nodes (kg) and the summary's fuel fields, for an engine; (None, {}) otherwise."""
    if r.fuel_rate_kg_per_s is None:
        return None, {}
    fuel = getattr(vehicle.powertrain, "fuel", None)
    cum = np.empty(t.size)
    cum[0] = 0.0
    np.cumsum(r.fuel_rate_kg_per_s * r.dt_s, out=cum[1:])
    kg = float(cum[-1])
    density = fuel.density_kg_per_l if fuel is not None else math.nan
    co2 = fuel.co2_kg_per_kg if fuel is not None else math.nan
    return cum, {"fuel_kg": kg, "fuel_l": kg / density, "co2_kg": kg * co2, "final_soc": math.nan,
                 "min_soc": math.nan}


def _over(value: FloatArray, limit: FloatArray | float) -> BoolArray:
    """Where ``value`` exceeds ``limit`` beyond the checks' one tolerance (LIMIT_RTOL, LIMIT_ATOL)."""
    lim = np.asarray(limit, dtype=float)
    return np.asarray(value > lim + LIMIT_RTOL * np.abs(lim) + LIMIT_ATOL)


_AS_IS, _NEGATED, _ABSOLUTE = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def _any_over(value: FloatArray, limit: FloatArray, kind: int) -> bool:  # pragma: no cover - compiled
    """Whether ``_over(value, limit)`` has a hit, for ``value`` as is, negated or absolute (``kind``)
    and ``limit`` one value or one per value, without its four temporaries (most profiles have none)."""
    step = 1 if limit.size == value.size else 0
    hit = False
    for i in range(value.size):
        x = value[i]
        x = -x if kind == _NEGATED else (abs(x) if kind == _ABSOLUTE else x)
        lim = limit[i * step]
        hit |= x > lim + LIMIT_RTOL * abs(lim) + LIMIT_ATOL
    return hit


def _has_over(value: FloatArray, limit: FloatArray | float, kind: int = _AS_IS) -> bool:
    lim = np.ascontiguousarray(limit, dtype=np.float64).reshape(-1)
    return bool(_any_over(np.ascontiguousarray(value, dtype=np.float64), lim, kind))


def _assemble(
    vehicle: Vehicle,
    r: IntervalResponse,
    nodes: _NodeArrays,
    s_nodes: FloatArray,
    v_nodes: FloatArray,
    limit_nodes: FloatArray,
    grade_nodes: FloatArray,
    extra_violations: list[Violation],
    miss_policy: TraceMissPolicy,
    max_accel_mps2: float | None,
    max_decel_mps2: float | None,
    max_jerk_mps3: float | None,
    warnings: Sequence[str],
) -> Evaluation:
    t, e, soc, jerk = nodes.t_s, nodes.energy_j, nodes.soc, nodes.jerk_mps3
    sums = np.empty(9)
    c = np.ascontiguousarray
    bat = vehicle.battery
    # No battery (an engine): the state of charge is undefined (NaN, reported as null).
    soc0, capacity = (bat.initial_soc, bat.capacity_j) if bat is not None else (math.nan, 1.0)
    _totals(
        c(r.dt_s), c(r.energy_j), c(r.accel_mps2), c(r.v_bar_mps), c(r.electric_power_w), c(r.brake_force_n),
        c(r.ds_m), float(soc0), float(capacity), t, e, soc, jerk, sums,
    )
    total_mid, jerk_sq, dist, regen, fric, trac, a_max, d_max, min_soc = sums.tolist()
    # Jerk between consecutive intervals, over the time between their midpoints.
    rms_jerk = math.sqrt(jerk_sq / total_mid) if total_mid > 0 else 0.0
    fuel_nodes, fuel_fields = _fuel_totals(vehicle, r, t)
    summary = Summary(
        energy_j=float(e[-1]),
        distance_m=dist,
        trip_time_s=float(t[-1]),
        regen_j=regen,
        friction_brake_j=fric,
        traction_j=trac,
        auxiliary_j=float(_auxiliary_power_w(vehicle) * t[-1]),
        max_accel_mps2=a_max,
        max_decel_mps2=d_max,
        rms_jerk_mps3=rms_jerk,
        final_soc=float(soc[-1]),
        min_soc=min_soc,
    )
    if fuel_fields:
        summary = dataclasses.replace(summary, **fuel_fields)
    s_a, s_b, t_a = s_nodes[:-1], s_nodes[1:], t[:-1]
    viol = list(extra_violations)
    # Each check builds its mask and value arrays only when it has a hit (most profiles have none).
    if _has_over(v_nodes, limit_nodes):
        viol += _violations("speed_limit", _over(v_nodes, limit_nodes), v_nodes, limit_nodes, "m/s", s_nodes, s_nodes,
                            t)
    if r.miss.any():
        # An engine beyond its maximum speed in every gear is its own kind of miss (its torque is moot).
        w_max = float(getattr(vehicle.powertrain, "max_engine_speed_radps", math.inf))
        overspeed = r.miss & (r.omega_radps > w_max * (1 + LIMIT_RTOL))
        torque_miss = r.miss & ~overspeed
        if torque_miss.any():
            viol += _violations("torque_envelope", torque_miss, r.torque_nm, r.max_torque_nm, "N m", s_a, s_b, t_a)
        if overspeed.any():
            viol += _violations("engine_speed", overspeed, r.omega_radps, w_max, "rad/s", s_a, s_b, t_a)
    if max_accel_mps2 is not None and _has_over(r.accel_mps2, max_accel_mps2):
        m = _over(r.accel_mps2, max_accel_mps2)
        viol += _violations("max_accel", m, r.accel_mps2, max_accel_mps2, "m/s^2", s_a, s_b, t_a)
    if max_decel_mps2 is not None and _has_over(r.accel_mps2, max_decel_mps2, _NEGATED):
        m = _over(-r.accel_mps2, max_decel_mps2)
        viol += _violations("max_decel", m, -r.accel_mps2, max_decel_mps2, "m/s^2", s_a, s_b, t_a)
    if max_jerk_mps3 is not None and jerk.size and _has_over(jerk, max_jerk_mps3, _ABSOLUTE):
        abs_jerk = np.abs(jerk)
        m = _over(abs_jerk, max_jerk_mps3)
        viol += _violations("max_jerk", m, abs_jerk, max_jerk_mps3, "m/s^3", s_b[:-1], s_b[:-1], t[1:-1])
    if min_soc < 0:
        low = soc < 0
        viol += _violations("soc", low, soc, 0.0, "(fraction)", s_nodes, s_nodes, t, worst="min")
    if miss_policy == "raise" and r.miss.any():
        first = next(v for v in viol if v.constraint in MISS_CONSTRAINTS)
        raise TraceMissError(
            ("the trace demands more torque than the powertrain can give: " if first.constraint == "torque_envelope"
             else "the trace drives the engine beyond its maximum speed in every gear: ") + first.describe(),
            ("route",),
            s_m=first.start_s_m,
            needed=first.value,
            limit=first.limit,
        )
    return Evaluation(
        s_m=s_nodes,
        t_s=t,
        speed_mps=v_nodes,
        speed_limit_mps=limit_nodes,
        grade_rad=grade_nodes,
        jerk_mps3=jerk,
        energy_j=e,
        soc=soc,
        intervals=r,
        summary=summary,
        violations=tuple(viol),
        warnings=tuple(warnings),
        fuel_kg=fuel_nodes,
        fuel_l=None if fuel_nodes is None or summary.fuel_l is None else fuel_nodes * _litres_per_kg(vehicle),
    )


@numba.njit(cache=True, nogil=True)
def _scan_profile(s: FloatArray, v: FloatArray) -> tuple[bool, int, int, int]:  # pragma: no cover - compiled
    """(any non-finite, first negative speed, first i with ``s[i+1] - s[i] <= 0``, first i with
    ``v[i] + v[i+1] <= 0``); -1 for none."""
    # A valid profile (every planner's) in one pass without branches (x - x == 0: finite), which
    # vectorises; only a failing one is searched for the first offender.
    ok = True
    for i in range(s.size - 1):
        ok &= ((s[i] - s[i] == 0.0) & (v[i] - v[i] == 0.0) & (v[i] >= 0) & (s[i + 1] - s[i] > 0)
               & (v[i] + v[i + 1] > 0))
    k = s.size - 1
    if ok and s[k] - s[k] == 0.0 and v[k] - v[k] == 0.0 and v[k] >= 0:
        return False, -1, -1, -1
    bad = False
    for i in range(s.size):
        if not (np.isfinite(s[i]) and np.isfinite(v[i])):
            bad = True
            break
    i_neg = -1
    for i in range(v.size):
        if v[i] < 0:
            i_neg = i
            break
    i_step = -1
    for i in range(s.size - 1):
        if s[i + 1] - s[i] <= 0:
            i_step = i
            break
    i_stuck = -1
    for i in range(v.size - 1):
        if v[i] + v[i + 1] <= 0:
            i_stuck = i
            break
    return bad, i_neg, i_step, i_stuck


@numba.njit(cache=True, nogil=True)
def _node_attributes(
    s_nodes: FloatArray,
    breaks_m: FloatArray,
    limit_mps: FloatArray,
    limit_at_break_mps: FloatArray,
    grade_rad: FloatArray,
    limit_nodes: FloatArray,
    grade_nodes: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Per node: the limit (the lower of both segments at a boundary) and the grade (rad) of the
    segment holding it, i.e. ``Route.segment_at`` (the later one at a boundary, clipped to the
    route) walked along the sorted nodes."""
    n_seg = breaks_m.size - 1
    # Segment by segment: its nodes' range by a binary search, then plain fills (which vectorise);
    # a per-node walk branched on every node (~2.5 ns each).
    lo = 0
    for seg in range(n_seg):
        # The nodes before the next boundary (a node on it is the next segment's); the last segment
        # takes the rest (beyond the end too).
        hi = s_nodes.size if seg == n_seg - 1 else np.searchsorted(s_nodes, breaks_m[seg + 1], side="left")
        hi = max(hi, lo)
        lim, grade = limit_mps[seg], grade_rad[seg]
        for i in range(lo, hi):
            limit_nodes[i] = lim
            grade_nodes[i] = grade
        if seg > 0:
            # Nodes on the boundary where this segment starts (first in the range): both limits apply.
            i = lo
            while i < hi and s_nodes[i] == breaks_m[seg]:
                limit_nodes[i] = limit_at_break_mps[seg]
                i += 1
        lo = hi


@numba.njit(cache=True, nogil=True)
def _insert_standing_nodes(
    s: FloatArray, v: FloatArray, pos: IntArray, s_out: FloatArray, v_out: FloatArray
) -> None:  # pragma: no cover - compiled
    """``np.insert(s, pos, s[pos])`` and ``np.insert(v, pos, 0.0)`` (``pos`` sorted) into ``s_out``
    and ``v_out`` in one pass: the node of each standing interval, repeated at speed 0 (np.insert's
    general path costs ~30 us per 23 000-node array)."""
    q = 0
    o = 0
    for i in range(s.size):
        while q < pos.size and pos[q] == i:
            s_out[o] = s[i]
            v_out[o] = 0.0
            o += 1
            q += 1
        s_out[o] = s[i]
        v_out[o] = v[i]
        o += 1


def _gears_for(vehicle: Vehicle, gears: Sequence[int] | IntArray | None, n: int) -> IntArray | None:
    """The forced gears of ``n`` intervals checked (None: the optimal-gear rule's everywhere).

    One gear per interval, numbered as the profile's gear column (1 = first gear; 0 = the rule's
    choice, as a standing interval always has). Only a conventional powertrain has gears. A gear
    that cannot deliver the interval's force (above full load, the engine below idle or above its
    maximum speed) is a miss like any other: flagged or raised, never clipped."""
    if gears is None:
        return None
    pt = vehicle.powertrain
    if not isinstance(pt, ConventionalPowertrain):
        raise ProblemError("gears are given for a powertrain without a gearbox (only a conventional one has gears)",
                           ("profile", "gear"))
    g = np.asarray(gears)
    if g.shape != (n,) or not (g.size == 0 or np.issubdtype(g.dtype, np.integer)):
        raise ProblemError(f"needs one integer gear per interval ({n}); got shape {g.shape}", ("profile", "gear"))
    if g.size and (int(g.min()) < 0 or int(g.max()) > pt.gear_count):
        raise ProblemError(f"gears must be 0 (the rule's) or 1..{pt.gear_count}; got {int(g.min())}..{int(g.max())}",
                           ("profile", "gear"))
    return np.ascontiguousarray(g, dtype=np.int64)


def _check_policy(policy: str) -> None:
    if policy not in ("flag", "raise"):
        raise ProblemError(f"must be 'flag' or 'raise'; got {policy!r}", ("trace_miss_policy",))


def evaluate(
    vehicle: Vehicle,
    route: Route,
    s_m: Sequence[float] | FloatArray,
    speed_mps: Sequence[float] | FloatArray,
    *,
    initial_speed_mps: float | None = None,
    final_speed_mps: float | None = None,
    max_accel_mps2: float | None = None,
    max_decel_mps2: float | None = None,
    max_jerk_mps3: float | None = None,
    trace_miss_policy: TraceMissPolicy = "flag",
    signal_margin_s: float = 0.0,
    gears: Sequence[int] | IntArray | None = None,
) -> Evaluation:
    """Evaluate a distance profile: speeds ``speed_mps`` (m/s) at positions ``s_m`` (m) on ``route``.

    ``s_m`` must start at 0, end at the route length and increase strictly; every stop of the route
    must be one of its nodes (the speed there must be 0; a stop between nodes is an error). The
    profile is checked against the route's limits, the boundary speeds (the route's, or the
    ones given), the stops, the given comfort limits and the torque envelope; what fails is in
    ``violations``.

    Traffic signals (``route.signals``): a profile standing still at a signal's stop line (a node)
    waits there until the next green window shrunk by ``signal_margin_s`` (s); a crossing outside
    every green window (no margin) is a ``signal`` violation (value: the crossing time, limit: the
    next green start, s). ``Evaluation.signals`` has each passage.

    ``gears`` (a conventional powertrain only): the gear of each interval ``s_m[k]..s_m[k+1]``
    (1-based as ``intervals.gear``; 0 = the optimal-gear rule's), e.g. a planner's gear state;
    None: the rule everywhere. A gear that cannot deliver is a ``torque_envelope`` or
    ``engine_speed`` miss, never clipped. Standing intervals (dwell, signal waits) are in neutral.
    """
    _check_policy(trace_miss_policy)
    s = np.asarray(s_m, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if s.ndim != 1 or s.size < 2 or v.shape != s.shape:
        raise ProblemError("needs at least 2 points and one speed per position", ("profile", "s_m"))
    bad_finite, i_neg, i_step, i_stuck = _scan_profile(np.ascontiguousarray(s), np.ascontiguousarray(v))
    if bad_finite:
        raise ProblemError("positions and speeds must be finite", ("profile",))
    if i_neg >= 0:
        i = i_neg
        raise ProblemError(f"speeds must be >= 0; point {i} is {v[i]:g} m/s", ("profile", "speed_mps"))
    if i_step >= 0:
        i = i_step + 1
        raise ProblemError(f"must increase strictly; point {i} ({s[i]:g} m) follows {s[i - 1]:g} m", ("profile", "s_m"))
    length = route.length_m
    if abs(s[0]) > 1e-6 or abs(s[-1] - length) > 1e-6 * max(1.0, length):
        raise ProblemError(
            f"must run from 0 to the route length {length:g} m; got {s[0]:g} to {s[-1]:g} m", ("profile", "s_m")
        )
    if i_stuck >= 0:
        i = i_stuck
        raise ProblemError(
            f"speed is 0 at both ends of the interval {s[i]:g}..{s[i + 1]:g} m: the vehicle cannot cover "
            "distance standing still",
            ("profile", "speed_mps"),
        )
    # Stops: each must be a node; its dwell becomes a standing interval after that node.
    stop_idx: list[tuple[int, float]] = []
    extra: list[Violation] = []
    stop_s = np.array([st.s_m for st in route.stops])
    # np.minimum/np.maximum, not np.clip: the same integers without np.clip's ~8 us of overhead.
    nearest = np.minimum(np.maximum(np.searchsorted(s, stop_s), 1), s.size - 1) if stop_s.size else np.zeros(
        0, dtype=np.int64)
    nearest = np.where(np.abs(s[nearest - 1] - stop_s) < np.abs(s[nearest] - stop_s), nearest - 1, nearest)
    for j, st in enumerate(route.stops):
        k = int(nearest[j])
        if abs(s[k] - st.s_m) > 1e-6:
            raise ProblemError(
                f"the route has a stop at {st.s_m:g} m, which is not a node of the profile (nearest {s[k]:g} m)",
                ("profile", "s_m"),
                stop_index=j,
            )
        if v[k] > SPEED_TOL_MPS:
            extra.append(Violation("stop", st.s_m, st.s_m, math.nan, 1, v[k], 0.0, "m/s"))
        stop_idx.append((k, st.dwell_s))
    v0 = route.initial_speed_mps if initial_speed_mps is None else initial_speed_mps
    vf = route.final_speed_mps if final_speed_mps is None else final_speed_mps
    if abs(v[0] - v0) > SPEED_TOL_MPS:
        extra.append(Violation("initial_speed", 0.0, 0.0, 0.0, 1, v[0], v0, "m/s"))
    if abs(v[-1] - vf) > SPEED_TOL_MPS:
        extra.append(Violation("final_speed", length, length, math.nan, 1, v[-1], vf, "m/s"))

    # A flat road (every standard cycle) has sin 0 and cos 1 everywhere (Route.mean_sin_cos).
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:]) if route.grade_rad.any() else (None, None)
    passages: list[SignalPassage] = []
    if route.signals:
        dwell_at = np.zeros(s.size)
        for k, d in stop_idx:
            dwell_at[k] += d
        passages, waits = signal_passages(route.signals, s, v, dwell_at, signal_margin_s, SPEED_TOL_MPS)
        stop_idx = stop_idx + waits
        extra += [Violation("signal", p.s_m, p.s_m, p.departure_s, 1, p.departure_s, p.next_green_s, "s")
                  for p in passages if not p.green]
    # Insert the standing intervals at stops with dwell and signal waits (node k repeated).
    ins = sorted((k, d) for k, d in stop_idx if d > 0)
    pos = np.array([k for k, _ in ins], dtype=np.int64)
    dwell = np.array([d for _, d in ins], dtype=float)
    r, nodes = _responses(vehicle, v, s, None, None, sin_g, cos_g, pos, dwell, _gears_for(vehicle, gears, s.size - 1))
    if ins:
        s_nodes, v_nodes = np.empty(s.size + pos.size), np.empty(s.size + pos.size)
        _insert_standing_nodes(np.ascontiguousarray(s), np.ascontiguousarray(v), pos, s_nodes, v_nodes)
    else:
        s_nodes, v_nodes = s, v
    limits = route.effective_speed_limit_mps
    # At a boundary both limits apply: the node also belongs to the segment before it.
    limit_at_break = np.minimum(limits, limits[np.maximum(np.arange(limits.size) - 1, 0)])
    limit_nodes, grade_nodes = nodes.speed_limit_mps, nodes.grade_rad
    _node_attributes(
        np.ascontiguousarray(s_nodes), np.ascontiguousarray(route.breaks_m, dtype=float),
        np.ascontiguousarray(limits, dtype=float), limit_at_break, np.ascontiguousarray(route.grade_rad, dtype=float),
        limit_nodes, grade_nodes,
    )
    out = _assemble(vehicle, r, nodes, s_nodes, v_nodes, limit_nodes, grade_nodes, extra, trace_miss_policy,
                    max_accel_mps2, max_decel_mps2, max_jerk_mps3, route.warnings)
    return dataclasses.replace(out, signals=tuple(passages)) if passages else out


def evaluate_trace(
    vehicle: Vehicle,
    time_s: Sequence[float] | FloatArray,
    speed_mps: Sequence[float] | FloatArray,
    *,
    route: Route | None = None,
    max_accel_mps2: float | None = None,
    max_decel_mps2: float | None = None,
    max_jerk_mps3: float | None = None,
    trace_miss_policy: TraceMissPolicy = "flag",
) -> Evaluation:
    """Evaluate a time trace: speeds ``speed_mps`` (m/s) at times ``time_s`` (s).

    Grade (and speed limits, for the checks) come from ``route`` when given, at the distance
    driven; otherwise the road is flat and unlimited. A demand beyond the torque envelope is a
    trace miss, flagged in ``violations`` or raised as :class:`TraceMissError`.
    """
    _check_policy(trace_miss_policy)
    from solvers.cycles import DriveCycle  # validation of the trace lives there

    cyc = DriveCycle("trace", np.asarray(time_s, dtype=float), np.asarray(speed_mps, dtype=float))
    t, v = cyc.time_s, cyc.speed_mps
    s = cyc.distance_m
    dt = np.diff(t)
    ds = np.diff(s)
    warnings: list[str] = []
    if route is not None:
        if s[-1] > route.length_m * (1 + 1e-6) + 1e-6:
            warnings.append(
                f"the trace drives {s[-1]:.1f} m, beyond the route's {route.length_m:.1f} m; the last "
                "segment's attributes are used past the end"
            )
        s_clip = np.minimum(s, route.length_m)
        sin_g: FloatArray | None
        cos_g: FloatArray | None
        sin_g, cos_g = route.mean_sin_cos(s_clip[:-1], s_clip[1:]) if route.grade_rad.any() else (None, None)
        seg = route.segment_at(s_clip)
        r, nodes = _responses(vehicle, v, None, dt, ds, sin_g, cos_g, _NO_STOPS, np.zeros(0))
        nodes.speed_limit_mps[:] = route.effective_speed_limit_mps[seg]
        nodes.grade_rad[:] = route.grade_rad[seg]
        warnings += route.warnings
    else:
        r, nodes = _responses(vehicle, v, None, dt, ds, None, None, _NO_STOPS, np.zeros(0))
        nodes.speed_limit_mps[:] = np.inf
        nodes.grade_rad[:] = 0.0
    limit_nodes, grade_nodes = nodes.speed_limit_mps, nodes.grade_rad
    return _assemble(vehicle, r, nodes, s, v, limit_nodes, grade_nodes, [], trace_miss_policy, max_accel_mps2,
                     max_decel_mps2, max_jerk_mps3, warnings)
