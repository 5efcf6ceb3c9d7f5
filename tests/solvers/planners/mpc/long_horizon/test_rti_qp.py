"""The QP of one real-time iteration (solvers/planners/mpc/long_horizon/rti_qp.py)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import PlanningProblem
from solvers.planners.mpc.long_horizon.model import build_model, nlp_cost_j
from solvers.planners.mpc.long_horizon.options import LongHorizonOptions
from solvers.planners.mpc.long_horizon.reference import initial_guess
from solvers.planners.mpc.long_horizon.rti_qp import QPBuilder, qp_size
from tests.solvers.planners.mpc.long_horizon.conftest import N_SMALL


def test_persistent_osqp_solves_the_rti_qps_as_casadi_osqp(hilly_problem: PlanningProblem) -> None:
    """The osqp package kept set up (new numbers each solve) gives the same QP solutions as CasADi's
    OSQP plugin (set up anew each call, eps 1e-7, polished), over a sequence of SQP iterations
    whose Hessian, constraint matrix and bounds all change."""
    model = build_model(hilly_problem, LongHorizonOptions(intervals=N_SMALL))
    lin = initial_guess(hilly_problem, model)
    persistent = QPBuilder(model, model.n, "osqp_persistent")
    casadi = QPBuilder(model, model.n, "osqp")
    cur = lin
    for lam in (3000.0, 3000.0, 8000.0):
        a, b = persistent.solve(0, cur, lam, 0, True, cur), casadi.solve(0, cur, lam, 0, True, cur)
        assert a.trajectory is not None and b.trajectory is not None
        v_a, v_b = model.speed_mps(a.trajectory.e_j), model.speed_mps(b.trajectory.e_j)
        assert np.max(np.abs(v_a - v_b)) < 1e-3  # m/s
        assert nlp_cost_j(model, a.trajectory, lam) == pytest.approx(nlp_cost_j(model, b.trajectory, lam), rel=1e-5)
        assert a.solve.converged and a.solve.cpu_ms > 0.0
        cur = a.trajectory
    # A fixed past (equal bounds) turns bound rows into equalities; the solution keeps them.
    fixed = persistent.solve(0, cur, 3000.0, 5, False, cur).trajectory
    assert fixed is not None
    assert np.allclose(fixed.e_j[:6], cur.e_j[:6], rtol=1e-6, atol=1e-2)  # J (standing start: E = 0)


def test_qp_size_is_the_builders(hilly_problem: PlanningProblem) -> None:
    model = build_model(hilly_problem, LongHorizonOptions(intervals=N_SMALL))
    b = QPBuilder(model, model.n, "osqp_persistent")
    assert qp_size(model.n) == (b.nv, b.a_pattern.shape[0])


def test_the_first_qp_of_a_cycle_route_in_fewer_iterations_for_the_static_scaling() -> None:
    """EUDC from the cycle (17 m intervals): the start-up QP at lambda_t = 0 from the heuristic
    guess, ill-conditioned for ADMM. The default settings (10 Ruiz passes once, one of OSQP's per
    update) need a fraction of the iterations of OSQP's own 3 passes alone; both costs are within
    OSQP's tolerance of a polished 1e-9 solve (measured: 1.8e-5 and 1.1e-6 relative)."""
    from solvers import load_preset
    from solvers.planners.mpc.qp import PERSISTENT_OSQP, QP_SOLVERS

    pb = PlanningProblem.from_cycle("eudc", load_preset("compact-ev"))
    m = build_model(pb, LongHorizonOptions())
    lin = initial_guess(pb, m)
    def builder(**settings: object) -> QPBuilder:
        b = QPBuilder(m, m.n, PERSISTENT_OSQP)
        b.qp = type(b.qp)(PERSISTENT_OSQP, b.h_pattern, b.a_pattern, {**QP_SOLVERS[PERSISTENT_OSQP], **settings})
        return b

    a = QPBuilder(m, m.n, PERSISTENT_OSQP).solve(0, lin, 0.0, 0, True, lin)
    b = builder(equilibration_passes=0, scaling=3).solve(0, lin, 0.0, 0, True, lin)
    tight = builder(eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=200_000).solve(0, lin, 0.0, 0, True, lin)
    assert a.trajectory is not None and b.trajectory is not None and tight.trajectory is not None
    assert a.solve.iterations * 3 <= b.solve.iterations
    ref = nlp_cost_j(m, tight.trajectory, 0.0)
    for sol in (a, b):
        assert sol.trajectory is not None
        assert nlp_cost_j(m, sol.trajectory, 0.0) == pytest.approx(ref, rel=5e-5)
