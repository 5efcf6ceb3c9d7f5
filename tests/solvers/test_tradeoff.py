"""The trade-off sweep (solvers/tradeoff.py): spacing, the shared work, the rising points flagged."""

from __future__ import annotations

import math

import pytest

from solvers import PlanningProblem, ProblemError, Route, Segment, Stop, load_preset
from solvers.plan import Plan, SolverStats
from solvers.status import Status
from solvers.tradeoff import TradeoffPoint, _flag_rises, target_trip_times, tradeoff


def _problem() -> PlanningProblem:
    route = Route.from_segments([Segment(700, 50 / 3.6), Segment(900, 70 / 3.6)], [Stop(700, 5)])
    return PlanningProblem(load_preset("compact-ev"), route)


def test_target_trip_times_span_the_slowdown() -> None:
    ts = target_trip_times(100.0, 4, 0.3)
    assert ts == pytest.approx([110.0, 120.0, 130.0])
    assert target_trip_times(100.0, 1, 0.3) == []


@pytest.mark.parametrize(("kw", "loc"), [({"points": 1}, ("points",)), ({"trip_times_s": [-1.0]}, ("trip_times_s", 0)),
                                         ({"max_slowdown": 0.0}, ("max_slowdown",))])
def test_bad_arguments_name_the_field(kw: dict[str, object], loc: tuple[object, ...]) -> None:
    with pytest.raises(ProblemError) as err:
        tradeoff(_problem(), "analytical", **kw)  # type: ignore[arg-type]
    assert err.value.loc == loc


class _Summary:
    def __init__(self, t: float, e: float) -> None:
        self.trip_time_s, self.energy_j = t, e


class _Ev:
    def __init__(self, t: float, e: float) -> None:
        self.summary = _Summary(t, e)


def _point(t: float, e: float) -> TradeoffPoint:
    plan = Plan("x", Status.OPTIMAL, _Ev(t, e), SolverStats("x", 1.0))  # type: ignore[arg-type]
    return TradeoffPoint(t, plan, 1.0)


def test_a_point_above_a_faster_one_is_flagged_and_sorted() -> None:
    warnings: list[str] = []
    pts = _flag_rises([_point(120, 9.0), _point(100, 10.0), _point(110, 9.5), _point(130, 9.6)], warnings)
    assert [p.trip_time_s for p in pts] == [100, 110, 120, 130]
    assert [p.rises for p in pts] == [False, False, False, True]
    assert len(warnings) == 1 and "130.0 s" in warnings[0]


@pytest.mark.parametrize("planner", ["analytical", "dp"])
def test_the_front_shares_the_planners_work_and_falls(planner: str) -> None:
    opts = {"ds_m": 10, "dv_mps": 0.1, "grid_error": False} if planner == "dp" else None
    tr = tradeoff(_problem(), planner, opts, points=4, max_slowdown=0.2)
    assert tr.shared_work
    energies = [p.energy_j for p in tr.points]
    assert all(e is not None and math.isfinite(e) for e in energies)
    assert energies == sorted(energies, reverse=True)  # type: ignore[type-var]
    assert tr.points[0].fastest and tr.points[0].trip_time_s == tr.fastest_trip_time_s
    if planner == "dp":  # the tables were built once: later points cost no table time
        assert all(p.plan is not None and p.plan.solver.extras["tables_ms"] == 0.0 for p in tr.points[1:])


def test_a_limit_between_speed_grid_points_costs_no_time() -> None:
    # 77 km/h is 21.39 m/s: between the 0.5 m/s grid's points, and on the grid as a cap.
    from solvers import Preferences, baseline
    from solvers.planners import plan

    v = 77 / 3.6
    route = Route.from_segments([Segment(3000, v)], initial_speed_mps=v, final_speed_mps=v)
    p = PlanningProblem(load_preset("ev-truck-40t"), route, Preferences(time_weight_w=1e7))
    fast = plan(p, "dp", {"ds_m": 10, "dv_mps": 0.5, "grid_error": False})
    assert fast.evaluation is not None
    assert fast.evaluation.summary.trip_time_s <= baseline(p).summary.trip_time_s * (1 + 1e-9)


@pytest.mark.xfail(strict=True, reason="issue 17 item 2, not fixed: one DP stage changes the speed by a whole grid "
                   "step (v dv / ds of acceleration), so on a full-power climb the DP slows faster than the truck "
                   "(docs/tradeoff.md)")
def test_dp_fastest_on_a_climb_is_slower_than_the_baseline() -> None:
    from solvers import Preferences, baseline
    from solvers.planners import plan

    v = 80 / 3.6
    route = Route.from_segments([Segment(500, v), Segment(1500, v, grade_rad=math.atan(0.06)), Segment(1500, v)],
                                initial_speed_mps=v, final_speed_mps=v)
    p = PlanningProblem(load_preset("ev-truck-40t"), route, Preferences(time_weight_w=1e7))
    fast = plan(p, "dp", {"grid_error": False})  # default grid: 173.1 s against 168.3 s when written
    assert fast.evaluation is not None
    assert fast.evaluation.summary.trip_time_s <= baseline(p).summary.trip_time_s * (1 + 1e-9)
