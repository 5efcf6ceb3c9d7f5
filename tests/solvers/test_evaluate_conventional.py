"""The evaluation model on a conventional vehicle: fuel, CO2, gears, idling, flagged misses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import Route, Segment, Stop, Vehicle, evaluate
from solvers.cycles import load_cycle
from solvers.evaluate import evaluate_trace
from solvers.powertrain import ConventionalPowertrain
from tests.conftest import SAME_MODEL_RTOL


def _pt(v: Vehicle) -> ConventionalPowertrain:
    assert isinstance(v.powertrain, ConventionalPowertrain)
    return v.powertrain


@pytest.mark.parametrize("grade_pct", [0.0, 3.0])
def test_cruise_fuel_equals_the_map_at_the_best_gear(diesel_truck: Vehicle, grade_pct: float) -> None:
    v = 70 / 3.6
    th = math.atan(grade_pct / 100)
    route = Route.from_segments([Segment(2000.0, 90 / 3.6, grade_rad=th)], initial_speed_mps=v, final_speed_mps=v)
    s = np.linspace(0, 2000, 201)
    ev = evaluate(diesel_truck, route, s, np.full(s.size, v))
    pt = _pt(diesel_truck)
    f = float(diesel_truck.resistance_force_n(np.array([v]), math.sin(th), math.cos(th))[0])
    fuels = [fuel for _, fuel, ok in pt.gear_options(v, f) if ok]
    rate = min(fuels)
    sm = ev.summary
    assert ev.feasible
    assert sm.fuel_kg == pytest.approx(rate * 2000 / v, rel=SAME_MODEL_RTOL)
    assert sm.fuel_l == pytest.approx(sm.fuel_kg / 0.836, rel=1e-12)
    assert sm.co2_kg == pytest.approx(sm.fuel_kg * 3.13, rel=1e-12)
    assert sm.fuel_l_per_100km == pytest.approx(sm.fuel_l / 2000 * 1e5, rel=1e-12)
    assert sm.energy_j == pytest.approx(sm.fuel_kg * 42.7e6, rel=SAME_MODEL_RTOL)  # fuel energy
    assert ev.fuel_kg is not None and ev.fuel_kg[-1] == pytest.approx(sm.fuel_kg, rel=1e-12)
    assert ev.intervals.gear is not None and len(set(ev.intervals.gear.tolist())) == 1
    assert math.isnan(sm.final_soc) and np.isnan(ev.soc).all()  # no battery


def test_standing_at_a_stop_idles(diesel_truck: Vehicle) -> None:
    route = Route.from_segments([Segment(400.0, 50 / 3.6)], [Stop(200.0, 30.0)])
    s = np.linspace(0, 400, 401)
    v = np.sqrt(np.maximum(0.0, 0.4 * np.minimum(s, 400 - s, out=None)))
    v = np.minimum(v, np.sqrt(2 * 0.4 * np.abs(s - 200)))
    ev = evaluate(diesel_truck, route, s, v)
    no_dwell = evaluate(diesel_truck, Route.from_segments([Segment(400.0, 50 / 3.6)], [Stop(200.0, 0.0)]), s, v)
    assert ev.summary.fuel_kg is not None and no_dwell.summary.fuel_kg is not None
    idle = _pt(diesel_truck).engine.idle_fuel_rate_kg_per_s()
    assert ev.summary.fuel_kg - no_dwell.summary.fuel_kg == pytest.approx(30.0 * idle, rel=1e-9)
    assert ev.intervals.gear is not None and 0 in ev.intervals.gear.tolist()


def test_wltc_on_the_truck_flags_every_interval_above_full_load(diesel_truck: Vehicle) -> None:
    cyc = load_cycle("wltc_class3b")
    ev = evaluate_trace(diesel_truck, cyc.time_s, cyc.speed_mps)
    r = ev.intervals
    assert r.fuel_rate_kg_per_s is not None and np.all(np.isfinite(r.fuel_rate_kg_per_s))
    assert ev.fuel_kg is not None and np.all(np.diff(ev.fuel_kg) >= 0)
    # A 40 t truck cannot follow the WLTC's accelerations: those intervals are flagged, the torque
    # reported is the one demanded (above full load), never clipped.
    assert r.miss.any()
    over = r.omega_radps > _pt(diesel_truck).engine.max_speed_radps  # above 122 km/h in top gear
    assert over.any() and np.all(r.miss[over])
    assert np.all(r.torque_nm[r.miss & ~over] > r.max_torque_nm[r.miss & ~over])
    assert {m.constraint for m in ev.trace_misses} == {"torque_envelope", "engine_speed"}
    assert sum(m.count for m in ev.trace_misses) == int(r.miss.sum())
    moving = r.v_bar_mps > 0
    ok = moving & ~r.miss
    assert np.all(r.torque_nm[ok] <= r.max_torque_nm[ok] * (1 + 1e-9) + 1e-9)  # no usable interval above full load


def test_electric_vehicles_report_no_fuel(compact_ev: Vehicle) -> None:
    cyc = load_cycle("wltc_class3b")
    ev = evaluate_trace(compact_ev, cyc.time_s, cyc.speed_mps)
    assert ev.summary.fuel_kg is None and ev.fuel_kg is None and ev.intervals.gear is None
    assert ev.summary.fuel_l_per_100km is None


def test_fused_conventional_path_equals_interval_response(diesel_truck: Vehicle) -> None:
    """The compiled pass of ``evaluate`` and ``evaluate_trace`` for an engine gives the very arrays
    of the NumPy definition (``interval_response`` through ``ConventionalPowertrain.respond``)."""
    from solvers.evaluate import interval_response

    rng = np.random.default_rng(5)
    route = Route.from_segments([Segment(500.0, 25.0, grade_rad=math.atan(0.03)), Segment(500.0, 25.0,
                                 grade_rad=math.atan(-0.05))], [Stop(500.0, 12.0)], initial_speed_mps=5.0)
    s = np.linspace(0, 1000, 501)
    v = np.clip(10 + np.cumsum(rng.normal(0, 0.3, s.size)), 0.5, 24.0)
    v[0] = 5.0
    v[250] = v[-1] = 0.0
    ev = evaluate(diesel_truck, route, s, v)
    r = ev.intervals
    ds = np.diff(s)
    dt = 2 * ds / (v[:-1] + v[1:])
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    ins = 250
    va, vb = np.insert(v[:-1], ins, 0.0), np.insert(v[1:], ins, 0.0)
    ref = interval_response(diesel_truck, va, vb, np.insert(dt, ins, 12.0), np.insert(ds, ins, 0.0),
                            np.insert(sin_g, ins, 0.0), np.insert(cos_g, ins, 1.0))
    for name in ("dt_s", "v_bar_mps", "accel_mps2", "wheel_force_n", "brake_force_n", "torque_nm", "omega_radps",
                 "max_torque_nm", "battery_power_w", "energy_j", "fuel_rate_kg_per_s", "gear", "miss"):
        np.testing.assert_array_equal(getattr(r, name), getattr(ref, name), err_msg=name)
    assert (r.gear == 0).sum() == 1 and r.miss.any() and (~r.miss).any()


def test_fused_trace_pass_equals_interval_response(diesel_truck: Vehicle) -> None:
    """``evaluate_trace``'s compiled pass (times given, flat road) is the NumPy definition bit for bit."""
    from solvers.evaluate import interval_response

    cyc = load_cycle("wltc_class3b")
    ev = evaluate_trace(diesel_truck, cyc.time_s, cyc.speed_mps)
    v = cyc.speed_mps
    dt, ds = np.diff(cyc.time_s), np.diff(cyc.distance_m)
    ref = interval_response(diesel_truck, v[:-1], v[1:], dt, ds)
    for name in ("dt_s", "ds_m", "v_bar_mps", "accel_mps2", "resistance_force_n", "wheel_force_n", "brake_force_n",
                 "torque_nm", "omega_radps", "max_torque_nm", "battery_power_w", "energy_j", "fuel_rate_kg_per_s",
                 "gear", "miss"):
        np.testing.assert_array_equal(getattr(ev.intervals, name), getattr(ref, name), err_msg=name)
    assert ev.intervals.gear is not None and {0, 1}.issubset(set(ev.intervals.gear.tolist()))  # stands, launches


def test_rule_entry_points_agree(diesel_truck: Vehicle) -> None:
    """``respond_one`` (the planners' entry, all of ``kernel_args``) gives what ``respond`` (the
    compact ``respond_fast``) gives: standing, launch, every gear forced or free, braking, misses."""
    from solvers.powertrain.conventional import respond_one

    pt = _pt(diesel_truck)
    rng = np.random.default_rng(11)
    v = np.concatenate([[0.0, 0.5, 1.0], rng.uniform(0, 36, 400)])
    f = rng.uniform(-80_000, 80_000, v.size)
    gears = rng.integers(0, pt.gear_count + 1, v.size)
    r = pt.respond_in_gears(v, f, gears)
    assert r.gear is not None and r.fuel_rate_kg_per_s is not None
    args = pt.kernel_args()
    res = np.empty(7)
    for i in range(v.size):
        g, miss = respond_one(float(v[i]), float(f[i]), int(gears[i]), *args, res)
        assert (g, miss) == (int(r.gear[i]), bool(r.miss[i]))
        got = [r.torque_nm[i], r.omega_radps[i], r.brake_force_n[i], r.max_torque_nm[i], r.fuel_rate_kg_per_s[i]]
        np.testing.assert_array_equal(res[:5], got)
    assert r.miss.any() and (~r.miss).any() and (r.gear == 0).any()
