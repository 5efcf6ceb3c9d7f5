"""Tests of the analytical planner (Wulf Ribelles et al.; Dehkordi et al. eq. 17)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from solvers import (
    InfeasibleRouteError,
    PlanningProblem,
    Preferences,
    ProblemError,
    Route,
    Segment,
    Status,
    Stop,
    UnknownPlannerError,
    Vehicle,
    evaluate,
    load_cycle,
    plan,
    route_from_cycle,
)
from solvers.planners._analytical_braking import BrakingModel, blended_braking, coast_then_regen, regen_only
from solvers.planners._analytical_fit import (
    CruiseTable,
    cruise_power_w,
    cruise_time_weight_w,
    fit_simplified_model,
    optimal_cruise_speed_mps,
)
from solvers.planners._analytical_modes import SubTripInfeasibleError, SubTripSolution, solve_subtrip
from solvers.planners._time_weight import TRIP_TIME_RTOL
from solvers.vehicle import (
    Battery,
    Driveline,
    ElectricPowertrain,
    Motor,
    QuadraticLoss,
    RoadLoad,
)

KMH = 1 / 3.6
V50 = 50 * KMH
B3 = 250.0  # W/(m/s^2)^2, the order of the compact EV's fitted b3
C0 = 0.1  # m/s^2

# The numerical OCP is discretised with piecewise-constant acceleration on N steps; its cost
# converges as h^2, and switching times are resolved to h/2 = t_f/(2N) (0.1 % of t_f at N=500).
N_STEPS = 500
COST_RTOL = 0.005  # issue 3: cost within 0.5 %
SWITCH_RTOL = 0.01  # issue 3: switching times within 1 % (of t_f)
TOL_A = 1e-4  # m/s^2: an interval with a within this of a bound is on that bound
TOL_V = 1e-5  # m/s: a node with v within this of vmax is on the speed limit


def _k(beta: float) -> float:
    return beta / B3 + C0 * C0


def _numerical_ocp(
    length_m: float, v0: float, vf: float, vmax: float, amax: float, dmax: float, tf: float, n: int = N_STEPS
) -> tuple[float, np.ndarray, np.ndarray]:
    """min int a^2 dt at fixed t_f (CasADi + IPOPT); returns (int a^2 dt, a per step, v per node)."""
    h = tf / n
    opti = ca.Opti()
    a = opti.variable(n)
    v = opti.variable(n + 1)
    s = opti.variable(n + 1)
    opti.minimize(h * ca.sumsqr(a))
    # Exact integration of the double integrator over each step (sparse equality constraints).
    opti.subject_to(v[1:] == v[:-1] + h * a)
    opti.subject_to(s[1:] == s[:-1] + h * v[:-1] + 0.5 * h * h * a)
    opti.subject_to(v[0] == v0)
    opti.subject_to(s[0] == 0)
    opti.subject_to(v[n] == vf)
    opti.subject_to(s[n] == length_m)
    opti.subject_to(opti.bounded(-dmax, a, amax))
    opti.subject_to(v <= vmax)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-11})
    sol = opti.solve()
    a_num = np.asarray(sol.value(a)).ravel()
    v_num = np.asarray(sol.value(v)).ravel()
    return float(h * np.sum(a_num**2)), a_num, v_num


def _numerical_modes(
    a: np.ndarray, v: np.ndarray, vmax: float, amax: float, dmax: float, tf: float
) -> tuple[list[str], list[float]]:
    """Mode of each step (MA / MD / CS / PA), run-length compressed: sequence and switch times."""
    h = tf / a.size
    modes = []
    for i, ai in enumerate(a):
        if ai >= amax - TOL_A:
            modes.append("MA")
        elif ai <= -dmax + TOL_A:
            modes.append("MD")
        elif v[i] >= vmax - TOL_V and v[i + 1] >= vmax - TOL_V:
            modes.append("CS")
        else:
            modes.append("PA")
    seq, times = [modes[0]], []
    for i in range(1, len(modes)):
        if modes[i] != seq[-1]:
            seq.append(modes[i])
            times.append(i * h)
    return seq, times


# One case per mode sequence of Sec. IV (and the two j > 0 shapes): (length, v0, vf, A, D, beta).
CASES = {
    "PA": (60.0, 0.0, 0.0, 1.3, 1.3, 50.0),
    "PA-CS-PA": (200.0, 0.0, 0.0, 3.0, 3.0, 2000.0),
    "MA-PA": (60.0, 0.0, 0.0, 1.0, 2.5, 500.0),
    "PA-MD": (60.0, 0.0, 0.0, 2.5, 1.0, 500.0),
    "MA-PA-MD": (60.0, 0.0, 0.0, 1.3, 1.3, 500.0),
    "MA-PA-CS-PA-MD": (500.0, 0.0, 0.0, 1.3, 1.3, 3000.0),
    "MA-PA-CS": (60.0, 0.0, V50, 3.0, 3.0, 5000.0),
    "PA-CS": (100.0, 0.0, V50, 3.0, 3.0, 2000.0),
    "CS-PA": (100.0, V50, 0.0, 3.0, 3.0, 2000.0),
    "CS-PA-MD": (60.0, V50, 0.0, 3.0, 3.0, 5000.0),
    "MA-PA-CS-PA": (100.0, 5.0, 10.0, 3.0, 3.0, 5000.0),
    "PA-CS-PA-MD": (100.0, 10.0, 5.0, 3.0, 3.0, 5000.0),
    "PA (acceleration)": (40.0, 10.0, 12.0, 1.5, 2.5, 2500.0),
    "PA (deceleration)": (100.0, 10.0, 5.0, 1.5, 2.5, 2500.0),
    "MD-PA": (100.0, V50, 0.0, 2.5, 1.0, 50.0),
    "PA-MA": (100.0, 0.0, V50, 1.0, 2.5, 50.0),
}


@pytest.mark.parametrize("name", list(CASES))
def test_closed_form_matches_numerical_ocp(name: str) -> None:
    length, v0, vf, amax, dmax, beta = CASES[name]
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    expected = name.split(" ")[0]
    assert sol.sequence == expected
    cost_num, a_num, v_num = _numerical_ocp(length, v0, vf, V50, amax, dmax, sol.trip_time_s)
    assert sol.accel_sq_integral == pytest.approx(cost_num, rel=COST_RTOL)
    seq, times = _numerical_modes(a_num, v_num, V50, amax, dmax, sol.trip_time_s)
    assert "-".join(seq) == expected
    assert np.allclose(times, sol.switching_times_s, atol=SWITCH_RTOL * sol.trip_time_s, rtol=0)


@pytest.mark.parametrize(
    ("name", "factors"),
    # The fully constrained case is within 0.2 % of the minimum time: only a small step down exists.
    [("PA", (0.97, 1.03)), ("MA-PA-MD", (0.97, 1.03)), ("MA-PA-CS-PA-MD", (0.9995, 1.01))],
)
def test_free_final_time_is_optimal(name: str, factors: tuple[float, float]) -> None:
    """H(t_f) = 0: moving t_f either way raises b3 int a^2 dt + beta' t_f (fixed-t_f numerical OCP)."""
    length, v0, vf, amax, dmax, beta = CASES[name]
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    bp = beta + B3 * C0 * C0
    best = sol.cost_j(B3, bp)
    for factor in factors:
        tf = sol.trip_time_s * factor
        sq, _, _ = _numerical_ocp(length, v0, vf, V50, amax, dmax, tf, n=300)
        assert B3 * sq + bp * tf > best


def _arc_speed_end(sol: SubTripSolution) -> tuple[float, float]:
    s = 0.0
    for _, d, v, a, j in sol.arcs:
        s += v * d + a * d * d / 2 + j * d**3 / 6
    _, d, v, a, j = sol.arcs[-1]
    return s, v + a * d + j * d * d / 2


@pytest.mark.parametrize("name", list(CASES))
def test_boundary_conditions_and_hamiltonian(name: str) -> None:
    """s(t_f) = s_f, v(t_f) = v_f, and H = -b3 a^2 + beta' + lambda_s v = 0 on every PA arc."""
    length, v0, vf, amax, dmax, beta = CASES[name]
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    s_end, v_end = _arc_speed_end(sol)
    assert s_end == pytest.approx(length, rel=1e-9)
    assert v_end == pytest.approx(vf, abs=1e-9)
    bp = beta + B3 * C0 * C0
    lam_s = 2 * B3 * sol.jerk_mps3
    for mode, d, v, a, j in sol.arcs:
        if mode == "PA":
            for tau in (0.0, d / 2, d):
                vt, at = v + a * tau + j * tau * tau / 2, a + j * tau
                assert -B3 * at * at + bp + lam_s * vt == pytest.approx(0.0, abs=1e-7 * bp)


def test_pa_matches_paper_eq_16() -> None:
    """Eq. (16b-d): the co-states and H(t_f) = 0 of the unconstrained solution."""
    length, v0, vf, beta = 300.0, 3.0, 6.0, 300.0
    sol = solve_subtrip(length, v0, vf, 40.0, 10.0, 10.0, _k(beta))
    assert sol.sequence == "PA"
    tf = sol.trip_time_s
    lam_s0 = 12 * B3 * (tf * vf - 2 * length + tf * v0) / tf**3
    lam_v0 = 4 * B3 * (tf * vf - 3 * length + 2 * tf * v0) / tf**2
    assert 2 * B3 * sol.jerk_mps3 == pytest.approx(lam_s0, rel=1e-9)
    assert -lam_v0 / (2 * B3) == pytest.approx(sol.arcs[0][3], rel=1e-9)
    bp = beta + B3 * C0**2
    h_tf = (bp * tf**4 - B3 * (6 * length - 2 * (vf + v0) * tf) ** 2 + 4 * B3 * vf * v0 * tf**2) / tf**4
    assert h_tf == pytest.approx(0.0, abs=1e-9 * bp)


def test_pa_cs_pa_matches_paper_eq_17() -> None:
    """Eq. (17c-h): entry/exit times and the explicit final time of PA-CS-PA."""
    length, v0, vf, vmax, beta = 400.0, 3.0, 6.0, V50, 1500.0
    sol = solve_subtrip(length, v0, vf, vmax, 10.0, 10.0, _k(beta))
    assert sol.sequence == "PA-CS-PA"
    bp = beta + B3 * C0**2
    sigma = math.sqrt(-(vf - vmax) / (vmax - v0))
    gamma = (vf - vmax) ** 3 + (v0 - vmax) ** 3 + 2 * sigma * (vf - vmax) * (vmax - v0) ** 2
    root = math.sqrt(B3) * vmax * math.sqrt(bp) * math.sqrt(-16 * gamma / (9 * vmax))
    tf = (2 * bp * length + root) / (2 * bp * vmax)
    ta = (3 * tf * vmax - 3 * length) / (vmax - v0 - vf * sigma + vmax * sigma)
    tb = tf + (3 * tf * vmax - 3 * length) * (vf - vmax) / ((vf - vmax) ** 2 + sigma * (vmax - v0) ** 2)
    assert sol.trip_time_s == pytest.approx(tf, rel=1e-9)
    assert sol.switching_times_s == pytest.approx((ta, tb), rel=1e-9)
    assert 2 * B3 * sol.jerk_mps3 == pytest.approx(-4 * B3 * (vmax - v0) / ta**2, rel=1e-9)  # eq. (17d)


def test_fully_constrained_matches_paper_eq_19() -> None:
    """Eq. (19e-j): lambda_s and the four switching times of MA-PA-CS-PA-MD."""
    length, v0, vf, amax, dmax, beta = 500.0, 1.0, 2.0, 1.3, 1.1, 3000.0
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    assert sol.sequence == "MA-PA-CS-PA-MD"
    bp = beta + B3 * C0**2
    umax, umin = amax + C0, dmax - C0  # u = a + c0
    lam_s = -bp / V50
    tf = sol.trip_time_s
    ta = -(lam_s * (V50 - v0) + B3 * (C0 - umax) ** 2) / (lam_s * (C0 - umax))
    tb = -(lam_s * (V50 - v0) - B3 * (C0 - umax) ** 2) / (lam_s * (C0 - umax))
    tc = (lam_s * (vf - V50 + tf * (C0 + umin)) + B3 * (C0 + umin) ** 2) / (lam_s * (C0 + umin))
    td = (lam_s * (vf - V50 + tf * (C0 + umin)) - B3 * (C0 + umin) ** 2) / (lam_s * (C0 + umin))
    assert 2 * B3 * sol.jerk_mps3 == pytest.approx(lam_s, rel=1e-12)
    assert sol.switching_times_s == pytest.approx((ta, tb, tc, td), rel=1e-9)


def test_ma_pa_md_matches_paper_eq_18() -> None:
    """Eq. (18f-h): the switching times of MA-PA-MD for its final time."""
    length, v0, vf, amax, dmax, beta = 60.0, 0.0, 0.0, 1.3, 1.3, 500.0
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    assert sol.sequence == "MA-PA-MD"
    umax, umin, tf, c0 = amax + C0, dmax - C0, sol.trip_time_s, C0
    phi = (
        -((vf - v0) ** 2) + tf**2 * (umax - c0) * (umin + c0) + 2 * c0 * tf * (v0 - vf)
        + (2 * tf * vf - 2 * length) * umax + (2 * tf * v0 - 2 * length) * umin
    )
    ta = (vf - v0 + c0 * tf + tf * umin - math.sqrt(3) * math.sqrt(phi)) / (umin + umax)
    tb = (vf - v0 + c0 * tf + tf * umin + math.sqrt(3) * math.sqrt(phi)) / (umin + umax)
    assert sol.switching_times_s == pytest.approx((ta, tb), rel=1e-9)


def test_ma_pa_md_explicit_final_time() -> None:
    """docs/analytical.md: p/q of eq. (18i) made explicit, s_f + v0^2/2A + vf^2/2D = Q w^2,
    against the root-found solution with v0, vf > 0."""
    length, v0, vf, amax, dmax, beta = 60.0, 2.0, 1.0, 1.3, 1.1, 1000.0
    sol = solve_subtrip(length, v0, vf, V50, amax, dmax, _k(beta))
    assert sol.sequence == "MA-PA-MD"
    k = _k(beta)
    q = (k - amax**2) ** 2 / (2 * amax) + (k - dmax**2) ** 2 / (2 * dmax)
    q += 2 * (amax + dmax) * (k - (amax**2 - amax * dmax + dmax**2) / 3)
    w = math.sqrt((length + v0**2 / (2 * amax) + vf**2 / (2 * dmax)) / q)
    tf = ((k - amax**2) * w - v0) / amax + 2 * (amax + dmax) * w + ((k - dmax**2) * w - vf) / dmax
    assert sol.trip_time_s == pytest.approx(tf, rel=1e-9)
    assert sol.jerk_mps3 == pytest.approx(-1 / (2 * w), rel=1e-9)


def test_fig3_study_walks_to_the_fully_constrained_sequence() -> None:
    """Fig. 3: s_f = 500 m, v0 = vf = 0, 50 km/h. Raising beta (the paper lists the betas from
    the fastest case down) shortens t_f and adds constraints one by one: PA first, then the
    speed or input constrained sequences, MA-PA-CS-PA-MD last."""
    betas = np.geomspace(20.0, 5e4, 40)
    sols = [solve_subtrip(500.0, 0.0, 0.0, V50, 1.3, 1.3, _k(b)) for b in betas]
    seqs = [s.sequence for s in sols]
    times = [s.trip_time_s for s in sols]
    assert seqs[0] == "PA"
    assert seqs[-1] == "MA-PA-CS-PA-MD"
    assert all(t1 < t0 for t0, t1 in itertools.pairwise(times))
    active = [set(s.split("-")) - {"PA"} for s in seqs]
    assert all(a0 <= a1 for a0, a1 in itertools.pairwise(active))  # constraints only join
    assert len(set(seqs)) >= 3


def test_too_short_subtrip_is_infeasible() -> None:
    with pytest.raises(SubTripInfeasibleError):
        solve_subtrip(30.0, V50, 0.0, V50, 1.5, 2.5, 10.0)  # needs 38.6 m at 2.5 m/s^2


# --- fitted model and cruise speeds ----------------------------------------------------------


def _ideal_vehicle(kt: float) -> Vehicle:
    """No speed losses, lossless driveline: eq. (4) holds exactly with b1 = 0, b2 = m_eff."""
    return Vehicle(
        mass_kg=1500.0,
        rotating_mass_kg=30.0,
        road_load=RoadLoad(150.0, 0.0, 0.4),
        powertrain=ElectricPowertrain(
            Driveline(0.3, 9.0, 1.0),
            Motor(1, 300.0, 150e3, 300.0, 150e3, QuadraticLoss(0.0, 0.0, 0.0, kt)),
        ),
        battery=Battery(50 * 3.6e6, 0.9),
    )


def test_fit_recovers_an_exact_model() -> None:
    veh = _ideal_vehicle(0.05)
    model = fit_simplified_model(veh, 30.0, 1.5, 2.5)
    m = veh.effective_mass_kg
    assert model.rmse_w == pytest.approx(0.0, abs=1e-6)  # W: eq. (4) is exact for this motor
    assert model.b1 == pytest.approx(0.0, abs=1e-6)
    assert model.b2 == pytest.approx(m, rel=1e-9)
    assert model.b3 == pytest.approx(0.05 * (m * 0.3 / 9.0) ** 2, rel=1e-9)


def test_fit_rmse_for_the_presets(compact_ev: Vehicle, truck: Vehicle) -> None:
    """The paper reports 0.85 kW for its car; our quadratic-loss presets fit at least as well."""
    car = fit_simplified_model(compact_ev, 130 * KMH, 1.5, 2.5)
    assert car.rmse_w < 850.0
    assert car.b3 > 0 and car.b2 > 0
    # b2 is the mechanical power equivalence m_eff / eta (within the driveline loss).
    assert compact_ev.effective_mass_kg < car.b2 * 1.02 < compact_ev.effective_mass_kg / 0.97 * 1.05
    heavy = fit_simplified_model(truck, 90 * KMH, 1.0, 2.0)
    assert heavy.rmse_w / (truck.effective_mass_kg * 1.0 * 90 * KMH) < 0.05  # under 5 % of peak power


def test_fit_is_memoised_per_vehicle_and_region(compact_ev: Vehicle) -> None:
    """The same vehicle and region give the same (frozen) model object; any change refits."""
    a = fit_simplified_model(compact_ev, 90 * KMH, 1.5, 2.5)
    assert fit_simplified_model(compact_ev, 90 * KMH, 1.5, 2.5) is a
    assert fit_simplified_model(compact_ev, 90.0 * KMH, 1.5, 2.5) is a  # float and int spellings alike
    b = fit_simplified_model(compact_ev, 100 * KMH, 1.5, 2.5)
    assert b is not a and b.speed_range_mps[1] == pytest.approx(100 * KMH)
    heavier = dataclasses.replace(compact_ev, mass_kg=compact_ev.mass_kg + 300.0)
    assert fit_simplified_model(heavier, 90 * KMH, 1.5, 2.5).b2 > a.b2


def test_v_opt_of_eq17_is_the_brute_force_minimum(compact_ev: Vehicle) -> None:
    """psi = 0 in eq. (17) gives v_opt = argmin P(v)/v; compare with a bounded scalar search."""
    table = CruiseTable.build(compact_ev)
    v_opt = optimal_cruise_speed_mps(table, 0.0)
    res = minimize_scalar(
        lambda v: float(cruise_power_w(compact_ev, np.array([v]))[0]) / v,
        bounds=(0.5, 40.0), method="bounded", options={"xatol": 1e-6},
    )
    assert v_opt == pytest.approx(res.x, abs=0.05 * KMH)  # well inside the 0.1 km/h table step
    assert cruise_time_weight_w(table, v_opt) == pytest.approx(0.0, abs=1.0)  # W, psi(v_opt) = 0


@pytest.mark.parametrize("v_kmh", [30.0, 50.0, 90.0])
def test_eq17_psi_makes_the_preferred_speed_optimal(compact_ev: Vehicle, v_kmh: float) -> None:
    table = CruiseTable.build(compact_ev)
    psi = cruise_time_weight_w(table, v_kmh * KMH)
    assert psi > 0
    assert optimal_cruise_speed_mps(table, psi) == pytest.approx(v_kmh * KMH, abs=0.1 * KMH)


# --- the planner ---------------------------------------------------------------------------


def _cycle_problem(vehicle: Vehicle, name: str) -> PlanningProblem:
    cyc = load_cycle(name)
    return PlanningProblem(
        vehicle, route_from_cycle(cyc),
        reference_time_s=tuple(cyc.time_s.tolist()), reference_speed_mps=tuple(cyc.speed_mps.tolist()),
    )


@pytest.mark.parametrize("cycle", ["eudc", "nedc", "wltc_class3b", "artemis_road"])
def test_eco_cycle_meets_the_reference_trip_time(compact_ev: Vehicle, cycle: str) -> None:
    problem = _cycle_problem(compact_ev, cycle)
    result = plan(problem, "analytical")
    assert result.status is Status.OPTIMAL
    assert result.evaluation is not None and result.baseline is not None
    assert result.evaluation.feasible
    duration = problem.reference_time_s[-1] - problem.reference_time_s[0]  # type: ignore[index]
    assert result.evaluation.summary.trip_time_s == pytest.approx(duration, rel=TRIP_TIME_RTOL)
    # Equal trip time, less energy than the cycle itself (the paper: 7 to 29 % savings).
    assert result.evaluation.summary.energy_j < result.baseline.summary.energy_j
    extras = result.solver.extras
    assert extras["time_weight_source"] == "reference_cycle"
    assert len(extras["mode_sequences"]) == extras["subtrips"]
    assert extras["fit_rmse_kw"] < 0.85


def test_plan_on_segments_matches_the_baseline_time(small_problem: PlanningProblem) -> None:
    result = plan(small_problem, "analytical", {"ds_m": 2.0})
    assert result.status is Status.OPTIMAL
    assert result.evaluation is not None and result.baseline is not None
    summary, base = result.evaluation.summary, result.baseline.summary
    assert summary.trip_time_s == pytest.approx(base.trip_time_s, rel=TRIP_TIME_RTOL)
    # The heuristic driver is (nearly) minimum-time, so at its trip time both drive bang-bang:
    # the energies agree to well under 1 %.
    assert summary.energy_j == pytest.approx(base.energy_j, rel=0.01)
    assert summary.max_accel_mps2 <= small_problem.preferences.max_accel_mps2 + 1e-9
    seqs = result.solver.extras["mode_sequences"]
    assert [round(m["start_m"], 6) for m in seqs] == [0.0, 800.0, 1200.0]
    assert all(m["switching_times_s"] == sorted(m["switching_times_s"]) for m in seqs)
    # 10 % more time than the heuristic: the closed forms save energy.
    slower = PlanningProblem(
        small_problem.vehicle, small_problem.route, Preferences(target_trip_time_s=1.1 * base.trip_time_s)
    )
    relaxed = plan(slower, "analytical")
    assert relaxed.evaluation is not None and relaxed.evaluation.feasible
    assert relaxed.evaluation.summary.trip_time_s == pytest.approx(1.1 * base.trip_time_s, rel=TRIP_TIME_RTOL)
    assert relaxed.evaluation.summary.energy_j < 0.97 * base.energy_j


def test_time_weight_and_target_time(compact_ev: Vehicle, small_route: Route) -> None:
    slow = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=200.0)), "analytical")
    fast = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=5000.0)), "analytical")
    assert slow.evaluation is not None and fast.evaluation is not None
    assert slow.solver.extras["time_weight_w"] == 200.0
    assert fast.evaluation.summary.trip_time_s < slow.evaluation.summary.trip_time_s
    assert fast.evaluation.summary.energy_j > slow.evaluation.summary.energy_j
    target = 0.5 * (fast.evaluation.summary.trip_time_s + slow.evaluation.summary.trip_time_s)
    tuned = plan(PlanningProblem(compact_ev, small_route, Preferences(target_trip_time_s=target)), "analytical")
    assert tuned.evaluation is not None
    assert tuned.evaluation.summary.trip_time_s == pytest.approx(target, rel=TRIP_TIME_RTOL)


def test_speed_reduction_uses_dehkordi_psi(compact_ev: Vehicle) -> None:
    """tau alone: psi of eq. (17) for v_c = (1 - tau) V; the cruise happens at v_c."""
    route = Route.from_segments([Segment(2000.0, 80 * KMH)])
    result = plan(PlanningProblem(compact_ev, route, Preferences(speed_reduction=0.1)), "analytical")
    assert result.status is Status.OPTIMAL and result.evaluation is not None
    assert result.solver.extras["time_weight_source"] == "speed_reduction"
    assert result.solver.extras["mode_sequences"][0]["sequence"].count("CS") == 1
    assert float(result.evaluation.speed_mps.max()) == pytest.approx(72 * KMH, abs=1e-6)


def test_cancel_and_bad_options(small_problem: PlanningProblem) -> None:
    result = plan(small_problem, "analytical", cancel=lambda: True)
    assert result.status is Status.CANCELLED and result.evaluation is None
    with pytest.raises(UnknownPlannerError):
        plan(small_problem, "analytical", {"grid": 3})


def test_infeasible_stop_names_the_place(compact_ev: Vehicle) -> None:
    route = Route.from_segments([Segment(500.0, 60 * KMH)], [Stop(20.0, 5.0)], initial_speed_mps=60 * KMH)
    with pytest.raises(InfeasibleRouteError) as info:
        plan(PlanningProblem(compact_ev, route, Preferences(time_weight_w=1000.0)), "analytical")
    assert info.value.s_m == pytest.approx(20.0)
    assert info.value.constraint == "max_decel"


# --- Dehkordi et al. decelerations ------------------------------------------------------------

REGEN_SHARE_OF_DP = 0.95  # issue 3: blended braking recovers >= 95 % of DP's regen (paper: 98 %)


def _braking_model(vehicle: Vehicle, decel_mps2: float = 4.0) -> BrakingModel:
    return BrakingModel(fit_simplified_model(vehicle, 70 * KMH, 1.5, decel_mps2), vehicle, decel_mps2)


def _stop_route(distance_m: float, v0_mps: float) -> Route:
    return Route.from_segments([Segment(distance_m, v0_mps)], [Stop(distance_m, 0.0)], initial_speed_mps=v0_mps)


def test_blended_braking_stops_in_a_short_distance(compact_ev: Vehicle) -> None:
    """70 -> 0 km/h in 50 m: regen alone cannot; Algorithm 1 stops there, uses the friction brake
    only where regeneration is saturated, and recovers about what DP recovers."""
    bm = _braking_model(compact_ev)
    v0, dist = 70 * KMH, 50.0
    assert regen_only(bm, v0, 0.0, dist) is None
    dec = blended_braking(bm, v0, 0.0, dist)
    assert dec.kind == "blended" and dec.entry_speed_mps is not None
    assert dec.s_m[-1] == pytest.approx(dist, abs=1e-9) and dec.speed_mps[-1] == 0.0
    route = _stop_route(dist, v0)
    ev = evaluate(compact_ev, route, dec.s_m, dec.speed_mps, max_decel_mps2=4.0)
    assert ev.feasible
    r = ev.intervals
    braking = r.brake_force_n > 1e-9
    assert braking.any()
    _, t_min = compact_ev.powertrain.torque_limits_nm(r.omega_radps[braking])
    assert np.allclose(r.torque_nm[braking], t_min, rtol=1e-9)  # friction only on top of full regen
    dp = plan(
        PlanningProblem(compact_ev, route, Preferences(time_weight_w=0.0, max_decel_mps2=4.0)),
        "dp", {"ds_m": 2.0, "dv_mps": 0.02},
    )
    assert dp.evaluation is not None
    assert dec.recovered_j(compact_ev) >= REGEN_SHARE_OF_DP * dp.evaluation.summary.regen_j


def test_regen_only_braking_needs_no_friction(compact_ev: Vehicle) -> None:
    bm = _braking_model(compact_ev)
    dec = regen_only(bm, 70 * KMH, 0.0, 100.0)
    assert dec is not None and dec.kind == "regen"
    ev = evaluate(compact_ev, _stop_route(100.0, 70 * KMH), dec.s_m, dec.speed_mps, max_decel_mps2=4.0)
    assert ev.feasible
    assert ev.summary.friction_brake_j == pytest.approx(0.0, abs=1e-6)  # J


def test_coasting_removes_the_low_speed_cruise(compact_ev: Vehicle) -> None:
    """Sec. IV-B.3 / Fig. 9: 70 -> 40 km/h over 500 m cruises at low speed with regen alone;
    coasting first leaves no |a| < 0.05 m/s^2 and still needs no friction."""
    bm = _braking_model(compact_ev)
    plain = regen_only(bm, 70 * KMH, 40 * KMH, 500.0)
    assert plain is not None
    a_plain = np.diff(plain.speed_mps**2) / (2 * np.diff(plain.s_m))
    assert np.min(np.abs(a_plain)) < 0.05
    dec = coast_then_regen(bm, 70 * KMH, 40 * KMH, 500.0)
    assert dec is not None and dec.kind == "coast_regen" and dec.coast_m > 0
    a = np.diff(dec.speed_mps**2) / (2 * np.diff(dec.s_m))
    assert np.min(np.abs(a)) >= 0.05
    assert dec.s_m[-1] == pytest.approx(500.0) and dec.speed_mps[-1] == pytest.approx(40 * KMH)
    assert dec.recovered_j(compact_ev) < plain.recovered_j(compact_ev)  # Fig. 9: a little less energy


def test_planner_brakes_a_pure_deceleration_leg_as_dehkordi(compact_ev: Vehicle) -> None:
    """100 -> 0 km/h over 187 m, nothing else: the leg has no cruise, yet ``braking: dehkordi``
    must plan it with Algorithm 1 (the closed form recovers only ~85 % of DP's regen here, where
    regeneration is power-limited) and recover about what DP recovers."""
    v0, dist = 100 * KMH, 187.0
    route = Route.from_segments([Segment(dist, v0)], initial_speed_mps=v0)
    problem = PlanningProblem(compact_ev, route, Preferences(time_weight_w=0.0, max_decel_mps2=4.0))
    result = plan(problem, "analytical", {"braking": "dehkordi"})
    assert result.evaluation is not None and result.evaluation.feasible
    decs = result.solver.extras["decelerations"]
    assert [d["kind"] for d in decs] == ["blended"] and decs[0]["start_m"] == pytest.approx(0.0)
    closed = plan(problem, "analytical", {"braking": "closed_form"}).evaluation
    dp = plan(problem, "dp", {"ds_m": 1.0, "dv_mps": 0.02}).evaluation
    assert closed is not None and dp is not None
    regen = result.evaluation.summary.regen_j
    assert regen >= REGEN_SHARE_OF_DP * dp.summary.regen_j
    assert regen > 1.05 * closed.summary.regen_j


def test_planner_with_dehkordi_braking(compact_ev: Vehicle) -> None:
    problem = _cycle_problem(compact_ev, "nedc")
    result = plan(problem, "analytical", {"braking": "dehkordi"})
    assert result.status is Status.OPTIMAL and result.evaluation is not None
    duration = problem.reference_time_s[-1] - problem.reference_time_s[0]  # type: ignore[index]
    assert result.evaluation.summary.trip_time_s == pytest.approx(duration, rel=TRIP_TIME_RTOL)
    decs = result.solver.extras["decelerations"]
    assert decs and all(d["kind"] in ("regen", "blended", "coast_regen", "max_decel") for d in decs)
    with pytest.raises(ProblemError):
        plan(problem, "analytical", {"braking": "abs"})


@pytest.mark.parametrize("seed", range(8))
def test_random_routes_give_feasible_plans(compact_ev: Vehicle, truck: Vehicle, sports_ev: Vehicle, seed: int) -> None:
    """Random limits, grades (+-6 %), stops, boundary speeds and time preferences: the sampled
    profile never breaks a limit, and without a time preference it takes the baseline's time
    (or says why it cannot)."""
    rng = np.random.default_rng(seed)
    vehicle = (compact_ev, truck, sports_ev)[seed % 3]
    segs = [
        Segment(float(rng.uniform(50, 1200)), float(rng.choice([30, 50, 70, 90, 110])) * KMH,
                grade_rad=float(np.arctan(rng.uniform(-0.06, 0.06))))
        for _ in range(int(rng.integers(1, 5)))
    ]
    length = sum(s.length_m for s in segs)
    stops = [Stop(float(x), float(rng.uniform(0, 20))) for x in np.sort(rng.uniform(20, length - 20, size=2))]
    v0 = float(rng.uniform(0, 0.5 * segs[0].speed_limit_mps))
    route = Route.from_segments(segs, stops, initial_speed_mps=v0, final_speed_mps=0.0)
    pref = (Preferences(), Preferences(time_weight_w=float(rng.uniform(100, 10000))))[seed % 2]
    result = plan(PlanningProblem(vehicle, route, pref), "analytical", {"ds_m": 2.0})
    assert result.evaluation is not None and result.baseline is not None
    assert result.status is Status.OPTIMAL, result.message
    if pref.time_weight_w is None and not result.warnings:
        t, t_base = result.evaluation.summary.trip_time_s, result.baseline.summary.trip_time_s
        assert t == pytest.approx(t_base, rel=TRIP_TIME_RTOL)


def test_truck_on_a_climb_is_capped_where_the_motors_run_out(truck: Vehicle) -> None:
    route = Route.from_segments([Segment(3000.0, 90 * KMH, grade_rad=math.atan(0.05))])
    result = plan(PlanningProblem(truck, route, Preferences(time_weight_w=5000.0)), "analytical")
    assert result.status is Status.OPTIMAL and result.evaluation is not None
    cap = result.solver.extras["mode_sequences"][0]["max_speed_mps"]
    assert cap < 90 * KMH
    # At the cap the motors still have the planner's minimum acceleration in hand.
    f_max = float(truck.powertrain.max_wheel_force_n(np.array([cap]))[0])
    f_res = float(truck.resistance_force_n(np.array([cap]), math.sin(math.atan(0.05)), math.cos(math.atan(0.05)))[0])
    assert (0.98 * f_max - f_res) / truck.effective_mass_kg >= 0.05 - 1e-9


def test_fixed_epsilon_and_max_trip_time(compact_ev: Vehicle, small_route: Route) -> None:
    problem = _cycle_problem(compact_ev, "eudc")
    fixed = plan(problem, "analytical", {"epsilon_mps": 2.0})
    assert fixed.solver.iterations == 1  # no tuning
    assert fixed.solver.extras["epsilon_mps"] == pytest.approx(2.0, abs=1e-6)  # m/s, eq. (21b) inverted
    free = plan(PlanningProblem(compact_ev, small_route, Preferences(time_weight_w=300.0)), "analytical")
    assert free.evaluation is not None
    limit = 0.95 * free.evaluation.summary.trip_time_s
    capped = plan(PlanningProblem(compact_ev, small_route, Preferences(max_trip_time_s=limit)), "analytical")
    assert capped.evaluation is not None and capped.status is Status.OPTIMAL
    assert limit * (1 - TRIP_TIME_RTOL) <= capped.evaluation.summary.trip_time_s <= limit


def test_cycle_the_vehicle_cannot_follow_gives_the_fastest_plan(truck: Vehicle) -> None:
    """The 40 t truck cannot drive EUDC in its 400 s (the cycle itself misses the envelope): the
    default target is out of reach, so the fastest feasible plan comes back with a warning."""
    problem = _cycle_problem(truck, "eudc")
    result = plan(problem, "analytical")
    assert result.status is Status.OPTIMAL and result.evaluation is not None
    assert result.baseline is not None and result.baseline.trace_misses
    assert result.solver.extras["fastest_fallback"] is True
    assert "epsilon_mps" not in result.solver.extras
    assert any("cannot be met" in w for w in result.warnings)
    assert result.evaluation.summary.trip_time_s > 400.0


# --- performance pass: the compiled paths give what the reference paths give ---------------
# The compiled kernels (evaluate's fused interval pass, the closed forms' root finds, the
# sampling) evaluate the same IEEE operations in the same order as the Python/NumPy code they
# replace, so the per-element results are compared for equality; only Summary totals are summed
# in a different order (running sums instead of NumPy's pairwise ones).
SUM_RTOL = 1e-12  # ~n * eps for 1e5 terms of one sign; the task allows 1e-9


def _numpy_reference(vehicle: Vehicle, route: Route, s: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    """The evaluation model's interval physics through the NumPy kernel (interval_response)."""
    from solvers.evaluate import interval_response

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
    assert ev.summary.energy_j == pytest.approx(float(np.sum(e)), rel=SUM_RTOL)
    np.testing.assert_array_equal(ev.t_s, np.concatenate([[0.0], np.cumsum(ref["dt_s"])]))
    assert ev.summary.traction_j == pytest.approx(float(np.sum(ref["electric_power_w"] * ref["dt_s"])), rel=SUM_RTOL)
    assert ev.summary.friction_brake_j == pytest.approx(float(np.sum(ref["brake_force_n"] * ref["ds_m"])), rel=SUM_RTOL)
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
    from solvers.evaluate import interval_response

    ref = interval_response(
        compact_ev, np.insert(v[:-1], pos, 0.0), np.insert(v[1:], pos, 0.0), np.insert(dt, pos, [12.0, 4.0]),
        np.insert(ds, pos, 0.0),
    )
    for name in ref.__slots__:
        np.testing.assert_array_equal(getattr(ev.intervals, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(ev.s_m, np.insert(s, pos, s[pos]))
    assert ev.summary.trip_time_s == pytest.approx(float(np.sum(ref.dt_s)), rel=SUM_RTOL)


def test_map_loss_takes_the_numpy_path(compact_ev: Vehicle) -> None:
    """A loss model the kernel does not mirror is evaluated by interval_response itself."""
    from dataclasses import replace

    from solvers.vehicle import MapLoss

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


def test_compiled_closed_forms_equal_the_python_reference() -> None:
    """solve_subtrip (compiled root finds) and solve_subtrips (all at once) give bit for bit what
    the Python version with scipy's brentq gives, over every branch of the mode selection."""
    from solvers.planners._analytical_modes import _solve_subtrip_py, min_distance_m, solve_subtrips

    rng = np.random.default_rng(5)
    cases = []
    for _ in range(1500):
        vmax, amax, dmax = rng.uniform(2, 40), rng.uniform(0.2, 3), rng.uniform(0.2, 4)
        v0 = float(rng.choice([0.0, vmax, rng.uniform(0, vmax)]))
        vf = float(rng.choice([0.0, vmax, rng.uniform(0, vmax)]))
        length = min_distance_m(v0, vf, amax, dmax) * float(rng.choice([1 + 1e-6, 1.01, 1.3, 3, 10, 100])) + 1.0
        cases.append((length, v0, vf, vmax, amax, dmax, 10 ** rng.uniform(-3, 2)))
    batch = solve_subtrips(*(list(col) for col in zip(*cases, strict=True)))
    sequences = set()
    for case, many in zip(cases, batch, strict=True):
        ref = _solve_subtrip_py(*case)
        one = solve_subtrip(*case)
        for sol in (one, many):
            assert sol.arcs == ref.arcs
            assert (sol.trip_time_s, sol.jerk_mps3, sol.k_mps4, sol.accel_sq_integral) == (
                ref.trip_time_s, ref.jerk_mps3, ref.k_mps4, ref.accel_sq_integral
            )
        sequences.add(ref.sequence)
    assert len(sequences) >= 12  # the cases reach (nearly) every mode sequence
    with pytest.raises(SubTripInfeasibleError):
        solve_subtrips([100.0, 10.0], [0.0, 20.0], [10.0, 0.0], [20.0, 20.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0])


def test_compiled_sampling_equals_the_arc_tuples(compact_ev: Vehicle) -> None:
    """The sampling inputs from the arc table (compiled) equal those from the solutions' arc
    tuples (the Python loop), and the solutions built from the table are solve_subtrip's."""
    from solvers.planners.analytical import (
        _arcs_from_solutions,
        _arcs_from_table,
        prepare_legs,
        sample_profile,
        solve_eco_cycle,
    )

    cyc = load_cycle("nedc")
    problem = PlanningProblem(compact_ev, route_from_cycle(cyc))
    pref = problem.preferences
    model = fit_simplified_model(compact_ev, 120 * KMH, pref.max_accel_mps2, pref.max_decel_mps2)
    legs = prepare_legs(problem, model)
    cycle = solve_eco_cycle(problem, legs, model, 3000.0, [leg.limit_mps for leg in legs])
    b = cycle.boundary_speed_mps
    for i, (leg, sol) in enumerate(zip(legs, cycle.solutions, strict=True)):
        k = 3000.0 / model.b3 + leg.c0_mps2**2
        assert sol == solve_subtrip(leg.length_m, b[i], b[i + 1], cycle.cap_mps[i], leg.accel_mps2, leg.decel_mps2, k)
    leg_times = [sol.trip_time_s + leg.dwell_s for sol, leg in zip(cycle.solutions, legs, strict=True)]
    assert cycle.trip_time_s == pytest.approx(problem.route.initial_dwell_s + sum(leg_times), rel=1e-15)
    for ds in (0.7, 1.0, 2.0):
        from_table = _arcs_from_table(
            cycle.table.arcs, cycle.table.n_arcs, np.array([leg.start_m for leg in legs]),
            np.array([leg.length_m for leg in legs]), np.array(cycle.cap_mps), ds,
        )
        for x, y in zip(from_table, _arcs_from_solutions(cycle, ds), strict=True):
            np.testing.assert_array_equal(x, y)
        s1, _ = sample_profile(cycle, ds)
        assert np.all(np.diff(s1) > 0) and s1[-1] == problem.route.length_m


# Sampling the closed-form arcs at 2 m instead of 1 m: the evaluated energy of the (re-tuned,
# equal-trip-time) plan changes by at most 0.003 % on the four standard cycles (measured); the
# question asked is whether it stays under 0.1 %.
DS_ENERGY_RTOL = 1e-3


@pytest.mark.parametrize("cycle_name", ["eudc", "nedc", "wltc_class3b", "artemis_road"])
def test_coarser_output_grid_keeps_the_energy(compact_ev: Vehicle, cycle_name: str) -> None:
    cyc = load_cycle(cycle_name)
    problem = PlanningProblem(
        compact_ev, route_from_cycle(cyc),
        reference_time_s=tuple(cyc.time_s.tolist()), reference_speed_mps=tuple(cyc.speed_mps.tolist()),
    )
    fine = plan(problem, "analytical", {"ds_m": 1.0})
    coarse = plan(problem, "analytical", {"ds_m": 2.0})
    assert fine.evaluation is not None and coarse.evaluation is not None
    assert coarse.status == Status.OPTIMAL
    assert coarse.evaluation.s_m.size < 0.6 * fine.evaluation.s_m.size
    e1, e2 = fine.evaluation.summary.energy_j, coarse.evaluation.summary.energy_j
    assert e2 == pytest.approx(e1, rel=DS_ENERGY_RTOL)
    t1, t2 = fine.evaluation.summary.trip_time_s, coarse.evaluation.summary.trip_time_s
    assert t2 == pytest.approx(t1, rel=2 * TRIP_TIME_RTOL)
