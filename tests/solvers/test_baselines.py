"""Baselines: the heuristic driver of Hamednia et al. eq. (19)-(20) and the cycle itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import (
    InfeasibleRouteError,
    PlanningProblem,
    Preferences,
    Route,
    Segment,
    Stop,
    Vehicle,
    baseline,
    heuristic_baseline,
    heuristic_profile,
    load_cycle,
)
from tests.conftest import KMH


def test_heuristic_driver_respects_every_limit(small_problem: PlanningProblem) -> None:
    ev = heuristic_baseline(small_problem)
    assert ev.violations == ()
    pref = small_problem.preferences
    assert ev.summary.max_accel_mps2 <= pref.max_accel_mps2 + 1e-9
    assert ev.summary.max_decel_mps2 <= pref.max_decel_mps2 + 1e-9
    # It does cruise at the limits: 50 km/h before 800 m, 70 km/h after the stop.
    s, v = ev.s_m, ev.speed_mps
    assert np.max(v[s < 800]) == pytest.approx(50 * KMH)
    assert np.max(v[s > 1200]) == pytest.approx(70 * KMH)
    # Trip time (eq. 20) is the integral of ds / v plus the dwell.
    s_h, v_h = heuristic_profile(small_problem)
    t = float(np.sum(2 * np.diff(s_h) / (v_h[1:] + v_h[:-1]))) + 20.0
    assert ev.summary.trip_time_s == pytest.approx(t, rel=1e-12)


def test_speed_reduction_cruises_lower(compact_ev: Vehicle, small_route: Route) -> None:
    p = PlanningProblem(compact_ev, small_route, Preferences(speed_reduction=0.1))
    ev = heuristic_baseline(p)
    assert np.max(ev.speed_mps[ev.s_m < 800]) == pytest.approx(0.9 * 50 * KMH)


def test_power_limited_acceleration(truck: Vehicle) -> None:
    # A loaded 40 t truck cannot reach 1.5 m/s^2 on a 5 % climb: the powertrain limits it.
    route = Route.from_segments([Segment(3000.0, 80 * KMH, grade_rad=math.atan(0.05))])
    ev = heuristic_baseline(PlanningProblem(truck, route))
    assert not ev.trace_misses
    assert ev.summary.max_accel_mps2 < 1.5
    r = ev.intervals
    # At speed it runs on the power limit (within the margin the heuristic keeps).
    pushing = r.torque_nm > 0.99 * r.max_torque_nm
    assert pushing.mean() > 0.5


def test_stop_too_close_for_the_decel_limit_is_infeasible(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(500.0, 70 * KMH)], [Stop(40.0, 5.0)], initial_speed_mps=70 * KMH)
    with pytest.raises(InfeasibleRouteError) as err:
        heuristic_profile(PlanningProblem(compact_ev, route))
    e = err.value
    assert e.constraint == "max_decel" and e.s_m == pytest.approx(40.0)
    assert e.needed == pytest.approx((70 * KMH) ** 2 / (2 * 40.0), rel=1e-9)
    assert e.limit == 2.5 and "4.73" in str(e)


def test_grade_the_motor_cannot_climb(compact_ev: Vehicle) -> None:
    weak = Vehicle(
        mass_kg=compact_ev.mass_kg * 3,
        rotating_mass_kg=compact_ev.rotating_mass_kg,
        road_load=compact_ev.road_load,
        powertrain=compact_ev.powertrain,
        battery=compact_ev.battery,
    )
    route = Route.from_segments([Segment(200.0, 50 * KMH), Segment(300.0, 50 * KMH, grade_rad=math.atan(0.25))])
    with pytest.raises(InfeasibleRouteError) as err:
        heuristic_profile(PlanningProblem(weak, route))
    assert err.value.constraint == "traction_force"
    assert err.value.needed is not None and err.value.limit is not None
    assert err.value.needed > err.value.limit
    assert err.value.s_m >= 200.0


def test_cycle_baseline_is_the_cycle(compact_ev: Vehicle) -> None:
    cyc = load_cycle("eudc")
    p = PlanningProblem.from_cycle(cyc, compact_ev)
    ev = baseline(p)
    assert ev.summary.trip_time_s == cyc.duration_s
    assert ev.summary.distance_m == pytest.approx(cyc.distance_m[-1], rel=1e-12)


class _WrappedPowertrain:
    """The compact EV's powertrain behind the bare Powertrain protocol (not an ElectricPowertrain):
    the heuristic driver must then use the tabulated envelope."""

    def __init__(self, inner: object) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


def test_heuristic_driver_on_a_protocol_powertrain(compact_ev: Vehicle) -> None:
    """On a climb where the power limit binds, the tabulated envelope drives as the exact one."""
    import dataclasses

    route = Route.from_segments([Segment(400.0, 90 * KMH), Segment(600.0, 90 * KMH, grade_rad=math.atan(0.08))])
    exact = PlanningProblem(compact_ev, route, Preferences(max_accel_mps2=3.0))
    wrapped = dataclasses.replace(compact_ev, powertrain=_WrappedPowertrain(compact_ev.powertrain))  # type: ignore[arg-type]
    s, v = heuristic_profile(exact)
    s_w, v_w = heuristic_profile(PlanningProblem(wrapped, route, Preferences(max_accel_mps2=3.0)))
    assert np.array_equal(s, s_w)
    # The envelope binds somewhere (else this test would not compare it): below the comfort limit.
    a = np.diff(v**2) / (2 * np.diff(s))
    assert np.any((a > 0.05) & (a < 3.0 - 1e-6) & (v[1:] < 90 * KMH - 1e-6))
    assert np.max(np.abs(v - v_w)) < 1e-4
