"""Full-power climb arcs (solvers/planners/analytical/climbs.py): the arc against scipy's ODE
solution with the powertrain's own envelope, the cutting of sub-trips, and whole plans of the
40 t trucks on routes with climbs they cannot hold at the limit."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from solvers import PlanningProblem, Route, Segment, Stop, Vehicle, plan
from solvers.errors import InfeasibleRouteError
from solvers.planners.analytical.climbs import (
    MIN_PIECE_M,
    Envelope,
    climb_arc,
    climb_stretches,
    climb_track,
    full_power_profile,
)
from solvers.planners.analytical.fit import fit_simplified_model
from solvers.planners.analytical.legs import prepare_legs
from solvers.vehicle_spec import load_preset
from tests.conftest import KMH

MARGIN = 0.98


def _climb_route(n: int = 10, seed: int = 1, v0_kmh: float = 80.0) -> Route:
    """~50 km at 80 km/h: flats, long +4..6 % climbs and -2..5 % descents (what a truck meets)."""
    rng = np.random.default_rng(seed)
    segs: list[Segment] = []
    for _ in range(n):
        segs += [Segment(2000.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=math.atan(rng.uniform(0.04, 0.06))),
                 Segment(1500.0, 80 * KMH, grade_rad=-math.atan(rng.uniform(0.02, 0.05)))]
    return Route.from_segments(segs, initial_speed_mps=v0_kmh * KMH, final_speed_mps=0.0)


def _scipy_speed(veh: Vehicle, route: Route, s_a: float, s_b: float, v_in: float, s_eval: np.ndarray) -> np.ndarray:
    """The motion equation at full traction, m_eff v dv/ds = margin F_max(v) - F_res(v, theta(s)),
    integrated by scipy (RK45, tight tolerances, piece by piece of constant grade) with the
    powertrain's exact envelope, at the distances ``s_eval``."""
    m_eff = veh.effective_mass_kg
    out = np.full(s_eval.size, np.nan)
    br = [s_a, *[float(x) for x in route.breaks_m if s_a < x < s_b], s_b]
    v = v_in
    for a, b in itertools.pairwise(br):
        sin, cos = (float(x[0]) for x in route.mean_sin_cos(np.array([a]), np.array([b])))

        def rhs(_s: float, y: np.ndarray, sin: float = sin, cos: float = cos) -> list[float]:
            vv = max(float(y[0]), 1e-3)
            f = float(veh.powertrain.max_wheel_force_n(np.array([vv]))[0]) * MARGIN
            return [(f - float(veh.resistance_force_n(np.array([vv]), sin, cos)[0])) / (m_eff * vv)]

        sol = solve_ivp(rhs, (a, b), [v], rtol=1e-10, atol=1e-10, dense_output=True)
        inside = (s_eval >= a) & (s_eval <= b)
        out[inside] = sol.sol(s_eval[inside])[0]
        v = float(sol.y[0, -1])
    return out


@pytest.mark.parametrize("preset", ["ev-truck-40t", "diesel-truck-40t"])
def test_full_power_arc_matches_scipy(preset: str) -> None:
    veh = load_preset(preset)
    route = _climb_route(2)
    env = Envelope.build(veh, 50.0, MARGIN)  # the descent takes it past 130 km/h (no cap here)
    s_a, s_b = 2000.0, 3500.0  # the first climb
    track = climb_track(route, s_a, s_b + 800.0, env)  # on into the descent: the speed recovers
    s, v, stall = full_power_profile(veh, track, 80 * KMH, 200.0, 5.0)
    assert stall < 0
    ref = _scipy_speed(veh, route, s_a, s_b + 800.0, 80 * KMH, s)
    assert np.max(np.abs(v - ref) / ref) < 2e-3  # the tabulated envelope (0.05 m/s steps) is the difference
    assert v.min() < 76 * KMH  # it sags: the limit cannot be held on these grades
    assert v[-1] > v.min()  # and recovers past the crest


def test_arc_holds_the_cap_and_meets_an_exit_speed() -> None:
    veh = load_preset("ev-truck-40t")
    route = Route.from_segments([Segment(300.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=math.atan(0.05)),
                                 Segment(400.0, 80 * KMH)])
    env = Envelope.build(veh, 30.0, MARGIN)
    track = climb_track(route, 0.0, 2200.0, env)
    arc = climb_arc(veh, track, 80 * KMH, 80 * KMH, 2.0)
    assert np.all(arc.speed_mps <= 80 * KMH + 1e-12)
    assert arc.speed_mps[np.searchsorted(arc.s_m, 299.0)] == pytest.approx(80 * KMH)  # held on the flat
    low = climb_arc(veh, track, 80 * KMH, 80 * KMH, 2.0, exit_max_mps=10.0, decel_mps2=1.0)
    assert low.exit_mps == pytest.approx(10.0)
    assert np.all(low.speed_mps <= arc.speed_mps + 1e-12)
    ds = np.diff(low.s_m)
    assert low.time_s == pytest.approx(float(np.sum(2 * ds / (low.speed_mps[:-1] + low.speed_mps[1:]))))


def test_a_grade_no_full_power_can_climb_is_refused() -> None:
    veh = load_preset("ev-truck-40t")
    route = Route.from_segments([Segment(500.0, 50 * KMH), Segment(2000.0, 50 * KMH, grade_rad=math.atan(0.2))])
    env = Envelope.build(veh, 20.0, MARGIN)
    with pytest.raises(InfeasibleRouteError, match="cannot climb"):
        climb_arc(veh, climb_track(route, 500.0, 2500.0, env), 50 * KMH, 50 * KMH, 2.0)


def test_climb_stretches_merge_short_holdable_pieces() -> None:
    grades = [0.0, 0.05, 0.0, 0.05, 0.0]
    lengths = [1000.0, 800.0, MIN_PIECE_M / 2, 600.0, 1000.0]
    route = Route.from_segments([Segment(ln, 80 * KMH, grade_rad=math.atan(g)) for ln, g in zip(lengths, grades,
                                                                                                  strict=True)])
    ok = np.array([g == 0.0 for g in grades])
    cut = climb_stretches(route, route.subtrips()[0], ok)
    assert cut == [(0.0, 1000.0, False), (1000.0, 2450.0, True), (2450.0, 3450.0, False)]


def test_legs_cut_out_the_climbs_only() -> None:
    veh = load_preset("ev-truck-40t")
    route = _climb_route(3)
    problem = PlanningProblem(veh, route)
    model = fit_simplified_model(veh, 80 * KMH, problem.preferences.max_accel_mps2, problem.preferences.max_decel_mps2)
    legs = prepare_legs(problem, model)
    climbs = [leg for leg in legs if leg.climb is not None]
    assert [(leg.start_m, leg.end_m) for leg in climbs] == [(2000.0, 3500.0), (7000.0, 8500.0), (12000.0, 13500.0)]
    m_eff = veh.effective_mass_kg
    for leg in legs:
        if leg.climb is None:  # the rest holds the limit with the acceleration in hand
            sin = np.sin(route.grade_rad[route.segment_at(np.array([leg.start_m]))])
            f_res = float(veh.resistance_force_n(np.array([leg.limit_mps]), sin, np.sqrt(1 - sin**2))[0])
            f_max = float(veh.powertrain.max_wheel_force_n(np.array([leg.limit_mps]))[0]) * MARGIN
            assert (f_max - f_res) / m_eff >= 0.05 - 1e-9


@pytest.mark.parametrize("preset", ["ev-truck-40t", "diesel-truck-40t"])
def test_truck_plans_a_hilly_route_inside_its_envelope(preset: str) -> None:
    """The report of issue 15: the truck at 80 km/h on a 50 km route with +4..6 % climbs used to
    fail ("cannot be held on its grade"); now every climb is a full-power arc and no interval of
    the plan is above the traction envelope."""
    veh = load_preset(preset)
    route = _climb_route(10)
    problem = PlanningProblem(veh, route)
    result = plan(problem, "analytical")
    ev = result.evaluation
    assert ev is not None
    assert result.status.value == "feasible", ev.violations
    assert not ev.trace_misses and not ev.intervals.miss.any()
    r = ev.intervals
    moving = r.v_bar_mps > 0.5
    f_max = np.asarray(veh.powertrain.max_wheel_force_n(r.v_bar_mps[moving]), dtype=float)
    assert np.all(r.wheel_force_n[moving] <= f_max * (1 + 1e-9))
    report = result.solver.extras["mode_sequences"]
    assert [m["sequence"] for m in report].count("FP") == 10
    # On a climb the speed stays under the cap and sags where the limit cannot be held; after
    # the crest the closed form brings it back up.
    sagging = 0
    for n, m in enumerate(report):
        if m["sequence"] != "FP":
            continue
        on = (ev.s_m >= m["start_m"]) & (ev.s_m <= m["end_m"])
        assert ev.speed_mps[on].max() <= m["max_speed_mps"] + 1e-9
        if m["final_speed_mps"] < m["initial_speed_mps"] - 1 * KMH:
            sagging += 1
            nxt = report[n + 1]
            after = (ev.s_m >= nxt["start_m"]) & (ev.s_m <= nxt["end_m"])
            assert ev.speed_mps[after].max() > m["final_speed_mps"] + 1 * KMH
    assert sagging >= 5


@pytest.mark.parametrize("preset", ["ev-truck-40t", "diesel-truck-40t"])
def test_a_launch_on_a_climb_keeps_the_comfort_limit(preset: str) -> None:
    """A stop inside a climb: the arc launches from rest at full traction, but no harder than
    max_accel_mps2 (the diesel's first gear gives it ~3 m/s^2 at walking pace)."""
    route = Route.from_segments(
        [Segment(1500.0, 50 * KMH), Segment(2000.0, 70 * KMH, grade_rad=math.atan(0.04)),
         Segment(1500.0, 90 * KMH, grade_rad=math.atan(-0.03)), Segment(1000.0, 50 * KMH)], [Stop(2500.0, 20.0)],
    )
    result = plan(PlanningProblem(load_preset(preset), route), "analytical")
    ev = result.evaluation
    assert ev is not None and result.status.value == "feasible", ev.violations
    assert float(np.max(ev.intervals.accel_mps2)) <= 1.5


def test_a_stop_at_the_top_of_a_climb() -> None:
    veh = load_preset("ev-truck-40t")
    route = Route.from_segments(
        [Segment(1000.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=math.atan(0.05)), Segment(1000.0, 80 * KMH)],
        [Stop(2500.0, 10.0)],
    )
    result = plan(PlanningProblem(veh, route), "analytical")
    ev = result.evaluation
    assert ev is not None and result.status.value == "feasible", ev.violations
    assert ev.speed_mps[np.searchsorted(ev.s_m, 2500.0)] == pytest.approx(0.0, abs=1e-9)
