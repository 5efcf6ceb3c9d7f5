"""``PlanningProblem.reference_arrays``: the reference cycle's tuples as arrays, made once per problem."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, load_preset


def test_reference_arrays_are_the_tuples_as_independent_copies() -> None:
    problem = PlanningProblem.from_cycle("ece15", load_preset("compact-ev"))
    assert problem.reference_time_s is not None and problem.reference_speed_mps is not None
    t_s, v_mps = problem.reference_arrays()
    assert t_s.dtype == np.float64 and t_s.flags.writeable
    assert t_s.tolist() == list(problem.reference_time_s)
    assert v_mps.tolist() == list(problem.reference_speed_mps)
    t_s[:] = -1.0  # the caller's copy: the next caller still gets the cycle
    again, _ = problem.reference_arrays()
    assert again.tolist() == list(problem.reference_time_s) and again is not t_s
    # A problem made by dataclasses.replace reads its own tuples, not the old problem's arrays.
    slower = dataclasses.replace(problem, reference_speed_mps=tuple(0.5 * v for v in problem.reference_speed_mps),
                                 preferences=Preferences())
    assert slower.reference_arrays()[1].tolist() == [0.5 * v for v in problem.reference_speed_mps]


def test_reference_arrays_need_a_reference_cycle() -> None:
    problem = PlanningProblem(load_preset("compact-ev"), Route.from_segments([Segment(300.0, 10.0)]))
    with pytest.raises(ValueError, match="no reference cycle"):
        problem.reference_arrays()
