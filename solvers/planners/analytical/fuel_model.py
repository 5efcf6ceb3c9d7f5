"""The analytical planner on an engine (docs/analytical.md Sec. 12): Wulf Ribelles et al.'s model
fitted to fuel power, which is never negative, and the decelerations that follow from it.

The fit (``fit.py``) is the same least squares on the powertrain's source power, which for an
engine is the fuel power ``mdot * LHV`` at the optimal gear; the region is the traction side
``F_w >= 0`` (an engine regenerates nothing, so ``u_lo = 0``). Below it the fuel is cut off:

    L(u, v) = b1 v + b2 u v + b3 u^2   (u > u_cut, the engine pulls; u_cut ~ 0)
    L(u, v) = 0                        (u <= u_cut: cut-off, engine brake, retarder, service brake)

Accelerations and cruising are the closed forms (their arcs have ``u > 0``). A deceleration is
different: in the cut-off region ``H = beta + lambda_s v + lambda_v (u - c0)`` is linear in ``u``,
so ``u`` is at a bound — coasting at cut-off (``u = u_cut``, the engine dragged, no fuel) while
``lambda_v < 0``, braking at ``-D`` once ``lambda_v > 0`` — and ``lambda_v' = -lambda_s > 0``: at most
one switch, coast before brake. Leaving a CS arc at ``V`` (where ``lambda_s = -(P_c + beta)/V``,
``P_c`` the cruise fuel power), ``H = 0`` on the coast gives ``lambda_v = -P_c / c0`` at its start,
so ``lambda_v`` reaches 0 after ``t_c = P_c V / (c0 (P_c + beta))``: the coast ends at

    v_x = V - c0 t_c = V beta / (P_c + beta),

then the vehicle brakes at ``D`` to the sub-trip's end speed (or coasts all the way when that is
above ``v_x``). :func:`coast_then_brake` builds it on the true road (the coasting speed by the
motion equation with the grade, compiled as in :mod:`.climbs`) and
:func:`apply_fuel_cut_decelerations` puts it in place of every closed-form deceleration that
follows a CS arc, or that is a whole sub-trip.

On the sampled profile, :func:`let_descents_run` lets gravity speed the vehicle up on a descent
(at cut-off) and :func:`coast_over_crests` cuts the fuel before a crest whose descent would be
braked: the same bang-bang in ``u`` (pull, then coast), the cut point the one of least fitted fuel
plus beta times the time, found by a compiled scan of the cut points.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from solvers.planners.analytical.climbs import ENVELOPE_STEP_MPS, grade_pieces, integrate
from solvers.planners.analytical.cycle import EcoCycle
from solvers.planners.analytical.fit import CruiseTable, SimplifiedModel
from solvers.planners.analytical.legs import Leg, leg_arrays
from solvers.planners.analytical.sampling import arc_lengths_m
from solvers.problem import PlanningProblem
from solvers.route import Route
from solvers.vehicle import GRAVITY_MPS2, Vehicle

__all__ = [
    "Coast",
    "apply_fuel_cut_decelerations",
    "coast_caps",
    "coast_end_speed_mps",
    "coast_force_n",
    "coast_over_crests",
    "coast_then_brake",
    "let_descents_run",
    "smooth_cruise_table",
]

FloatArray = npt.NDArray[np.float64]
_CUT_MARGIN = 1.05  # coast a little below the force at which the engine would need fuel (N, relative)


def coast_force_n(vehicle: Vehicle, v_mps: FloatArray) -> FloatArray:
    """Wheel force (N, <= 0) of coasting in gear at fuel cut-off: the wheels drive the engine's
    auxiliaries (``T_g < 0`` needs ``F_w < -P_aux / (eta v)``); 0 for a powertrain without them."""
    aux, eta = _aux_and_efficiency(vehicle)
    v = np.maximum(np.asarray(v_mps, dtype=float), 0.5)
    return np.asarray(-_CUT_MARGIN * aux / (eta * v) - 1.0, dtype=float)


def _aux_and_efficiency(vehicle: Vehicle) -> tuple[float, float]:
    """The engine's auxiliary power (W; 0 without) and the driveline efficiency (1 without a transmission)."""
    pt = vehicle.powertrain
    tr = getattr(pt, "transmission", None)
    return float(getattr(pt, "auxiliary_power_w", 0.0)), (float(tr.efficiency) if tr is not None else 1.0)


def _cut_power_w(vehicle: Vehicle) -> float:
    """``P_aux`` at the wheels with the cut-off margin (W): the compiled coasts' force is this over ``v``."""
    aux, eta = _aux_and_efficiency(vehicle)
    return _CUT_MARGIN * aux / eta


def coast_end_speed_mps(v_mps: float, cruise_power_w: float, time_weight_w: float) -> float:
    """``v_x = V beta / (P_c + beta)`` (m/s): where the coast ends and braking begins (module docstring)."""
    p = max(cruise_power_w, 0.0)
    return v_mps * time_weight_w / (p + time_weight_w) if p + time_weight_w > 0 else 0.0


@dataclass(frozen=True, slots=True, eq=False)
class Coast:
    """A deceleration as nodes (m from its start, m/s): cruise, coast, brake; where the coast
    starts and ends (m from the start) and the speed where braking begins (m/s)."""

    s_m: FloatArray
    speed_mps: FloatArray
    coast_start_m: float
    coast_end_m: float
    brake_speed_mps: float


def _coast_nodes(vehicle: Vehicle, route: Route, s_a: float, s_b: float, v_a: float, forward: bool,
                 v_stop: float, ds_m: float) -> tuple[FloatArray, FloatArray]:
    """Coasting speed from ``(s_a, v_a)`` towards ``s_b`` (forward) or backwards in distance from
    ``(s_b, v_a)`` towards ``s_a``, on the true grade; stops where the speed passes ``v_stop``
    (above it going backwards). Nodes in increasing ``s``."""
    v_hi = max(v_a, v_stop) + 2.0
    n = math.ceil(v_hi / ENVELOPE_STEP_MPS) + 2
    f = coast_force_n(vehicle, np.arange(n, dtype=float) * ENVELOPE_STEP_MPS)
    br, sn, cs = grade_pieces(route, s_a, s_b)
    r = vehicle.road_load
    mg = vehicle.mass_kg * GRAVITY_MPS2
    sign = 1.0
    if not forward:  # s' = -s: the same equation with every force negated
        br, sn, cs = -br[::-1].copy(), sn[::-1].copy(), cs[::-1].copy()
        sign = -1.0
    # The buffers' size, on Python floats (a few pieces: NumPy calls cost more than the sum).
    br_l = br.tolist()
    n_max = sum(max(1, math.ceil(abs(b - a) / ds_m - 1e-9)) for a, b in itertools.pairwise(br_l)) + 1
    s_out, v_out = np.empty(n_max), np.empty(n_max)
    cap = v_stop if not forward else v_a
    cnt, _ = integrate(np.ascontiguousarray(br), np.ascontiguousarray(sn), np.ascontiguousarray(cs), v_a,
                        max(cap, v_a), ENVELOPE_STEP_MPS, sign * f, sign * r.f0_n, sign * r.f1_n_per_mps,
                        sign * r.f2_n_per_mps2, sign * mg, vehicle.effective_mass_kg, ds_m, 1e9, s_out, v_out)
    s, v = s_out[:cnt], v_out[:cnt]
    if not forward:
        s, v = -s[::-1], v[::-1]
    return s, v


def coast_then_brake(
    vehicle: Vehicle, route: Route, s_entry: float, s_end: float, v_entry: float, v_final: float,
    brake_speed_mps: float, decel_mps2: float, ds_m: float,
) -> Coast | None:
    """Cruise at ``v_entry`` from ``s_entry``, coast at cut-off, brake at ``decel_mps2`` from
    ``brake_speed_mps`` to ``v_final`` at ``s_end`` (m, m/s). Nodes from ``s_entry``; None when
    coasting does not slow the vehicle there (a descent) or the pieces do not fit."""
    length = s_end - s_entry
    if length <= 0 or v_entry <= v_final or (v_entry**2 - v_final**2) / (2.0 * decel_mps2) >= length:
        return None  # no room to coast: braking at D all the way is what the closed form does
    v_x = min(max(brake_speed_mps, v_final), v_entry)
    s_x = s_end - (v_x * v_x - v_final * v_final) / (2.0 * decel_mps2)  # braking starts here
    if s_x <= s_entry:
        return None
    # Coast backwards from (s_x, v_x) until the speed is back at v_entry: the coast start.
    s_c, v_c = _coast_nodes(vehicle, route, s_entry, s_x, v_x, False, v_entry, ds_m)
    # Where the backward coast is back at the entry speed nearest the brake point; before it the
    # plan cruises. (Its speed at s_entry says nothing: backwards through a descent it falls again,
    # which sent a 100 m coast of a fastest plan down the forward branch: 5.2 km, +108 s.)
    reached = np.nonzero(v_c >= v_entry - 1e-6)[0]
    if reached.size == 0:
        # Not back at the entry speed before s_entry: coast from the entry forwards and brake
        # where it meets the braking curve (a shorter coast than the optimum asks).
        s_f, v_f = _coast_nodes(vehicle, route, s_entry, s_end, v_entry, True, 0.0, ds_m)
        v_brk = np.sqrt(v_final * v_final + 2.0 * decel_mps2 * np.maximum(s_end - s_f, 0.0))
        below = np.nonzero(v_brk <= v_f)[0]
        if below.size == 0 or np.any(np.diff(v_f) > 1e-9):
            return None
        k = int(below[0])
        if k == 0:
            return None
        # Where the coast meets the braking curve, between nodes k - 1 and k (linear in the gap).
        g0, g1 = v_f[k - 1] - v_brk[k - 1], v_f[k] - v_brk[k]
        w = float(g0 / (g0 - g1)) if g0 != g1 else 1.0
        s_m = float(s_f[k - 1] + w * (s_f[k] - s_f[k - 1]))
        s_b, v_b = _brake_nodes(s_m, s_end, v_final, decel_mps2, ds_m)
        s = np.concatenate([s_f[:k], s_b])
        v = np.minimum(np.concatenate([v_f[:k], v_b]), v_entry)
        return Coast(s - s_entry, v, 0.0, s_m - s_entry, float(v_b[0]))
    start = int(reached[-1])  # the last node still at the entry speed
    if np.any(np.diff(v_c[start:]) > 1e-9):
        return None  # the coast would speed up somewhere (a descent): keep the closed form
    s_cs = float(s_c[start])
    s_b, v_b = _brake_nodes(s_x, s_end, v_final, decel_mps2, ds_m)
    n_cs = max(1, math.ceil((s_cs - s_entry) / ds_m))
    s_cruise = np.linspace(s_entry, s_cs, n_cs + 1)
    s = np.concatenate([s_cruise, s_c[start + 1 :], s_b[1:]])
    v = np.concatenate([np.full(s_cruise.size, v_entry), v_c[start + 1 :], v_b[1:]])
    return Coast(s - s_entry, np.minimum(v, v_entry), s_cs - s_entry, s_x - s_entry, v_x)


def _brake_nodes(s_a: float, s_b: float, v_final: float, decel: float, ds_m: float) -> tuple[FloatArray, FloatArray]:
    """Uniform braking at ``decel`` from ``s_a`` to ``v_final`` at ``s_b``: nodes (m, m/s)."""
    n = max(1, math.ceil((s_b - s_a) / ds_m))
    s = np.linspace(s_a, s_b, n + 1)
    return s, np.sqrt(v_final * v_final + 2.0 * decel * (s_b - s))


def _deceleration_entry(cycle: EcoCycle, k: int) -> tuple[float, float] | None:
    """Where leg ``k``'s deceleration may start (m) and at what speed (m/s): the *start* of its
    last CS arc (the coast begins on it, where the optimum asks, not where the closed form's
    short PA-MD would), or the leg start for a leg that slows down all the way; None otherwise."""
    leg, sol, cap = cycle.legs[k], cycle.solutions[k], cycle.cap_mps[k]
    if leg.climb is not None:
        return None
    v_start, vf = cycle.boundary_speed_mps[k], cycle.boundary_speed_mps[k + 1]
    last_cs = max((i for i, arc in enumerate(sol.arcs) if arc[0] == "CS"), default=-1)
    if last_cs >= 0:
        if last_cs == len(sol.arcs) - 1 or vf >= cap - 1e-9:
            return None
        lengths = arc_lengths_m(sol.arcs)
        f = leg.length_m / sum(lengths)
        return leg.start_m + f * sum(lengths[:last_cs]), cap
    # a(t) is linear on every arc: the leg only slows down when a <= 0 at both ends of each
    if vf < v_start - 1e-9 and all(arc[3] <= 1e-12 and arc[3] + arc[4] * arc[1] <= 1e-12 for arc in sol.arcs):
        return leg.start_m, v_start
    return None


def apply_fuel_cut_decelerations(
    problem: PlanningProblem, cycle: EcoCycle, table: CruiseTable, s: FloatArray, v: FloatArray, ds_m: float
) -> tuple[FloatArray, FloatArray, list[dict[str, Any]]]:
    """Replace each closed-form deceleration after a CS arc (and each leg that only slows down)
    by cruise, coast at cut-off and brake (:func:`coast_then_brake`, the coast's end speed by
    :func:`coast_end_speed_mps` with the leg's beta and the cruise fuel power); returns the new
    nodes and a report."""
    route, veh, decel = problem.route, problem.vehicle, problem.preferences.max_decel_mps2
    pieces_s: list[FloatArray] = []
    pieces_v: list[FloatArray] = []
    report: list[dict[str, Any]] = []
    cursor = 0
    for k, leg in enumerate(cycle.legs):
        entry = _deceleration_entry(cycle, k)
        if entry is None or leg.end_m - entry[0] <= 1e-6:
            continue
        s_e, v_e = entry
        vf = cycle.boundary_speed_mps[k + 1]
        p_c = float(np.interp(v_e, table.speed_mps, table.power_w))
        v_x = coast_end_speed_mps(v_e, p_c, cycle.time_weight_w[k])
        dec = coast_then_brake(veh, route, s_e, leg.end_m, v_e, vf, v_x, decel, ds_m)
        if dec is None:
            continue
        i0 = int(np.searchsorted(s, s_e, side="right"))  # first node after the entry
        i1 = int(np.searchsorted(s, leg.end_m - 1e-9, side="left"))  # the leg's end node
        pieces_s += [s[cursor:i0], s_e + dec.s_m[1:-1]]
        pieces_v += [v[cursor:i0], dec.speed_mps[1:-1]]
        cursor = i1
        report.append({"start_m": s_e, "end_m": leg.end_m, "coast_start_m": s_e + dec.coast_start_m,
                       "brake_start_m": s_e + dec.coast_end_m, "brake_speed_mps": dec.brake_speed_mps})
    pieces_s.append(s[cursor:])
    pieces_v.append(v[cursor:])
    s_new, v_new = np.concatenate(pieces_s), np.concatenate(pieces_v)
    keep = np.concatenate([np.diff(s_new) > 1e-7, [True]])
    keep[0] = True
    return s_new[keep], v_new[keep], report


def coast_caps(problem: PlanningProblem, legs: Sequence[Leg], caps: Sequence[float]) -> list[float]:
    """Caps (m/s) no higher than what coasting alone brings down to the next leg's speed: a leg
    that does not end at a stop gets at most ``sqrt(b^2 + 2 c L)``, ``b = min(cap, next cap)``
    (eq. 20), ``c`` the coasting deceleration on its mean grade at ``b``, ``L`` its length. Without
    recuperation a speed peak that must be braked away costs its kinetic energy; the optimum
    (DP) rides over short higher-limit sub-trips at nearly the speed of their neighbours.
    A backward pass, so a lowered cap lowers the leg before it; legs on a descent (``c <= 0``)
    and climbs keep theirs."""
    veh, route = problem.vehicle, problem.route
    out = list(caps)
    arr = leg_arrays(legs)
    sin_m, cos_m = route.mean_sin_cos(arr.start_m, arr.end_m)
    m_eff = veh.effective_mass_kg
    # Vehicle.resistance_force_n and coast_force_n at one speed, on Python floats: the same IEEE
    # operations in the same order as on their one-element arrays (every engine solve runs this
    # loop: 77 legs on the WLTC, ~0.8 ms a solve as NumPy calls).
    r = veh.road_load
    f0, f1, f2, mg = r.f0_n, r.f1_n_per_mps, r.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2
    aux, eta = _aux_and_efficiency(veh)
    sin_l, cos_l = sin_m.tolist(), cos_m.tolist()
    for i in range(len(legs) - 2, -1, -1):
        leg = legs[i]
        if leg.ends_at_stop or leg.climb is not None:
            continue
        b = min(out[i], out[i + 1])
        vb = max(b, 0.5)
        f_res = f0 * cos_l[i] + vb * (f1 + f2 * vb) + mg * sin_l[i]
        f_coast = -_CUT_MARGIN * aux / (eta * max(vb, 0.5)) - 1.0
        c = (f_res - f_coast) / m_eff
        if c > 0:
            out[i] = min(out[i], math.sqrt(b * b + 2.0 * c * leg.length_m))
    return out


def smooth_cruise_table(vehicle: Vehicle, model: SimplifiedModel, table: CruiseTable) -> CruiseTable:
    """Cruise fuel power (W) of the fitted model, ``P(v) = b1 v + b2 c(v) v + b3 c(v)^2`` with
    ``c(v) = F_res(v) / m_eff``, on the table's speeds: for eq. (22) and the coast's ``P_c``. The
    evaluation model's cruise fuel power jumps at every gear change, so ``argmin (P + beta)/v``
    jumps between gears' local minima as beta moves (on a 6 km route from 43 to 51 km/h at one
    beta) and the trip time cannot be tuned across the jump; the fitted power is smooth."""
    v = table.speed_mps
    c = np.asarray(vehicle.resistance_force_n(v), dtype=float) / vehicle.effective_mass_kg
    return CruiseTable(v, np.asarray(model.power_w(c, v), dtype=float))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _coast_step(vk: float, ds: float, sin_g: float, cos_g: float, f0: float, f1: float, f2: float, mg: float,
                m_eff: float, aux_cut: float, amax: float) -> float:  # pragma: no cover - compiled
    """The speed (m/s) after coasting ``ds`` m at cut-off on the grade from ``vk``: the motion equation
    at the interval's mean speed, two fixed-point steps, at most ``amax``; scalars only, so that it
    inlines into the compiled walks without reference counting."""
    vn = vk
    for _ in range(2):
        vm = max(0.5 * (vk + vn), 0.5)
        f = -aux_cut / vm - 1.0 - (f0 * cos_g + vm * (f1 + f2 * vm) + mg * sin_g)
        e = vk * vk + 2.0 * min(f / m_eff, amax) * ds
        vn = math.sqrt(e) if e > 0.0 else 0.0
    return vn


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _let_run(
    s: FloatArray, v: FloatArray, sin_g: FloatArray, cos_g: FloatArray, lim: FloatArray, ceil: FloatArray,
    f0: float, f1: float, f2: float, mg: float, m_eff: float, aux_cut: float, amax: float,
) -> FloatArray:  # pragma: no cover - compiled; the fuel-model tests cover it
    """The forward pass of :func:`let_descents_run` (nodes ``s``, plan speeds ``v``, per interval
    ``sin``/``cos``, per node the limit and the braking ceiling)."""
    n = s.size
    out = v.copy()
    for k in range(n - 1):
        ds = s[k + 1] - s[k]
        if ds <= 0.0:
            continue
        vk = out[k]
        above = vk > v[k] + 1e-9
        if not above and v[k + 1] < v[k] - 1e-9:
            continue  # the plan slows down here (a coast or a braking it chose): keep it
        vn = _coast_step(vk, ds, sin_g[k], cos_g[k], f0, f1, f2, mg, m_eff, aux_cut, amax)
        if above or vn > v[k + 1] + 1e-9:  # never below the plan: back on it, the engine pulls
            out[k + 1] = max(v[k + 1], min(vn, lim[k + 1], ceil[k + 1]))
    return out


def let_descents_run(problem: PlanningProblem, s: FloatArray, v: FloatArray) -> FloatArray:
    """Speeds (m/s) at the nodes ``s`` where a descent is let run: wherever the plan ``v`` holds or
    raises its speed but coasting at cut-off would be faster (gravity beats the road load: the plan
    brakes there, burning nothing), the vehicle coasts instead, up to the limit and no faster than
    it can brake at ``max_decel_mps2`` back to the plan's speed where that is lower ahead; above the
    plan it goes on coasting until it is back on it. No fuel anywhere the speeds differ (cut-off),
    less braking, and the time saved lets the tuning cruise slower elsewhere. Without recuperation
    this is what DP does on a descent (docs/analytical.md Sec. 12)."""
    route, veh, pref = problem.route, problem.vehicle, problem.preferences
    if s.size < 3 or not (route.grade_rad < 0).any():
        return v
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    lim_seg = route.effective_speed_limit_mps * (1.0 - pref.speed_reduction)
    a = route.segment_at(np.maximum(s - 1e-6, 0.0))
    b = route.segment_at(np.minimum(s + 1e-6, route.length_m - 1e-9))
    lim = np.minimum(lim_seg[a], lim_seg[b])
    lim = np.maximum(lim, v)  # never below the plan (its own caps already sit under the limits)
    # The braking ceiling: back to the plan's speed wherever it is lower ahead, at 90 % of D.
    ds = np.diff(s)
    ceil = np.asarray(_ceiling(v, lim, ds, 0.9 * pref.max_decel_mps2), dtype=float)
    r = veh.road_load
    return np.asarray(_let_run(
        s, v, np.ascontiguousarray(sin_g), np.ascontiguousarray(cos_g), np.ascontiguousarray(lim), ceil,
        r.f0_n, r.f1_n_per_mps, r.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2, veh.effective_mass_kg,
        _cut_power_w(veh), pref.max_accel_mps2 * (1.0 - 1e-3),
    ), dtype=float)


@numba.njit(cache=True, nogil=True)
def _ceiling(v: FloatArray, lim: FloatArray, ds: FloatArray, decel: float) -> FloatArray:  # pragma: no cover
    """Per node the highest speed from which braking at ``decel`` keeps under the limits ``lim``
    everywhere ahead and gets back to ``v`` at the stops and the end (never below ``v``)."""
    n = v.size
    c = np.empty(n)
    c[n - 1] = v[n - 1]
    for k in range(n - 2, -1, -1):
        c[k] = max(v[k], min(lim[k], math.sqrt(c[k + 1] * c[k + 1] + 2.0 * decel * ds[k])))
        if v[k] <= 1e-9:  # a stop
            c[k] = 0.0
    return c



# Cut-off points tried per crest: every _CREST_STEP nodes back from the crest until _CREST_PAST
# steps past the best (the cost is unimodal in the cut point), then halving steps around the best.
_CREST_STEP = 32
_CREST_PAST = 2
_CREST_MIN_SPEED_MPS = 2.0  # a crest coasted over no slower than this


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _force(v0: float, v1: float, ds: float, sin_g: float, cos_g: float, f0: float, f1: float, f2: float,
           mg: float, m_eff: float) -> float:  # pragma: no cover - compiled
    """Wheel force (N) of an interval of constant acceleration from ``v0`` to ``v1`` over ``ds``."""
    vm = 0.5 * (v0 + v1)
    return m_eff * (v1 * v1 - v0 * v0) / (2.0 * ds) + f0 * cos_g + vm * (f1 + f2 * vm) + mg * sin_g


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cut_cost(
    c: int, s: FloatArray, w: FloatArray, sin_g: FloatArray, cos_g: FloatArray, beta: FloatArray, fuel: FloatArray,
    f0: float, f1: float, f2: float, mg: float, m_eff: float, aux_cut: float, amax: float, out: FloatArray,
) -> tuple[float, int]:  # pragma: no cover - compiled
    """Cost change (J) of cutting the fuel at node ``c`` of the plan ``w`` and coasting until the
    coast is back on the plan: ``sum(beta dt_new - (fuel + beta) dt_old)`` over the coasted
    intervals (the coast burns none; ``fuel`` per interval in W) and the node where it joins the
    plan (speeds in ``out``); ``inf`` when it falls under the crest minimum, meets a stop or never
    joins."""
    n = s.size
    vk = w[c]
    out[c] = vk
    dj = 0.0
    for j in range(c, n - 1):
        ds = s[j + 1] - s[j]
        dt_old = 2.0 * ds / (w[j] + w[j + 1]) if w[j] + w[j + 1] > 0.0 else 0.0
        vn = _coast_step(vk, ds, sin_g[j], cos_g[j], f0, f1, f2, mg, m_eff, aux_cut, amax)
        if vn >= w[j + 1]:  # back on the plan (by a little braking at most: no fuel)
            dj += beta[j] * (2.0 * ds / (vk + w[j + 1]) - dt_old) - fuel[j] * dt_old
            out[j + 1] = w[j + 1]
            return dj, j + 1
        if vn < _CREST_MIN_SPEED_MPS or w[j + 1] <= 0.0:
            return math.inf, j + 1
        dj += beta[j] * (2.0 * ds / (vk + vn) - dt_old) - fuel[j] * dt_old
        out[j + 1] = vn
        vk = vn
    return math.inf, n - 1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _crest_coasts(
    s: FloatArray, v: FloatArray, sin_g: FloatArray, cos_g: FloatArray, beta: FloatArray, f0: float, f1: float,
    f2: float, mg: float, m_eff: float, aux_cut: float, amax: float, b1: float, b2: float, b3: float,
) -> FloatArray:  # pragma: no cover - compiled; the fuel-model tests cover it
    """The pass of :func:`coast_over_crests` (nodes ``s``, plan speeds ``v``, per interval the
    grade's ``sin``/``cos`` and beta (W); the fitted fuel power ``b1 v + b2 u v + b3 u^2``)."""
    n = s.size
    w = v.copy()
    fuel = np.zeros(n - 1)
    pull = np.zeros(n - 1, dtype=np.bool_)
    brake = np.zeros(n - 1, dtype=np.bool_)
    for j in range(n - 1):
        ds = s[j + 1] - s[j]
        vm = 0.5 * (w[j] + w[j + 1])
        if ds <= 0.0 or vm <= 0.0:
            continue
        fw = _force(w[j], w[j + 1], ds, sin_g[j], cos_g[j], f0, f1, f2, mg, m_eff)
        if fw > 0.0:
            u = fw / m_eff
            fuel[j] = max(b1 * vm + b2 * u * vm + b3 * u * u, 0.0)
            pull[j] = True
        # Braking on a descent (more than coasting at cut-off takes): energy the crest could keep.
        brake[j] = sin_g[j] < 0.0 and fw < -aux_cut / max(vm, 0.5) - 1.0 - 100.0
    trial = np.empty(n)
    k = 0
    while k < n - 1:
        b = k
        while b < n - 1 and not brake[b]:
            b += 1
        if b >= n - 1:
            break
        nxt = b  # past the braking run
        while nxt < n - 1 and brake[nxt]:
            nxt += 1
        p1 = b - 1  # the engine's last pulling run before the braking: nodes p0..p1 may cut
        while p1 >= k and not pull[p1]:
            p1 -= 1
        if p1 < k:
            k = nxt
            continue
        p0 = p1
        while p0 > k and pull[p0 - 1]:
            p0 -= 1
        best_dj, best_c = 0.0, -1
        c = p1
        while c >= p0:
            dj, _ = _cut_cost(c, s, w, sin_g, cos_g, beta, fuel, f0, f1, f2, mg, m_eff, aux_cut, amax, trial)
            if dj == math.inf:
                break  # an earlier cut falls lower still
            if dj < best_dj:
                best_dj, best_c = dj, c
            elif best_c >= 0 and c < best_c - _CREST_PAST * _CREST_STEP:
                break
            c -= _CREST_STEP
        if best_c < 0:
            k = nxt
            continue
        h = _CREST_STEP // 2
        while h >= 1:  # halving steps around the best
            for c in (best_c - h, best_c + h):
                if p0 <= c <= p1:
                    dj, _ = _cut_cost(c, s, w, sin_g, cos_g, beta, fuel, f0, f1, f2, mg, m_eff, aux_cut, amax,
                                      trial)
                    if dj < best_dj:
                        best_dj, best_c = dj, c
                        break
            h //= 2
        _, m = _cut_cost(best_c, s, w, sin_g, cos_g, beta, fuel, f0, f1, f2, mg, m_eff, aux_cut, amax, trial)
        for j in range(best_c + 1, m):
            w[j] = trial[j]
        for j in range(best_c, m):  # the coasted intervals burn nothing now
            fuel[j] = 0.0
            pull[j] = False
        k = max(m, nxt)
    return w


def coast_over_crests(problem: PlanningProblem, model: SimplifiedModel, cycle: EcoCycle, s: FloatArray,
                      v: FloatArray) -> FloatArray:
    """Speeds (m/s) at the nodes ``s`` where the fuel is cut before a crest: wherever the plan ``v``
    brakes on a descent (after :func:`let_descents_run`, at the limit), the engine's last pulling
    run before it (the climb's full-power arc, or a cruise) is cut at the point that minimises the
    fitted fuel plus beta times the time, and the vehicle coasts from there over the crest and down
    until it is back on the plan. The kinetic energy goes into the climb instead of being braked
    away downhill; in the cut-off region the Hamiltonian is linear in ``u`` (module docstring), so
    the control is at a bound: pull, then coast. This is what DP does at a crest (the speed dips to
    gain it back downhill); the retune spends the time lost elsewhere."""
    route, veh, pref = problem.route, problem.vehicle, problem.preferences
    if s.size < 3 or not (route.grade_rad < 0).any():
        return v
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    starts = np.array([leg.start_m for leg in cycle.legs])
    leg_of = np.clip(np.searchsorted(starts, 0.5 * (s[:-1] + s[1:]), side="right") - 1, 0, len(cycle.legs) - 1)
    beta = np.asarray(cycle.time_weight_w, dtype=float)[leg_of]
    r = veh.road_load
    return np.asarray(_crest_coasts(
        s, v, np.ascontiguousarray(sin_g), np.ascontiguousarray(cos_g), np.ascontiguousarray(beta),
        r.f0_n, r.f1_n_per_mps, r.f2_n_per_mps2, veh.mass_kg * GRAVITY_MPS2, veh.effective_mass_kg,
        _cut_power_w(veh), pref.max_accel_mps2 * (1.0 - 1e-3), model.b1, model.b2, model.b3,
    ), dtype=float)
