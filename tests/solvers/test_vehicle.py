"""Vehicle model: loss models at hand-computed points, the envelope, validation messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import (
    Battery,
    Driveline,
    ElectricPowertrain,
    MapLoss,
    Motor,
    PolynomialLoss,
    ProblemError,
    QuadraticLoss,
    list_presets,
    load_preset,
    preset_spec,
    vehicle_from_spec,
    vehicle_to_spec,
)
from tests.conftest import EXACT_RTOL as EXACT


def test_quadratic_loss_hand_computed() -> None:
    loss = QuadraticLoss(k0_w=100, k1_w_per_radps=0.5, k2_w_per_radps2=0.0006, kt_w_per_nm2=0.08)
    # 100 + 0.5*500 + 0.0006*500^2 + 0.08*100^2 = 100 + 250 + 150 + 800
    assert loss.loss_w(np.array([500.0]), np.array([100.0]))[0] == pytest.approx(1300.0, rel=EXACT)
    # Generating torque: the T^2 term is symmetric.
    assert loss.loss_w(np.array([500.0]), np.array([-100.0]))[0] == pytest.approx(1300.0, rel=EXACT)


def test_polynomial_loss_hand_computed() -> None:
    loss = PolynomialLoss(p=((60, 0, 0.05), (0.3, 0, 2e-5), (4e-4, 0, 0)))
    # 60 + 0.05*50^2 + 0.3*100 + 2e-5*100*50^2 + 4e-4*100^2 = 60 + 125 + 30 + 5 + 4
    assert loss.loss_w(np.array([100.0]), np.array([50.0]))[0] == pytest.approx(224.0, rel=EXACT)
    # A T^1 term and a fifth power of omega.
    loss5 = PolynomialLoss(p=((0, 2, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (1e-9, 0, 0)))
    assert loss5.loss_w(np.array([10.0]), np.array([3.0]))[0] == pytest.approx(6 + 1e-4, rel=EXACT)


def _map() -> MapLoss:
    return MapLoss(
        speed_radps=(0.0, 200.0, 400.0, 800.0),
        torque_nm=(-300.0, 0.0, 300.0),
        loss_w_table=((50, 20, 60), (900, 100, 1100), (1500, 200, 1700), (3000, 400, 3300)),
    )


def test_map_loss_exact_at_nodes_and_bilinear_between() -> None:
    m = _map()
    w, t = np.meshgrid(m.speed_radps, m.torque_nm, indexing="ij")
    assert np.allclose(m.loss_w(w, t), np.array(m.loss_w_table), rtol=EXACT, atol=0)
    # Midpoint of the cell (200..400, 0..300): the mean of its four corners.
    mid = m.loss_w(np.array([300.0]), np.array([150.0]))[0]
    assert mid == pytest.approx((100 + 1100 + 200 + 1700) / 4, rel=EXACT)


def test_map_efficiency_table() -> None:
    m = MapLoss(speed_radps=(0.0, 1000.0), torque_nm=(-200.0, 200.0), efficiency_table=((0.9, 0.9), (0.9, 0.9)))
    # Motoring: |wT| (1/eta - 1); generating: |wT| (1 - eta).
    assert m.loss_w(np.array([100.0]), np.array([100.0]))[0] == pytest.approx(1e4 * (1 / 0.9 - 1), rel=1e-12)
    assert m.loss_w(np.array([100.0]), np.array([-100.0]))[0] == pytest.approx(1e4 * 0.1, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"speed_radps": (0.0, 0.0), "torque_nm": (-1.0, 1.0), "loss_w_table": ((1, 1), (1, 1))}, "speed_radps"),
        ({"speed_radps": (0.0, 1.0), "torque_nm": (-1.0, 1.0), "loss_w_table": ((1, 1),)}, "loss_w"),
        ({"speed_radps": (0.0, 1.0), "torque_nm": (-1.0, 1.0), "efficiency_table": ((1.5, 1), (1, 1))}, "efficiency"),
        ({"speed_radps": (0.0, 1.0), "torque_nm": (-1.0, 1.0)}, "loss"),
    ],
)
def test_map_validation_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ProblemError) as err:
        MapLoss(**kwargs)  # type: ignore[arg-type]
    assert field in ".".join(map(str, err.value.loc)) or field in str(err.value)


def test_envelope_torque_and_power_limited(compact_ev) -> None:  # type: ignore[no-untyped-def]
    pt = compact_ev.powertrain
    t_max, t_min = pt.torque_limits_nm(np.array([100.0, 1000.0]))
    assert t_max[0] == pytest.approx(245.0)  # torque-limited at low speed
    assert t_max[1] == pytest.approx(100e3 / 1000.0)  # power-limited: P/omega
    assert t_min[1] == pytest.approx(-50e3 / 1000.0)
    # Four motors: totals are four times the per-motor values.
    sports = load_preset("sports-ev-4wd").powertrain
    assert sports.torque_limits_nm(np.array([10.0]))[0][0] == pytest.approx(4 * 200.0)


def test_negative_loss_polynomial_is_rejected() -> None:
    with pytest.raises(ProblemError, match="negative loss"):
        ElectricPowertrain(
            Driveline(0.3, 9.0, 0.97),
            Motor(1, 200, 80e3, 200, 50e3, PolynomialLoss(p=((0, -1.0, 0),))),
        )


def test_map_must_cover_envelope() -> None:
    small = MapLoss(speed_radps=(0.0, 1000.0), torque_nm=(-50.0, 50.0), loss_w_table=((1, 1), (1, 1)))
    with pytest.raises(ProblemError, match="envelope needs"):
        ElectricPowertrain(Driveline(0.3, 9.0, 0.97), Motor(1, 200, 80e3, 200, 50e3, small))


def _spec() -> dict:  # type: ignore[type-arg]
    return preset_spec("compact-ev")


@pytest.mark.parametrize(
    ("path", "value", "loc", "unit"),
    [
        (("mass_kg",), -1600, "mass_kg", "kg"),
        (("driveline", "efficiency"), 1.5, "driveline.efficiency", "[0.3, 1]"),
        (("motor", "max_power_kw"), 0, "motor.max_power_kw", "> 0 kW"),
        (("motor", "max_regen_power_kw"), -5, "motor.max_regen_power_kw", ">= 0 kW"),
        (("battery", "capacity_kwh"), -52, "battery.capacity_kwh", "> 0 kWh"),
        (("motor", "loss"), {"type": "map", "speed_radps": [0, 500, 1000], "torque_nm": [-250, 0, 250],
                             "loss_w": [[1, 2, 3], [1, 2], [1, 2, 3]]}, "motor.loss.loss_w.1", "row 1 with 2 values"),
        (("battery", "initial_soc"), 1.2, "battery.initial_soc", "(0, 1]"),
        (("motor", "loss", "type"), "cubic", "motor.loss.type", "quadratic"),
        (("road_load", "drag_coefficient"), "high", "road_load.drag_coefficient", "number"),
    ],
)
def test_bad_vehicle_fields_name_field_and_unit(path: tuple[str, ...], value: object, loc: str, unit: str) -> None:
    spec = _spec()
    node = spec
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(ProblemError) as err:
        vehicle_from_spec(spec)
    assert ".".join(map(str, err.value.loc)) == loc
    assert unit in err.value.msg


def test_si_classes_name_their_si_fields() -> None:
    loss = QuadraticLoss(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ProblemError) as err:
        Motor(1, 200.0, -1.0, 200.0, 0.0, loss)
    assert err.value.loc == ("motor", "max_power_w") and " W" in err.value.msg
    with pytest.raises(ProblemError) as err:
        Motor(1, 200.0, 80e3, 200.0, -1.0, loss)
    assert err.value.loc == ("motor", "max_regen_power_w")
    with pytest.raises(ProblemError) as err:
        Battery(0.0, 0.9)
    assert err.value.loc == ("battery", "capacity_j") and " J" in err.value.msg


def test_ragged_loss_map_names_the_row() -> None:
    with pytest.raises(ProblemError) as err:
        MapLoss(speed_radps=(0.0, 1000.0), torque_nm=(-50.0, 50.0), loss_w_table=((1.0, 1.0), (1.0,)))
    assert err.value.loc == ("motor", "loss", "loss_w", 1)
    with pytest.raises(ProblemError) as err:
        MapLoss(speed_radps=(0.0, 1000.0), torque_nm=(-50.0, 50.0), efficiency_table=((0.9, 0.9),))
    assert err.value.loc == ("motor", "loss", "efficiency") and "1 rows" in err.value.msg


def test_unknown_field_is_an_error() -> None:
    spec = _spec()
    spec["motor"]["max_torque"] = 10
    with pytest.raises(ProblemError, match="max_torque"):
        vehicle_from_spec(spec)


def test_presets_ship_with_sources_and_round_trip() -> None:
    ids = {p["id"] for p in list_presets()}
    assert ids == {"compact-ev", "sports-ev-4wd", "ev-truck-40t", "diesel-truck-40t"}
    for pid in ids:
        veh = load_preset(pid)
        assert all(p["source"] for p in list_presets())
        again = vehicle_from_spec(vehicle_to_spec(veh))
        assert again.road_load == veh.road_load
        assert again.powertrain == veh.powertrain
        assert again.battery == veh.battery


def test_physical_road_load(compact_ev) -> None:  # type: ignore[no-untyped-def]
    rl = compact_ev.road_load
    assert rl.f0_n == pytest.approx(0.009 * 1600 * 9.81)
    assert rl.f1_n_per_mps == 0
    assert rl.f2_n_per_mps2 == pytest.approx(0.5 * 1.2 * 0.33 * 2.512)
    assert math.isclose(compact_ev.effective_mass_kg, 1634)
