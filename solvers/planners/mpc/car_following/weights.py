"""The weights of the car-following step problem, scaled to the vehicle's energy.

The step cost adds the source energy (J) to the pull to the target speed, the change of
acceleration and the TIV/TTC slack. The source energy grows with the vehicle: reaching a speed
``v`` costs about ``p2 m_eff v^2 / 2`` of it (``p2``: source watts per wheel watt of the eq. (37)
or (40) fit, ``m_eff``: effective mass). Fixed weights that suit a 1.6 t car are 57x too weak for
a 40 t diesel truck: with 200 J per (m/s)^2 per s, standing still (idling) was cheaper than
leaving, and the truck never moved from rest behind a lead that drove off (docs/mpc.md). So the
defaults are per unit of the energy scale ``E = p2 m_eff`` (kg, i.e. J per (m/s)^2), chosen so the
compact EV (``E`` = 1629 kg) keeps about its former weights (200, 50, 1e6).
"""

from __future__ import annotations

from dataclasses import dataclass

from solvers.planners.mpc.car_following.options import CarFollowingOptions
from solvers.planners.mpc.fit import VehicleFit

__all__ = ["JERK_PER_ENERGY_S3", "SLACK_PER_ENERGY_PER_M2", "TARGET_PER_ENERGY_PER_S", "StepWeights", "energy_scale_kg",
           "step_weights"]

TARGET_PER_ENERGY_PER_S = 0.12
"""Default pull to the target speed per unit of ``E`` (1/s): ``0.12 E`` J per (m/s)^2 per s."""
JERK_PER_ENERGY_S3 = 0.03
"""Default change-of-acceleration weight per unit of ``E`` (s^3): ``0.03 E`` J s per (m/s^2)^2."""
SLACK_PER_ENERGY_PER_M2 = 600.0
"""TIV/TTC (and minimum-gap) shortfall weight per unit of ``E`` (s^2/m^2 ... J per m and per m^2
over kg): far above any energy at stake (the compact EV's 1e6 J per m^2, a 40 t truck's 5.6e7)."""


@dataclass(frozen=True, slots=True)
class StepWeights:
    """The step cost's weights: the pull to the target (J per (m/s)^2 per s), the change of
    acceleration (J s per (m/s^2)^2), the slack (J per m and per m^2)."""

    target: float
    jerk: float
    slack: float


def energy_scale_kg(fit: VehicleFit, m_eff_kg: float) -> float:
    """``E = p2 m_eff`` (kg = J per (m/s)^2): the source energy per unit of ``v^2 / 2`` gained,
    at least ``m_eff`` (a fit with ``p2 = 0`` would leave no scale)."""
    return max(fit.power.p2, 1.0) * m_eff_kg


def step_weights(opts: CarFollowingOptions, fit: VehicleFit, m_eff_kg: float) -> StepWeights:
    """The options' weights, or the defaults scaled by :func:`energy_scale_kg` where they are null."""
    e = energy_scale_kg(fit, m_eff_kg)
    target = TARGET_PER_ENERGY_PER_S * e if opts.target_weight is None else opts.target_weight
    jerk = JERK_PER_ENERGY_S3 * e if opts.jerk_weight is None else opts.jerk_weight
    return StepWeights(target, jerk, SLACK_PER_ENERGY_PER_M2 * e)
