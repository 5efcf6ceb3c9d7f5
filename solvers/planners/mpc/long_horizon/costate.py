"""The time costate lambda_t (W) of the long-horizon MPC and its derivative-free Newton steps.

Hamednia et al., Appendix A: ``f(lambda_t) = t_predicted_end - t_allowed`` (eq. 45) falls as
lambda_t grows. At the first update the root is bracketed by ``lambda_min = 0`` and
``lambda_max`` (eq. 49-52) and, because ``f`` is very convex near ``lambda_min`` (a cost that
ignores time lets the vehicle crawl), refined by bisections in ``log lambda_t`` on the same
linearisation; the final bracket's chord places the first lambda_t. ``f'_max`` of eq. (47) is
eq. (49)'s chord of the whole bracket, or the final bracket's when that is flatter. Every update
then takes one Newton step (eq. 46) with the secant slope (eq. 48), never flatter than ``f'_max``
and never changing lambda_t by more than a factor of 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from solvers.errors import InfeasibleRouteError
from solvers.planners.mpc.closed_loop import LoopStop, Solve
from solvers.planners.mpc.long_horizon.model import Trajectory
from solvers.planners.mpc.long_horizon.rti_qp import WindowSolution
from solvers.planners.trip_time import TRIP_TIME_RTOL, TripTimeGoal
from solvers.status import Status

__all__ = ["COSTATE_TOL", "TimeCostate"]

COSTATE_TOL = 1e-4  # relative arrival-time error at which the start-up refinement stops
_COSTATE_FLOOR = 1e-6  # smallest lambda_t used by the Newton steps, as a fraction of lambda_max
_SECANT_RTOL = 1e-6  # a step in lambda_t (relative) below which eq. (48)'s secant is not taken


@dataclass(slots=True)
class TimeCostate:
    """lambda_t (W) between ``lambda_min = 0`` and ``lam_max``, and the Newton steps' memory."""

    lam_max: float
    lam: float = 0.0
    slope_max: float = -1.0  # f'_max (s/W), eq. (47)
    notes: list[str] = field(default_factory=list)
    _prev: tuple[float, float] | None = None

    @property
    def floor(self) -> float:
        return _COSTATE_FLOOR * self.lam_max

    def _negative(self, slope: float, t_allow: float) -> float:
        """A slope the Newton step can divide by: negative, at least a 1e-4 share of the allowed
        time over lambda_max (an arrival that does not depend on lambda_t, e.g. a 1e308 s maximum)."""
        tiny = COSTATE_TOL * t_allow / self.lam_max
        return slope if math.isfinite(slope) and slope < -tiny else -tiny

    def start(
        self,
        solve: Callable[[float], WindowSolution],
        arrival: Callable[[Trajectory], float],
        t_allow: float,
        bisections: int,
        goal: TripTimeGoal,
        grid: str,
    ) -> list[Solve]:
        """Eq. (49)-(52) and the log bisections; returns the start-up solves. ``arrival`` is the
        predicted arrival time (s) at the window's end of a solution, ``t_allow`` the time allowed
        there, ``grid`` describes the grid for messages. Raises :class:`InfeasibleRouteError` at
        the goal's field when a user's trip time is out of reach, :class:`LoopStop` when a
        start-up QP does not converge."""
        solves: list[Solve] = []

        def t_at(lam: float) -> float:
            sol = solve(lam)
            solves.append(sol.solve)
            if sol.trajectory is None:
                raise LoopStop(Status.ITERATION_LIMIT, f"the start-up QP at lambda_t = {lam:.0f} W did not converge "
                                                       f"(status {sol.solve.status!r}); no plan to drive")
            return arrival(sol.trajectory)

        def f_at(lam: float) -> float:
            return t_at(lam) - t_allow

        slowest, fastest = t_at(0.0), t_at(self.lam_max)
        f_max, f_min = slowest - t_allow, fastest - t_allow
        self._check_reach(slowest, fastest, t_allow, goal, grid)
        self.slope_max = self._negative((f_max - f_min) / (0.0 - self.lam_max), t_allow)
        self.lam = -f_max / self.slope_max if f_max > 0 else 0.0  # eq. (52)
        if f_max > 0 and bisections > 0:
            lo_pt, hi_pt = (self.floor, math.inf), (self.lam_max, f_min)
            for _ in range(bisections):
                self.lam = math.sqrt(lo_pt[0] * hi_pt[0])
                f_mid = f_at(self.lam)
                if f_mid > 0:
                    lo_pt = (self.lam, f_mid)
                else:
                    hi_pt = (self.lam, f_mid)
                if abs(f_mid) <= COSTATE_TOL * t_allow:
                    break
            if math.isfinite(lo_pt[1]) and hi_pt[1] < lo_pt[1]:
                tight = self._negative((hi_pt[1] - lo_pt[1]) / (hi_pt[0] - lo_pt[0]), t_allow)
                self.lam = lo_pt[0] - lo_pt[1] / tight
                # The Newton steps' bound: eq. (49)'s chord unless the final bracket's is flatter. The
                # bracket's alone is the local slope at the first linearisation, often on the steep side
                # of an active-set kink; as the bound it held lambda_t to steps of a few % while the
                # linearisation moved away (NEDC: 41 800 OSQP iterations, 2.6 s; with this 9 200, 0.9 s;
                # WLTC 1.20 -> 1.07 s; energies within 0.03 %; EUDC, where the bracket's is flatter, unchanged).
                self.slope_max = max(tight, self.slope_max)
        return solves

    def _check_reach(self, slowest: float, fastest: float, t_allow: float, goal: TripTimeGoal, grid: str) -> None:
        """The allowed time against the arrivals at lambda_t = 0 (the most economical plan) and at
        lambda_max (the fastest): a user's goal out of reach is an error at its field, the
        default goal out of reach a note (the run drives the nearest it can)."""
        band = TRIP_TIME_RTOL * t_allow
        if fastest - t_allow > band:
            self._out_of_reach(goal, t_allow, fastest, f"cannot be met on {grid}: even lambda_t = "
                               f"{self.lam_max:.0f} W arrives after {fastest:.1f} s", "lambda_t = lambda_max")
        if slowest - t_allow < -band and goal.kind == "exact":
            self._out_of_reach(goal, t_allow, slowest, f"is slower than the most economical plan on {grid} "
                               f"({slowest:.1f} s at lambda_t = 0); use max_trip_time_s to allow up to a time "
                               "instead", "lambda_t = 0")

    def _out_of_reach(self, goal: TripTimeGoal, t_allow: float, nearest: float, why: str, driving: str) -> None:
        if goal.user_given:
            raise InfeasibleRouteError(f"the trip time {t_allow:.6g} s {why}", s_m=0.0, constraint="trip_time",
                                       needed=t_allow, limit=nearest, loc=goal.loc)
        self.notes.append(f"the default trip time {t_allow:.1f} s {why}; driving at {driving}")

    def update(self, f_now: float, t_allow: float) -> None:
        """One Newton step (eq. 46-48) from the arrival error ``f_now`` (s) of the latest solution."""
        slope = self.slope_max
        # The secant of eq. (48) only over a real step: across the solvers' jitter in lambda_t (1e-7 W
        # between converged updates) it is noise, and a noisy secant of either sign decided whether
        # the costate answered a changed arrival time at once or an update later.
        if self._prev is not None and abs(self.lam - self._prev[0]) > _SECANT_RTOL * self.lam:
            secant = (f_now - self._prev[1]) / (self.lam - self._prev[0])  # eq. (48)
            slope = min(secant, self.slope_max)  # eq. (47): never a flatter slope than the bracket's
        self._prev = (self.lam, f_now)
        step = self.lam - f_now / self._negative(slope, t_allow)  # eq. (46)
        # At most a factor of 2 either way: f is so convex near lambda_min that an overshoot there
        # would make the vehicle crawl for an update.
        self.lam = float(min(max(step, max(0.5 * self.lam, self.floor)), min(2.0 * self.lam, self.lam_max)))
