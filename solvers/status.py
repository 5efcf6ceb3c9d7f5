"""Planner outcome codes and their messages, from one table (as scipy.optimize does)."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["STATUS_MESSAGES", "Status"]


class Status(StrEnum):
    """What a planner run ended with. ``optimal`` and ``feasible`` are successes."""

    OPTIMAL = "optimal"
    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"
    CANCELLED = "cancelled"
    NUMERICAL_ERROR = "numerical_error"

    @property
    def success(self) -> bool:
        """True for the statuses that carry a usable plan."""
        return self in (Status.OPTIMAL, Status.FEASIBLE)

    @property
    def message(self) -> str:
        """The standard message for this status."""
        return STATUS_MESSAGES[self]


STATUS_MESSAGES: dict[Status, str] = {
    Status.OPTIMAL: "Optimal on the planner's grid or model; the profile satisfies every constraint.",
    Status.FEASIBLE: "A profile satisfying every constraint was found; optimality is not proven.",
    Status.INFEASIBLE: "No profile satisfies the constraints.",
    Status.ITERATION_LIMIT: "The iteration limit was reached before convergence.",
    Status.TIME_LIMIT: "The time limit was reached before convergence.",
    Status.CANCELLED: "The run was cancelled.",
    Status.NUMERICAL_ERROR: "The numerical backend failed (NaN or a solver error).",
}
