"""Planner ``analytical``: closed-form PMP eco-driving (Wulf Ribelles et al., ECC 2021).

Pipeline (``docs/analytical.md`` has the derivations):

1. Fit the simplified model ``c0, b1, b2, b3`` (eq. 4/6) to the vehicle's evaluation model
   (:mod:`._analytical_fit`); the RMSE goes to ``solver.extras["fit_rmse_kw"]``.
2. Cut the route into sub-trips at limit changes and stops (``Route.subtrips``, eq. 20 for the
   final speeds), replace limits above the optimal cruise speed of eq. (22), and make the
   boundary speeds reachable at the input limits (a forward/backward pass).
3. Solve each sub-trip in closed form with free final time (:mod:`._analytical_modes`), the mode
   sequence chosen by checking the active constraints successively.
4. The time weight beta: the user's ``time_weight_w``; or tuned (bracketed root find,
   ``_time_weight.tune_time_weight``) to ``target_trip_time_s`` / ``max_trip_time_s``; on a
   route from a reference cycle, eq. (21) with epsilon tuned so the trip time matches the
   cycle within 0.2 %; with ``speed_reduction`` tau alone, Dehkordi et al.'s eq. (17) psi for
   the preferred speed ``v_c = (1 - tau) V`` of each sub-trip; otherwise tuned to the heuristic
   baseline's trip time (plans are compared at equal trip time).
5. Sample every sub-trip's ``v(t)`` onto a distance grid (``ds_m``) and score it with
   :func:`solvers.evaluate.evaluate`.

Speed (``docs/analytical.md`` Sec. 7): the closed forms, the sampling and the evaluation run as
compiled passes over arrays; Python objects per arc are made only for the final plan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from solvers.baselines import baseline
from solvers.errors import InfeasibleRouteError, PlannerError, ProblemError
from solvers.evaluate import evaluate
from solvers.plan import CancelCheck, Plan, ProgressCallback, SolverStats
from solvers.planners._analytical_braking import BrakingModel, dehkordi_deceleration
from solvers.planners._analytical_fit import (
    CruiseTable,
    SimplifiedModel,
    cruise_time_weight_w,
    fit_simplified_model,
    mean_speed_from_time_weight_mps,
    optimal_cruise_speed_mps,
    time_weight_from_mean_speed_w,
)
from solvers.planners._analytical_modes import (
    SubTripInfeasibleError,
    SubTripSolution,
    SubTripTable,
    solve_subtrip,
    solve_subtrips_table,
)
from solvers.planners._options import parse_options
from solvers.planners._time_weight import TRIP_TIME_RTOL, tune_time_weight
from solvers.problem import PlanningProblem
from solvers.status import Status
from solvers.vehicle import GRAVITY_MPS2, Vehicle

NAME = "analytical"

__all__ = ["NAME", "AnalyticalOptions", "EcoCycle", "Leg", "plan", "prepare_legs", "solve_eco_cycle"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BRAKING_MODES = ("closed_form", "dehkordi")
# Boundary speeds are made reachable over this share of a sub-trip, so that no sub-trip sits at
# the minimum-time limit (where the family parameter runs to infinity).
_REACH_SHARE = 0.995
# After tuning on the closed-form trip time, the evaluated (sampled) trip time is checked; a
# second pass corrects the target when they differ by more than this share of the tolerance.
_RETUNE_SHARE = 0.5
# Corrections of that kind at most; Dehkordi braking (time-blind, psi = 0) moves the sampled time
# furthest from the closed form's, and takes up to about four.
_RETUNE_ROUNDS = 6
# The least acceleration (m/s^2) the motors must have in hand at a speed the planner cruises at.
_MIN_MOTOR_ACCEL_MPS2 = 0.05
_FASTEST_BETA_W = 1e9  # the top of tune_time_weight's bracket: the minimum-time limit


@dataclass(frozen=True, slots=True)
class AnalyticalOptions:
    """Options of the analytical planner (SI units).

    ``ds_m``: output grid step (m, default 1.0); each closed-form arc is sampled with at least
    one node per ``ds_m`` of distance.
    ``cruise_speed``: apply the optimal cruise speed of eq. (22) (default True): limits above
    ``argmin_v (P(v) + z beta) / v`` are replaced by it.
    ``cruise_weight_scale``: ``z`` of eq. (22) (dimensionless, default 1.0; 1 makes eq. 22 the
    cost per metre of the OCP itself).
    ``epsilon_mps``: fixed epsilon of eq. (21) (m/s) for routes from a reference cycle; None
    (default) tunes it to the cycle's duration.
    ``traction_margin``: share of the traction envelope the planner plans with (default 0.98),
    so the sampled profile stays inside the envelope.
    ``fit_speed_points`` / ``fit_accel_points``: grid of the model fit (default 40 x 40).
    ``braking``: ``"closed_form"`` (default: the PA/MD arcs of Wulf Ribelles et al.) or
    ``"dehkordi"``: every deceleration that follows a cruise (CS) is replaced, over the same
    distance, by Dehkordi et al.'s regen-only PMP braking (eq. 19, with the coasting-then-regen
    heuristic of Sec. IV-B.3 when it would cruise at low speed), or by blended braking
    (Algorithm 1) where regeneration alone cannot stop in that distance.
    """

    ds_m: float = field(
        default=1.0,
        metadata={"description": "Output grid step (m, default 1.0): each closed-form arc gets at least one node "
                  "per ds_m of its distance."},
    )
    cruise_speed: bool = field(
        default=True,
        metadata={"description": "Apply the optimal cruise speed of Wulf Ribelles et al. eq. (22) (default true): "
                  "limits above argmin_v (P(v) + z beta)/v are replaced by it."},
    )
    cruise_weight_scale: float = field(
        default=1.0, metadata={"description": "z of eq. (22) (dimensionless, default 1.0)."}
    )
    epsilon_mps: float | None = field(
        default=None,
        metadata={"description": "Fixed epsilon of eq. (21) (m/s) on routes from a reference cycle; null "
                  "(default) tunes it so the trip time matches the cycle within 0.2 %."},
    )
    traction_margin: float = field(
        default=0.98,
        metadata={"description": "Share of the traction envelope planned with (default 0.98), so the sampled "
                  "profile stays inside it."},
    )
    fit_speed_points: int = field(
        default=40, metadata={"description": "Speeds in the grid of the model fit (default 40)."}
    )
    fit_accel_points: int = field(
        default=40, metadata={"description": "Accelerations per speed in the grid of the model fit (default 40)."}
    )
    braking: str = field(
        default="closed_form",
        metadata={"description": "'closed_form' (default: the PA/MD arcs of Wulf Ribelles et al.) or 'dehkordi': "
                  "decelerations after a cruise use Dehkordi et al.'s regen-only PMP braking (eq. 19, coasting "
                  "first when it would cruise at low speed) or blended braking (Algorithm 1)."},
    )

    def __post_init__(self) -> None:
        if not (isinstance(self.ds_m, int | float) and math.isfinite(self.ds_m) and 0.05 <= self.ds_m <= 100):
            raise ProblemError(f"must be in [0.05, 100] m; got {self.ds_m!r}", ("ds_m",))
        if not isinstance(self.cruise_speed, bool):
            raise ProblemError(f"must be true or false; got {self.cruise_speed!r}", ("cruise_speed",))
        if not (math.isfinite(self.cruise_weight_scale) and self.cruise_weight_scale >= 0):
            raise ProblemError(f"must be >= 0; got {self.cruise_weight_scale!r}", ("cruise_weight_scale",))
        if self.epsilon_mps is not None and not math.isfinite(self.epsilon_mps):
            raise ProblemError(f"must be a finite number of m/s; got {self.epsilon_mps!r}", ("epsilon_mps",))
        if not (math.isfinite(self.traction_margin) and 0.5 <= self.traction_margin <= 1.0):
            raise ProblemError(f"must be in [0.5, 1]; got {self.traction_margin!r}", ("traction_margin",))
        if self.braking not in BRAKING_MODES:
            raise ProblemError(f"must be one of {list(BRAKING_MODES)}; got {self.braking!r}", ("braking",))
        for name in ("fit_speed_points", "fit_accel_points"):
            n = getattr(self, name)
            if not (isinstance(n, int) and 3 <= n <= 500):
                raise ProblemError(f"must be a whole number from 3 to 500; got {n!r}", (name,))


@dataclass(frozen=True, slots=True)
class Leg:
    """One sub-trip as the closed forms see it: place (m), limit (m/s), input limits as
    accelerations (m/s^2), ``c0`` with the sub-trip's mean grade (m/s^2), stop and dwell (s)."""

    start_m: float
    end_m: float
    limit_mps: float
    accel_mps2: float
    decel_mps2: float
    c0_mps2: float
    ends_at_stop: bool
    dwell_s: float

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m


@dataclass(frozen=True, slots=True, eq=False)
class EcoCycle:
    """The closed-form plan: per-leg solutions (``table``, as arrays; ``solutions`` as objects),
    boundary speeds (m/s), caps (m/s), beta (W), the cruise speed (m/s) and the trip time (s)."""

    legs: tuple[Leg, ...]
    table: SubTripTable
    boundary_speed_mps: tuple[float, ...]
    cap_mps: tuple[float, ...]
    time_weight_w: tuple[float, ...]
    cruise_speed_mps: float | None
    trip_time_s: float
    # The SubTripSolution objects, built on first use: a tuning solve needs only the trip time.
    _solutions: list[tuple[SubTripSolution, ...]] = field(default_factory=list, init=False, repr=False)

    @property
    def solutions(self) -> tuple[SubTripSolution, ...]:
        """One :class:`SubTripSolution` per leg (what ``solve_subtrip`` gives for it)."""
        if not self._solutions:
            self._solutions.append(tuple(self.table.solutions()))
        return self._solutions[0]


class _CancelledError(Exception):
    pass


# --- preparation ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _MotorReach:
    """The acceleration (m/s^2) the motors have in hand up to each speed ``v`` (m/s, 64 points up
    to a limit) on a grade, capped at the comfort limit, and what follows from it alone."""

    v: FloatArray
    acc: FloatArray
    f_need: float  # road load at standstill (N)
    f_give: float  # traction at standstill (N)
    ok: npt.NDArray[np.bool_]  # enough acceleration in hand, and moving
    any_ok: bool
    comfort_binds: bool  # at the limit itself the comfort limit binds
    v_top: float
    a_top: float

    @classmethod
    def build_all(
        cls, veh: Vehicle, keys: Sequence[tuple[float, float]], traction_margin: float, max_accel_mps2: float
    ) -> dict[tuple[float, float], _MotorReach]:
        """One vectorised pass for all ``(limit_mps, sin_max)`` keys (row k is what a pass for
        key k alone gives: the same elementwise operations)."""
        m_eff = veh.effective_mass_kg
        lim = np.array([k[0] for k in keys], dtype=float)
        sin_max = np.array([k[1] for k in keys], dtype=float)[:, None]
        v = np.linspace(np.zeros(lim.size), lim, 64, axis=1)
        f_max = veh.powertrain.max_wheel_force_n(np.maximum(v, 1e-3)) * traction_margin
        f_res = veh.resistance_force_n(v, sin_max, np.sqrt(1.0 - sin_max * sin_max))
        acc = np.minimum(np.minimum.accumulate((f_max - f_res) / m_eff, axis=1), max_accel_mps2)
        ok = (acc >= _MIN_MOTOR_ACCEL_MPS2) & (v > 0)
        any_ok = [bool(x) for x in np.asarray(ok.any(axis=1)).ravel()]
        binds = [bool(x) for x in ok[:, -1] & (acc[:, -1] >= max_accel_mps2 - 1e-12)]
        f_need, f_give = f_res[:, 0].tolist(), f_max[:, 0].tolist()
        v_top, a_top = v[:, -1].tolist(), acc[:, -1].tolist()
        return {
            key: cls(v[n], acc[n], f_need[n], f_give[n], ok[n], any_ok[n], binds[n], v_top[n], a_top[n])
            for n, key in enumerate(keys)
        }


def prepare_legs(problem: PlanningProblem, model: SimplifiedModel, traction_margin: float = 0.98) -> tuple[Leg, ...]:
    """The sub-trips with their input limits: ``A`` is the smaller of the comfort limit and what
    the motors give at every speed up to the limit on the steepest grade of the sub-trip;
    ``D`` is the comfort deceleration (the friction brake makes up what regeneration cannot)."""
    route, veh, pref = problem.route, problem.vehicle, problem.preferences
    m_eff = veh.effective_mass_kg
    subs = route.subtrips()
    starts = np.array([sub.start_m for sub in subs])
    ends = np.array([sub.end_m for sub in subs])
    sin_mean, _ = route.mean_sin_cos(starts, ends)
    seg_a = route.segment_at(starts)
    seg_b = route.segment_at(np.maximum(ends - 1e-6, starts))
    sin_seg = np.sin(route.grade_rad).tolist()
    seg_a_l, seg_b_l, sin_mean_l = seg_a.tolist(), seg_b.tolist(), sin_mean.tolist()
    # Per (limit, steepest grade): the envelope and what does not depend on the sub-trip's length
    # (a WLTC has 77 sub-trips but 5 such keys; the per-sub-trip work is then a few float ops).
    keys = [(sub.speed_limit_mps, max(sin_seg[seg_a_l[i] : seg_b_l[i] + 1])) for i, sub in enumerate(subs)]
    motor_acc = _MotorReach.build_all(veh, list(dict.fromkeys(keys)), traction_margin, pref.max_accel_mps2)
    legs: list[Leg] = []
    n_subs = len(subs)
    for i, sub in enumerate(subs):
        reach = motor_acc[keys[i]]
        v, acc, f_need, f_give = reach.v, reach.acc, reach.f_need, reach.f_give
        # Speeds the sub-trip must reach (a fixed start or end speed) bound its cap from below.
        need = max(problem.v0 if i == 0 else 0.0, problem.vf if i == n_subs - 1 else 0.0)
        ok = reach.ok if need <= 0.0 else reach.ok & (v >= need - 1e-9)
        any_ok = reach.any_ok if need <= 0.0 else bool(ok.any())
        if not any_ok and need > 0 and reach.any_ok:
            k_need = int(np.searchsorted(v, need - 1e-9))
            raise InfeasibleRouteError(
                f"the boundary speed {need * 3.6:.1f} km/h of the sub-trip s_m={sub.start_m:.1f}..{sub.end_m:.1f} "
                f"cannot be held on its grade: the motors have {float(acc[min(k_need, acc.size - 1)]):.3f} m/s^2 in "
                f"hand there; the analytical planner needs {_MIN_MOTOR_ACCEL_MPS2:g}",
                s_m=sub.start_m,
                constraint="traction_force",
                needed=_MIN_MOTOR_ACCEL_MPS2,
                limit=float(acc[min(k_need, acc.size - 1)]),
            )
        if not any_ok:
            raise InfeasibleRouteError(
                f"the motors cannot climb the grade between s_m={sub.start_m:.1f} and {sub.end_m:.1f}: at "
                f"standstill the road needs {f_need:.0f} N, the powertrain gives {f_give:.0f} N",
                s_m=sub.start_m,
                constraint="traction_force",
                needed=f_need,
                limit=f_give,
            )
        if reach.comfort_binds and reach.v_top >= need - 1e-9:  # i.e. ok[-1] with the need
            v_cap, a_cap = reach.v_top, reach.a_top  # the comfort limit binds: nothing to trade
        else:
            # One acceleration limit per sub-trip: trade the cap against the acceleration it
            # allows, by the minimum time to cover the sub-trip from rest (accelerate, cruise).
            vc, ac = v[ok], acc[ok]
            length = sub.end_m - sub.start_m
            t_min = np.where(
                vc * vc / (2 * ac) <= length, vc / (2 * ac) + length / vc, np.sqrt(2 * length / ac)
            )
            n = int(np.argmin(t_min))
            v_cap, a_cap = float(vc[n]), float(ac[n])
        legs.append(
            Leg(
                start_m=sub.start_m,
                end_m=sub.end_m,
                limit_mps=v_cap,
                accel_mps2=a_cap,
                decel_mps2=pref.max_decel_mps2,
                c0_mps2=model.c0_mps2 + GRAVITY_MPS2 * veh.mass_kg * sin_mean_l[i] / m_eff,
                ends_at_stop=sub.ends_at_stop,
                dwell_s=sub.dwell_s,
            )
        )
    return tuple(legs)


def _boundary_speeds(problem: PlanningProblem, legs: Sequence[Leg], caps: Sequence[float]) -> list[float]:
    """Eq. (20) on the capped limits, then made reachable at the input limits."""
    n = len(legs)
    b = [0.0] * (n + 1)
    fixed = [False] * (n + 1)
    b[0], fixed[0] = problem.v0, True
    for i, leg in enumerate(legs):
        if i == n - 1:
            b[i + 1], fixed[i + 1] = (0.0 if leg.ends_at_stop else problem.vf), True
        elif leg.ends_at_stop:
            b[i + 1], fixed[i + 1] = 0.0, True
        else:
            b[i + 1] = min(caps[i], caps[i + 1])
    for i, leg in enumerate(legs):  # forward: can the vehicle get that fast?
        reach = math.sqrt(b[i] * b[i] + 2.0 * leg.accel_mps2 * leg.length_m * _REACH_SHARE)
        if b[i + 1] > reach:
            if fixed[i + 1]:
                full = math.sqrt(b[i] * b[i] + 2.0 * leg.accel_mps2 * leg.length_m)
                raise InfeasibleRouteError(
                    f"the final speed {b[i + 1] * 3.6:.2f} km/h at s_m={leg.end_m:.1f} cannot be reached: from "
                    f"{b[i] * 3.6:.2f} km/h at {leg.accel_mps2:.2f} m/s^2 the most is {full * 3.6:.2f} km/h",
                    s_m=leg.end_m,
                    constraint="final_speed",
                    needed=b[i + 1],
                    limit=full,
                )
            b[i + 1] = reach
    for i in range(n - 1, -1, -1):  # backward: can it slow down in time?
        leg = legs[i]
        reach = math.sqrt(b[i + 1] * b[i + 1] + 2.0 * leg.decel_mps2 * leg.length_m * _REACH_SHARE)
        if b[i] > reach:
            if fixed[i]:
                need = (b[i] ** 2 - b[i + 1] ** 2) / (2.0 * leg.length_m)
                raise InfeasibleRouteError(
                    f"from {b[i] * 3.6:.1f} km/h at s_m={leg.start_m:.1f} the vehicle cannot slow to "
                    f"{b[i + 1] * 3.6:.1f} km/h by s_m={leg.end_m:.1f}: that needs a deceleration of {need:.2f} "
                    f"m/s^2; max_decel_mps2 is {leg.decel_mps2:g}",
                    s_m=leg.end_m,
                    constraint="max_decel",
                    needed=need,
                    limit=leg.decel_mps2,
                    loc=("preferences", "max_decel_mps2"),
                )
            b[i] = reach
    return b


def solve_eco_cycle(
    problem: PlanningProblem,
    legs: Sequence[Leg],
    model: SimplifiedModel,
    time_weight_w: float | Sequence[float],
    caps: Sequence[float],
    cruise_speed_mps: float | None = None,
) -> EcoCycle:
    """Closed-form solutions of every leg for beta (W; one value or one per leg) under the speed
    caps ``caps`` (m/s per leg; the optimal cruise speed already applied)."""
    n = len(legs)
    betas = [float(time_weight_w)] * n if isinstance(time_weight_w, int | float) else [float(b) for b in time_weight_w]
    caps = list(caps)
    caps[0] = max(caps[0], problem.v0)
    caps[-1] = max(caps[-1], problem.vf)
    b = _boundary_speeds(problem, legs, caps)
    b3 = model.b3
    lengths = [leg.length_m for leg in legs]
    ks = [max(betas[i] / b3 + leg.c0_mps2 * leg.c0_mps2, 1e-9) for i, leg in enumerate(legs)]
    try:
        # All legs in one compiled pass (solve_subtrip leg by leg gives the same, ~10x slower).
        table = solve_subtrips_table(
            lengths, b[:-1], b[1:], caps, [leg.accel_mps2 for leg in legs], [leg.decel_mps2 for leg in legs], ks
        )
    except SubTripInfeasibleError:  # the boundary pass should make this unreachable; name the leg
        for i, leg in enumerate(legs):
            try:
                solve_subtrip(lengths[i], b[i], b[i + 1], caps[i], leg.accel_mps2, leg.decel_mps2, ks[i])
            except SubTripInfeasibleError as err:
                raise InfeasibleRouteError(
                    f"sub-trip s_m={leg.start_m:.1f}..{leg.end_m:.1f}: {err}",
                    s_m=leg.start_m,
                    constraint="distance",
                    needed=err.needed_m,
                    limit=err.length_m,
                ) from None
        raise
    total = problem.route.initial_dwell_s
    for t_leg, leg in zip(table.scalars[:, 0].tolist(), legs, strict=True):
        total += t_leg + leg.dwell_s
    return EcoCycle(tuple(legs), table, tuple(b), tuple(caps), tuple(betas), cruise_speed_mps, total)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _expand_arcs(
    dur: FloatArray,
    v0s: FloatArray,
    a0s: FloatArray,
    jks: FloatArray,
    counts: IntArray,
    starts: FloatArray,
    scale: FloatArray,
    caps: FloatArray,
    end_arc: IntArray,
    end_s: FloatArray,
    end_v: FloatArray,
    v_start: float,
    s_out: FloatArray,
    v_out: FloatArray,
) -> int:  # pragma: no cover - compiled; the sampling tests cover it
    """Nodes of every arc (``counts[a]`` uniform in time, the last at the arc's end) after a first
    node ``(0, v_start)``; the last node of arc ``end_arc[l]`` is leg ``l``'s end ``(end_s, end_v)``.
    Interior nodes within 1e-7 m of the next are dropped (rounding). Returns the node count."""
    n_tot = s_out.size
    s_tmp = np.empty(n_tot)
    v_tmp = np.empty(n_tot)
    is_end = np.zeros(n_tot, dtype=np.bool_)
    s_tmp[0] = 0.0
    v_tmp[0] = v_start
    o = 1
    leg = 0
    for arc in range(dur.size):
        d, vs, a, j, c = dur[arc], v0s[arc], a0s[arc], jks[arc], counts[arc]
        st, f, cap = starts[arc], scale[arc], caps[arc]
        for i in range(c):
            q = (i + 1) / c
            tau = d * q
            s_tmp[o] = st + f * tau * (vs + tau * (0.5 * a + tau * j / 6.0))
            x = vs + tau * (a + 0.5 * j * tau)
            v_tmp[o] = min(max(x, 0.0), cap)
            o += 1
        if leg < end_arc.size and end_arc[leg] == arc:
            s_tmp[o - 1] = end_s[leg]
            v_tmp[o - 1] = end_v[leg]
            is_end[o - 1] = True
            leg += 1
    n = 0
    for i in range(o):
        # keep the first node, every leg end and each node clear of the next one
        if i == 0 or i == o - 1 or is_end[i] or s_tmp[i + 1] - s_tmp[i] > 1e-7:
            s_out[n] = s_tmp[i]
            v_out[n] = v_tmp[i]
            n += 1
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _arcs_from_table(
    arcs: FloatArray,
    n_arcs: IntArray,
    leg_start: FloatArray,
    leg_length: FloatArray,
    leg_cap: FloatArray,
    ds_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """The per-arc inputs of :func:`_expand_arcs` from the arc table, as ``sample_profile``'s
    Python loop computes them (same expressions, same summation order)."""  # pragma: no cover
    n_tot = 0
    for i in range(n_arcs.size):
        n_tot += n_arcs[i]
    dur, v0s, a0s, jks = np.empty(n_tot), np.empty(n_tot), np.empty(n_tot), np.empty(n_tot)
    counts = np.empty(n_tot, dtype=np.int64)
    starts, scale, caps = np.empty(n_tot), np.empty(n_tot), np.empty(n_tot)
    end_arc = np.empty(n_arcs.size, dtype=np.int64)
    o = 0
    for i in range(n_arcs.size):
        c = n_arcs[i]
        total = 0.0
        for q in range(c):
            d, vs, a, j = arcs[i, q, 0], arcs[i, q, 1], arcs[i, q, 2], arcs[i, q, 3]
            total += vs * d + 0.5 * a * d * d + j * d * d * d / 6.0
        f = leg_length[i] / total if total > 0 else 1.0
        local = 0.0
        for q in range(c):
            d, vs, a, j = arcs[i, q, 0], arcs[i, q, 1], arcs[i, q, 2], arcs[i, q, 3]
            length = vs * d + 0.5 * a * d * d + j * d * d * d / 6.0
            dur[o], v0s[o], a0s[o], jks[o] = d, vs, a, j
            counts[o] = max(1, math.ceil(length / ds_m))
            starts[o] = leg_start[i] + local * f
            scale[o] = f
            caps[o] = leg_cap[i]
            local += length
            o += 1
        end_arc[i] = o - 1
    return dur, v0s, a0s, jks, counts, starts, scale, caps, end_arc


def sample_profile(cycle: EcoCycle, ds_m: float) -> tuple[FloatArray, FloatArray]:
    """Nodes ``(s_m, speed_mps)`` of the closed-form trajectories: each arc is sampled uniformly
    in time with at least one node per ``ds_m`` of its distance; leg ends are exact nodes."""
    dur_a, v0_a, a0_a, j_a, cnt_a, start_a, scale_a, cap_a, end_a = _arcs_from_table(
        cycle.table.arcs, cycle.table.n_arcs, np.array([leg.start_m for leg in cycle.legs]),
        np.array([leg.length_m for leg in cycle.legs]), np.array(cycle.cap_mps, dtype=float), float(ds_m),
    )
    n_tot = int(cnt_a.sum()) + 1
    s_out = np.empty(n_tot)
    v_out = np.empty(n_tot)
    n = _expand_arcs(
        dur_a, v0_a, a0_a, j_a, cnt_a, start_a, scale_a, cap_a, end_a,
        np.array([leg.end_m for leg in cycle.legs]), np.array(cycle.boundary_speed_mps[1:], dtype=float),
        float(cycle.boundary_speed_mps[0]), s_out, v_out,
    )
    return s_out[:n], v_out[:n]


def _arcs_from_solutions(
    cycle: EcoCycle, ds_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """The per-arc inputs of :func:`_expand_arcs` from the solutions' arc tuples."""
    dur: list[float] = []
    v0s: list[float] = []
    a0s: list[float] = []
    jks: list[float] = []
    counts: list[int] = []
    starts: list[float] = []
    scale: list[float] = []
    caps: list[float] = []
    end_arc: list[int] = []
    ceil = math.ceil
    for leg, sol, cap in zip(cycle.legs, cycle.solutions, cycle.cap_mps, strict=True):
        arcs = sol.arcs
        arc_len = [vs * d + 0.5 * a * d * d + j * d * d * d / 6.0 for _, d, vs, a, j in arcs]
        total = sum(arc_len)
        f = leg.length_m / total if total > 0 else 1.0
        local = 0.0
        start_m = leg.start_m
        for (_, d, vs, a, j), length in zip(arcs, arc_len, strict=True):
            dur.append(d)
            v0s.append(vs)
            a0s.append(a)
            jks.append(j)
            counts.append(max(1, ceil(length / ds_m)))
            starts.append(start_m + local * f)
            local += length
        scale += [f] * len(arcs)
        caps += [cap] * len(arcs)
        end_arc.append(len(dur) - 1)
    return (
        np.array(dur), np.array(v0s), np.array(a0s), np.array(jks), np.array(counts, dtype=np.int64),
        np.array(starts), np.array(scale), np.array(caps), np.array(end_arc, dtype=np.int64),
    )


def apply_dehkordi_braking(
    problem: PlanningProblem, cycle: EcoCycle, model: SimplifiedModel, s: FloatArray, v: FloatArray
) -> tuple[FloatArray, FloatArray, list[dict[str, Any]]]:
    """Replace each deceleration that follows a CS arc, and each leg that is one deceleration
    from start to end, by Dehkordi et al.'s braking over the same distance (from the CS end, or
    the leg start, to the leg end); returns the new nodes and a report."""
    route, pref = problem.route, problem.preferences
    pieces_s: list[FloatArray] = []
    pieces_v: list[FloatArray] = []
    report: list[dict[str, Any]] = []
    cursor = 0
    boundary = cycle.boundary_speed_mps
    for k, (leg, sol, cap) in enumerate(zip(cycle.legs, cycle.solutions, cycle.cap_mps, strict=True)):
        v_start, vf = boundary[k], boundary[k + 1]
        last_cs = max((i for i, arc in enumerate(sol.arcs) if arc[0] == "CS"), default=-1)
        if last_cs >= 0:
            if last_cs == len(sol.arcs) - 1 or vf >= cap - 1e-9:
                continue
            lengths = [vs * d + 0.5 * a * d * d + j * d * d * d / 6.0 for _, d, vs, a, j in sol.arcs]
            f = leg.length_m / sum(lengths)
            entry = leg.start_m + f * sum(lengths[: last_cs + 1])
        else:
            # No cruise: only a leg that slows down all the way is a braking manoeuvre of its own.
            j0 = int(np.searchsorted(s, leg.start_m - 1e-9, side="left"))
            j1 = int(np.searchsorted(s, leg.end_m + 1e-9, side="right"))
            if vf >= v_start - 1e-9 or np.any(np.diff(v[j0:j1]) > 1e-9):
                continue
            entry, cap = leg.start_m, v_start
        distance = leg.end_m - entry
        if distance <= 1e-6:
            continue
        sin_g, cos_g = route.mean_sin_cos(np.array([entry]), np.array([leg.end_m]))
        bm = BrakingModel(model, problem.vehicle, pref.max_decel_mps2, float(sin_g[0]), float(cos_g[0]))
        dec = dehkordi_deceleration(bm, cap, vf, distance)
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


# --- time weight ---------------------------------------------------------------------------


def _caps_for(legs: Sequence[Leg], tau: float, v_cruise: float | None) -> list[float]:
    caps = [leg.limit_mps * (1.0 - tau) for leg in legs]
    if v_cruise is not None:
        caps = [min(c, v_cruise) for c in caps]
    return caps


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | AnalyticalOptions | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan ``problem`` with the closed-form eco-driving solutions (module docstring)."""
    opts = parse_options(AnalyticalOptions, options, NAME)
    t_start = time.perf_counter()
    veh, route, pref = problem.vehicle, problem.route, problem.preferences
    base = baseline(problem)
    if progress:
        progress(0.05)
    v_top = float(np.max(route.effective_speed_limit_mps))
    model = fit_simplified_model(
        veh, v_top, pref.max_accel_mps2, pref.max_decel_mps2,
        n_speed=opts.fit_speed_points, n_accel=opts.fit_accel_points,
    )
    legs = prepare_legs(problem, model, opts.traction_margin)
    table = CruiseTable.build(veh, v_hi_mps=max(v_top, 2.0))
    tau = pref.speed_reduction
    warnings: list[str] = []
    extras: dict[str, Any] = {}

    def solve(beta: float) -> EcoCycle:
        if cancel is not None and cancel():
            raise _CancelledError
        v_cruise = optimal_cruise_speed_mps(table, beta, opts.cruise_weight_scale) if opts.cruise_speed else None
        return solve_eco_cycle(problem, legs, model, beta, _caps_for(legs, tau, v_cruise), v_cruise)

    braking_report: list[dict[str, Any]] = []

    def profile(c: EcoCycle) -> tuple[FloatArray, FloatArray]:
        nonlocal braking_report
        s_n, v_n = sample_profile(c, opts.ds_m)
        if opts.braking == "dehkordi":
            s_n, v_n, braking_report = apply_dehkordi_braking(problem, c, model, s_n, v_n)
        return s_n, v_n

    evaluations = 0
    cycle: EcoCycle | None = None
    try:
        target: float | None = None
        at_most = False
        if pref.time_weight_w is not None:
            source = "time_weight_w"
            cycle = solve(pref.time_weight_w)
            evaluations = 1
        elif pref.target_trip_time_s is not None or pref.max_trip_time_s is not None:
            source = "target_trip_time_s" if pref.target_trip_time_s is not None else "max_trip_time_s"
            target = pref.target_trip_time_s if pref.target_trip_time_s is not None else pref.max_trip_time_s
            at_most = pref.max_trip_time_s is not None
        elif problem.reference_time_s is not None and problem.reference_speed_mps is not None:
            source = "reference_cycle"
            ref_t = np.asarray(problem.reference_time_s)
            ref_v = np.asarray(problem.reference_speed_mps)
            duration = float(ref_t[-1] - ref_t[0])
            v_ref = float(np.sum(0.5 * (ref_v[1:] + ref_v[:-1]) * np.diff(ref_t))) / duration
            extras["reference_mean_speed_mps"] = v_ref
            if opts.epsilon_mps is not None:
                beta = time_weight_from_mean_speed_w(veh, v_ref + opts.epsilon_mps)
                cycle = solve(beta)
                evaluations = 1
            else:
                target = duration
        elif tau > 0:
            source = "speed_reduction"
            # Dehkordi et al. eq. (17): psi for the preferred speed of each sub-trip; eq. (22)
            # with that psi gives v_c back, so the caps are the preferred speeds themselves.
            caps = _caps_for(legs, tau, None)
            psis = [cruise_time_weight_w(table, c) for c in caps]
            cycle = solve_eco_cycle(problem, legs, model, psis, caps, None)
            evaluations = 1
        else:
            source = "baseline_trip_time"
            target = base.summary.trip_time_s
        if target is not None:
            goal = target
            # Eq. (21b) at the mean speed the target implies: a bracket around the answer.
            moving_s = target - route.initial_dwell_s - sum(leg.dwell_s for leg in legs)
            beta_guess = max(time_weight_from_mean_speed_w(veh, route.length_m / max(moving_s, 1.0)), 10.0)
            for _ in range(_RETUNE_ROUNDS):  # tune on the closed-form time, then correct for the sampling
                try:
                    tuned = tune_time_weight(
                        lambda beta: ((c := solve(beta)).trip_time_s, c), goal,
                        beta_lo_w=beta_guess / 3.0, beta_hi_w=beta_guess * 3.0, at_most=at_most,
                    )
                except InfeasibleRouteError:
                    if cycle is not None:  # a corrected target just out of reach: keep the last plan
                        break
                    if source not in ("baseline_trip_time", "reference_cycle"):
                        raise
                    # A default target (the baseline's or the cycle's time), not the user's: the
                    # cycle may ask more than the vehicle gives, and the heuristic driver uses the
                    # whole envelope at every speed where the closed forms use one acceleration
                    # limit per sub-trip. Plan the fastest and say so.
                    cycle = solve(_FASTEST_BETA_W)
                    evaluations += 1
                    extras["fastest_fallback"] = True
                    what = "reference cycle's" if source == "reference_cycle" else "baseline's"
                    warnings.append(
                        f"the {what} trip time {target:.1f} s cannot be met with one acceleration limit per "
                        f"sub-trip; the fastest analytical plan is used (closed-form trip time "
                        f"{cycle.trip_time_s:.1f} s)"
                    )
                    break
                evaluations += tuned.evaluations
                cycle = tuned.result
                s_nodes, v_nodes = profile(cycle)
                t_eval = _sampled_trip_time(problem, cycle, s_nodes, v_nodes)
                err = t_eval / target - 1.0
                if abs(err) <= _RETUNE_SHARE * TRIP_TIME_RTOL and (not at_most or err <= 0):
                    break
                goal = goal * target / t_eval * (1.0 - (0.25 * TRIP_TIME_RTOL if at_most else 0.0))
    except _CancelledError:
        return Plan(
            planner=NAME,
            status=Status.CANCELLED,
            evaluation=None,
            solver=SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, evaluations, {}),
            baseline=base,
        )
    if progress:
        progress(0.8)
    if cycle is None:
        raise PlannerError("the analytical planner produced no plan")
    s_nodes, v_nodes = profile(cycle)
    ev = evaluate(
        veh, route, s_nodes, v_nodes,
        initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
        max_accel_mps2=pref.max_accel_mps2, max_decel_mps2=pref.max_decel_mps2, max_jerk_mps3=pref.max_jerk_mps3,
    )
    if pref.max_jerk_mps3 is not None:
        warnings.append("the analytical planner does not bound jerk; max_jerk_mps3 is only checked")
    betas = cycle.time_weight_w
    extras.update(
        {
            "fit_rmse_kw": model.rmse_w / 1e3,
            "model": {
                "c0_mps2": model.c0_mps2, "b1": model.b1, "b2": model.b2, "b3": model.b3,
                "speed_range_mps": list(model.speed_range_mps), "accel_range_mps2": list(model.accel_range_mps2),
                "points": model.points,
            },
            "time_weight_source": source,
            "time_weight_w": betas[0] if len(set(betas)) == 1 else list(betas),
            "cruise_speed_mps": cycle.cruise_speed_mps,
            "closed_form_trip_time_s": cycle.trip_time_s,
            "subtrips": len(cycle.legs),
            "mode_sequences": _mode_report(cycle),
            "braking": opts.braking,
        }
    )
    if opts.braking == "dehkordi":
        extras["decelerations"] = braking_report
    if source == "reference_cycle" and not extras.get("fastest_fallback"):
        extras["epsilon_mps"] = mean_speed_from_time_weight_mps(veh, betas[0]) - extras["reference_mean_speed_mps"]
    status = Status.OPTIMAL if ev.feasible else Status.INFEASIBLE
    detail = "" if ev.feasible else "the sampled profile breaks: " + "; ".join(v.describe() for v in ev.violations[:3])
    if progress:
        progress(1.0)
    return Plan(
        planner=NAME,
        status=status,
        evaluation=ev,
        solver=SolverStats(NAME, (time.perf_counter() - t_start) * 1e3, evaluations, extras),
        baseline=base,
        warnings=tuple(warnings),
        detail=detail,
    )


def _sampled_trip_time(problem: PlanningProblem, cycle: EcoCycle, s: FloatArray, v: FloatArray) -> float:
    """Trip time (s) of the sampled profile as the evaluation model computes it."""
    ds = np.diff(s)
    moving = float(np.sum(2.0 * ds / (v[:-1] + v[1:])))
    return moving + problem.route.initial_dwell_s + sum(leg.dwell_s for leg in cycle.legs)


def _mode_report(cycle: EcoCycle) -> list[dict[str, Any]]:
    out = []
    for leg, sol, v0, vf, cap in zip(
        cycle.legs, cycle.solutions, cycle.boundary_speed_mps[:-1], cycle.boundary_speed_mps[1:], cycle.cap_mps,
        strict=True,
    ):
        out.append(
            {
                "start_m": leg.start_m,
                "end_m": leg.end_m,
                "sequence": sol.sequence,
                "switching_times_s": list(sol.switching_times_s),
                "trip_time_s": sol.trip_time_s,
                "initial_speed_mps": v0,
                "final_speed_mps": vf,
                "max_speed_mps": cap,
                "accel_limit_mps2": leg.accel_mps2,
                "decel_limit_mps2": leg.decel_mps2,
            }
        )
    return out
