"""The conventional powertrain against hand computation (vehicle-model.md, "Conventional powertrain")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import Vehicle
from solvers.errors import ProblemError
from solvers.powertrain import ConventionalPowertrain, Engine, Fuel, FuelMap, FullLoadCurve, Retarder, Transmission
from solvers.powertrain.gear_map import gear_map
from solvers.vehicle import Powertrain
from tests.conftest import SAME_MODEL_RTOL

RPM = 2 * math.pi / 60
G_PER_H = 1 / 3.6e6


def _pt(v: Vehicle) -> ConventionalPowertrain:
    assert isinstance(v.powertrain, ConventionalPowertrain)
    return v.powertrain


def _hand(pt: ConventionalPowertrain, v: float, f: float, g: int) -> tuple[float, float, float, bool]:
    """(engine speed, engine torque, fuel rate, usable) in gear g by the model's equations, fuel from scipy."""
    tr, en = pt.transmission, pt.engine
    ratio = tr.gear_ratios[g - 1] * tr.final_drive_ratio
    w = v * ratio / tr.wheel_radius_m
    drive = f * tr.wheel_radius_m / (ratio * tr.efficiency) if f >= 0 else f * tr.wheel_radius_m * tr.efficiency / ratio
    t = drive + en.auxiliary_power_w / w
    usable = en.idle_speed_radps <= w <= en.max_speed_radps and t <= float(en.full_load.max_torque(w))
    fuel = float(en.fuel_map.reference()(w, t)) if t >= 0 else 0.0
    return w, t, fuel, usable


def test_both_powertrains_implement_the_protocol(diesel_truck: Vehicle, compact_ev: Vehicle) -> None:
    assert isinstance(diesel_truck.powertrain, Powertrain) and isinstance(compact_ev.powertrain, Powertrain)
    assert diesel_truck.powertrain.kind == "conventional" and compact_ev.powertrain.kind == "electric"
    assert diesel_truck.battery is None and not diesel_truck.is_electric
    with pytest.raises(ProblemError, match="electric vehicles only") as err:
        diesel_truck.electric("planner 'analytical'")
    assert err.value.loc == ("vehicle", "powertrain")


def test_fuel_at_a_hand_computed_operating_point(diesel_truck: Vehicle) -> None:
    """12th gear at 1203.6 rpm with 1067 N m at the flywheel: VECTO's map point, 25176.6 g/h."""
    pt = _pt(diesel_truck)
    tr, en = pt.transmission, pt.engine
    w = 1203.6 * RPM
    v = w * tr.wheel_radius_m / (tr.gear_ratios[-1] * tr.final_drive_ratio)
    ratio = tr.gear_ratios[-1] * tr.final_drive_ratio
    f = (1067.0 - en.auxiliary_power_w / w) * ratio * tr.efficiency / tr.wheel_radius_m
    r = pt.respond_in_gears(np.array([v]), np.array([f]), np.array([12]))
    assert r.fuel_rate_kg_per_s is not None
    assert r.omega_radps[0] == pytest.approx(w, rel=1e-12)
    assert r.torque_nm[0] == pytest.approx(1067.0, rel=1e-12)
    assert r.fuel_rate_kg_per_s[0] == pytest.approx(25176.6 * G_PER_H, rel=1e-9)
    assert r.source_power_w[0] == pytest.approx(25176.6 * G_PER_H * 42.7e6, rel=1e-9)
    assert not r.miss[0]


@pytest.mark.parametrize("grade_pct", [0.0, 2.0])
def test_cruise_equals_the_map_at_the_best_gear(diesel_truck: Vehicle, grade_pct: float) -> None:
    pt = _pt(diesel_truck)
    v = 80 / 3.6
    th = math.atan(grade_pct / 100)
    f = float(diesel_truck.resistance_force_n(np.array([v]), math.sin(th), math.cos(th))[0])
    cands = [(fuel, g) for g in range(1, 13) for (_, _, fuel, ok) in [_hand(pt, v, f, g)] if ok]
    best_fuel, best_g = min(cands, key=lambda c: (c[0], -c[1]))
    r = pt.respond(np.array([v]), np.array([f]))
    assert r.gear is not None and r.fuel_rate_kg_per_s is not None
    assert int(r.gear[0]) == best_g
    assert r.fuel_rate_kg_per_s[0] == pytest.approx(best_fuel, rel=SAME_MODEL_RTOL)
    if grade_pct == 0:  # the preset's note: 12th gear, 1273 rpm, 707 N m, 18.0 kg/h
        assert best_g == 12 and r.omega_radps[0] / RPM == pytest.approx(1273.2, abs=0.1)
        assert r.torque_nm[0] == pytest.approx(707.5, abs=0.1) and best_fuel * 3600 == pytest.approx(18.0, abs=0.01)


def _flat_engine(aux_w: float = 0.0, stop_start: bool = False) -> Engine:
    """An engine whose fuel map is constant (1 g/s everywhere): every usable gear ties."""
    w = [50.0, 50.0, 250.0, 250.0]
    t = [-500.0, 3000.0, -500.0, 3000.0]
    return Engine(
        idle_speed_radps=60.0, max_speed_radps=200.0,
        full_load=FullLoadCurve((60.0, 200.0), (2000.0, 2000.0), (-200.0, -300.0)),
        fuel_map=FuelMap(tuple(w), tuple(t), (1e-3,) * 4),
        fuel=Fuel("diesel", 42.7e6, 0.836, 3.13), auxiliary_power_w=aux_w, stop_start=stop_start,
    )


def _flat_pt(retarder: Retarder | None = None) -> ConventionalPowertrain:
    return ConventionalPowertrain(Transmission(0.5, 3.0, (4.0, 2.0, 1.0), 0.95), _flat_engine(), retarder)


def test_a_tie_goes_to_the_higher_gear() -> None:
    pt = _flat_pt()
    # v = 20 m/s: gear 1 at 480 rad/s (too fast), gear 2 at 240 (too fast)... choose v = 8 m/s:
    # gears at 192, 96 and 48 rad/s: gears 1 and 2 usable, 3 below idle.
    r = pt.respond(np.array([8.0]), np.array([1000.0]))
    assert r.gear is not None and int(r.gear[0]) == 2
    assert [ok for _, _, ok in pt.gear_options(8.0, 1000.0)] == [True, True, False]


def test_braking_gear_highest_unless_more_engine_brake_is_needed() -> None:
    pt = _flat_pt()
    v = 8.0  # gears 1 (192 rad/s) and 2 (96 rad/s) usable
    k2 = 0.5 / (2.0 * 3.0)
    # A light braking force the engine brake of gear 2 holds: highest usable gear, no service brake.
    t_mot2 = -200.0 - 100.0 * (96.0 - 60.0) / 140.0
    f_light = 0.5 * t_mot2 / (k2 * 0.95)
    r = pt.respond(np.array([v]), np.array([f_light]))
    assert r.gear is not None and r.fuel_rate_kg_per_s is not None
    assert int(r.gear[0]) == 2 and r.brake_force_n[0] == 0.0 and r.fuel_rate_kg_per_s[0] == 0.0  # cut-off
    # A hard one: gear 1 brakes most (its motoring torque at 192 rad/s times the larger ratio).
    f_hard = -20_000.0
    r = pt.respond(np.array([v]), np.array([f_hard]))
    assert r.gear is not None and int(r.gear[0]) == 1
    t_mot1 = -200.0 - 100.0 * (192.0 - 60.0) / 140.0
    k1 = 0.5 / (4.0 * 3.0)
    engine_brake_n = -t_mot1 / (k1 * 0.95)
    assert r.torque_nm[0] == pytest.approx(t_mot1, rel=1e-12)
    assert r.brake_force_n[0] == pytest.approx(20_000.0 - engine_brake_n, rel=1e-9)
    # A retarder takes the next part before the service brake.
    ret = _flat_pt(Retarder(max_torque_nm=500.0, max_power_w=1e9))
    r2 = ret.respond(np.array([v]), np.array([f_hard]))
    assert r2.brake_force_n[0] == pytest.approx(20_000.0 - engine_brake_n - 500.0 * 3.0 / (0.5 * 0.95), rel=1e-9)


def test_launch_slips_the_clutch_at_idle(diesel_truck: Vehicle) -> None:
    pt = _pt(diesel_truck)
    tr, en = pt.transmission, pt.engine
    v, f = 0.5, 20_000.0  # first gear reaches idle at 0.70 m/s
    w1 = v * tr.gear_ratios[0] * tr.final_drive_ratio / tr.wheel_radius_m
    assert w1 < en.idle_speed_radps
    t_clutch = f * tr.wheel_radius_m / (tr.gear_ratios[0] * tr.final_drive_ratio * tr.efficiency)
    r = pt.respond(np.array([v]), np.array([f]))
    assert r.gear is not None and r.fuel_rate_kg_per_s is not None
    assert int(r.gear[0]) == 1 and r.omega_radps[0] == en.idle_speed_radps
    t_eng = t_clutch + en.auxiliary_power_w / en.idle_speed_radps
    assert r.torque_nm[0] == pytest.approx(t_eng, rel=1e-12)
    assert r.loss_w[0] == pytest.approx(t_clutch * (en.idle_speed_radps - w1), rel=1e-12)  # slip power
    assert r.fuel_rate_kg_per_s[0] == pytest.approx(float(en.fuel_map.reference()(en.idle_speed_radps, t_eng)),
                                                    rel=SAME_MODEL_RTOL)


def test_idling_and_stop_start(diesel_truck: Vehicle) -> None:
    pt = _pt(diesel_truck)
    en = pt.engine
    r = pt.respond(np.array([0.0]), np.array([0.0]))
    idle = float(en.fuel_map.reference()(en.idle_speed_radps, en.auxiliary_power_w / en.idle_speed_radps))
    assert r.gear is not None and r.fuel_rate_kg_per_s is not None
    assert int(r.gear[0]) == 0 and r.fuel_rate_kg_per_s[0] == pytest.approx(idle, rel=SAME_MODEL_RTOL)
    assert diesel_truck.standstill_power_w == pytest.approx(idle * 42.7e6, rel=SAME_MODEL_RTOL)
    ss = ConventionalPowertrain(pt.transmission, _flat_engine(stop_start=True))
    assert ss.standstill_power_w() == 0.0
    r = ss.respond(np.array([0.0]), np.array([0.0]))
    assert r.fuel_rate_kg_per_s is not None and r.fuel_rate_kg_per_s[0] == 0.0


def test_above_full_load_is_flagged_not_clipped(diesel_truck: Vehicle) -> None:
    pt = _pt(diesel_truck)
    v, f = 20.0, 60_000.0  # no gear has that at 72 km/h
    r = pt.respond(np.array([v]), np.array([f]))
    assert r.miss[0] and r.torque_nm[0] > r.max_torque_nm[0] > 0
    assert all(not ok for _, _, ok in pt.gear_options(v, f))
    # The envelope the planners see is the best usable gear's full load.
    f_max = float(pt.max_wheel_force_n(np.array([v]))[0])
    assert not pt.respond(np.array([v]), np.array([0.999 * f_max])).miss[0]
    assert pt.respond(np.array([v]), np.array([1.001 * f_max])).miss[0]


def test_a_forced_gear_is_used_and_an_unusable_one_flagged(diesel_truck: Vehicle) -> None:
    pt = _pt(diesel_truck)
    v = 80 / 3.6
    f = float(diesel_truck.resistance_force_n(np.array([v]))[0])
    r = pt.respond_in_gears(np.array([v, v]), np.array([f, f]), np.array([11, 3]))
    assert r.gear is not None and r.gear.tolist() == [11, 3]
    assert r.miss.tolist() == [False, True]  # 3rd gear at 80 km/h overspeeds the engine
    with pytest.raises(ProblemError, match=r"1\.\.12"):
        pt.respond_in_gears(np.array([v]), np.array([f]), np.array([13]))


def test_tabulated_gear_map_is_close_to_the_exact_rule(diesel_truck: Vehicle) -> None:
    """Hamednia's offline bottom level: the table is within 0.5 % (median) and 5 % (95th
    percentile) of the exact rule; its worst points straddle the fuel cut-off and gear jumps."""
    pt = _pt(diesel_truck)
    acc = gear_map(pt).accuracy(pt)
    assert acc.points > 1000
    assert acc.median_rel < 0.005 and acc.p95_rel < 0.05
    assert gear_map(pt) is gear_map(pt)  # built once per vehicle
