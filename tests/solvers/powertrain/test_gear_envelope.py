"""The optimal-gear fuel rate at a fixed speed as an exact piecewise-linear function of wheel force,
against the rule itself (``ConventionalPowertrain.respond``)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import Vehicle
from solvers.powertrain import ConventionalPowertrain, Engine, Fuel, FuelMap, FullLoadCurve, Transmission
from solvers.powertrain.gear_envelope import build_envelopes
from tests.conftest import SAME_MODEL_RTOL


def _pt(v: Vehicle) -> ConventionalPowertrain:
    assert isinstance(v.powertrain, ConventionalPowertrain)
    return v.powertrain


def _check(pt: ConventionalPowertrain, v: np.ndarray, f_max: float, per_speed: int, seed: int) -> None:
    """At random forces per speed: the same misses as the rule, the rule's fuel rate to rounding
    (ties between gears within the rule's 1e-9 aside)."""
    env = build_envelopes(pt, v)
    rng = np.random.default_rng(seed)
    s = np.repeat(np.arange(v.size), per_speed)
    f = rng.uniform(-f_max, f_max, s.size)
    exact = pt.respond(v[s], f)
    assert exact.fuel_rate_kg_per_s is not None
    got = env.fuel_rate(s, f)
    np.testing.assert_array_equal(np.isinf(got), exact.miss)
    ok = ~exact.miss
    assert ok.sum() > 0.3 * ok.size and exact.miss.any()
    ref = exact.fuel_rate_kg_per_s
    np.testing.assert_allclose(got[ok], ref[ok], rtol=SAME_MODEL_RTOL, atol=0)
    # Beyond a tie it is rounding (measured 1.2e-15 relative at most on the preset truck); fuel cut
    # off is 0 exactly.
    pos = ok & (ref > 0)
    assert np.max(np.abs(got[pos] - ref[pos]) / ref[pos]) < 1e-12
    assert np.all(got[ok & (ref == 0)] == 0)


def test_envelope_is_the_rule_on_the_preset_truck(diesel_truck: Vehicle) -> None:
    pt = _pt(diesel_truck)
    rng = np.random.default_rng(1)
    # Launch speeds (clutch slipping), every gear's range, and above the top speed (no gear at all).
    v = np.concatenate([rng.uniform(0.05, pt.top_speed_mps() + 2.0, 1500), [0.1, 1.0, 2.0, 2.1]])
    _check(pt, v, 80_000.0, 200, 2)


def test_envelope_at_the_forces_where_the_rule_changes(diesel_truck: Vehicle) -> None:
    """Near the breakpoints themselves: zero force, each gear's fuel cut-off and full-load force."""
    pt = _pt(diesel_truck)
    v = np.array([3.0, 8.0, 14.0, 22.0])
    env = build_envelopes(pt, v)
    tr, en = pt.transmission, pt.engine
    forces, speeds = [], []
    for s, vs in enumerate(v):
        for ratio in tr.gear_ratios:
            w = vs * ratio * tr.final_drive_ratio / tr.wheel_radius_m
            if not en.idle_speed_radps <= w <= en.max_speed_radps:
                continue
            k = tr.wheel_radius_m / (ratio * tr.final_drive_ratio)
            a = en.auxiliary_power_w / w
            t_full = float(en.full_load.max_torque(w))
            for f in (-a / (k * tr.efficiency), 0.0, (t_full - a) * tr.efficiency / k):
                for d in (-1e-3, 1e-3):
                    forces.append(f + d)
                    speeds.append(s)
    f = np.array(forces)
    idx = np.array(speeds)
    exact = pt.respond(v[idx], f)
    assert exact.fuel_rate_kg_per_s is not None
    got = env.fuel_rate(idx, f)
    np.testing.assert_array_equal(np.isinf(got), exact.miss)
    ok = ~exact.miss
    np.testing.assert_allclose(got[ok], exact.fuel_rate_kg_per_s[ok], rtol=SAME_MODEL_RTOL, atol=1e-15)


def test_envelope_with_a_hand_made_engine() -> None:
    """A small map with auxiliaries and no idle-speed point on the grid, three gears."""
    w = [50.0, 50.0, 50.0, 130.0, 130.0, 130.0, 250.0, 250.0, 250.0, 180.0]
    t = [-500.0, 1000.0, 3000.0, -500.0, 1200.0, 3000.0, -500.0, 900.0, 3000.0, 2100.0]
    fuel = [1e-4, 2e-3, 6e-3, 2e-4, 3.5e-3, 9e-3, 4e-4, 5e-3, 1.4e-2, 8e-3]
    engine = Engine(
        idle_speed_radps=60.0, max_speed_radps=200.0,
        full_load=FullLoadCurve((60.0, 120.0, 200.0), (1500.0, 2500.0, 2000.0), (-200.0, -250.0, -300.0)),
        fuel_map=FuelMap(tuple(w), tuple(t), tuple(fuel)),
        fuel=Fuel("diesel", 42.7e6, 0.836, 3.13), auxiliary_power_w=3000.0,
    )
    pt = ConventionalPowertrain(Transmission(0.5, 3.0, (4.0, 2.0, 1.0), 0.95), engine)
    v = np.linspace(0.2, pt.top_speed_mps() + 1.0, 400)
    _check(pt, v, 40_000.0, 300, 5)


def test_envelope_refuses_standing_still(diesel_truck: Vehicle) -> None:
    with pytest.raises(ValueError, match="speeds > 0"):
        build_envelopes(_pt(diesel_truck), np.array([0.0, 1.0]))
