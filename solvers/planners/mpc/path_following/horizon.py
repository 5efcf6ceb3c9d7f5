"""What the path-following MPC sees of the route over its horizon: curvature, the reference speed
of eq. (10), the hard speed cap and the lateral bounds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.problem import PlanningProblem
from solvers.route import Route

__all__ = [
    "SPEED_CAP_MARGIN_MPS",
    "TRACK_MARGIN_M",
    "Horizon",
    "RouteLookup",
    "braking_envelope",
    "lookup",
    "route_heading",
]

FloatArray = npt.NDArray[np.float64]

# The route's speed cap is hard in the MPC; the executed plant may overshoot the predicted node by
# the linearisation error of one SQP step, so the bound sits this far below the limit.
SPEED_CAP_MARGIN_MPS = 0.05
# The track limit is softened in the MPC (as in the paper); planning it this far inside keeps the
# slack it may use (a fraction of a millimetre in practice) inside the road edge that is checked.
TRACK_MARGIN_M = 0.05


@dataclass(frozen=True, slots=True, eq=False)
class Horizon:
    """The horizon's interval curvatures (1/m) and lateral bounds (m), node reference speeds and caps (m/s)."""

    kappa_1pm: FloatArray
    v_ref_mps: FloatArray
    v_cap_mps: FloatArray
    d_bound_m: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class RouteLookup:
    """Route attributes queried along the horizon (beyond the end: the last segment continues)."""

    route: Route
    v_cap_mps: FloatArray  # per segment, hard
    v_ref_mps: FloatArray  # per segment, eq. (10) with (1 - tau) on the limit
    half_width_m: FloatArray  # per segment, inf where none
    final_speed_mps: float
    decel_mps2: float  # the reference brakes into the final speed and into corners at this rate
    vehicle_half_width_m: float
    entry_mps: FloatArray | None = None  # per break: the braking envelope there (m/s), see reference()
    heading_rad: FloatArray | None = None  # per break: the heading change from the start (rad); None: computed

    def segment(self, s_m: FloatArray) -> npt.NDArray[np.int64]:
        return self.route.segment_at(np.minimum(s_m, self.route.length_m))

    def mean_curvature(self, s_a: FloatArray, s_b: FloatArray) -> FloatArray:
        """Length-weighted mean curvature (1/m) over each ``[s_a, s_b]``."""
        b = self.route.breaks_m
        heading = self.heading_rad if self.heading_rad is not None else route_heading(self.route)
        k_last = float(self.route.curvature_1pm[-1])

        def h(s: FloatArray) -> FloatArray:
            inside = np.interp(np.minimum(s, b[-1]), b, heading)
            return np.asarray(inside + k_last * np.maximum(s - b[-1], 0.0), dtype=float)

        return np.asarray((h(s_b) - h(s_a)) / (s_b - s_a), dtype=float)

    def reference(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Eq. (10) at nodes ``s_m`` under a braking envelope at ``decel_mps2`` into every later
        segment's eq. (10) speed and into the final speed at the route's end; and the hard cap there
        (the lower limit at a boundary), less the margin (m/s).

        Why the envelope: eq. (10) is local, and from 70 km/h a 15 m corner (23 km/h at 3 m/s^2)
        needs 55 m of braking at 3 m/s^2, more than the 50 m horizon sees; without it the closed
        loop on the circuit track entered the hairpin at 11 m/s^2 of lateral acceleration and the
        QPs failed (measured; docs/path_following.md)."""
        seg = self.segment(s_m)
        cap = self.v_cap_mps[seg].copy()
        prev = self.segment(np.maximum(s_m - 1e-6, 0.0))
        cap = np.minimum(cap, self.v_cap_mps[prev])  # at a boundary both limits apply
        to_go = np.maximum(self.route.length_m - s_m, 0.0)
        v_ref = np.minimum(self.v_ref_mps[seg], np.sqrt(self.final_speed_mps**2 + 2 * self.decel_mps2 * to_go))
        if self.entry_mps is not None:
            b = self.route.breaks_m
            nxt = np.minimum(seg + 1, b.size - 1)
            ahead = np.maximum(b[nxt] - np.minimum(s_m, self.route.length_m), 0.0)
            v_ref = np.minimum(v_ref, np.sqrt(self.entry_mps[nxt] ** 2 + 2 * self.decel_mps2 * ahead))
        return v_ref, cap - SPEED_CAP_MARGIN_MPS

    def horizon(self, s0_m: float, ds_m: float, nodes: int) -> Horizon:
        """The horizon of ``nodes`` intervals of ``ds_m`` from ``s0_m``."""
        s_h = np.asarray(s0_m + ds_m * np.arange(nodes + 1), dtype=float)
        v_ref, v_cap = self.reference(s_h)
        hw = self.half_width_m[self.segment(0.5 * (s_h[:-1] + s_h[1:]))]
        d_bound = np.minimum(hw - self.vehicle_half_width_m - TRACK_MARGIN_M, 1e3)
        return Horizon(self.mean_curvature(s_h[:-1], s_h[1:]), v_ref, v_cap, d_bound)


def lookup(problem: PlanningProblem, opts: PathFollowingOptions, decel_mps2: float) -> RouteLookup:
    """The route as the controller queries it: eq. (10) per segment, caps, half-widths."""
    route = problem.route
    kappa = np.abs(route.curvature_1pm)
    with np.errstate(divide="ignore"):
        corner = np.where(kappa > 0, np.sqrt(opts.max_lateral_accel_mps2 / np.maximum(kappa, 1e-300)), np.inf)
    cap = route.effective_speed_limit_mps
    cruise = cap * (1.0 - problem.preferences.speed_reduction)
    hw = np.where(np.isnan(route.half_width_m), np.inf, route.half_width_m)
    v_ref = np.minimum(cruise, corner)
    return RouteLookup(route, cap, v_ref, hw, problem.vf, decel_mps2, opts.vehicle_half_width_m,
                       braking_envelope(route.breaks_m, v_ref, problem.vf, decel_mps2), route_heading(route))


def route_heading(route: Route) -> FloatArray:
    """At each break (m): the heading change from the start (rad), the integral of the curvature."""
    return np.concatenate([[0.0], np.cumsum(np.diff(route.breaks_m) * route.curvature_1pm)])


def braking_envelope(breaks_m: FloatArray, v_seg_mps: FloatArray, final_mps: float, decel_mps2: float) -> FloatArray:
    """At each break (m): the highest speed (m/s) from which every later segment's speed
    ``v_seg_mps`` (entered at its start) and ``final_mps`` at the end can be reached braking at
    ``decel_mps2``."""
    n = v_seg_mps.size
    out = np.empty(n + 1)
    out[n] = final_mps
    for i in range(n - 1, -1, -1):
        ell = breaks_m[i + 1] - breaks_m[i]
        out[i] = min(float(v_seg_mps[i]), math.sqrt(out[i + 1] ** 2 + 2 * decel_mps2 * ell))
    return out
