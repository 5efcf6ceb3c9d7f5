"""What a path-following run reports beyond the evaluation: the path-following profile on the control
nodes, the bicycle model's energy by dissipation source, the track margin (SI units)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.planners.mpc.path_following.bicycle import BicycleParams, kinetic_energy_j, power_terms
from solvers.planners.mpc.path_following.controller import PathFollowingRun
from solvers.planners.mpc.path_following.plant import HighFidelityPlant
from solvers.route import Route
from solvers.vehicle import Vehicle

__all__ = ["edge_margin_m", "energy_extras", "profile_extras"]

FloatArray = npt.NDArray[np.float64]


def _q(run: PathFollowingRun, name: str) -> FloatArray:
    return np.asarray(run.quad[:, list(run.quadratures).index(name)], dtype=float)


def edge_margin_m(run: PathFollowingRun, route: Route, vehicle_half_width_m: float) -> FloatArray:
    """Per node: the room (m) between the vehicle's side and the road's edge (inf without a width)."""
    hw = route.half_width_m[route.segment_at(run.s_m)]
    return np.asarray(np.where(np.isnan(hw), np.inf, hw - np.abs(run.states[:, 0]) - vehicle_half_width_m))


def profile_extras(run: PathFollowingRun, params: BicycleParams, route: Route, margin_m: FloatArray) -> dict[str, Any]:
    """The path-following quantities on the control nodes (the evaluation's nodes)."""
    states, inputs = run.states, run.inputs
    kappa_nodes = route.curvature_1pm[route.segment_at(run.s_m)]
    if isinstance(run.plant, HighFidelityPlant):
        _, a_y = run.plant.accelerations(run.plant_states, kappa_nodes)
    else:
        a_y = np.array([float(power_terms(params, states[i], float(kappa_nodes[i])).accel_y)
                        for i in range(run.s_m.size)])
    time_s = _q(run, "time_s")
    return {
        "s_m": run.s_m.tolist(),
        "lateral_offset_m": states[:, 0].tolist(),
        "heading_error_rad": states[:, 1].tolist(),
        "longitudinal_speed_mps": states[:, 2].tolist(),
        "lateral_speed_mps": states[:, 3].tolist(),
        "yaw_rate_radps": states[:, 4].tolist(),
        "steering_rad": states[:, 5].tolist(),
        "model_torque_nm": states[:, 6].tolist(),
        "lateral_accel_mps2": a_y.tolist(),
        # Inputs hold over each interval; on nodes, node k carries interval k (the last repeats).
        "steering_rate_radps": np.concatenate([inputs[:, 0], inputs[-1:, 0]]).tolist(),
        "torque_rate_nmps": np.concatenate([inputs[:, 1], inputs[-1:, 1]]).tolist(),
        "model_time_s": time_s.tolist(),
        "mad_lateral_offset_m": float(np.mean(np.abs(states[:, 0]))),
        "max_abs_lateral_offset_m": float(np.max(np.abs(states[:, 0]))),
        "min_edge_margin_m": float(np.min(margin_m)),
        "max_abs_lateral_accel_mps2": float(np.max(np.abs(a_y))),
        "mean_speed_mps": float((run.s_m[-1] - run.s_m[0]) / time_s[-1]),
    }


def energy_extras(run: PathFollowingRun, params: BicycleParams, vehicle: Vehicle) -> dict[str, Any]:
    """The plant's energy (J): by dissipation source (they add up to the mechanical energy at the
    wheels), electric losses, auxiliaries and the battery energy.

    ``model`` plant: the bicycle model's terms; ``model_battery_energy_j`` = ``plant_battery_energy_j``.
    ``high_fidelity`` plant: the wheels' torques and speeds; the driveline loss between motors and
    wheels, and the electric loss of the vehicle's own motor loss model at each motor's speed and
    torque over the plant's sub-steps (:meth:`.plant.HighFidelityPlant.electric_loss_j`)."""
    sources = ("longitudinal_slip", "lateral_slip", "rolling", "drag")
    by_source = {"inertial": kinetic_energy_j(params, run.states[-1]) - kinetic_energy_j(params, run.states[0]),
                 **{name: float(_q(run, f"{name}_j")[-1]) for name in sources}}
    mechanical = float(_q(run, "mechanical_j")[-1])
    time_s = _q(run, "time_s")
    aux = vehicle.electric("path following")[1].auxiliary_power_w * float(time_s[-1])
    out: dict[str, Any] = {
        "energy_by_source_j": by_source,
        "energy_by_source_cumulative_j": {name: _q(run, f"{name}_j").tolist() for name in sources},
        "mechanical_energy_j": mechanical,
        "auxiliary_energy_j": aux,
    }
    if isinstance(run.plant, HighFidelityPlant):
        t_sub, loss_cum = run.plant.electric_loss_j()
        loss = float(loss_cum[-1]) if loss_cum.size else 0.0
        motor = float(_q(run, "motor_mechanical_j")[-1])
        out.update({
            "plant": "high_fidelity",
            "electric_loss_j": loss,
            "electric_loss_cumulative_j": np.interp(time_s, t_sub, loss_cum).tolist() if t_sub.size else [],
            "driveline_loss_j": float(_q(run, "driveline_j")[-1]),
            "motor_mechanical_energy_j": motor,
            "plant_battery_energy_j": motor + loss + aux,
            "max_tyre_friction_use": run.plant.max_friction_use,
        })
    else:
        loss = float(_q(run, "electric_loss_j")[-1])
        out.update({"plant": "model", "electric_loss_j": loss, "model_battery_energy_j": mechanical + loss + aux,
                    "plant_battery_energy_j": mechanical + loss + aux})
    return out
