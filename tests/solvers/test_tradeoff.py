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


def _climb_route(kind: str) -> Route:
    v = 80 / 3.6
    if kind == "6pct":  # issue 17: the DP's fastest plan took 173.1 s against the baseline's 168.3 s
        segs = [Segment(500, v), Segment(1500, v, grade_rad=math.atan(0.06)), Segment(1500, v)]
    else:  # up 4 %, down 3 %, up 2 %
        segs = [Segment(300, v), Segment(2000, v, grade_rad=math.atan(0.04)),
                Segment(800, v, grade_rad=math.atan(-0.03)), Segment(1200, v, grade_rad=math.atan(0.02)),
                Segment(500, v)]
    return Route.from_segments(segs, initial_speed_mps=v, final_speed_mps=v)


def test_dp_10mw_plan_on_a_climb_is_no_slower_than_the_baseline() -> None:
    # Issue 17: one DP stage changes the speed by a whole grid step, so on a full-power climb the
    # grid alone slows faster than the truck (173.1 s against 168.3 s); along the fastest profile
    # (solvers/planners/dp/fastest.py) it keeps up (168.28 s measured).
    from solvers import Preferences, baseline
    from solvers.planners import plan

    p = PlanningProblem(load_preset("ev-truck-40t"), _climb_route("6pct"), Preferences(time_weight_w=1e7))
    fast = plan(p, "dp", {"grid_error": False})  # the default grid
    assert fast.evaluation is not None and fast.evaluation.violations == ()
    assert fast.evaluation.summary.trip_time_s <= baseline(p).summary.trip_time_s * (1 + 1e-9)


def _assert_front_starts_at_the_baseline(p: PlanningProblem, extra: tuple[float, ...] = (0.0, 0.01)) -> None:
    """The DP's fastest point no slower than the baseline, and the baseline's time plus each of
    ``extra`` met (issue 17: "+0 %" and "+1 %" failed on a 50 km truck route)."""
    from solvers import baseline

    t_base = baseline(p).summary.trip_time_s
    tr = tradeoff(p, "dp", {"grid_error": False}, trip_times_s=[t_base * (1 + x) for x in extra])
    fast = tr.points[0]
    assert fast.fastest and fast.evaluation is not None and fast.evaluation.violations == ()
    assert tr.fastest_trip_time_s <= t_base * (1 + 1e-9)
    assert not any("slower than the baseline" in w for w in tr.warnings)
    for pt in tr.points[1:]:
        assert pt.error is None and pt.trip_time_s is not None and pt.target_trip_time_s is not None
        assert abs(pt.trip_time_s / pt.target_trip_time_s - 1) <= 0.002


@pytest.mark.parametrize("vehicle", ["ev-truck-40t", "diesel-truck-40t"])
@pytest.mark.parametrize("kind", ["6pct", "rolling"])
def test_dp_front_on_a_climb_starts_at_the_baseline(vehicle: str, kind: str) -> None:
    # The diesel truck's most economical plan on the 6 % climb is its fastest (203.3 s for every
    # time weight down to 1e-6 W: full load on the climb, where nothing below the fastest profile
    # holds a speed, then cruising), so a slower trip time is out of reach there: "+0 %" only.
    extra = (0.0,) if (vehicle, kind) == ("diesel-truck-40t", "6pct") else (0.0, 0.01)
    _assert_front_starts_at_the_baseline(PlanningProblem(load_preset(vehicle), _climb_route(kind)), extra)


def _hilly(km: float, elevation_scale: float) -> Route:
    """The first ``km`` of the shipped hilly route (signal-free), its elevation scaled."""
    import json
    from importlib import resources

    import numpy as np

    data = json.loads(resources.files("solvers").joinpath("data/routes/hilly_118km.json").read_text())
    s = np.asarray(data["s_m"], dtype=float)
    keep = s <= km * 1000
    limit = np.asarray(data["speed_limit_kmh"], dtype=float)[: int(keep.sum()) - 1] / 3.6
    v0 = float(data["initial_speed_kmh"]) / 3.6
    return Route.from_elevation(s[keep], elevation_scale * np.asarray(data["elevation_m"], dtype=float)[keep], limit,
                                initial_speed_mps=v0, final_speed_mps=v0)


@pytest.mark.parametrize("vehicle", ["ev-truck-40t", "diesel-truck-40t"])
def test_dp_front_on_a_hilly_route_starts_at_the_baseline(vehicle: str) -> None:
    # 10 km of the hilly route with its elevation doubled: on the grid alone the DP's fastest fell
    # behind on every long climb (50 km: 2301.8 s against 2262.6 s for the EV truck).
    _assert_front_starts_at_the_baseline(PlanningProblem(load_preset(vehicle), _hilly(10.0, 2.0)))
