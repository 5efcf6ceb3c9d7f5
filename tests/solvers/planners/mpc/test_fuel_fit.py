"""The conventional vehicle's planning models (solvers/planners/mpc/fuel_fit.py): eq. (37), (39)."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import Vehicle, load_preset
from solvers.errors import PlannerError
from solvers.planners.mpc.fuel_fit import (
    CV_LIMIT_MIN_SPEED_MPS,
    braking_split,
    fit_conventional,
    fit_fuel_power,
    fit_traction_limit,
    fuel_cut_limit,
    fuel_fit_accuracy,
    gear_distribution,
    time_costate_max_w,
)
from tests.conftest import KMH


@pytest.fixture(scope="module")
def diesel() -> Vehicle:
    return load_preset("diesel-truck-40t")


def test_fuel_fit_against_the_exact_map_at_sample_points(diesel: Vehicle) -> None:
    fit = fit_fuel_power(diesel, 2.0, 25.0)
    assert min(fit.p0_w, fit.p1_w_per_mps3, fit.p2, fit.p3_per_n) >= 0.0  # eq. (37) signs
    acc = fuel_fit_accuracy(diesel, fit, cruise_speed_mps=80 * KMH)
    assert acc.points > 4000
    # Measured: median 1.7 %, cruise at 80 km/h 2 %; the low-load corner (p95 ~19 %) is where
    # the gear changes and the small-torque fuel make the map least affine.
    assert acc.median_rel < 0.03
    assert acc.cruise_rel < 0.04
    assert acc.p95_rel < 0.3
    # Directly at a few points: a 12 kN climb at 60 km/h and a 5 kN cruise at 85 km/h.
    pt = diesel.powertrain
    for v, f in ((60 * KMH, 12_000.0), (85 * KMH, 5_000.0)):
        exact = float(pt.respond(np.array([v]), np.array([f])).source_power_w[0])
        assert float(fit.power_w(np.array([v]), np.array([f]))[0]) == pytest.approx(exact, rel=0.05)
    # The fit's own RMS error is what the accuracy check finds (same region, other points).
    assert acc.rmse_w == pytest.approx(fit.rmse_w, rel=0.2)


def test_traction_limit_is_an_inner_approximation(diesel: Vehicle) -> None:
    lim = fit_traction_limit(diesel, 1.0, 25.0)
    assert lim.upper and lim.c1_nmps > 0  # y1 >= 0: the engine's power at the wheel
    v = np.linspace(1.0, 25.0, 5000)
    f_max = diesel.powertrain.max_wheel_force_n(v)
    assert np.all(lim.value_n(v) <= f_max + 1e-6)  # inside the gears' envelope at every speed
    # And tight above the paper's v0 = 8 km/h: within 6 % of the envelope on average.
    above = v >= CV_LIMIT_MIN_SPEED_MPS
    gap = (f_max[above] - lim.value_n(v[above])) / f_max[above]
    assert float(np.mean(gap)) < 0.06


def test_vehicle_fit_has_no_negative_traction(diesel: Vehicle) -> None:
    fit = fit_conventional(diesel, 2.0, 25.0)
    assert fit.force_lo.value_n(np.array([5.0, 20.0])).tolist() == [0.0, 0.0]  # F_gamma_min = 0
    assert fit.power.speed_range_mps == (2.0, 25.0)
    # lambda_t's bracket is in fuel watts: twice the peak fuel power, more than twice the engine's shaft power.
    class _M:  # the one attribute time_costate_max_w reads
        class grid:  # noqa: N801
            v_max_mps = np.array([25.0])
    lam_max = time_costate_max_w(diesel, _M)
    assert lam_max > 2 * 325e3


def test_fuel_cut_limit_keeps_the_fitted_fuel_power_non_negative(diesel: Vehicle) -> None:
    fit = fit_conventional(diesel, 2.0, 25.0).power
    lim = fuel_cut_limit(fit)
    assert not lim.upper
    v = np.linspace(0.5, 25.0, 500)
    f_lo = lim.value_n(v)
    assert np.all(f_lo < 0)  # engine braking is allowed: the fuel is cut off there
    at_limit = fit.power_w(v, f_lo)
    assert float(at_limit.min()) >= 0.0  # never below zero: an engine recovers nothing
    above = v >= 2.0  # the hyperbola's part: the idle and load terms cancel, p1 v^3 + p3 v F^2 is left
    expected = fit.p1_w_per_mps3 * v[above] ** 3 + fit.p3_per_n * v[above] * f_lo[above] ** 2
    assert at_limit[above] == pytest.approx(expected, rel=1e-9, abs=1e-6)
    # The fuel power falls from F = 0 to the limit: braking with the engine is cheaper than coasting.
    assert np.all(at_limit < fit.power_w(v, np.zeros_like(v)))


def test_the_fits_refuse_an_electric_vehicle(compact_ev: Vehicle) -> None:
    with pytest.raises(PlannerError, match="conventional"):
        fit_fuel_power(compact_ev, 2.0, 25.0)


def test_braking_split_and_gear_distribution() -> None:
    split = braking_split(np.array([-3000.0, 1000.0, -500.0]), np.array([1000.0, 0.0, 0.0]),
                          np.array([10.0, 10.0, 20.0]))
    assert split.total_j == pytest.approx(3000 * 10 + 500 * 20)
    assert split.service_j == pytest.approx(1000 * 10)
    assert split.driveline_j == pytest.approx(split.total_j - split.service_j)
    share = gear_distribution(np.array([12, 12, 11, 0]), np.array([10.0, 20.0, 10.0, 0.0]), 12)
    assert share.size == 13 and share.sum() == pytest.approx(1.0)
    assert share[12] == pytest.approx(0.75) and share[11] == pytest.approx(0.25)
