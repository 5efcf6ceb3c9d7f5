"""The compiled evaluation pass of solvers/evaluate.py against its NumPy kernel (interval_response).

The compiled kernels evaluate the same IEEE operations in the same order as the NumPy code they
replace, so the per-element results are compared for equality; only Summary totals are summed in
a different order (running sums instead of NumPy's pairwise ones): EXACT_RTOL, ~n eps for 1e5
terms of one sign. (Moved from the analytical planner's tests, where the compiled pass was made.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solvers import Route, Segment, Stop, Vehicle, evaluate
from solvers.evaluate import interval_response
from solvers.vehicle import MapLoss
from tests.conftest import EXACT_RTOL, KMH, LIMIT_ATOL, LIMIT_RTOL

V50 = 50 * KMH


def _numpy_reference(vehicle: Vehicle, route: Route, s: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    """The evaluation model's interval physics through the NumPy kernel (interval_response)."""
    ds = np.diff(s)
    dt = 2 * ds / (v[:-1] + v[1:])
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    r = interval_response(vehicle, v[:-1], v[1:], dt, ds, sin_g, cos_g)
    return {name: getattr(r, name) for name in r.__slots__}


@pytest.mark.parametrize("preset", ["compact_ev", "sports_ev", "truck"])
def test_fused_evaluation_equals_the_numpy_kernel(preset: str, request: pytest.FixtureRequest) -> None:
    vehicle: Vehicle = request.getfixturevalue(preset)  # quadratic (compact, truck) and polynomial loss
    rng = np.random.default_rng(11)
    segs = [
        Segment(float(rng.uniform(200, 800)), float(rng.choice([30, 50, 80])) * KMH,
                grade_rad=float(np.arctan(rng.uniform(-0.06, 0.06))))
        for _ in range(8)
    ]
    route = Route.from_segments(segs, initial_speed_mps=0.0, final_speed_mps=0.0)
    s = route.discretise(2.0).s_m
    v = 1.0 + 14.0 * np.sin(np.pi * s / route.length_m) ** 0.5  # over some limits: violations too
    v[0] = v[-1] = 0.0
    ev = evaluate(vehicle, route, s, v, max_accel_mps2=0.3, max_decel_mps2=0.3, max_jerk_mps3=0.01)
    ref = _numpy_reference(vehicle, route, s, v)
    for name, value in ref.items():
        np.testing.assert_array_equal(getattr(ev.intervals, name), value, err_msg=name)
    e = ref["energy_j"]
    assert ev.summary.energy_j == pytest.approx(float(np.sum(e)), rel=EXACT_RTOL)
    np.testing.assert_array_equal(ev.t_s, np.concatenate([[0.0], np.cumsum(ref["dt_s"])]))
    traction, friction = np.sum(ref["electric_power_w"] * ref["dt_s"]), np.sum(ref["brake_force_n"] * ref["ds_m"])
    assert ev.summary.traction_j == pytest.approx(float(traction), rel=EXACT_RTOL)
    assert ev.summary.friction_brake_j == pytest.approx(float(friction), rel=EXACT_RTOL)
    assert {x.constraint for x in ev.violations} >= {"speed_limit", "max_accel", "max_decel", "max_jerk"}


def test_fused_evaluation_with_dwell_equals_the_numpy_kernel(compact_ev: Vehicle) -> None:
    """Standing intervals at stops are inserted where np.insert puts them, with the same physics."""
    route0 = Route.from_segments([Segment(600.0, V50), Segment(500.0, 30 * KMH)])
    s = route0.discretise(1.0).s_m
    stops = (Stop(float(s[200]), 12.0), Stop(float(s[700]), 0.0), Stop(float(s[900]), 4.0))
    route = Route.from_segments([Segment(600.0, V50), Segment(500.0, 30 * KMH)], stops=stops)
    v = np.minimum(8.0, 0.5 + 0.2 * np.abs(s - s[[0, 200, 700, 900, -1]][:, None]).min(axis=0))
    ev = evaluate(compact_ev, route, s, v)
    pos = np.array([200, 900])
    ds, dt = np.diff(s), 2 * np.diff(s) / (v[:-1] + v[1:])
    ref = interval_response(
        compact_ev, np.insert(v[:-1], pos, 0.0), np.insert(v[1:], pos, 0.0), np.insert(dt, pos, [12.0, 4.0]),
        np.insert(ds, pos, 0.0),
    )
    for name in ref.__slots__:
        np.testing.assert_array_equal(getattr(ev.intervals, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(ev.s_m, np.insert(s, pos, s[pos]))
    assert ev.summary.trip_time_s == pytest.approx(float(np.sum(ref.dt_s)), rel=EXACT_RTOL)


def test_map_loss_takes_the_numpy_path(compact_ev: Vehicle) -> None:
    """A loss model the kernel does not mirror is evaluated by interval_response itself."""
    w = np.linspace(0.0, 1500.0, 16)
    t = np.linspace(-400.0, 400.0, 17)
    table = 200.0 + 0.02 * np.abs(w[:, None] * t[None, :]) + 0.05 * t[None, :] ** 2
    loss = MapLoss(tuple(w.tolist()), tuple(t.tolist()), loss_w_table=tuple(map(tuple, table.tolist())))
    motor = replace(compact_ev.powertrain.motor, loss=loss, max_torque_nm=400.0, max_regen_torque_nm=400.0)
    vehicle = replace(compact_ev, powertrain=replace(compact_ev.powertrain, motor=motor))
    route = Route.from_segments([Segment(400.0, V50, grade_rad=0.03), Segment(300.0, V50, grade_rad=-0.02)])
    s = route.discretise(2.0).s_m
    v = 2.0 + 10.0 * np.sin(np.pi * s / route.length_m)
    v[-1] = 0.0
    ev = evaluate(vehicle, route, s, v, initial_speed_mps=2.0)
    ref = _numpy_reference(vehicle, route, s, v)
    for name, value in ref.items():
        np.testing.assert_array_equal(getattr(ev.intervals, name), value, err_msg=name)



def test_engine_cruises_equal_the_numpy_kernel(diesel_truck: Vehicle) -> None:
    """The engine pass reuses the powertrain's response for an interval repeating the last one's
    speed and force (cruises, standing runs): still the NumPy definition bit for bit, a forced gear
    change in the middle of a cruise included (the same speed and force, another gear)."""
    route = Route.from_segments([Segment(400.0, 80 * KMH), Segment(400.0, 80 * KMH, grade_rad=0.03)],
                                [Stop(300.0, 8.0)])
    s = route.discretise(2.0).s_m
    v = np.minimum(15.0, np.sqrt(2.0 * np.abs(s - 300.0)))  # launch, cruise at 15 m/s, stop, cruise
    v[0] = v[-1] = 0.0
    v[(s > 600) & (s < 700)] = 9.0  # a second cruise on the climb
    gears = np.zeros(s.size - 1, dtype=np.int64)
    cruise = np.flatnonzero((v[:-1] == 15.0) & (v[1:] == 15.0))
    gears[cruise[5:12]] = 9  # the same speed and force in the rule's gear, then in 9th
    ev = evaluate(diesel_truck, route, s, v, gears=gears)
    pos = np.array([int(np.flatnonzero(s == 300.0)[0])])
    ds = np.diff(s)
    sin_g, cos_g = route.mean_sin_cos(s[:-1], s[1:])
    ref = interval_response(
        diesel_truck, np.insert(v[:-1], pos, 0.0), np.insert(v[1:], pos, 0.0),
        np.insert(2 * ds / (v[:-1] + v[1:]), pos, 8.0), np.insert(ds, pos, 0.0), np.insert(sin_g, pos, 0.0),
        np.insert(cos_g, pos, 1.0), np.insert(gears, pos, 0),
    )
    for name in ref.__slots__:
        np.testing.assert_array_equal(getattr(ev.intervals, name), getattr(ref, name), err_msg=name)
    r = ev.intervals
    assert r.gear is not None
    repeats = (r.v_bar_mps[1:] == r.v_bar_mps[:-1]) & (r.wheel_force_n[1:] == r.wheel_force_n[:-1])
    assert repeats.sum() > r.v_bar_mps.size // 4  # the reuse is exercised
    assert len(set(r.gear[np.insert(cruise, pos, 0)[3:14]].tolist())) == 2  # the forced change is taken


def test_node_series_and_violations_equal_their_definitions(compact_ev: Vehicle) -> None:
    """The node arrays and the violations of the compiled checks against plain definitions: the
    standing nodes as np.insert puts them, each node's limit (the lower one on a boundary) and
    grade, and each run of a limit's violation with its worst value."""
    route = Route.from_segments(
        [Segment(300.0, 50 * KMH), Segment(200.0, 30 * KMH, grade_rad=0.04), Segment(300.0, 70 * KMH,
                                                                                   grade_rad=-0.02)],
        [Stop(300.0, 5.0), Stop(650.0, 10.0)],
    )
    s = route.discretise(5.0).s_m
    v = 2.0 + 14.0 * np.abs(np.sin(np.pi * s / 350.0))  # above 30 and 50 km/h in places
    v[0] = v[-1] = 0.0
    stops = [int(np.flatnonzero(s == x)[0]) for x in (300.0, 650.0)]
    v[stops] = 0.0
    ev = evaluate(compact_ev, route, s, v, max_accel_mps2=0.8, max_decel_mps2=0.8)
    pos = np.array(stops)
    s_nodes, v_nodes = np.insert(s, pos, s[pos]), np.insert(v, pos, 0.0)
    np.testing.assert_array_equal(ev.s_m, s_nodes)
    np.testing.assert_array_equal(ev.speed_mps, v_nodes)
    lim = route.effective_speed_limit_mps
    seg = route.segment_at(s_nodes)
    on_inner_break = np.isin(s_nodes, route.breaks_m[1:-1])
    np.testing.assert_array_equal(ev.speed_limit_mps,
                                  np.where(on_inner_break, np.minimum(lim[seg], lim[np.maximum(seg - 1, 0)]), lim[seg]))
    np.testing.assert_array_equal(ev.grade_rad, route.grade_rad[seg])

    def runs(value: np.ndarray, limit: np.ndarray | float) -> list[tuple[int, int, float]]:
        lim_v = np.broadcast_to(limit, value.shape)
        out: list[tuple[int, int, float]] = []
        for i, x in enumerate(value):
            if x > lim_v[i] + LIMIT_RTOL * abs(lim_v[i]) + LIMIT_ATOL:
                if out and out[-1][1] == i - 1:
                    out[-1] = (out[-1][0], i, max(out[-1][2], float(x)))
                else:
                    out.append((i, i, float(x)))
        return out

    a = ev.intervals.accel_mps2
    for name, value, limit in (("speed_limit", v_nodes, ev.speed_limit_mps), ("max_accel", a, 0.8),
                               ("max_decel", -a, 0.8)):
        want = runs(value, limit)
        got = [x for x in ev.violations if x.constraint == name]
        assert want, name
        assert [(x.count, x.value) for x in got] == [(b - a_ + 1, worst) for a_, b, worst in want], name
        assert [x.start_t_s for x in got] == [float(ev.t_s[a_]) for a_, _, _ in want], name
