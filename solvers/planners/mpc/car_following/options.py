"""Options of MPC mode ``car_following`` (Dehkordi et al.), described once, in SI units.

The lead vehicle and a cut-in are nested option objects: ``lead_vehicle`` is ``{"trace":
{"time_s", "speed_mps"}, "initial_gap_m"}`` (the lead drives the trace, then holds its last
speed) or ``{"speed_mps", "accel_mps2", "initial_gap_m"}`` (constant acceleration, saturating
at 0 and at the road's highest limit); ``cut_in`` is ``{"time_s", "gap_m", "speed_mps",
"accel_mps2"}``. (The API spells the lead's speeds in km/h; the service converts them.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.errors import ProblemError
from solvers.planners.mpc.qp import QP_SOLVERS
from solvers.planners.options import option

__all__ = ["CarFollowingOptions", "CutInOptions", "LeadTraceOptions", "LeadVehicleOptions"]


@dataclass(frozen=True, slots=True)
class LeadTraceOptions:
    """The lead vehicle's recorded speed over time."""

    time_s: tuple[float, ...] = option((), "Times of the samples, increasing (the first is t = 0 of the drive).",
                                       unit="s")
    speed_mps: tuple[float, ...] = option((), "The lead's speed at each time.", unit="m/s", ge=0)

    def __post_init__(self) -> None:
        if len(self.time_s) < 2 or len(self.speed_mps) != len(self.time_s):
            raise ProblemError(f"needs at least 2 times with one speed each; got {len(self.time_s)} times and "
                               f"{len(self.speed_mps)} speeds", ("time_s",))
        if np.any(np.diff(np.asarray(self.time_s)) <= 0):
            raise ProblemError("times must increase", ("time_s",))


@dataclass(frozen=True, slots=True)
class LeadVehicleOptions:
    """The lead vehicle: a trace, or a constant-acceleration start; and the gap at t = 0."""

    initial_gap_m: float | None = option(None, "Bumper-to-bumper distance to the lead at t = 0 (required).",
                                         unit="m", gt=0)
    trace: LeadTraceOptions | None = option(None, "The lead's recorded speed over time.")
    speed_mps: float | None = option(None, "The lead's speed at t = 0 (without a trace).", unit="m/s", ge=0)
    accel_mps2: float = option(0.0, "The lead's constant acceleration (without a trace).", unit="m/s^2")

    def __post_init__(self) -> None:
        if self.initial_gap_m is None:
            raise ProblemError("needs initial_gap_m", ("initial_gap_m",))
        if (self.trace is None) == (self.speed_mps is None):
            raise ProblemError("needs either trace or speed_mps (not both)", ("trace",))


@dataclass(frozen=True, slots=True)
class CutInOptions:
    """At ``time_s`` a vehicle cuts in ``gap_m`` ahead at ``speed_mps`` and keeps ``accel_mps2``."""

    time_s: float | None = option(None, "When the vehicle cuts in (required).", unit="s", ge=0)
    gap_m: float | None = option(None, "Its distance ahead of the ego then (required).", unit="m", gt=0)
    speed_mps: float | None = option(None, "Its speed then (required).", unit="m/s", ge=0)
    accel_mps2: float = option(0.0, "Its constant acceleration from then on.", unit="m/s^2")

    def __post_init__(self) -> None:
        missing = [n for n in ("time_s", "gap_m", "speed_mps") if getattr(self, n) is None]
        if missing:
            raise ProblemError(f"needs time_s, gap_m and speed_mps; missing {missing}", (missing[0],))


@dataclass(frozen=True, slots=True)
class CarFollowingOptions:
    """Options of MPC mode ``car_following``: EcoSafe car following behind a lead vehicle (SI units)."""

    lead_vehicle: LeadVehicleOptions | None = option(None, "The lead vehicle (required): a trace or a "
                                                           "constant-acceleration start, and the initial gap.")
    lead_prediction: str = option("constant_accel", "How the MPC predicts the lead: from its current speed and "
                                                    "acceleration (the paper), or the whole trace known ahead.",
                                  choices=("constant_accel", "trace"))
    tiv_min_s: float = option(2.0, "Minimum time headway, eq. (28): gap >= v TIV_min + min_gap_m.", unit="s", ge=0)
    ttc_min_s: float = option(6.0, "Minimum time to collision, eq. (28).", unit="s", ge=0)
    min_gap_m: float = option(5.0, "The standstill gap l of gap >= v TIV_min + l.", unit="m", ge=0)
    step_s: float = option(0.5, "MPC time step.", unit="s", ge=0.05, le=5.0)
    horizon_steps: int = option(24, "Prediction steps of each short-term problem.", ge=2, le=400)
    target: str = option("analytical", "Long-term target: the analytical planner's plan of the route without the "
                                       "lead (falls back to speed_reduction when it fails), or (1 - tau) V_limit "
                                       "(eq. 17).", choices=("analytical", "speed_reduction"))
    target_weight: float | None = option(None, "Pull of the speed to the target: J per (m/s)^2 per s; null = 0.12 /s "
                                               "x p2 m_eff, scaled to the vehicle's energy (196 for compact-ev, "
                                               "11 100 for diesel-truck-40t).", ge=0)
    jerk_weight: float | None = option(None, "J s per (m/s^2)^2 on the change of acceleration between steps; null = "
                                             "0.03 s^3 x p2 m_eff (49 for compact-ev).", ge=0)
    short_term_solver: str = option("qp", "How each step's problem is solved: a sparse QP (qp_solver), or dynamic "
                                          "programming on a speed lattice (the paper's DP idea).",
                                    choices=("qp", "dp"))
    dp_accel_step_mps2: float = option(0.1, "The DP's acceleration lattice step.", unit="m/s^2", ge=0.01, le=1.0)
    qp_solver: str = option("piqp", "CasADi conic plugin (piqp solved every step of the benchmark scenarios).",
                            choices=sorted(QP_SOLVERS))
    cut_in: CutInOptions | None = option(None, "A vehicle that cuts in ahead of the ego.")
    max_time_s: float | None = option(None, "Stop the simulation after this long; null = 3x the target's trip "
                                            "time plus 60 s and the stops' dwell.", unit="s", gt=0)
    emergency_decel_mps2: float | None = option(8.0, "When the comfort-braking plan would enter the minimum gap, "
                                                     "that step may brake up to this (about the tyre limit); null "
                                                     "= never beyond comfort.", unit="m/s^2", gt=0, le=15)

    def __post_init__(self) -> None:
        if self.lead_vehicle is None:
            raise ProblemError("car following needs options.lead_vehicle", ("lead_vehicle",))
