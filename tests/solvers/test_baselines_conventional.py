"""The heuristic driver in a diesel truck: shifts up through the gears, idles at a stop."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import PlanningProblem, Route, Segment, Stop, Vehicle
from solvers.baselines import heuristic_baseline
from solvers.powertrain import ConventionalPowertrain


def test_truck_driver_shifts_up_and_idles_at_the_stop(diesel_truck: Vehicle) -> None:
    route = Route.from_segments([Segment(3000.0, 60 / 3.6), Segment(3000.0, 80 / 3.6, grade_rad=0.03)],
                                [Stop(3000.0, 30.0)])
    ev = heuristic_baseline(PlanningProblem(vehicle=diesel_truck, route=route))
    assert ev.feasible, [v.describe() for v in ev.violations]
    gear = ev.intervals.gear
    assert gear is not None and ev.summary.fuel_kg is not None
    # Launch from rest: first gear with the clutch slipping, then up through the box while accelerating.
    accel = ev.intervals.accel_mps2
    first_cruise = int(np.argmax((accel <= 1e-9) & (ev.intervals.v_bar_mps > 1)))
    launch = gear[:first_cruise]
    assert launch[0] == 1 and np.all(np.diff(launch) >= 0) and launch[-1] >= 10
    # One standing interval at the stop, in neutral, idling for the dwell.
    standing = np.flatnonzero(gear == 0)
    assert standing.size == 1 and ev.intervals.dt_s[standing[0]] == pytest.approx(30.0)
    pt = diesel_truck.powertrain
    assert isinstance(pt, ConventionalPowertrain)
    assert ev.intervals.fuel_rate_kg_per_s is not None
    assert ev.intervals.fuel_rate_kg_per_s[standing[0]] == pytest.approx(pt.engine.idle_fuel_rate_kg_per_s())
    assert ev.intervals.fuel_rate_kg_per_s[standing[0]] > 0
