"""The fastest profile as the DP's extra state (solvers/planners/dp/fastest.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Route, Segment, Stop, evaluate, heuristic_baseline, load_preset
from solvers.planners.dp import fastest
from solvers.planners.dp.grid import key_bands, lay_out
from solvers.planners.dp.solve import backward, build_stages, trip_time_s
from solvers.tradeoff import SLOWER_RTOL
from tests.conftest import KMH

V = 80 * KMH


def _climb(vehicle: str, beta: float = 1e7) -> PlanningProblem:
    route = Route.from_segments([Segment(500, V), Segment(1500, V, grade_rad=math.atan(0.06)), Segment(1500, V)],
                                initial_speed_mps=V, final_speed_mps=V)
    return PlanningProblem(load_preset(vehicle), route, Preferences(time_weight_w=beta))


@pytest.mark.parametrize("vehicle", ["ev-truck-40t", "diesel-truck-40t", "compact-ev"])
def test_the_fastest_profile_is_drivable_and_no_slower_than_the_heuristic_driver(vehicle: str) -> None:
    route = Route.from_segments([Segment(700, 50 * KMH), Segment(1500, V, grade_rad=math.atan(0.05)),
                                 Segment(800, 60 * KMH)], [Stop(700, 5.0)])
    p = PlanningProblem(load_preset(vehicle), route)
    lay = lay_out(p, 4.0, 0.05)
    chain = fastest.build_chain(p, lay, 0.0)
    v = fastest.fastest_speeds(lay, chain, p.vf)
    assert v is not None and chain.on.any()
    ev = evaluate(p.vehicle, p.route, lay.grid.s_m, v, initial_speed_mps=p.v0, final_speed_mps=p.vf)
    assert ev.violations == () and not ev.intervals.miss.any()
    assert np.all(v <= lay.hi_mps + 1e-9)
    # Within the trade-off's SLOWER_RTOL (1e-4): the heuristic steps 1 m, the DP's nodes 4 m, and an
    # interval from accelerating into braking for a lower limit is one constant acceleration on the
    # DP's nodes (the compact EV: 189.3289 s against 189.3262 s, measured; both trucks faster).
    assert ev.summary.trip_time_s <= heuristic_baseline(p).summary.trip_time_s * (1 + SLOWER_RTOL)


@pytest.mark.parametrize("beta", [300.0, 3000.0, 1e7])
def test_the_chain_only_adds_paths(beta: float) -> None:
    """The grid's paths are a subset: the optimum with the chain is never above the grid's alone,
    and its objective is the evaluation model's energy + beta * time of the profile it rolls out."""
    p = _climb("ev-truck-40t", beta)
    lay = lay_out(p, 4.0, 0.05)
    bands = key_bands(lay, 1.5, 2.5)
    with_chain = backward(p, build_stages(p, lay, bands, 0.0), beta, None, None)
    grid_only = backward(p, build_stages(p, lay, bands, 0.0, chain=False), beta, None, None)
    assert with_chain.objective_j <= grid_only.objective_j * (1 + 1e-12)
    ev = evaluate(p.vehicle, p.route, lay.grid.s_m, with_chain.speed_mps, initial_speed_mps=p.v0,
                  final_speed_mps=p.vf)
    assert ev.violations == ()
    t = trip_time_s(lay, with_chain.speed_mps)
    assert with_chain.objective_j == pytest.approx(ev.summary.energy_j + beta * t, rel=1e-9)
    if beta == 1e7:  # the climb at full power: 168.28 s against 173.06 s on the grid alone
        assert t < trip_time_s(lay, grid_only.speed_mps) - 4.0


def test_a_coarser_grid_keeps_the_grids_paths_only() -> None:
    from solvers.planners.dp.grid import subset
    from solvers.planners.dp.solve import gathered_stages

    p = _climb("ev-truck-40t")
    lay = lay_out(p, 4.0, 0.05)
    st = build_stages(p, lay, key_bands(lay, 1.5, 2.5), 0.0)
    coarse, sub = subset(lay, 2)
    assert st.chain is not None
    assert gathered_stages(st, coarse, sub, key_bands(coarse, 1.5, 2.5)).chain is None


def test_a_target_the_state_jumps_over_is_met_on_the_grid_alone() -> None:
    # With the state, the plans' trip times jump from 129.48 s to 128.30 s across the target
    # (129.02 s: the heuristic's plus 8 %); the grid alone meets it (measured 2026-12-17).
    from solvers import baseline
    from solvers.planners import plan

    route = Route.from_segments([Segment(700, 50 * KMH), Segment(900, 70 * KMH, grade_rad=math.atan(0.01))],
                                [Stop(700, 5.0)])
    p = PlanningProblem(load_preset("compact-ev"), route, Preferences(extra_time=0.08))
    target = baseline(p).summary.trip_time_s * 1.08
    res = plan(p, "dp", {"ds_m": 20, "dv_mps": 0.5, "grid_error": False})
    assert res.evaluation is not None and not res.warnings, res.warnings
    assert res.evaluation.summary.trip_time_s == pytest.approx(target, rel=0.002)
    assert res.solver.extras["fastest_profile_state"].startswith("not used")
