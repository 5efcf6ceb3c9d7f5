"""Decelerations of Dehkordi et al. (Sec. IV-B): regen-only PMP braking, blended braking
(Algorithm 1) and coasting-then-regen, on the analytical planner's fitted model, and their use
in an eco-cycle (:func:`apply_dehkordi_braking`, option ``braking = "dehkordi"``).

With ``P = b1 v + b2 u v + b3 u^2`` (eq. 4 of Wulf Ribelles et al., fitted), ``u = a + c(v)``,
``c(v) = F_res(v) / m_eff`` and ``psi = 0`` (eq. 19), ``H = 0`` and ``dH/da = 0`` give the
feedback law of eq. (14a)/(19) (derivation in docs/analytical.md)::

    a(v) = -sqrt((G(v) + mu v) / b3),   G(v) = b1 v + b2 v c(v) + b3 c(v)^2,   mu = lambda_s + eps,

clipped at the regen-only limit ``a_r(v) = -F_regen,max(v) / m_eff - c(v)`` and the comfort
deceleration ``-D``. The distance penalty ``mu`` is found by a line search (bisection on
``log(mu - mu*)``; ``mu*`` is where the law would cruise) so the deceleration ends in the given
distance. Profiles are distance profiles ``(s_m, speed_mps)`` from ``v0`` at 0 to ``vf`` at the
distance, for :func:`solvers.evaluate.evaluate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from solvers.evaluate import interval_response
from solvers.planners.analytical.cycle import EcoCycle
from solvers.planners.analytical.fit import SimplifiedModel
from solvers.planners.analytical.sampling import arc_lengths_m
from solvers.problem import PlanningProblem
from solvers.vehicle import Vehicle

__all__ = [
    "BrakingModel",
    "Deceleration",
    "apply_dehkordi_braking",
    "blended_braking",
    "coast_then_regen",
    "dehkordi_deceleration",
    "regen_only",
]

FloatArray = npt.NDArray[np.float64]
_N_SPEED = 600  # speed nodes of a deceleration's phase-plane integration
_CRUISE_ACCEL_MPS2 = 0.05  # |a| below this counts as cruising (Sec. IV-B.3's small epsilon)


@dataclass(frozen=True, slots=True)
class BrakingModel:
    """What the decelerations need: the fitted model, the vehicle (for the regen envelope and
    the energy), the comfort deceleration ``decel_mps2`` (> 0) and the grade (sin, cos)."""

    model: SimplifiedModel
    vehicle: Vehicle
    decel_mps2: float
    sin_grade: float = 0.0
    cos_grade: float = 1.0

    def resistance_mps2(self, v: FloatArray) -> FloatArray:
        """``c(v) = F_res(v) / m_eff`` (m/s^2)."""
        veh = self.vehicle
        f_res = np.asarray(veh.resistance_force_n(v, self.sin_grade, self.cos_grade), dtype=float)
        return f_res / veh.effective_mass_kg

    def regen_limit_mps2(self, v: FloatArray) -> FloatArray:
        """Hardest deceleration without the friction brake, ``a_r(v)`` (m/s^2, negative)."""
        veh = self.vehicle
        f_r = np.asarray(veh.powertrain.max_regen_wheel_force_n(np.maximum(v, 1e-3)), dtype=float)
        return -f_r / veh.effective_mass_kg - self.resistance_mps2(v)

    def g_w(self, v: FloatArray, c: FloatArray) -> FloatArray:
        """``G(v) = b1 v + b2 v c + b3 c^2`` (W)."""
        m = self.model
        return np.asarray(m.b1 * v + m.b2 * v * c + m.b3 * c * c, dtype=float)


@dataclass(frozen=True, slots=True, eq=False)
class Deceleration:
    """A deceleration as a distance profile (m, m/s), its kind, and the numbers that made it:
    ``mu`` (W/(m/s)), the blended entry speed (m/s), the coasting distance (m)."""

    s_m: FloatArray
    speed_mps: FloatArray
    kind: Literal["regen", "blended", "coast_regen", "max_decel"]
    mu: float | None = None
    entry_speed_mps: float | None = None
    coast_m: float = 0.0

    def recovered_j(self, vehicle: Vehicle, sin_grade: float = 0.0, cos_grade: float = 1.0) -> float:
        """Energy the motor returns to the battery over the profile (J, >= 0), on a constant grade."""
        return _recovered_j(vehicle, self.s_m, self.speed_mps, sin_grade, cos_grade)


def _recovered_j(
    vehicle: Vehicle, s: FloatArray, v: FloatArray, sin_grade: float = 0.0, cos_grade: float = 1.0
) -> float:
    ds = np.diff(s)
    dt = 2 * ds / (v[:-1] + v[1:])
    r = interval_response(vehicle, v[:-1], v[1:], dt, ds, sin_grade, cos_grade)
    return float(np.sum(np.maximum(-r.electric_power_w, 0.0) * dt))


def _profile(v: FloatArray, a: FloatArray, distance: float) -> tuple[FloatArray, FloatArray, float]:
    """Distance nodes for speeds ``v`` (descending) at accelerations ``a`` < 0: ``ds = v dv / |a|``."""
    integrand = v / np.maximum(-a, 1e-12)
    dv = -np.diff(v)
    seg = 0.5 * (integrand[:-1] + integrand[1:]) * dv
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if distance > 0 and total > 0:
        s = s * (distance / total)  # the trapezoid's error, spread over the profile
    return s, v, total


def regen_only(bm: BrakingModel, v0: float, vf: float, distance_m: float) -> Deceleration | None:
    """Eq. (19): regen-only PMP deceleration ``v0 -> vf`` (m/s) in ``distance_m``; None when
    even braking at the regen limit all the way needs more distance."""
    if not (v0 > vf >= 0 and distance_m > 0):
        return None
    b3 = bm.model.b3
    v = np.linspace(v0, vf, _N_SPEED)
    c = bm.resistance_mps2(v)
    g = bm.g_w(v, c)
    a_lo = np.maximum(bm.regen_limit_mps2(v), -bm.decel_mps2)
    if float(np.max(a_lo)) >= 0:  # the road itself would stop the vehicle harder than regen
        return None
    pos = v > 1e-9
    mu_star = float(np.max(-g[pos] / v[pos]))
    mu_sat = float(np.max((b3 * a_lo[pos] ** 2 - g[pos]) / v[pos]))
    span = max(mu_sat - mu_star, 1.0) * 4.0

    def dist(x: float) -> tuple[float, FloatArray]:
        mu = mu_star + math.exp(x)
        a = np.maximum(-np.sqrt(np.maximum(g + mu * v, 0.0) / b3), a_lo)
        return _profile(v, a, 0.0)[2], a

    x_hi = math.log(span)
    d_min, _ = dist(x_hi)
    if distance_m < d_min:
        return None
    x_lo = math.log(span) - 40.0  # mu within e^-40 of the cruise point: longer is cruising anyway
    lo, hi = x_lo, x_hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if dist(mid)[0] > distance_m:
            lo = mid
        else:
            hi = mid
    _, a = dist(hi)
    s, vv, _ = _profile(v, a, distance_m)
    return Deceleration(s, vv, "regen", mu=mu_star + math.exp(hi))


def blended_braking(bm: BrakingModel, v0: float, vf: float, distance_m: float, n_entry: int = 30) -> Deceleration:
    """Algorithm 1: friction-assisted entry along a line in the (v, a) plane from ``(v0, -D)``
    to a point ``(v_r, a_r(v_r))`` of the regen-only boundary (eq. 20-24), then the regen-only
    PMP (eq. 19) for the rest; the entry point is the grid point that recovers the most energy."""
    d = bm.decel_mps2
    best: Deceleration | None = None
    best_e = -math.inf
    for v_r in np.linspace(vf, v0, n_entry + 2)[1:-1]:
        a_r = float(bm.regen_limit_mps2(np.array([v_r]))[0])
        if a_r <= -d or a_r >= 0:
            continue
        k = (-d - a_r) / (v0 - v_r)  # slope of eq. (20)
        v1 = np.linspace(v0, v_r, 200)
        a1 = a_r + k * (v1 - v_r)
        s1, _, len1 = _profile(v1, a1, 0.0)
        joined = _then_regen(bm, s1, v1, len1, float(v_r), vf, distance_m)
        if joined is None:
            continue
        tail, s, v = joined
        e = _recovered_j(bm.vehicle, s, v, bm.sin_grade, bm.cos_grade)
        if e > best_e:
            best_e = e
            best = Deceleration(s, v, "blended", mu=tail.mu, entry_speed_mps=float(v_r))
    if best is not None:
        return best
    # No entry point leaves room for the regen-only arc: brake at the comfort limit throughout.
    v = np.linspace(v0, vf, _N_SPEED)
    s, vv, _ = _profile(v, np.full(v.size, -d), distance_m)
    return Deceleration(s, vv, "max_decel")


def coast_then_regen(
    bm: BrakingModel, v0: float, vf: float, distance_m: float, n_coast: int = 40
) -> Deceleration | None:
    """Sec. IV-B.3: coast (T = 0, ``a = -c(v)``) first, then the regen-only PMP, with the
    shortest coasting (grid search on the coasting end speed, i.e. the coasting time) that
    leaves no low-speed cruise (|a| >= 0.05 m/s^2 throughout). None when regen-only is
    infeasible; the plain regen-only profile when it does not cruise."""
    plain = regen_only(bm, v0, vf, distance_m)
    if plain is None or _min_decel(plain) >= _CRUISE_ACCEL_MPS2:
        return plain
    for v2 in np.linspace(v0, vf, n_coast + 2)[1:-1]:
        vc = np.linspace(v0, float(v2), 200)
        cc = bm.resistance_mps2(vc)
        if float(np.min(cc)) <= 0:
            return plain  # downhill: coasting does not slow the vehicle
        s1, _, len1 = _profile(vc, -cc, 0.0)
        joined = _then_regen(bm, s1, vc, len1, float(v2), vf, distance_m)
        if joined is None:
            break
        tail, s, v = joined
        if _min_decel(tail) >= _CRUISE_ACCEL_MPS2:
            return Deceleration(s, v, "coast_regen", mu=tail.mu, coast_m=len1)
    return plain


def _then_regen(
    bm: BrakingModel, s1: FloatArray, v1: FloatArray, len1: float, v_entry: float, vf: float, distance_m: float
) -> tuple[Deceleration, FloatArray, FloatArray] | None:
    """The regen-only PMP from ``v_entry`` to ``vf`` over what a first piece (nodes ``s1``, ``v1``,
    ``len1`` m long) leaves of ``distance_m``, and the joined nodes; None when nothing is left or
    regeneration alone cannot stop in the rest."""
    rest = distance_m - len1
    if rest <= 0:
        return None
    tail = regen_only(bm, v_entry, vf, rest)
    if tail is None:
        return None
    return tail, np.concatenate([s1, len1 + tail.s_m[1:]]), np.concatenate([v1, tail.speed_mps[1:]])


def _min_decel(dec: Deceleration) -> float:
    """Smallest |a| (m/s^2) over the profile's intervals."""
    ds = np.diff(dec.s_m)
    a = (dec.speed_mps[1:] ** 2 - dec.speed_mps[:-1] ** 2) / (2 * ds)
    return float(np.min(np.abs(a)))


def dehkordi_deceleration(bm: BrakingModel, v0: float, vf: float, distance_m: float) -> Deceleration:
    """Regen-only when it fits (with coasting first if it would cruise), blended otherwise."""
    dec = coast_then_regen(bm, v0, vf, distance_m)
    return dec if dec is not None else blended_braking(bm, v0, vf, distance_m)


# --- in the eco-cycle ------------------------------------------------------------------------


def _braking_entry(
    cycle: EcoCycle, k: int, s: FloatArray, v: FloatArray
) -> tuple[float, float] | None:
    """Where leg ``k``'s braking manoeuvre starts (m) and its entry speed (m/s): the end of its
    last CS arc, or the leg start for a leg that slows down all the way; None for neither."""
    leg, sol, cap = cycle.legs[k], cycle.solutions[k], cycle.cap_mps[k]
    if leg.climb is not None:
        return None  # a full-power arc, not a deceleration
    v_start, vf = cycle.boundary_speed_mps[k], cycle.boundary_speed_mps[k + 1]
    last_cs = max((i for i, arc in enumerate(sol.arcs) if arc[0] == "CS"), default=-1)
    if last_cs >= 0:
        if last_cs == len(sol.arcs) - 1 or vf >= cap - 1e-9:
            return None
        lengths = arc_lengths_m(sol.arcs)
        f = leg.length_m / sum(lengths)
        return leg.start_m + f * sum(lengths[: last_cs + 1]), cap
    # No cruise: only a leg that slows down all the way is a braking manoeuvre of its own.
    j0 = int(np.searchsorted(s, leg.start_m - 1e-9, side="left"))
    j1 = int(np.searchsorted(s, leg.end_m + 1e-9, side="right"))
    if vf >= v_start - 1e-9 or np.any(np.diff(v[j0:j1]) > 1e-9):
        return None
    return leg.start_m, v_start


def apply_dehkordi_braking(
    problem: PlanningProblem, cycle: EcoCycle, model: SimplifiedModel, s: FloatArray, v: FloatArray
) -> tuple[FloatArray, FloatArray, list[dict[str, Any]]]:
    """Replace each deceleration that follows a CS arc, and each leg that is one deceleration
    from start to end, by Dehkordi et al.'s braking over the same distance (from the CS end, or
    the leg start, to the leg end); returns the new nodes ``(s_m, speed_mps)`` and a report."""
    route, pref = problem.route, problem.preferences
    pieces_s: list[FloatArray] = []
    pieces_v: list[FloatArray] = []
    report: list[dict[str, Any]] = []
    cursor = 0
    for k, leg in enumerate(cycle.legs):
        entry_cap = _braking_entry(cycle, k, s, v)
        if entry_cap is None or leg.end_m - entry_cap[0] <= 1e-6:
            continue
        entry, cap = entry_cap
        vf = cycle.boundary_speed_mps[k + 1]
        sin_g, cos_g = route.mean_sin_cos(np.array([entry]), np.array([leg.end_m]))
        bm = BrakingModel(model, problem.vehicle, pref.max_decel_mps2, float(sin_g[0]), float(cos_g[0]))
        dec = dehkordi_deceleration(bm, cap, vf, leg.end_m - entry)
        i0 = int(np.searchsorted(s, entry, side="right"))  # first node after the entry
        i1 = int(np.searchsorted(s, leg.end_m - 1e-9, side="left"))  # the leg's end node
        pieces_s += [s[cursor:i0], entry + dec.s_m[1:-1]]
        pieces_v += [v[cursor:i0], dec.speed_mps[1:-1]]
        cursor = i1
        report.append(
            {"start_m": entry, "end_m": leg.end_m, "kind": dec.kind, "entry_speed_mps": dec.entry_speed_mps,
             "coast_m": dec.coast_m}
        )
    pieces_s.append(s[cursor:])
    pieces_v.append(v[cursor:])
    s_new, v_new = np.concatenate(pieces_s), np.concatenate(pieces_v)
    keep = np.concatenate([np.diff(s_new) > 1e-7, [True]])
    keep[0] = True
    return s_new[keep], v_new[keep], report
