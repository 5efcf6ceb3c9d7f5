"""``evaluate(gears=...)``: a plan's own gears instead of the optimal-gear rule's (issue 15, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import ProblemError, Route, Segment, Stop, Vehicle, evaluate
from solvers.evaluate import interval_response
from solvers.powertrain import ConventionalPowertrain

_FIELDS = ("dt_s", "ds_m", "v_bar_mps", "accel_mps2", "resistance_force_n", "wheel_force_n", "brake_force_n",
           "torque_nm", "omega_radps", "max_torque_nm", "battery_power_w", "energy_j", "fuel_rate_kg_per_s", "gear",
           "miss")


def _hilly_profile() -> tuple[Route, np.ndarray, np.ndarray]:
    """A random profile with a launch, a stop with dwell, a climb and a descent."""
    rng = np.random.default_rng(5)
    route = Route.from_segments([Segment(500.0, 25.0, grade_rad=math.atan(0.03)),
                                 Segment(500.0, 25.0, grade_rad=math.atan(-0.05))], [Stop(500.0, 12.0)])
    s = np.linspace(0, 1000, 501)
    v = np.clip(10 + np.cumsum(rng.normal(0, 0.3, s.size)), 0.5, 24.0)
    v[0] = v[250] = v[-1] = 0.0
    return route, s, v


def _without_dwell(gears: np.ndarray, ev_gear: np.ndarray, route: Route, s: np.ndarray) -> np.ndarray:
    """The rule's gears of the original intervals (the standing interval of a dwell taken out)."""
    k = int(np.searchsorted(s, route.stops[0].s_m))
    assert ev_gear[k] == 0
    return np.delete(gears, k)


def test_the_rules_own_gears_give_the_rule_bit_for_bit(diesel_truck: Vehicle) -> None:
    route, s, v = _hilly_profile()
    rule = evaluate(diesel_truck, route, s, v)
    assert rule.intervals.gear is not None
    own = _without_dwell(rule.intervals.gear, rule.intervals.gear, route, s)
    assert len(set(own.tolist())) > 3  # launch, several gears
    forced = evaluate(diesel_truck, route, s, v, gears=own)
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(forced.intervals, name), getattr(rule.intervals, name), err_msg=name)
    assert forced.summary == rule.summary
    assert [x.constraint for x in forced.violations] == [x.constraint for x in rule.violations]
    # 0 lets the rule choose: all zeros is the rule too.
    free = evaluate(diesel_truck, route, s, v, gears=np.zeros(s.size - 1, dtype=np.int64))
    assert free.summary == rule.summary


def test_forced_gears_take_the_numpy_path_equally(diesel_truck: Vehicle) -> None:
    """The compiled pass with forced gears equals ``interval_response(gears=)`` (the NumPy definition)."""
    pt = diesel_truck.powertrain
    assert isinstance(pt, ConventionalPowertrain)
    rng = np.random.default_rng(3)
    route = Route.from_segments([Segment(1000.0, 25.0, grade_rad=math.atan(0.02))], initial_speed_mps=8.0,
                                final_speed_mps=8.0)
    s = np.linspace(0, 1000, 201)
    v = np.clip(8 + np.cumsum(rng.normal(0, 0.3, s.size)), 0.5, 24.0)
    v[0] = v[-1] = 8.0
    gears = rng.integers(0, pt.gear_count + 1, s.size - 1)
    ev = evaluate(diesel_truck, route, s, v, gears=gears)
    ds = np.diff(s)
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    ref = interval_response(diesel_truck, v[:-1], v[1:], 2 * ds / (v[:-1] + v[1:]), ds, sin_g, cos_g, gears)
    for name in _FIELDS:
        np.testing.assert_array_equal(getattr(ev.intervals, name), getattr(ref, name), err_msg=name)
    assert ev.intervals.gear is not None
    moving_forced = gears > 0
    np.testing.assert_array_equal(ev.intervals.gear[moving_forced], gears[moving_forced])
    assert ev.intervals.miss.any() and (~ev.intervals.miss).any()  # random gears: some cannot deliver


def test_a_forced_gear_that_cannot_deliver_is_flagged_not_clipped(diesel_truck: Vehicle) -> None:
    pt = diesel_truck.powertrain
    assert isinstance(pt, ConventionalPowertrain)
    v = 70 / 3.6
    s = np.linspace(0, 1000, 11)
    speed = np.full(s.size, v)

    def climb(pct: float) -> tuple[Route, list[tuple[int, float, bool]]]:
        th = math.atan(pct / 100)
        r = Route.from_segments([Segment(1000.0, 90 / 3.6, grade_rad=th)], initial_speed_mps=v, final_speed_mps=v)
        f = float(diesel_truck.resistance_force_n(np.array([v]), math.sin(th), math.cos(th))[0])
        return r, pt.gear_options(v, f)

    route, opts = climb(3.0)
    rule = evaluate(diesel_truck, route, s, speed)
    assert rule.feasible and rule.intervals.gear is not None
    g_rule = int(rule.intervals.gear[0])
    # Top gear on a 3 % climb at 70 km/h is above full load: a torque miss.
    top = pt.gear_count
    assert not opts[top - 1][2] and top != g_rule
    ev = evaluate(diesel_truck, route, s, speed, gears=np.full(s.size - 1, top))
    assert [x.constraint for x in ev.violations] == ["torque_envelope"]
    assert ev.violations[0].count == s.size - 1
    assert ev.intervals.miss.all() and ev.intervals.gear is not None and (ev.intervals.gear == top).all()
    assert (ev.intervals.torque_nm > ev.intervals.max_torque_nm).all()  # the demand, not clipped
    # First gear at 70 km/h: the engine beyond its maximum speed.
    low = evaluate(diesel_truck, route, s, speed, gears=np.full(s.size - 1, 1))
    assert [x.constraint for x in low.violations] == ["engine_speed"]
    assert (low.intervals.omega_radps > pt.max_engine_speed_radps).all()
    with pytest.raises(ProblemError):
        evaluate(diesel_truck, route, s, speed, gears=np.full(s.size - 1, top), trace_miss_policy="raise")
    # A usable forced gear other than the rule's burns at least the rule's fuel (a 2 % climb).
    route, opts = climb(2.0)
    rule = evaluate(diesel_truck, route, s, speed)
    assert rule.feasible and rule.intervals.gear is not None
    g_rule = int(rule.intervals.gear[0])
    usable = [g for g, _, ok in opts if ok and g != g_rule]
    assert usable
    other = evaluate(diesel_truck, route, s, speed, gears=np.full(s.size - 1, usable[0]))
    assert other.feasible
    assert other.summary.fuel_kg is not None and rule.summary.fuel_kg is not None
    assert other.summary.fuel_kg >= rule.summary.fuel_kg
    np.testing.assert_allclose(other.summary.fuel_kg, opts[usable[0] - 1][1] * 1000 / v, rtol=1e-9)


def test_bad_gears_are_refused(diesel_truck: Vehicle, compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(100.0, 20.0)], initial_speed_mps=10.0, final_speed_mps=10.0)
    s = np.linspace(0, 100, 6)
    v = np.full(s.size, 10.0)
    for bad in (np.ones(4, dtype=np.int64), np.full(5, 99), np.full(5, -1), np.full(5, 1.5)):
        with pytest.raises(ProblemError) as e:
            evaluate(diesel_truck, route, s, v, gears=bad)
        assert e.value.loc == ("profile", "gear")
    with pytest.raises(ProblemError) as e:
        evaluate(compact_ev, route, s, v, gears=np.ones(5, dtype=np.int64))
    assert e.value.loc == ("profile", "gear")
