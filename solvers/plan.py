"""The one result type every planner returns, and the protocol planners implement.

In the spirit of ``scipy.optimize.OptimizeResult``: ``status`` (an enum), ``success`` and
``message`` derived from it, the profile as the evaluation model scored it, and solver statistics
with planner-specific extras. Expected outcomes are statuses; exceptions are for invalid problems
(:class:`~solvers.errors.ProblemError`) and backend failures (:class:`~solvers.errors.PlannerError`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from solvers.evaluate import Evaluation
from solvers.problem import PlanningProblem
from solvers.status import Status

__all__ = ["CancelCheck", "Plan", "Planner", "ProgressCallback", "SolverStats"]

ProgressCallback = Callable[[float], None]
"""Called with the fraction of the work done, 0..1."""
CancelCheck = Callable[[], bool]
"""Polled by planners between stages; True asks the planner to stop with status ``cancelled``."""


@dataclass(frozen=True, slots=True)
class SolverStats:
    """``name`` of the method, wall time (ms), iterations, and planner-specific ``extras``
    (the names api.md fixes: ``grid``, ``fit_rmse_kw``, ``updates``, ...)."""

    name: str
    solve_time_ms: float
    iterations: int = 0
    extras: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True, eq=False)
class Plan:
    """What a planner returns. ``evaluation`` is None only when no profile was produced."""

    planner: str
    status: Status
    evaluation: Evaluation | None
    solver: SolverStats
    baseline: Evaluation | None = None
    warnings: tuple[str, ...] = ()
    detail: str = ""

    @property
    def success(self) -> bool:
        return self.status.success

    @property
    def message(self) -> str:
        return f"{self.status.message} {self.detail}".strip()


class Planner(Protocol):
    """A planner module: ``plan(problem, options)`` and its options class."""

    name: str

    def plan(
        self,
        problem: PlanningProblem,
        options: Mapping[str, Any] | None = None,
        *,
        progress: ProgressCallback | None = None,
        cancel: CancelCheck | None = None,
    ) -> Plan: ...
