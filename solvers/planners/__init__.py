"""The planner registry: one front door, dispatch by name (as ``scipy.optimize.minimize``).

Each planner is a module in this package exposing ``NAME``, an options dataclass and
``plan(problem, options=None, *, progress=None, cancel=None) -> Plan``. A planner is available
once its module ``solvers/planners/<name>.py`` exists; an unknown name is an
:class:`UnknownPlannerError` listing the available ones.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Mapping
from typing import Any, cast

from solvers.errors import UnknownPlannerError
from solvers.plan import CancelCheck, Plan, Planner, ProgressCallback
from solvers.problem import PlanningProblem

__all__ = ["KNOWN_PLANNERS", "available_planners", "get_planner", "plan"]

# Every planner family of the product; only those with a module below are available.
KNOWN_PLANNERS = ("analytical", "dp", "mpc")
# A family built from mode modules is available once one of its modes is.
_MODE_MODULES = {"mpc": ("mpc_long_horizon", "mpc_car_following", "mpc_path_following")}


def _built(module: str) -> bool:
    return importlib.util.find_spec(f"solvers.planners.{module}") is not None


_MODULES: dict[str, str] = {
    name: f"solvers.planners.{name}"
    for name in KNOWN_PLANNERS
    if _built(name) and (name not in _MODE_MODULES or any(_built(m) for m in _MODE_MODULES[name]))
}


def available_planners() -> list[str]:
    """Names of the planners that are built."""
    return sorted(_MODULES)


def get_planner(name: str) -> Planner:
    """The planner module registered under ``name``."""
    if name not in _MODULES:
        known = available_planners()
        if name in KNOWN_PLANNERS:
            msg = f"planner {name!r} is not built yet; available: {known or 'none'}"
        else:
            msg = f"unknown planner {name!r}; available: {known or 'none'}"
        raise UnknownPlannerError(msg, valid=known, loc=("planner",))
    return cast(Planner, importlib.import_module(_MODULES[name]))


def plan(
    problem: PlanningProblem,
    planner: str,
    options: Mapping[str, Any] | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan ``problem`` with the planner named ``planner``."""
    return get_planner(planner).plan(problem, options, progress=progress, cancel=cancel)
