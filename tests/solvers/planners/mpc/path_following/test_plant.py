"""The high-fidelity plant (solvers/planners/mpc/path_following/plant.py): hand-checked straight-line
acceleration and steady cornering, the tyre's saturation, and the energy balance over a closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import PlanningProblem, Preferences, Status, Vehicle
from solvers.planners import mpc
from solvers.planners.mpc.path_following.plant import HF_QUADRATURES, HighFidelityPlant, PlantParams
from solvers.tracks import Corner, build_test_track
from solvers.vehicle import GRAVITY_MPS2

# The wheel power balance closes to the RK4 error of the quadratures (relative).
BALANCE_RTOL = 1e-6


def _plant(vehicle: Vehicle, speed_mps: float, torque_nm: float, steer_rad: float = 0.0) -> HighFidelityPlant:
    p = PlantParams.from_vehicle(vehicle)
    return HighFidelityPlant(p, vehicle, np.array([0.0, 0.0, speed_mps, 0.0, 0.0, steer_rad, torque_nm]))


def test_straight_line_acceleration_by_hand(sports_ev: Vehicle) -> None:
    for torque in (300.0, -300.0):  # driving (G eta T / r) and regenerating (G T / (eta r))
        pl = _plant(sports_ev, 15.0, torque)
        p = pl.params
        pl.drive(np.zeros(2), 0.0, 5.0)  # the load-transfer lag settles
        z = pl.state
        eta = p.driveline_efficiency if torque > 0 else 1 / p.driveline_efficiency
        v = z[2]
        resist = (p.rolling_coefficient * p.mass_kg * GRAVITY_MPS2 + p.drag_linear_n_per_mps * v
                  + p.drag_quadratic_n_per_mps2 * v**2)
        hand = (p.gear_ratio * eta * torque / p.wheel_radius_m - resist) / p.mass_kg
        ax, ay = pl.accelerations(z[None, :], np.zeros(1))
        assert ax[0] == pytest.approx(hand, rel=1e-3)
        assert abs(ay[0]) < 1e-9 and abs(z[3]) < 1e-9  # straight: no lateral motion
        # Longitudinal load transfer m a_x h / L shifts load to the rear when accelerating.
        assert z[9] == pytest.approx(hand, rel=2e-2)
        # Over 20 m more the speed follows v dv/ds = a_x (a_x nearly constant): v^2 - v0^2 = 2 a_x s.
        v0 = v
        pl.drive(np.zeros(2), 0.0, 20.0)
        assert pl.state[2] ** 2 - v0**2 == pytest.approx(2 * hand * 20.0, rel=2e-2)


def test_steady_cornering_by_hand_and_saturation(sports_ev: Vehicle) -> None:
    p = PlantParams.from_vehicle(sports_ev)
    length = p.cg_to_front_m + p.cg_to_rear_m

    def steady(speed: float, steer: float) -> tuple[float, float, float]:
        pl = _plant(sports_ev, speed, 0.0, steer)
        for _ in range(40):  # hold the speed with the torque the drag needs, 40 x 1 m
            z = pl.state
            need = (p.rolling_coefficient * p.mass_kg * GRAVITY_MPS2 + p.drag_quadratic_n_per_mps2 * z[2] ** 2
                    + p.drag_linear_n_per_mps * z[2]) * p.wheel_radius_m / (p.gear_ratio * p.driveline_efficiency)
            pl._z[6] = pl._z[8] = need + p.mass_kg * (speed - z[2]) * 2.0 * p.wheel_radius_m / p.gear_ratio
            pl.drive(np.zeros(2), steer * 0.98 / length, 1.0)
        z = pl.state
        _, ay = pl.accelerations(z[None, :], np.array([steer * 0.98 / length]))
        return z[2], z[4], float(ay[0])

    # Low lateral acceleration (about 0.35 m/s^2): the linear range, where the cornering stiffness is
    # proportional to the axle load (B C D = 19 per rad on both axles) and the car is neutral:
    # r = v delta / L.
    v, r, ay = steady(10.0, 0.01)
    assert r == pytest.approx(v * 0.01 / length, rel=0.03)
    assert ay == pytest.approx(v * r, rel=0.02)  # steady: a_y = v_x r (v_y constant)
    # Beyond the friction limit (a_y = 11.3 m/s^2 in the linear model) the tyres saturate: the yaw
    # rate falls well short of the linear value and a_y stays below mu g (mu = 1 at the nominal load,
    # less on the loaded outer wheels).
    v, r, ay = steady(15.0, 0.14)
    linear = v * 0.14 / length
    assert r < 0.9 * linear
    assert ay < 9.81


def test_high_fidelity_closed_loop_energy_balance(sports_ev: Vehicle) -> None:
    track = build_test_track((Corner(40.0, math.radians(90), True),), straight_m=40.0)
    problem = PlanningProblem(sports_ev, track.route, Preferences(max_accel_mps2=3.0, max_decel_mps2=3.0))
    plan = mpc.plan(problem, {"mode": "path_following"})
    assert plan.status is Status.FEASIBLE, plan.message
    x = plan.solver.extras
    assert x["plant"] == "high_fidelity" and x["failed_steps"] == 0
    by_source = x["energy_by_source_j"]
    assert set(by_source) == {"inertial", "longitudinal_slip", "lateral_slip", "rolling", "drag"}
    assert all(by_source[k] > 0 for k in ("longitudinal_slip", "lateral_slip", "rolling", "drag"))
    assert sum(by_source.values()) == pytest.approx(x["mechanical_energy_j"], rel=BALANCE_RTOL)
    assert x["motor_mechanical_energy_j"] - x["driveline_loss_j"] == pytest.approx(x["mechanical_energy_j"],
                                                                                  rel=1e-12)
    assert x["driveline_loss_j"] > 0 and x["electric_loss_j"] > 0
    total = x["motor_mechanical_energy_j"] + x["electric_loss_j"] + x["auxiliary_energy_j"]
    assert x["plant_battery_energy_j"] == pytest.approx(total, rel=1e-12)
    # The electric loss is the vehicle's own loss model: at rest on the envelope it is >= 0, and the
    # cumulative curve on the nodes ends at the total.
    assert x["electric_loss_cumulative_j"][-1] == pytest.approx(x["electric_loss_j"], rel=1e-9)
    assert 0 < x["max_tyre_friction_use"] < 1
    assert len(HF_QUADRATURES) == 8
