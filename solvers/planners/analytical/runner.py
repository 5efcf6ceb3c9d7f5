"""One request's eco-cycle machinery: the fitted model, the legs and the cruise table, built once;
eco-cycle solves (counted, with the caller's cancel check) and the sampled profile of a cycle."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.plan import CancelCheck
from solvers.planners.analytical.braking import apply_dehkordi_braking
from solvers.planners.analytical.cycle import EcoCycle, caps_for, solve_eco_cycle
from solvers.planners.analytical.fit import (
    CruiseTable,
    SimplifiedModel,
    cruise_time_weight_w,
    fit_simplified_model,
    optimal_cruise_speed_mps,
)
from solvers.planners.analytical.fuel_model import (
    apply_fuel_cut_decelerations,
    coast_caps,
    coast_over_crests,
    let_descents_run,
    smooth_cruise_table,
)
from solvers.planners.analytical.legs import Leg, prepare_legs
from solvers.planners.analytical.options import AnalyticalOptions
from solvers.planners.analytical.sampling import sample_profile, sampled_trip_time
from solvers.problem import PlanningProblem
from solvers.vehicle import Vehicle

__all__ = ["CancelledError", "CycleRunner", "Profile"]

FloatArray = npt.NDArray[np.float64]


def _cruise_table(vehicle: Vehicle, v_hi_mps: float) -> CruiseTable:
    """``CruiseTable.build(vehicle, v_hi_mps=v_hi_mps)``, memoised for hashable vehicles as the fit
    is (it depends on the vehicle and the top speed alone; ~0.15 ms a request: 4,700 cruise points)."""
    try:
        hash(vehicle)
    except TypeError:
        return CruiseTable.build(vehicle, v_hi_mps=v_hi_mps)
    return _cruise_table_memo(vehicle, float(v_hi_mps))


@functools.lru_cache(maxsize=64)
def _cruise_table_memo(vehicle: Vehicle, v_hi_mps: float) -> CruiseTable:
    return CruiseTable.build(vehicle, v_hi_mps=v_hi_mps)


class CancelledError(Exception):
    """The caller's cancel check asked to stop."""


@dataclass(frozen=True, slots=True, eq=False)
class Profile:
    """A cycle's sampled profile: nodes (m, m/s) and the Dehkordi decelerations used (a report)."""

    s_m: FloatArray
    speed_mps: FloatArray
    decelerations: list[dict[str, Any]]


@dataclass(eq=False)
class CycleRunner:
    """What every eco-cycle solve of one request shares; ``solves`` counts the solves."""

    problem: PlanningProblem
    opts: AnalyticalOptions
    model: SimplifiedModel
    legs: tuple[Leg, ...]
    table: CruiseTable
    cancel: CancelCheck | None = None
    solves: int = 0
    _last: tuple[EcoCycle, Profile] | None = field(default=None, repr=False)

    @classmethod
    def build(
        cls, problem: PlanningProblem, opts: AnalyticalOptions, cancel: CancelCheck | None = None,
        fitted: tuple[SimplifiedModel, CruiseTable] | None = None,
    ) -> CycleRunner:
        """Fit the simplified model over the route's speeds, cut the legs, tabulate cruise power;
        ``fitted``: a model and table already fitted for these speeds (the legs between signals
        share the whole route's)."""
        veh, pref = problem.vehicle, problem.preferences
        if opts.braking == "dehkordi" and not veh.is_electric:
            raise ProblemError(
                "'dehkordi' braking recovers energy by regeneration; a conventional vehicle recovers none (its "
                "decelerations coast at fuel cut-off, then brake): use 'closed_form'", ("options", "braking"),
            )
        v_top = float(np.max(problem.route.effective_speed_limit_mps))
        if fitted is not None:
            model, table = fitted
        else:
            model = fit_simplified_model(
                veh, v_top, pref.max_accel_mps2, pref.max_decel_mps2,
                n_speed=opts.fit_speed_points, n_accel=opts.fit_accel_points,
            )
            table = _cruise_table(veh, max(v_top, 2.0))
        legs = prepare_legs(problem, model, opts.traction_margin)
        if not veh.is_electric:  # idempotent: the fitted model's smooth cruise fuel power
            table = smooth_cruise_table(veh, model, table)
        return cls(problem, opts, model, legs, table, cancel)

    def _count(self) -> None:
        if self.cancel is not None and self.cancel():
            raise CancelledError
        self.solves += 1

    def solve(self, time_weight_w: float) -> EcoCycle:
        """The eco-cycle for beta (W), capped at the optimal cruise speed of eq. (22) (option
        ``cruise_speed``) and at ``(1 - speed_reduction)`` times the limits."""
        self._count()
        opts = self.opts
        v_cruise = (optimal_cruise_speed_mps(self.table, time_weight_w, opts.cruise_weight_scale)
                    if opts.cruise_speed else None)
        caps = caps_for(self.legs, self.problem.preferences.speed_reduction, v_cruise)
        if not self.problem.vehicle.is_electric:
            caps = coast_caps(self.problem, self.legs, caps)
        return solve_eco_cycle(self.problem, self.legs, self.model, time_weight_w, caps, v_cruise, self.opts.ds_m)

    def solve_preferred_speeds(self) -> EcoCycle:
        """Dehkordi et al. eq. (17): per leg the psi (W) that makes ``v_c = (1 - tau) V`` the
        optimal cruise speed; eq. (22) with that psi gives ``v_c`` back, so the caps are ``v_c``."""
        self._count()
        caps = caps_for(self.legs, self.problem.preferences.speed_reduction, None)
        psis = [cruise_time_weight_w(self.table, c) for c in caps]
        return solve_eco_cycle(self.problem, self.legs, self.model, psis, caps, None, self.opts.ds_m)

    def profile(self, cycle: EcoCycle) -> Profile:
        """``cycle`` sampled at ``ds_m`` (with Dehkordi braking when asked); the last one is kept."""
        if self._last is not None and self._last[0] is cycle:
            return self._last[1]
        s, v = sample_profile(cycle, self.opts.ds_m)
        report: list[dict[str, Any]] = []
        if not self.problem.vehicle.is_electric:
            # No recuperation: decelerations coast at fuel cut-off, then brake (fuel_model.py).
            s, v, report = apply_fuel_cut_decelerations(self.problem, cycle, self.table, s, v, self.opts.ds_m)
            v = let_descents_run(self.problem, s, v)
            v = coast_over_crests(self.problem, self.model, cycle, s, v)
        elif self.opts.braking == "dehkordi":
            s, v, report = apply_dehkordi_braking(self.problem, cycle, self.model, s, v)
        out = Profile(s, v, report)
        self._last = (cycle, out)
        return out

    def sampled_trip_time_s(self, cycle: EcoCycle) -> float:
        """Trip time (s) of the sampled profile as the evaluation model computes it."""
        prof = self.profile(cycle)
        return sampled_trip_time(self.problem, cycle, prof.s_m, prof.speed_mps)
