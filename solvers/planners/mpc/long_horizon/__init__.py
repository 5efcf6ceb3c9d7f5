"""MPC mode ``long_horizon``: RTI-SQP eco-driving over the whole route (Hamednia et al., EV case).

Spatial model (eq. 6-9, :mod:`.model`) on a distance grid (:mod:`.grid`); stage cost eq. (41) with
the battery power of eq. (40) and the force limits of eq. (42)-(43) fitted to the vehicle's
evaluation model (``solvers/planners/mpc/fit.py``); one QP per update (:mod:`.rti_qp`), one Newton
step on the time costate (:mod:`.costate`), the evaluation model as the plant (:mod:`.plant`), the
heuristic driver as initial guess and default allowed time (:mod:`.reference`), the loop itself in
:mod:`.controller`; :mod:`.sqp` is the open-loop SQP that verifies the RTI. Traffic signals
(:mod:`.signals`): a green window per signal, chosen by the analytical planner's window DP, bounds
the time state at the signal's node in every QP.
"""

from solvers.planners.mpc.long_horizon.controller import LongHorizonRun, run_closed_loop
from solvers.planners.mpc.long_horizon.model import Model, Trajectory, build_model, nlp_cost_j
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.planners.mpc.long_horizon.planner import MODE, estimate, plan
from solvers.planners.mpc.long_horizon.sqp import SQPResult, solve_sqp
from solvers.planners.mpc.long_horizon.warm import warm_up

__all__ = [
    "MODE",
    "LongHorizonOptions",
    "LongHorizonRun",
    "Model",
    "SQPResult",
    "Trajectory",
    "build_model",
    "estimate",
    "nlp_cost_j",
    "plan",
    "run_closed_loop",
    "solve_sqp",
    "warm_up",
]
