"""DP with the gear as a state and a shift cost (``options.shift_penalty_g``; issue 15, item 3)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, ProblemError, Route, Segment, Status, Stop, Vehicle, evaluate
from solvers.planners import dp
from solvers.powertrain import ConventionalPowertrain
from solvers.signals import Signal
from tests.conftest import SAME_MODEL_RTOL
from tests.solvers.planners.dp import ENGINE_ROUTE, traced_peak


def _pt(v: Vehicle) -> ConventionalPowertrain:
    assert isinstance(v.powertrain, ConventionalPowertrain)
    return v.powertrain


def _three_gears(truck: Vehicle) -> Vehicle:
    """The truck with three of its ratios (gears 6 to 8): each usable somewhere between 5 and 10 m/s."""
    pt = _pt(truck)
    tr = dataclasses.replace(pt.transmission, gear_ratios=pt.transmission.gear_ratios[5:8])
    return dataclasses.replace(truck, powertrain=dataclasses.replace(pt, transmission=tr))


def _shifts(gears: np.ndarray) -> int:
    """Changes of gear along the moving intervals (a standing interval is neutral, not a shift)."""
    g = gears[gears > 0]
    return int((g[1:] != g[:-1]).sum())


def _exhaustive(problem: PlanningProblem, ds_m: float, dv_mps: float, beta: float, penalty_j: float
                ) -> tuple[float, np.ndarray, np.ndarray]:
    """Every sequence of grid speeds and every gear sequence through ``evaluate(gears=)``: the
    least fuel energy + beta * time + penalty per change of gear over the plans without violations."""
    pt = _pt(problem.vehicle)
    grid = problem.route.discretise(ds_m)
    s, cap = grid.s_m, grid.max_speed_mps
    speeds = np.arange(0.0, cap.max() + 1e-9, dv_mps)
    choices = [[problem.v0]] + [speeds[speeds <= cap[k] + 1e-12].tolist() for k in range(1, s.size - 1)] + [
        [problem.vf]]
    pref = problem.preferences
    best = (math.inf, np.zeros(0), np.zeros(0, dtype=np.int64))
    gear_seqs = list(itertools.product(range(1, pt.gear_count + 1), repeat=s.size - 1))
    for seq in itertools.product(*choices):
        v = np.array(seq)
        if not ((v[:-1] + v[1:]) > 0).all():
            continue
        a = (v[1:] ** 2 - v[:-1] ** 2) / (2 * np.diff(s))
        if (a > pref.max_accel_mps2 + 1e-9).any() or (-a > pref.max_decel_mps2 + 1e-9).any():
            continue
        for gs in gear_seqs:
            g = np.array(gs, dtype=np.int64)
            ev = evaluate(problem.vehicle, problem.route, s, v, gears=g, max_accel_mps2=pref.max_accel_mps2,
                          max_decel_mps2=pref.max_decel_mps2)
            if not ev.feasible:
                continue
            cost = ev.summary.energy_j + beta * ev.summary.trip_time_s + penalty_j * _shifts(g)
            if cost < best[0]:
                best = (cost, v, g)
    return best


# Measured optima (exhaustive): 5 -> 9 m/s shifts once at penalty 0 and 0.3 g, not at 1 g; the 3 %
# climb at 7 m/s shifts twice at 0 and holds one gear (and speed) at 1 g; braking burns no fuel.
@pytest.mark.parametrize(("v0", "vf", "grade_pct", "penalty_g"), [
    (5.0, 9.0, 0.0, 0.0), (5.0, 9.0, 0.0, 0.3), (5.0, 9.0, 0.0, 1.0), (7.0, 7.0, 3.0, 0.0), (7.0, 7.0, 3.0, 1.0),
    (9.0, 5.0, 2.0, 0.5)])
def test_dp_with_the_gear_state_equals_exhaustive_search(diesel_truck: Vehicle, v0: float, vf: float,
                                                         grade_pct: float, penalty_g: float) -> None:
    vehicle = _three_gears(diesel_truck)
    route = Route.from_segments([Segment(60.0, 12.0, grade_rad=math.atan(grade_pct / 100))],
                                initial_speed_mps=v0, final_speed_mps=vf)
    beta = 20_000.0
    problem = PlanningProblem(vehicle, route, Preferences(time_weight_w=beta, max_accel_mps2=2.0,
                                                          max_decel_mps2=2.0))
    p_j = penalty_g * 1e-3 * _pt(vehicle).fuel.lower_heating_value_j_per_kg
    best, v, g = _exhaustive(problem, 20.0, 1.0, beta, p_j)
    assert math.isfinite(best)
    res = dp.plan(problem, {"ds_m": 20.0, "dv_mps": 1.0, "shift_penalty_g": penalty_g})
    assert res.status is Status.OPTIMAL and res.evaluation is not None
    assert res.solver.extras["objective_j"] == pytest.approx(best, rel=SAME_MODEL_RTOL)
    ev = res.evaluation
    assert ev.intervals.gear is not None
    # The plan itself costs the optimum: its gears are the state's, evaluated as such.
    cost = ev.summary.energy_j + beta * ev.summary.trip_time_s + p_j * _shifts(ev.intervals.gear)
    assert cost == pytest.approx(best, rel=SAME_MODEL_RTOL)
    assert ev.feasible
    np.testing.assert_array_equal(ev.speed_mps, v)
    if penalty_g > 0:  # at 0 the gears of equal cost (fuel cut-off) may differ
        np.testing.assert_array_equal(ev.intervals.gear, g)


def _hilly() -> Route:
    return Route.from_segments([Segment(1500.0, 80 / 3.6, grade_rad=math.atan(0.02)),
                                Segment(1500.0, 80 / 3.6, grade_rad=math.atan(-0.02)),
                                Segment(1000.0, 60 / 3.6)], [Stop(4000.0 - 600.0, 10.0)])


_GRID = {"ds_m": 20.0, "dv_mps": 0.25}


def test_off_by_default_and_null_is_todays_plan(diesel_truck: Vehicle) -> None:
    problem = PlanningProblem(diesel_truck, _hilly())
    today = dp.plan(problem, _GRID)
    off = dp.plan(problem, {**_GRID, "shift_penalty_g": None})
    assert dp.DPOptions().shift_penalty_g is None
    assert today.evaluation is not None and off.evaluation is not None
    np.testing.assert_array_equal(off.evaluation.speed_mps, today.evaluation.speed_mps)
    assert off.evaluation.summary == today.evaluation.summary
    assert "gear_state" not in off.solver.extras


def test_penalty_zero_is_the_rule_and_a_large_penalty_shifts_less(diesel_truck: Vehicle) -> None:
    beta = 5_000.0
    problem = PlanningProblem(diesel_truck, _hilly(), Preferences(time_weight_w=beta))
    # The rule's plan with the same passes (no fastest-profile state, no grid-error pass).
    rule = dp.plan(problem, {**_GRID, "fastest_profile": False, "grid_error": False})
    zero = dp.plan(problem, {**_GRID, "shift_penalty_g": 0.0})
    large = dp.plan(problem, {**_GRID, "shift_penalty_g": 200.0})
    for p in (rule, zero, large):
        assert p.status is Status.OPTIMAL and p.evaluation is not None and p.evaluation.feasible
    assert rule.evaluation is not None and zero.evaluation is not None and large.evaluation is not None
    # Penalty 0: the same optimum (the rule is the least fuel over the gears, transition by transition).
    assert zero.solver.extras["objective_j"] == pytest.approx(rule.solver.extras["objective_j"], rel=1e-9)
    f_rule, f_zero = rule.evaluation.summary.fuel_kg, zero.evaluation.summary.fuel_kg
    assert f_rule is not None and f_zero is not None
    assert f_zero <= f_rule * (1 + 1e-3)
    g_zero, g_large = zero.evaluation.intervals.gear, large.evaluation.intervals.gear
    assert g_zero is not None and g_large is not None
    assert _shifts(g_large) < _shifts(g_zero)
    assert large.solver.extras["gear_state"]["shifts"] == _shifts(g_large)
    assert zero.solver.extras["grid_error_estimate_j"] is None  # off with the gear state, and said so
    assert "gear as a state" in zero.detail and "grid-error" in zero.detail
    assert "shift_penalty_g" in zero.solver.extras["optimality"]
    # Fewer shifts cost fuel: never less than the rule's optimum at this beta.
    obj_large = large.solver.extras["objective_j"]
    assert obj_large >= zero.solver.extras["objective_j"] * (1 - 1e-12)


def test_the_plans_gear_column_is_the_states(diesel_truck: Vehicle) -> None:
    """The evaluation of the plan is in the state's gears: re-evaluated with them, bit for bit; the
    rule's gears differ (the penalty holds gears the rule would leave)."""
    problem = PlanningProblem(diesel_truck, _hilly(), Preferences(time_weight_w=5_000.0))
    res = dp.plan(problem, {**_GRID, "shift_penalty_g": 50.0})
    ev = res.evaluation
    assert ev is not None and ev.intervals.gear is not None
    route = problem.route
    k = int(np.searchsorted(ev.s_m, route.stops[0].s_m))
    state_gears = np.delete(ev.intervals.gear, k)  # the stop's standing interval (neutral) taken out
    assert ev.intervals.gear[k] == 0 and (state_gears > 0).all()
    again = evaluate(diesel_truck, route, np.delete(ev.s_m, k), np.delete(ev.speed_mps, k), gears=state_gears)
    assert again.summary == ev.summary
    by_rule = evaluate(diesel_truck, route, np.delete(ev.s_m, k), np.delete(ev.speed_mps, k))
    assert by_rule.intervals.gear is not None
    assert not np.array_equal(by_rule.intervals.gear, ev.intervals.gear)
    assert by_rule.summary.fuel_kg is not None and ev.summary.fuel_kg is not None
    assert by_rule.summary.fuel_kg <= ev.summary.fuel_kg


def test_refused_for_an_electric_vehicle_and_with_signals(compact_ev: Vehicle, diesel_truck: Vehicle) -> None:
    route = Route.from_segments([Segment(500.0, 15.0)])
    for fn in (dp.plan, dp.estimate):
        with pytest.raises(ProblemError) as e:
            fn(PlanningProblem(compact_ev, route), {"shift_penalty_g": 1.0})
        assert e.value.loc == ("options", "shift_penalty_g")
    signals = Route.from_segments([Segment(500.0, 15.0)], signals=[Signal(250.0, green_windows_s=((0.0, 30.0),))])
    with pytest.raises(ProblemError) as e:
        dp.plan(PlanningProblem(diesel_truck, signals), {"shift_penalty_g": 1.0})
    assert e.value.loc == ("options", "shift_penalty_g") and "signals" in str(e.value)
    with pytest.raises(ProblemError):
        dp.plan(PlanningProblem(diesel_truck, route), {"shift_penalty_g": -1.0})


def test_estimate_prices_the_gear_state(diesel_truck: Vehicle) -> None:
    problem = PlanningProblem(diesel_truck, _hilly())
    off = dp.estimate(problem, _GRID)
    on = dp.estimate(problem, {**_GRID, "shift_penalty_g": 1.0})
    n_g = _pt(diesel_truck).gear_count
    assert on.details["gear_state_bytes"] > 0 and off.details["gear_state_bytes"] == 0
    assert on.memory_bytes > off.memory_bytes + 0.5 * n_g * 8 * off.details["table_entries"]
    assert on.seconds > off.seconds and on.work > off.work + n_g * off.details["transitions_per_pass"]


def test_a_target_trip_time_is_met_with_the_gear_state(diesel_truck: Vehicle) -> None:
    """The time weight tuned with the rule's gears, then with the gear state on the plan's grid."""
    target = 300.0
    problem = PlanningProblem(diesel_truck, _hilly(), Preferences(target_trip_time_s=target))
    res = dp.plan(problem, {**_GRID, "shift_penalty_g": 20.0})
    assert res.status is Status.OPTIMAL and res.evaluation is not None
    assert res.evaluation.summary.trip_time_s == pytest.approx(target, rel=2e-3)
    assert not res.warnings
    ex = res.solver.extras
    assert 1 <= ex["gear_state_passes"] <= dp.planner.GEAR_STATE_MAX_PASSES + 1
    assert ex["gear_state"]["shifts"] == _shifts(res.evaluation.intervals.gear)


def test_reported_memory_bounds_the_measured_peak_with_the_gear_state(diesel_truck: Vehicle) -> None:
    """``peak_memory_bytes`` counts the per-gear tables, policies and values beside the plan's
    tables and bounds what tracemalloc measures (not by more than 3x); the estimate bounds both."""
    problem = PlanningProblem(diesel_truck, ENGINE_ROUTE, Preferences(time_weight_w=5000.0))
    opts = {"ds_m": 20.0, "dv_mps": 0.05, "shift_penalty_g": 5.0}
    res, peak = traced_peak(problem, opts)
    reported = res.solver.extras["peak_memory_bytes"]
    assert peak <= reported <= 3 * peak
    assert dp.estimate(problem, opts).memory_bytes >= reported


def test_a_tradeoff_plans_every_point_with_the_gear_state(diesel_truck: Vehicle) -> None:
    """``plan_goals`` (one grid, several goals) builds the per-gear tables once and plans each point with them."""
    from solvers.tradeoff import tradeoff

    tr = tradeoff(PlanningProblem(diesel_truck, _hilly()), "dp", {**_GRID, "shift_penalty_g": 10.0}, points=3)
    plans = [p.plan for p in tr.points if p.plan is not None]
    assert len(plans) == 3
    for p in plans:
        assert p.evaluation is not None and p.evaluation.feasible and p.evaluation.intervals.gear is not None
        assert p.solver.extras["gear_state"]["shifts"] == _shifts(p.evaluation.intervals.gear)
    times = [p.evaluation.summary.trip_time_s for p in plans if p.evaluation is not None]
    assert times == sorted(times)
