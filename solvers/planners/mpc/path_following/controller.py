"""The path-following MPC's closed loop (Rocha et al.): one economic MPC per control interval.

Every ``ds = horizon_m / horizon_nodes`` metres the controller measures the full state of the
plant, solves the economic MPC of eq. (9) (:mod:`.ocp`) and applies the first input for the next
``ds`` metres. A solve that does not converge is not applied: the previous plan's input for this
interval is (its shifted warm start); with no converged plan yet, or after more failures in a row
than the plan's horizon, the run stops with ``iteration_limit``
(``solvers/planners/mpc/closed_loop.py``). The plant is the same single-track model
(:mod:`.bicycle`) integrated with ``plant_substeps`` RK4 sub-steps per interval and split at every
change of curvature: a consistency check of the controller, not a high-fidelity simulator. A lap
the controller cannot drive ends as ``infeasible`` with the place and the reason: a plant state that
is no longer finite (the vehicle spun out of the model's range), a vehicle that stalls (below
0.5 m/s; the spatial model needs it moving) or one whose centre is more than 1 m beyond the road's
edge.

The plant is ``options.plant`` (:mod:`.plant`): ``high_fidelity`` (default; a double-track model
with magic-formula tyres, load transfer and actuator lags that the controller does not know) or
``model`` (the single-track model itself, integrated with ``plant_substeps`` RK4 sub-steps).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.plan import CancelCheck, ProgressCallback
from solvers.planners.mpc import closed_loop
from solvers.planners.mpc.closed_loop import LoopResult, LoopStop, Solve, StepOutcome
from solvers.planners.mpc.path_following.bicycle import BicycleParams
from solvers.planners.mpc.path_following.horizon import RouteLookup
from solvers.planners.mpc.path_following.ocp import PathOcp
from solvers.planners.mpc.path_following.plant import HighFidelityPlant, ModelPlant, make_plant
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["PathFollowingRun", "control_nodes", "run_closed_loop", "steady_torque_nm"]

FloatArray = npt.NDArray[np.float64]
_TIME = 0  # "time_s" leads both plants' quadratures
_STALL_MPS = 0.5  # below this the spatial model's 1 / s_dot is too large to integrate: a stall
_OFF_ROAD_M = 1.0  # the vehicle's centre this far beyond the road's edge: off the track, the lap ends


def steady_torque_nm(params: BicycleParams, speed_mps: float) -> float:
    """Torque (N m) that holds ``speed_mps`` on a straight: rolling plus drag over C_E."""
    v = speed_mps
    f = params.rolling_force_n + params.drag_linear_n_per_mps * v + params.drag_quadratic_n_per_mps2 * v**2
    return f / params.motor_speed_per_wheel_speed_1pm


def control_nodes(length_m: float, ds_m: float) -> FloatArray:
    """The positions (m) where the controller runs: every ``ds_m`` from 0, and the route's end."""
    s = np.concatenate([np.arange(0.0, length_m - 1e-9, ds_m), [length_m]])
    if s.size >= 2 and s[-1] - s[-2] < 1e-6:
        s = np.delete(s, -2)
    return np.asarray(s, dtype=float)


@dataclass(frozen=True, slots=True)
class PathFollowingRun:
    """The closed loop's result on the control nodes: measured plant states ``(steps + 1, 7)``,
    inputs ``(steps, 2)``, cumulative plant quadratures ``(steps + 1, len(plant.quadratures))``, the
    step log, the largest slack of each softened constraint, the set-up solve's time (ms), the plant,
    its full states on the nodes (``(steps + 1, 11)`` for the high-fidelity plant, else the 7), the
    QP solver's iterations per step (sqp_rti) and the steps whose QP stopped at its iteration cap."""

    s_m: FloatArray
    states: FloatArray
    inputs: FloatArray
    quad: FloatArray
    loop: LoopResult
    max_slack: FloatArray
    max_projection: float
    setup_ms: float
    plant: ModelPlant | HighFidelityPlant
    plant_states: FloatArray
    qp_iterations: npt.NDArray[np.int64]
    qp_capped_steps: int

    @property
    def quadratures(self) -> tuple[str, ...]:
        """Names of the columns of ``quad``."""
        return tuple(self.plant.quadratures)


class _Controller:
    """The state of the loop between steps (module docstring)."""

    def __init__(self, problem: PlanningProblem, params: BicycleParams, ocp: PathOcp, look: RouteLookup,
                 plant_substeps: int, plant: str = "model", front_torque_share: float = 0.5) -> None:
        self.route, self.ocp, self.look = problem.route, ocp, look
        st = ocp.settings
        self.n, self.ds = st.nodes, st.ds_m
        self.s_nodes = control_nodes(problem.route.length_m, self.ds)
        self.steps = self.s_nodes.size - 1
        xi0 = np.array([0.0, 0.0, problem.v0, 0.0, 0.0, 0.0, steady_torque_nm(params, problem.v0)])
        self.plant = make_plant(plant, problem.vehicle, params, xi0, plant_substeps, front_torque_share,
                                codegen=st.codegen == "auto")
        self.xi = self.plant.xi
        self.states = np.empty((self.steps + 1, self.xi.size))
        self.states[0] = self.xi
        full = self._full_state()
        self.plant_states = np.empty((self.steps + 1, full.size))
        self.plant_states[0] = full
        self.inputs = np.zeros((self.steps, 2))
        self.qp_iterations = np.zeros(self.steps, dtype=np.int64)  # sqp_rti: the QP solver's, per step
        self.qp_capped = 0  # steps whose QP stopped at its iteration cap (ocp.QP_ITERATION_CAP)
        self.quad = np.zeros((self.steps + 1, len(self.plant.quadratures)))
        self.max_slack = np.zeros(3)
        self.max_projection = 0.0
        self.k = 0
        self.failed_in_a_row: int | None = None  # None until a solve converged
        self.setup_ms = self._setup()

    def _setup(self) -> float:
        """One untimed solve at the initial state: CasADi allocates its workspace on the first call,
        which would otherwise count as the slowest step. The warm start is reset afterwards."""
        t0 = time.perf_counter()
        h = self.look.horizon(0.0, self.ds, self.n)
        self.setup_solve = self.ocp.solve(self.xi, h.kappa_1pm, h.v_ref_mps, h.v_cap_mps, h.d_bound_m)
        self.ocp.initial_guess(self.xi)
        return (time.perf_counter() - t0) * 1e3

    def _full_state(self) -> FloatArray:
        return self.plant.state if isinstance(self.plant, HighFidelityPlant) else self.plant.xi

    @property
    def finished(self) -> bool:
        return self.k >= self.steps

    def progress(self) -> float:
        return self.k / self.steps

    def _fallback(self, status: str, s_m: float) -> None:
        """A failed solve: the previous plan stands in while it lasts (closed_loop.py)."""
        if self.failed_in_a_row is None or self.failed_in_a_row + 1 >= self.n:
            why = "before any solve converged" if self.failed_in_a_row is None else (
                f"in {self.failed_in_a_row + 1} steps in a row, longer than the last converged plan")
            raise LoopStop(Status.ITERATION_LIMIT, f"the {self.ocp.settings.solver} solve did not converge at "
                                                   f"s_m={s_m:.1f} (status {status!r}) {why}")
        self.failed_in_a_row += 1

    def _drive(self, u: FloatArray, s_a: float, s_b: float) -> FloatArray:
        """Integrate the plant over [s_a, s_b], split at every change of curvature; the quadratures."""
        breaks, route = self.route.breaks_m, self.route
        cuts = breaks[(breaks > s_a + 1e-9) & (breaks < s_b - 1e-9)]
        q = np.zeros(len(self.plant.quadratures))
        before = self.xi.copy()
        for a, b in zip(np.concatenate([[s_a], cuts]), np.concatenate([cuts, [s_b]]), strict=True):
            kap = float(route.curvature_1pm[route.segment_at(0.5 * (a + b))])
            q += self.plant.drive(u, kap, b - a)
            self.xi = self.plant.xi
            if not (np.all(np.isfinite(self.xi)) and self.xi[2] > _STALL_MPS):
                break
        # A lap the controller cannot drive ends as a plan with the reason (never a backend failure):
        # the vehicle stalls, spins out of the model's range, or leaves the road.
        where = (f"at s_m={s_b:.1f} (before it: speed {before[2]:.2f} m/s, lateral offset {before[0]:.2f} m, "
                 f"heading error {before[1]:.3f} rad)")
        if not np.all(np.isfinite(self.xi)):
            raise LoopStop(Status.INFEASIBLE, f"the closed loop lost the vehicle {where}: the plant's state is no "
                                              "longer finite (spun or stalled); this controller cannot drive the lap")
        if self.xi[2] <= _STALL_MPS:
            raise LoopStop(Status.INFEASIBLE, f"the vehicle stalled {where} (speed {self.xi[2]:.3g} m/s); "
                                              "the spatial model needs it moving")
        hw = float(self.look.half_width_m[self.look.segment(np.array([s_b]))[0]])
        if abs(self.xi[0]) > hw + _OFF_ROAD_M:
            raise LoopStop(Status.INFEASIBLE, f"the vehicle left the track {where}: lateral offset "
                                              f"{self.xi[0]:.2f} m on a half-width of {hw:g} m")
        return q

    def step(self) -> StepOutcome:
        k = self.k
        s0, s1 = float(self.s_nodes[k]), float(self.s_nodes[k + 1])
        # The controller's time (the horizon, the bounds, the solve, the warm start; not the plant):
        # what a vehicle's computer would spend per step. Python's cyclic garbage collection waits
        # until it is done, as in a real-time loop: one full collection took 65 ms of CPU within a
        # step of the 1.5 km lap (measured), ten solves' worth; the whole step's time
        # (``step_wall_ms_*``) still includes it.
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            t0, c0 = time.perf_counter(), time.thread_time()
            h = self.look.horizon(s0, self.ds, self.n)
            sol = self.ocp.solve(self.xi, h.kappa_1pm, h.v_ref_mps, h.v_cap_mps, h.d_bound_m)
            wall_ms, cpu_ms = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        finally:
            if gc_was_enabled:
                gc.enable()
        self.qp_iterations[k] = sol.qp_iterations
        self.qp_capped += sol.return_status == "QP_iteration_limit" and not sol.previous_plan  # applied
        if sol.previous_plan:
            self._fallback(sol.return_status, s0)
        else:
            self.failed_in_a_row = 0
            self.max_slack = np.maximum(self.max_slack, sol.slack.max(axis=0))
            self.max_projection = max(self.max_projection, sol.projection)
        self.inputs[k] = sol.u[0]
        t0 = float(self.quad[k, _TIME])
        q = self._drive(sol.u[0], s0, s1)
        self.states[k + 1] = self.xi
        self.plant_states[k + 1] = self._full_state()
        self.quad[k + 1] = self.quad[k] + q
        self.k += 1
        rec = Solve(sol.success, sol.return_status, sol.iterations, wall_ms, cpu_ms)
        return StepOutcome(s0, t0, (rec,), (), fallback=sol.previous_plan)


def run_closed_loop(problem: PlanningProblem, params: BicycleParams, ocp: PathOcp, look: RouteLookup,
                    plant_substeps: int, *, plant: str = "model", front_torque_share: float = 0.5,
                    progress: ProgressCallback | None = None,
                    cancel: CancelCheck | None = None) -> tuple[PathFollowingRun, Any]:
    """Drive ``problem.route`` in closed loop against ``plant`` (``"model"`` or ``"high_fidelity"``);
    returns the run and the set-up solve."""
    ctl = _Controller(problem, params, ocp, look, plant_substeps, plant, front_torque_share)
    loop = closed_loop.run(ctl, cancel=cancel, progress=progress)
    n_done = ctl.k
    run = PathFollowingRun(ctl.s_nodes[: n_done + 1], ctl.states[: n_done + 1], ctl.inputs[:n_done],
                           ctl.quad[: n_done + 1], loop, ctl.max_slack, ctl.max_projection, ctl.setup_ms,
                           ctl.plant, ctl.plant_states[: n_done + 1], ctl.qp_iterations[:n_done], ctl.qp_capped)
    return run, ctl.setup_solve
