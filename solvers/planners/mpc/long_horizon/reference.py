"""The heuristic driver (Hamednia et al., eq. 19-20): the initial guess, the baseline, the allowed time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.baselines import cycle_baseline, heuristic_profile
from solvers.evaluate import Evaluation, evaluate
from solvers.planners.mpc.long_horizon.model import Model, Trajectory, trajectory_from_speeds
from solvers.problem import PlanningProblem

__all__ = ["Reference", "heuristic_profile", "heuristic_reference", "initial_guess"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class Reference:
    """The heuristic driver's profile (the initial guess) and the baseline, computed once."""

    s_m: FloatArray
    speed_mps: FloatArray
    baseline: Evaluation


def heuristic_reference(problem: PlanningProblem) -> Reference:
    """The heuristic profile of ``problem`` and its baseline (the cycle's on a route from a cycle)."""
    s_h, v_h = heuristic_profile(problem)
    if problem.reference_time_s is not None:
        base = cycle_baseline(problem)
    else:  # what solvers.baselines.heuristic_baseline does, without driving the heuristic twice
        base = evaluate(
            problem.vehicle, problem.route, s_h, v_h, initial_speed_mps=problem.v0, final_speed_mps=problem.vf,
            signal_margin_s=problem.preferences.signal_margin_s,
        )
    return Reference(s_h, v_h, base)


def initial_guess(problem: PlanningProblem, model: Model, ref: Reference | None = None) -> Trajectory:
    """The heuristic profile on the grid, within the node bounds: the first linearisation point."""
    ref = ref or heuristic_reference(problem)
    v = np.interp(model.grid.s_m, ref.s_m, ref.speed_mps)
    v = np.clip(v, model.grid.v_min_mps, model.grid.v_max_mps)
    return trajectory_from_speeds(model, v)
