"""``solvers`` stands alone: importing it loads no web module, and its public names are pinned."""

from __future__ import annotations

import json
import subprocess
import sys

import solvers

WEB_MODULES = ("app", "fastapi", "pydantic", "pydantic_settings", "sqlalchemy", "starlette", "uvicorn", "alembic",
               "distributed", "httpx")

PUBLIC = [
    "DEFAULT_SPEED_LIMIT_STEPS_MPS", "Battery", "Chassis", "DriveCycle", "Driveline", "EcoplanError",
    "ElectricPowertrain", "Evaluation", "InfeasibleRouteError", "MapLoss", "Motor", "Plan", "PlannerError",
    "PlanningProblem", "PolynomialLoss", "Preferences", "ProblemError", "QuadraticLoss", "RoadLoad", "Route",
    "RouteGrid", "Segment", "Signal", "SolverStats", "Status", "Stop", "SubTrip", "Summary", "TraceMissError",
    "UnknownPlannerError", "Vehicle", "Violation", "available_planners", "baseline", "cycle_baseline", "cycle_names",
    "evaluate", "evaluate_trace", "get_planner", "heuristic_baseline", "heuristic_profile", "interval_response",
    "list_presets", "load_cycle", "load_preset", "plan", "preset_spec", "route_from_cycle", "vehicle_from_spec",
    "vehicle_to_spec",
    # The conventional powertrain (issue 15).
    "ConventionalPowertrain", "Engine", "Fuel", "FuelMap", "FullLoadCurve", "Retarder", "Transmission",
]


def test_solvers_imports_without_web_modules() -> None:
    code = (
        "import json, sys\n"
        "import solvers, solvers.planners\n"
        "for name in solvers.available_planners():\n"
        "    solvers.get_planner(name)\n"
        f"web = {WEB_MODULES!r}\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in web)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_public_names_are_pinned() -> None:
    assert sorted(solvers.__all__) == sorted(PUBLIC)
    for name in PUBLIC:
        assert hasattr(solvers, name), name
