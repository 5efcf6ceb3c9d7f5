"""MPC mode ``path_following``: spatial economic MPC on a curvilinear bicycle model (Rocha et al.).

The model (eq. 1-3, spatial form eq. 7-8, RK4, power balance) is :mod:`.bicycle`; the OCP of
eq. (9) and its CasADi solvers (our real-time iteration, ipopt, fatrop) :mod:`.ocp`; the route
over the horizon (curvature, eq. 10, caps, lateral bounds) :mod:`.horizon`; what a request must
satisfy and the OCP settings :mod:`.settings`; the closed loop and its plant :mod:`.controller`;
the path-following extras :mod:`.result`; ``plan`` and ``estimate`` :mod:`.planner`; the
closed loop's plants (the model itself, or the high-fidelity double track) :mod:`.plant`;
``warm_up`` :mod:`.warm`. The plan's
evaluation is the core evaluation model's on the executed ``v_x(s)``.
"""

from solvers.planners.mpc.path_following.controller import PathFollowingRun
from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.planners.mpc.path_following.planner import MODE, estimate, fair_baseline, plan
from solvers.planners.mpc.path_following.warm import warm_up

__all__ = ["MODE", "PathFollowingOptions", "PathFollowingRun", "estimate", "fair_baseline", "plan", "warm_up"]
