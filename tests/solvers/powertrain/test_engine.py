"""The engine refuses a fuel map that does not cover its full-load range, with the numbers."""

from __future__ import annotations

import pytest

from solvers.errors import ProblemError
from solvers.vehicle_spec import preset_spec, vehicle_from_spec


def test_map_must_cover_full_load_up_to_max_speed() -> None:
    spec = preset_spec("diesel-truck-40t")
    spec["engine"]["max_speed_rpm"] = 2100  # the map ends at 1957 rpm
    with pytest.raises(ProblemError, match=r"at 19\d\d rpm, .*outside the map's points \(speeds 500\.\.1957 rpm\)") \
            as err:
        vehicle_from_spec(spec)
    assert err.value.loc == ("engine", "fuel_map")


def test_map_must_cover_full_load_torque() -> None:
    spec = preset_spec("diesel-truck-40t")
    spec["engine"]["full_load"]["max_torque_nm"] = [t * 1.3 for t in spec["engine"]["full_load"]["max_torque_nm"]]
    with pytest.raises(ProblemError, match=r"full load \(\d+ N m\) lies outside"):
        vehicle_from_spec(spec)


def test_full_load_must_span_idle_to_max_speed_and_aux_fit_at_idle() -> None:
    spec = preset_spec("diesel-truck-40t")
    spec["engine"]["idle_speed_rpm"] = 550
    with pytest.raises(ProblemError, match=r"must cover idle to maximum speed, 550\.\.1950 rpm"):
        vehicle_from_spec(spec)
    spec = preset_spec("diesel-truck-40t")
    spec["engine"]["auxiliary_power_w"] = 90_000
    with pytest.raises(ProblemError, match="at idle"):
        vehicle_from_spec(spec)
