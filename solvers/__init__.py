"""ecoplan's numerics: vehicle and route models, the evaluation model, baselines and planners.

Pure Python and NumPy/SciPy; never imports the web service (``app``).
"""

from solvers.baselines import baseline, cycle_baseline, heuristic_baseline, heuristic_profile
from solvers.cycles import DEFAULT_SPEED_LIMIT_STEPS_MPS, DriveCycle, cycle_names, load_cycle, route_from_cycle
from solvers.errors import (
    EcoplanError,
    InfeasibleRouteError,
    PlannerError,
    ProblemError,
    TraceMissError,
    UnknownPlannerError,
)
from solvers.evaluate import Evaluation, Summary, Violation, evaluate, evaluate_trace, interval_response
from solvers.plan import Plan, SolverStats
from solvers.planners import available_planners, get_planner, plan
from solvers.powertrain import ConventionalPowertrain, Engine, Fuel, FuelMap, FullLoadCurve, Retarder, Transmission
from solvers.problem import PlanningProblem, Preferences
from solvers.route import Route, RouteGrid, Segment, Stop, SubTrip
from solvers.signals import Signal
from solvers.status import Status
from solvers.vehicle import (
    Battery,
    Chassis,
    Driveline,
    ElectricPowertrain,
    MapLoss,
    Motor,
    PolynomialLoss,
    QuadraticLoss,
    RoadLoad,
    Vehicle,
)
from solvers.vehicle_spec import list_presets, load_preset, preset_spec, vehicle_from_spec, vehicle_to_spec

__all__ = [
    "DEFAULT_SPEED_LIMIT_STEPS_MPS",
    "Battery",
    "Chassis",
    "ConventionalPowertrain",
    "DriveCycle",
    "Driveline",
    "EcoplanError",
    "ElectricPowertrain",
    "Engine",
    "Evaluation",
    "Fuel",
    "FuelMap",
    "FullLoadCurve",
    "InfeasibleRouteError",
    "MapLoss",
    "Motor",
    "Plan",
    "PlannerError",
    "PlanningProblem",
    "PolynomialLoss",
    "Preferences",
    "ProblemError",
    "QuadraticLoss",
    "Retarder",
    "RoadLoad",
    "Route",
    "RouteGrid",
    "Segment",
    "Signal",
    "SolverStats",
    "Status",
    "Stop",
    "SubTrip",
    "Summary",
    "TraceMissError",
    "Transmission",
    "UnknownPlannerError",
    "Vehicle",
    "Violation",
    "available_planners",
    "baseline",
    "cycle_baseline",
    "cycle_names",
    "evaluate",
    "evaluate_trace",
    "get_planner",
    "heuristic_baseline",
    "heuristic_profile",
    "interval_response",
    "list_presets",
    "load_cycle",
    "load_preset",
    "plan",
    "preset_spec",
    "route_from_cycle",
    "vehicle_from_spec",
    "vehicle_to_spec",
]
