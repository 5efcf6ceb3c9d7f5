"""The eco-cycle: every leg's closed-form solution for one time weight (Wulf Ribelles et al., Sec. VI)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solvers.errors import InfeasibleRouteError
from solvers.planners.analytical.climbs import ClimbArc, climb_arc
from solvers.planners.analytical.fit import SimplifiedModel
from solvers.planners.analytical.legs import Leg, boundary_speeds, boundary_speeds_array, leg_arrays
from solvers.planners.analytical.modes import (
    FP_MODE,
    MODES,
    SubTripInfeasibleError,
    SubTripSolution,
    SubTripTable,
    solve_subtrip,
    solve_subtrips_table,
)
from solvers.problem import PlanningProblem

__all__ = ["EcoCycle", "caps_for", "mode_report", "solve_eco_cycle"]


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
    # Full-power arcs of the climb legs (leg index -> arc); their table rows are one "FP" arc each.
    climbs: dict[int, ClimbArc] = field(default_factory=dict)
    # The SubTripSolution objects, built on first use: a tuning solve needs only the trip time.
    _solutions: list[tuple[SubTripSolution, ...]] = field(default_factory=list, init=False, repr=False)

    @property
    def solutions(self) -> tuple[SubTripSolution, ...]:
        """One :class:`SubTripSolution` per leg (what ``solve_subtrip`` gives for it)."""
        if not self._solutions:
            self._solutions.append(tuple(self.table.solutions()))
        return self._solutions[0]


def caps_for(legs: Sequence[Leg], speed_reduction: float, cruise_speed_mps: float | None) -> list[float]:
    """Speed caps (m/s per leg): each leg's limit times ``1 - speed_reduction``, and no higher
    than the optimal cruise speed of eq. (22) when one is given."""
    # On the legs' arrays (the same products and minima as per leg: every tuning solve calls this).
    caps = leg_arrays(legs).limit_mps * (1.0 - speed_reduction)
    if cruise_speed_mps is not None:
        caps = np.minimum(caps, cruise_speed_mps)
    out: list[float] = caps.tolist()
    return out


def solve_eco_cycle(
    problem: PlanningProblem,
    legs: Sequence[Leg],
    model: SimplifiedModel,
    time_weight_w: float | Sequence[float],
    caps: Sequence[float],
    cruise_speed_mps: float | None = None,
    climb_step_m: float = 1.0,
) -> EcoCycle:
    """Closed-form solutions of every leg for beta (W; one value or one per leg) under the speed
    caps ``caps`` (m/s per leg; the optimal cruise speed already applied); climb legs get their
    full-power arc (nodes at most ``climb_step_m`` apart)."""
    n = len(legs)
    betas = [float(time_weight_w)] * n if isinstance(time_weight_w, int | float) else [float(b) for b in time_weight_w]
    caps = list(caps)
    caps[0] = max(caps[0], problem.v0)
    caps[-1] = max(caps[-1], problem.vf)
    arr = leg_arrays(legs)
    if not arr.has_climbs:  # the common case: arrays end to end, no Python loop over the legs
        return _solve_plain(problem, legs, model, betas, caps, cruise_speed_mps)
    veh, decel, accel = problem.vehicle, problem.preferences.max_decel_mps2, problem.preferences.max_accel_mps2
    free_arcs: dict[tuple[int, float], ClimbArc] = {}

    def climb_exit(i: int, v_in: float) -> float:
        key = (i, v_in)
        if key not in free_arcs:
            track = legs[i].climb
            assert track is not None
            free_arcs[key] = climb_arc(veh, track, v_in, caps[i], climb_step_m, accel_max_mps2=accel)
        return free_arcs[key].exit_mps

    b = boundary_speeds(problem, legs, caps, climb_exit)
    b3 = model.b3
    ks = [max(betas[i] / b3 + leg.c0_mps2 * leg.c0_mps2, 1e-9) for i, leg in enumerate(legs)]
    climbs: dict[int, ClimbArc] = {}
    for i, leg in enumerate(legs):
        if leg.climb is not None:
            arc = free_arcs.get((i, b[i]))
            if arc is None or arc.exit_mps > b[i + 1] * (1.0 + 1e-12):
                arc = climb_arc(veh, leg.climb, b[i], caps[i], climb_step_m, b[i + 1], decel, accel)
            climbs[i] = arc
    normal = [i for i in range(n) if i not in climbs]
    try:
        # All legs in one compiled pass (solve_subtrip leg by leg gives the same, ~10x slower).
        part = solve_subtrips_table(
            [legs[i].length_m for i in normal], [b[i] for i in normal], [b[i + 1] for i in normal],
            [caps[i] for i in normal], [legs[i].accel_mps2 for i in normal], [legs[i].decel_mps2 for i in normal],
            [ks[i] for i in normal],
        )
    except SubTripInfeasibleError:  # the boundary pass should make this unreachable; name the leg
        _raise_for_the_leg(legs, b, caps, ks)
        raise
    table = part if not climbs else _with_climbs(part, normal, climbs, legs, b, ks)
    total = problem.route.initial_dwell_s
    for t_leg, leg in zip(table.scalars[:, 0].tolist(), legs, strict=True):
        total += t_leg + leg.dwell_s
    legs_t = legs if isinstance(legs, tuple) else tuple(legs)
    return EcoCycle(legs_t, table, tuple(b), tuple(caps), tuple(betas), cruise_speed_mps, total, climbs)


def _solve_plain(
    problem: PlanningProblem, legs: Sequence[Leg], model: SimplifiedModel, betas: list[float], caps: list[float],
    cruise_speed_mps: float | None,
) -> EcoCycle:
    """:func:`solve_eco_cycle` for legs without climbs: the compiled boundary pass and closed forms
    on the legs' arrays (the same operations as the general path, so the same cycle)."""
    arr = leg_arrays(legs)
    cap_a = np.array(caps, dtype=float)
    b = boundary_speeds_array(problem, legs, cap_a)
    c0 = arr.c0_mps2
    ks = np.maximum(np.array(betas) / model.b3 + c0 * c0, 1e-9)
    try:
        table = solve_subtrips_table(arr.length_m, b[:-1], b[1:], cap_a, arr.accel_mps2, arr.decel_mps2, ks)
    except SubTripInfeasibleError:
        b_l, ks_l = b.tolist(), ks.tolist()
        _raise_for_the_leg(legs, b_l, caps, ks_l)
        raise
    total = problem.route.initial_dwell_s
    for t_leg, dwell in zip(table.scalars[:, 0].tolist(), arr.dwell_s, strict=True):
        total += t_leg + dwell
    legs_t = legs if isinstance(legs, tuple) else tuple(legs)
    return EcoCycle(legs_t, table, tuple(b.tolist()), tuple(caps), tuple(betas), cruise_speed_mps, total, {})


def _with_climbs(
    part: SubTripTable, normal: Sequence[int], climbs: dict[int, ClimbArc], legs: Sequence[Leg],
    b: Sequence[float], ks: Sequence[float],
) -> SubTripTable:
    """The closed forms' table with one row per leg: a climb leg's row is one ``FP`` arc (its
    duration, entry speed and mean acceleration; the nodes are the arc's, spliced in by the sampling)."""
    n = len(legs)
    modes = np.zeros((n, part.modes.shape[1]), dtype=np.int64)
    arcs = np.zeros((n, part.arcs.shape[1], 4))
    n_arcs = np.zeros(n, dtype=np.int64)
    scalars = np.zeros((n, 4))
    idx = np.asarray(normal, dtype=np.int64)
    modes[idx], arcs[idx], n_arcs[idx], scalars[idx] = part.modes, part.arcs, part.n_arcs, part.scalars
    for i, arc in climbs.items():
        t = arc.time_s
        modes[i, 0] = FP_MODE
        arcs[i, 0] = (t, b[i], (b[i + 1] - b[i]) / t if t > 0 else 0.0, 0.0)
        n_arcs[i] = 1
        scalars[i] = (t, arc.accel_sq_integral, 0.0, ks[i])
    return SubTripTable(np.array([leg.length_m for leg in legs]), modes, arcs, n_arcs, scalars)


def _raise_for_the_leg(legs: Sequence[Leg], b: Sequence[float], caps: Sequence[float], ks: Sequence[float]) -> None:
    """Raise the :class:`InfeasibleRouteError` of the first leg :func:`solve_subtrip` rejects."""
    for i, leg in enumerate(legs):
        if leg.climb is not None:
            continue
        try:
            solve_subtrip(leg.length_m, b[i], b[i + 1], caps[i], leg.accel_mps2, leg.decel_mps2, ks[i])
        except SubTripInfeasibleError as err:
            raise InfeasibleRouteError(
                f"sub-trip s_m={leg.start_m:.1f}..{leg.end_m:.1f}: {err}",
                s_m=leg.start_m, constraint="distance", needed=err.needed_m, limit=err.length_m,
            ) from None


def mode_report(cycle: EcoCycle) -> list[dict[str, Any]]:
    """Per leg: place (m), mode sequence, switching times (s), trip time (s), boundary speeds,
    cap (m/s) and input limits (m/s^2): ``solver.extras["mode_sequences"]``. Read from the table's
    arrays (the same numbers as :attr:`EcoCycle.solutions`' objects, without making them)."""
    t = cycle.table
    # Switching times: running sums of the arc durations (left to right, as a loop would add them).
    dur = np.where(np.arange(t.arcs.shape[1]) < t.n_arcs[:, None], t.arcs[:, :, 0], 0.0)  # unused rows: 0
    cnt_l = t.n_arcs.tolist()
    switching = [row[: n - 1] for row, n in zip(np.cumsum(dur, axis=1).tolist(), cnt_l, strict=True)]
    seqs: dict[tuple[int, ...], str] = {}  # a WLTC has 77 legs but a handful of mode sequences
    names = []
    for row, n in zip(t.modes.tolist(), cnt_l, strict=True):
        key = tuple(row[:n])
        seq = seqs.get(key)
        if seq is None:
            seq = seqs[key] = "-".join(MODES[m] for m in key)
        names.append(seq)
    arr = leg_arrays(cycle.legs)
    b = cycle.boundary_speed_mps
    # One comprehension over the columns (a WLTC's 77 rows: ~10 % under the indexed loop).
    return [
        {"start_m": a, "end_m": e, "sequence": seq, "switching_times_s": sw, "trip_time_s": tt,
         "initial_speed_mps": v0, "final_speed_mps": vf, "max_speed_mps": cap, "accel_limit_mps2": acc,
         "decel_limit_mps2": dec}
        for a, e, seq, sw, tt, v0, vf, cap, acc, dec in zip(
            arr.start_m.tolist(), arr.end_m.tolist(), names, switching, t.scalars[:, 0].tolist(), b[:-1], b[1:],
            cycle.cap_mps, arr.accel_mps2.tolist(), arr.decel_mps2.tolist(), strict=True,
        )
    ]
