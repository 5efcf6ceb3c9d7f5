"""Planner ``mpc``: model predictive control, one module per mode, chosen by ``options.mode``.

Modes: ``long_horizon`` (Hamednia et al.), ``car_following`` (Dehkordi et al.), ``path_following``
(Rocha et al.), in ``mpc_<mode>.py``. The remaining options go to the mode's own options class.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Mapping
from typing import Any

from solvers.errors import ProblemError, UnknownPlannerError
from solvers.plan import CancelCheck, Plan, ProgressCallback
from solvers.problem import PlanningProblem

NAME = "mpc"
MODES = ("long_horizon", "car_following", "path_following")
DEFAULT_MODE = "long_horizon"

__all__ = ["DEFAULT_MODE", "MODES", "NAME", "available_modes", "plan"]


def available_modes() -> list[str]:
    """The modes whose module is built."""
    return [m for m in MODES if importlib.util.find_spec(f"solvers.planners.mpc_{m}") is not None]


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan with the MPC mode named in ``options["mode"]`` (default ``long_horizon``)."""
    opts = dict(options or {})
    mode = opts.pop("mode", DEFAULT_MODE)
    if mode not in MODES:
        raise ProblemError(f"must be one of {list(MODES)}; got {mode!r}", ("options", "mode"))
    if mode not in available_modes():
        raise UnknownPlannerError(
            f"mpc mode {mode!r} is not built yet; available: {available_modes() or 'none'}",
            valid=available_modes(),
            loc=("options", "mode"),
        )
    module = importlib.import_module(f"solvers.planners.mpc_{mode}")
    result: Plan = module.plan(problem, opts, progress=progress, cancel=cancel)
    return result
