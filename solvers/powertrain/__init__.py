"""Powertrains other than the single-gear electric drive of :mod:`solvers.vehicle`.

- :mod:`~solvers.powertrain.fuel_map`: an engine's fuel map (scattered points, Delaunay-linear).
- :mod:`~solvers.powertrain.engine`: the engine (curves, fuel map, fuel, auxiliaries).
- :mod:`~solvers.powertrain.conventional`: engine + gearbox + retarder, and the optimal-gear rule.
- :mod:`~solvers.powertrain.gear_map`: the optimal-gear fuel rate tabulated on (speed, force).
- :mod:`~solvers.powertrain.gear_envelope`: the optimal-gear fuel rate at one speed, exactly, as a
  piecewise-linear function of wheel force.
"""

from solvers.powertrain.conventional import ConventionalPowertrain, Retarder, Transmission
from solvers.powertrain.engine import Engine, Fuel, FullLoadCurve
from solvers.powertrain.fuel_map import FuelMap

__all__ = ["ConventionalPowertrain", "Engine", "Fuel", "FuelMap", "FullLoadCurve", "Retarder", "Transmission"]
