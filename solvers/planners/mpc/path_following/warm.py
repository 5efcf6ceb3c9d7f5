"""``warm_up()`` of MPC mode ``path_following``."""

from __future__ import annotations

from solvers.planners.mpc.path_following.planner import plan

__all__ = ["warm_up"]


def warm_up() -> None:
    """Load what a path-following request uses: CasADi, the RTI's compiled stage function and the
    high-fidelity plant's (compiled into the cache on a machine that has neither, 10-30 s each; loaded
    from it afterwards), HPIPM's workspace, the loss fit and the evaluation model. A 12 m straight of
    the ``sports-ev-4wd`` preset at 30 km/h: a dozen control steps."""
    from solvers import PlanningProblem, Route, Segment, load_preset

    route = Route.from_segments([Segment(12.0, 50 / 3.6, half_width_m=3.5)], initial_speed_mps=30 / 3.6,
                                final_speed_mps=30 / 3.6, name="path-following warm-up")
    plan(PlanningProblem(load_preset("sports-ev-4wd"), route))
