"""The analytical planner on an engine (solvers/planners/analytical/fuel_model.py): the coast's
end speed against a numerical optimum, coast-then-brake on the road, and whole plans of the
diesel truck (no fuel while decelerating, inside full load, within 5 % of DP on WLTC)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from solvers import PlanningProblem, Preferences, Route, Segment, Stop, plan
from solvers.errors import ProblemError
from solvers.evaluate import evaluate
from solvers.planners.analytical.fit import fit_simplified_model
from solvers.planners.analytical.fuel_model import (
    apply_fuel_cut_decelerations,
    coast_end_speed_mps,
    coast_force_n,
    coast_over_crests,
    coast_then_brake,
    let_descents_run,
)
from solvers.planners.analytical.options import AnalyticalOptions
from solvers.planners.analytical.runner import CycleRunner
from solvers.planners.analytical.sampling import sample_profile
from solvers.vehicle_spec import load_preset
from tests.conftest import KMH
from tests.solvers.planners.analytical import cycle_problem


@pytest.mark.parametrize(("v", "p_c", "beta", "c", "d"), [(22.0, 150e3, 50e3, 0.1, 2.0), (12.0, 40e3, 120e3, 0.2, 1.0),
                                                          (30.0, 300e3, 5e3, 0.15, 2.5)])
def test_coast_end_speed_is_the_numerical_optimum(v: float, p_c: float, beta: float, c: float, d: float) -> None:
    """Cruise at V, coast at c, brake at D to a stop over a fixed distance: the fuel (P_c while
    cruising, none after) plus beta times the time, minimised numerically over where braking
    starts, is minimal at v_x = V beta / (P_c + beta)."""
    length = v * v / (2 * c) + 200.0  # room to coast all the way and to cruise first

    def cost(v_x: float) -> float:
        coast_m = (v * v - v_x * v_x) / (2 * c)
        brake_m = v_x * v_x / (2 * d)
        cruise_m = length - coast_m - brake_m
        t = cruise_m / v + (v - v_x) / c + v_x / d
        return p_c * cruise_m / v + beta * t

    best = minimize_scalar(cost, bounds=(0.0, v), method="bounded", options={"xatol": 1e-9})
    assert coast_end_speed_mps(v, p_c, beta) == pytest.approx(best.x, abs=1e-5)


def test_coast_then_brake_on_the_road() -> None:
    veh = load_preset("diesel-truck-40t")
    route = Route.from_segments([Segment(3000.0, 80 * KMH, grade_rad=math.atan(0.01))])
    dec = coast_then_brake(veh, route, 0.0, 3000.0, 80 * KMH, 0.0, 8.0, 1.5, 1.0)
    assert dec is not None
    assert dec.speed_mps[0] == pytest.approx(80 * KMH) and dec.speed_mps[-1] == pytest.approx(0.0, abs=1e-9)
    assert dec.s_m[-1] == pytest.approx(3000.0)
    assert np.all(np.diff(dec.speed_mps) <= 1e-9)
    assert dec.brake_speed_mps == pytest.approx(8.0)
    # The coast follows the motion equation at cut-off: m_eff v dv/ds = F_coast(v) - F_res(v).
    on = (dec.s_m > dec.coast_start_m + 1) & (dec.s_m < dec.coast_end_m - 1)
    s, v = dec.s_m[on], dec.speed_mps[on]
    a = np.diff(v * v) / (2 * np.diff(s))
    vm = 0.5 * (v[1:] + v[:-1])
    sin = math.sin(math.atan(0.01))
    want = (coast_force_n(veh, vm) - veh.resistance_force_n(vm, sin, math.cos(math.atan(0.01)))) / veh.effective_mass_kg
    assert np.allclose(a, want, rtol=2e-3)


def test_the_fit_is_to_fuel_power_on_the_traction_side() -> None:
    veh = load_preset("diesel-truck-40t")
    model = fit_simplified_model(veh, 80 * KMH, 1.5, 2.5)
    assert model.accel_range_mps2[0] == pytest.approx(0.0)  # an engine takes nothing back
    v, u = np.array([15.0]), np.array([0.3])
    fuel_w = float(veh.powertrain.respond(v, veh.effective_mass_kg * u).source_power_w[0])
    assert float(model.power_w(u, v)[0]) == pytest.approx(fuel_w, rel=0.1)


def test_dehkordi_braking_is_refused_for_an_engine() -> None:
    problem = PlanningProblem(load_preset("diesel-truck-40t"), Route.from_segments([Segment(2000.0, 60 * KMH)]))
    with pytest.raises(ProblemError, match="recovers none") as err:
        plan(problem, "analytical", {"braking": "dehkordi"})
    assert err.value.loc == ("options", "braking")


@pytest.fixture(scope="module")
def wltc_truck() -> PlanningProblem:
    veh = load_preset("diesel-truck-40t")
    # The 40 t truck cannot drive WLTC in its 1800 s; 2400 s is a time both planners reach.
    return PlanningProblem(veh, cycle_problem(veh, "wltc_class3b").route, Preferences(target_trip_time_s=2400.0))


def test_diesel_plan_coasts_at_cut_off_and_stays_inside_full_load(wltc_truck: PlanningProblem) -> None:
    result = plan(wltc_truck, "analytical")
    ev = result.evaluation
    assert ev is not None and result.status.value == "feasible", ev.violations
    assert ev.summary.trip_time_s == pytest.approx(2400.0, rel=2e-3)
    it = ev.intervals
    assert not it.miss.any()
    assert it.fuel_rate_kg_per_s is not None
    decel = it.accel_mps2 < -0.05
    assert float(np.sum(it.fuel_rate_kg_per_s[decel] * it.dt_s[decel])) < 1e-3 * float(ev.summary.fuel_kg or 0.0)
    assert result.solver.extras["decelerations"]
    assert result.baseline is not None and ev.summary.fuel_kg < result.baseline.summary.fuel_kg


@pytest.mark.slow
def test_diesel_plan_within_five_percent_of_dp_on_wltc(wltc_truck: PlanningProblem) -> None:
    a = plan(wltc_truck, "analytical")
    d = plan(wltc_truck, "dp")
    assert a.evaluation is not None and d.evaluation is not None
    fa, fd = a.evaluation.summary.fuel_kg, d.evaluation.summary.fuel_kg
    assert fa is not None and fd is not None
    assert d.evaluation.summary.trip_time_s == pytest.approx(a.evaluation.summary.trip_time_s, rel=0.01)
    assert fa <= 1.05 * fd, (fa, fd)


def test_diesel_trip_time_targets_are_met_across_gear_changes() -> None:
    """The cruise speed of eq. (22) on the fitted (smooth) fuel power: on the evaluation model's
    cruise power it jumped between gears' local minima (43 -> 51 km/h at one beta) and 550 and
    600 s could not be tuned on this route (502 s and 603 s came out)."""
    veh = load_preset("diesel-truck-40t")
    route = Route.from_segments(
        [Segment(1500.0, 50 * KMH), Segment(2000.0, 70 * KMH, grade_rad=math.atan(0.04)),
         Segment(1500.0, 90 * KMH, grade_rad=math.atan(-0.03)), Segment(1000.0, 50 * KMH)], [Stop(2500.0, 20.0)],
    )
    fuel = []
    for target in (500.0, 550.0, 600.0, 650.0):
        result = plan(PlanningProblem(veh, route, Preferences(target_trip_time_s=target)), "analytical")
        ev = result.evaluation
        assert ev is not None and result.status.value == "feasible", ev.violations
        assert ev.summary.trip_time_s == pytest.approx(target, rel=2e-3)
        fuel.append(ev.summary.fuel_kg)
    assert fuel == sorted(fuel, reverse=True)  # slower, less fuel


def test_a_descent_is_let_run_on_no_fuel() -> None:
    """A 4 % descent between flats: where the closed forms hold the cruise cap (braking on the
    slope), let_descents_run coasts at cut-off up to the limit and back down to the plan; it never
    goes below the plan or above the limit, adds no fuel, brakes less and arrives sooner."""
    veh = load_preset("diesel-truck-40t")
    route = Route.from_segments([Segment(2000.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=-math.atan(0.04)),
                                 Segment(2500.0, 80 * KMH)])
    problem = PlanningProblem(veh, route, Preferences(time_weight_w=2e4))
    run = CycleRunner.build(problem, AnalyticalOptions())
    cycle = run.solve(2e4)
    s, v = sample_profile(cycle, 1.0)
    s, v, _ = apply_fuel_cut_decelerations(problem, cycle, run.table, s, v, 1.0)
    w = let_descents_run(problem, s, v)
    assert np.all(w >= v - 1e-12) and np.all(w <= 80 * KMH + 1e-9)
    on_slope = (s > 2000.0) & (s < 3500.0)
    assert float(np.max(w[on_slope])) > float(np.max(v[on_slope])) + 1.0  # it ran, > 3.6 km/h faster
    assert w[-1] == v[-1] == 0.0
    a, b = (evaluate(veh, route, s, x, initial_speed_mps=0.0, final_speed_mps=0.0) for x in (v, w))
    assert a.summary.fuel_kg is not None and b.summary.fuel_kg is not None
    assert b.summary.fuel_kg <= a.summary.fuel_kg * (1 + 1e-9)
    assert b.summary.trip_time_s < a.summary.trip_time_s - 1.0
    assert b.summary.friction_brake_j < a.summary.friction_brake_j


def test_the_fuel_is_cut_before_a_crest() -> None:
    """A 5 % climb that needs full power, then a 4 % descent braked at the limit: coast_over_crests
    cuts the fuel before the crest and coasts over it and down until back on the plan. Never above
    the plan, no lower than 2 m/s, cut-off all the way (no fuel where the speeds differ), so less
    fuel and less braking; the cut is where fuel plus beta times the time is least, so the trip
    takes longer by less than the fuel saved is worth at beta."""
    veh = load_preset("diesel-truck-40t")
    route = Route.from_segments([Segment(2000.0, 80 * KMH), Segment(1500.0, 80 * KMH, grade_rad=math.atan(0.05)),
                                 Segment(1500.0, 80 * KMH, grade_rad=-math.atan(0.04)), Segment(2000.0, 80 * KMH)])
    beta = 2e5
    problem = PlanningProblem(veh, route, Preferences(time_weight_w=beta))
    run = CycleRunner.build(problem, AnalyticalOptions())
    cycle = run.solve(beta)
    s, v = sample_profile(cycle, 1.0)
    s, v, _ = apply_fuel_cut_decelerations(problem, cycle, run.table, s, v, 1.0)
    v = let_descents_run(problem, s, v)
    w = coast_over_crests(problem, run.model, cycle, s, v)
    assert np.all(w <= v + 1e-12)
    changed = np.nonzero(w < v - 1e-9)[0]
    assert changed.size > 100
    assert s[changed[0]] < 3500.0 < s[changed[-1]]  # cut on the climb, joined again on the descent
    assert float(np.min(w[changed])) >= 2.0
    a, b = (evaluate(veh, route, s, x, initial_speed_mps=0.0, final_speed_mps=0.0) for x in (v, w))
    fuel_a, fuel_b = a.summary.fuel_kg, b.summary.fuel_kg
    assert fuel_a is not None and fuel_b is not None and b.intervals.fuel_rate_kg_per_s is not None
    on = changed[:-1]
    assert float(np.max(b.intervals.fuel_rate_kg_per_s[on])) == 0.0  # coasting at cut-off
    assert b.summary.friction_brake_j < a.summary.friction_brake_j
    lhv = veh.powertrain.engine.fuel.lower_heating_value_j_per_kg
    dt = b.summary.trip_time_s - a.summary.trip_time_s
    assert 0.0 < beta * dt < (fuel_a - fuel_b) * lhv


# DP's fuel (kg) on the 50 km climb route (bench/bench_analytical.py, climb_route) at its defaults,
# tuned to the same trip time: 19.361 kg at 2700 s, 18.939 kg at 2800 s (measured 2026-12-17). The
# analytical plans were 20.367 and 20.053 kg (+5.2 %, +5.9 %) while they held the climbs' full power
# up to the crest and braked the descents at the limit; with the fuel cut before the crest
# (coast_over_crests) they are 19.212 and 18.792 kg (-0.8 %, -0.8 %; not on DP's grid, so a little
# below it). Issue 15's goal: within 5 %.
CLIMB_GAP = {2700.0: 0.05, 2800.0: 0.05}


@pytest.mark.slow
@pytest.mark.parametrize("target", sorted(CLIMB_GAP))
def test_diesel_plan_against_dp_on_the_climb_route(target: float) -> None:
    from bench.bench_analytical import climb_route

    problem = PlanningProblem(load_preset("diesel-truck-40t"), climb_route(), Preferences(target_trip_time_s=target))
    a, d = plan(problem, "analytical"), plan(problem, "dp")
    assert a.evaluation is not None and d.evaluation is not None and a.status.value == "feasible"
    fa, fd = a.evaluation.summary.fuel_kg, d.evaluation.summary.fuel_kg
    assert fa is not None and fd is not None
    assert a.evaluation.summary.trip_time_s == pytest.approx(d.evaluation.summary.trip_time_s, rel=0.01)
    assert abs(fa / fd - 1.0) <= CLIMB_GAP[target], (fa, fd)
