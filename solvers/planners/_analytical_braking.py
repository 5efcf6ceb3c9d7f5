"""Decelerations of Dehkordi et al. (Sec. IV-B): regen-only PMP braking, blended braking
(Algorithm 1) and coasting-then-regen, on the analytical planner's fitted model.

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
from typing import Literal

import numpy as np
import numpy.typing as npt

from solvers.evaluate import interval_response
from solvers.planners._analytical_fit import SimplifiedModel
from solvers.vehicle import Vehicle

__all__ = ["BrakingModel", "Deceleration", "blended_braking", "coast_then_regen", "dehkordi_deceleration", "regen_only"]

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
        rest = distance_m - len1
        if rest <= 0:
            continue
        tail = regen_only(bm, float(v_r), vf, rest)
        if tail is None:
            continue
        s = np.concatenate([s1, len1 + tail.s_m[1:]])
        v = np.concatenate([v1, tail.speed_mps[1:]])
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
        rest = distance_m - len1
        if rest <= 0:
            break
        tail = regen_only(bm, float(v2), vf, rest)
        if tail is None:
            break
        if _min_decel(tail) >= _CRUISE_ACCEL_MPS2:
            s = np.concatenate([s1, len1 + tail.s_m[1:]])
            v = np.concatenate([vc, tail.speed_mps[1:]])
            return Deceleration(s, v, "coast_regen", mu=tail.mu, coast_m=len1)
    return plain


def _min_decel(dec: Deceleration) -> float:
    """Smallest |a| (m/s^2) over the profile's intervals."""
    ds = np.diff(dec.s_m)
    a = (dec.speed_mps[1:] ** 2 - dec.speed_mps[:-1] ** 2) / (2 * ds)
    return float(np.min(np.abs(a)))


def dehkordi_deceleration(bm: BrakingModel, v0: float, vf: float, distance_m: float) -> Deceleration:
    """Regen-only when it fits (with coasting first if it would cruise), blended otherwise."""
    dec = coast_then_regen(bm, v0, vf, distance_m)
    return dec if dec is not None else blended_braking(bm, v0, vf, distance_m)
