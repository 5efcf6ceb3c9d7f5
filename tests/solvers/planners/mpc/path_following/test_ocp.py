"""The OCP of mode path_following (solvers/planners/mpc/path_following/ocp.py): the real-time
iteration's damping, its fixed point, compiled stage functions."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Status, Vehicle
from solvers.planners import mpc
from solvers.planners.mpc.path_following.bicycle import BicycleParams, fit_loss_polynomial
from solvers.planners.mpc.path_following.controller import steady_torque_nm
from solvers.planners.mpc.path_following.ocp import PathOcp, compile_function
from solvers.planners.mpc.path_following.options import PathFollowingOptions
from solvers.planners.mpc.path_following.settings import ocp_settings
from solvers.tracks import Corner, build_test_track

# The paper's softened limit is 3 m/s^2; the slack may lift it a little at corner entry.
ACCEL_SOFT_TOL_MPS2 = 0.1
PREFS = Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0)


def test_economic_weighting_keeps_the_tight_corner_within_limits(sports_ev: Vehicle) -> None:
    # Regression (Table I, {q_ax, q_e} = {0, 10}): with an eigenvalue floor in SI units the RTI
    # barely moved the torque plan, braked too late into the 30 m corner (|a_y| up to 6.5 m/s^2 here,
    # off the road on the full lap). The 50 m corner before it is the lap's corner 4.
    track = build_test_track((Corner(50.0, math.radians(90), False), Corner(30.0, math.radians(120), True)),
                             straight_m=60.0)
    problem = PlanningProblem(sports_ev, track.route, PREFS)
    plan = mpc.plan(problem, {"mode": "path_following", "q_d": 10.0, "q_ax": 0.0, "q_e": 10.0, "plant": "model"})
    assert plan.status is Status.FEASIBLE, plan.message
    x = plan.solver.extras
    assert x["failed_steps"] == 0
    assert x["min_edge_margin_m"] > 0
    assert x["max_abs_lateral_accel_mps2"] <= 3.0 + ACCEL_SOFT_TOL_MPS2
    # No bang-bang steering: the steering rate does not jump across most of its range between steps.
    rate = np.asarray(x["steering_rate_radps"])
    assert np.max(np.abs(np.diff(rate))) < 0.5


def test_damped_rti_converges_to_the_nlp_solution(sports_ev: Vehicle) -> None:
    # The Levenberg-Marquardt damping changes the step, not the fixed point: iterated at one state
    # the RTI reaches ipopt's solution of the same NLP.
    problem = PlanningProblem(sports_ev, build_test_track().route, PREFS)
    coeffs, _ = fit_loss_polynomial(sports_ev, 1.1 * float(np.max(problem.route.effective_speed_limit_mps)))
    params = BicycleParams.from_vehicle(sports_ev, coeffs)
    st = ocp_settings(problem, PathFollowingOptions(q_ax=0.0, q_e=10.0))
    n = st.nodes
    xi0 = np.array([0.1, 0.0, 15.0, 0.0, 0.0, 0.0, steady_torque_nm(params, 15.0)])
    kappa = np.concatenate([np.zeros(20), np.full(n - 20, 1 / 50)])  # a 50 m corner 20 m ahead
    v_ref = np.concatenate([np.full(21, 19.4), np.full(n - 20, math.sqrt(3 * 50.0))])
    args = (xi0, kappa, v_ref, np.full(n + 1, 19.4), np.full(n, 2.5))
    ref = PathOcp(params, dataclasses.replace(st, solver="ipopt", max_iterations=500)).solve(*args)
    assert ref.success
    rti = PathOcp(params, dataclasses.replace(st, sqp_iterations=40)).solve(*args)
    assert rti.success and not rti.previous_plan
    # Scaled by the input limits (0.5 rad/s, 4000 N m/s) and the torque range (617 N m).
    assert np.max(np.abs(rti.u[0] - ref.u[0]) / [0.5, 4000.0]) < 1e-3
    assert np.max(np.abs(rti.xi[:, 6] - ref.xi[:, 6])) < 0.01 * 617
    assert np.max(np.abs(rti.xi[:, 2] - ref.xi[:, 2])) < 0.01


def test_compiled_functions_are_cached_and_agree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The image ships gcc (docker/Dockerfile): a machine without one must fail here, not skip.
    assert shutil.which("gcc") is not None, "the compile cache needs a C compiler (gcc)"
    monkeypatch.setenv("ECOPLAN_CASADI_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    fn = ca.Function("tb_probe", [x], [ca.sin(x[0]) * x[1] ** 2 + ca.exp(x[2]), ca.jacobian(ca.sumsqr(x), x)])
    first = compile_function(fn)
    assert first is not None and first.compile_s > 0
    again = compile_function(fn)
    assert again is not None and again.compile_s == 0.0 and again.library == first.library
    assert Path(first.library).parent == tmp_path
    point = np.array([0.3, -1.2, 0.5])
    for compiled, interpreted in zip(again.function(point), fn(point), strict=True):
        assert np.allclose(np.asarray(compiled), np.asarray(interpreted), rtol=1e-14, atol=0)
    # A different function (here: another constant) gets its own library.
    other = compile_function(ca.Function("tb_probe", [x], [2 * x[0], x[1]]))
    assert other is not None and other.library != first.library
    # No compiler (a slim image that ships the cache): cached libraries still load, new ones fall back.
    monkeypatch.setenv("CC", "no-such-compiler")
    cached = compile_function(fn)
    assert cached is not None and cached.library == first.library
    assert compile_function(ca.Function("tb_probe", [x], [3 * x[0]])) is None
