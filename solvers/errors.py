"""The one error tree of ecoplan's numerics.

::

    EcoplanError                 base of everything raised on purpose
    ├── ProblemError             the input is invalid: names the field (loc) and the numbers
    │   ├── InfeasibleRouteError the input is valid but no profile can satisfy it (where, what, limit)
    │   └── TraceMissError       a recorded trace asks more than the powertrain gives (policy "raise")
    ├── UnknownPlannerError      a planner or option name that does not exist (lists valid ones)
    └── PlannerError             a numerical backend failed (translated at the planner's boundary)

Expected planner outcomes (iteration limit, cancelled) are statuses in ``solvers.status``, not
exceptions. ``app/problems.py`` maps each class to an RFC 9457 problem, once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = [
    "EcoplanError",
    "InfeasibleRouteError",
    "PlannerError",
    "ProblemError",
    "TraceMissError",
    "UnknownPlannerError",
]

Loc = tuple[str | int, ...]


class EcoplanError(Exception):
    """Base class of every error ecoplan raises on purpose."""


class ProblemError(EcoplanError, ValueError):
    """Invalid input. ``errors`` lists ``(loc, msg)`` pairs; ``loc`` is the field path.

    Extra keyword arguments are numbers that explain the failure (kept in ``details``).
    """

    def __init__(
        self,
        msg: str,
        loc: Sequence[str | int] = (),
        *,
        errors: Sequence[tuple[Loc, str]] | None = None,
        **details: Any,
    ) -> None:
        super().__init__(msg)
        self.msg = msg
        self.loc: Loc = tuple(loc)
        self.errors: list[tuple[Loc, str]] = list(errors) if errors else [(self.loc, msg)]
        self.details: dict[str, Any] = details

    def prefixed(self, *prefix: str | int) -> ProblemError:
        """The same error with ``prefix`` put in front of every location."""
        err = type(self).__new__(type(self))
        err.__dict__.update(self.__dict__)
        err.args = self.args
        err.loc = (*prefix, *self.loc)
        err.errors = [((*prefix, *loc), m) for loc, m in self.errors]
        return err

    def __str__(self) -> str:
        if len(self.errors) == 1:
            loc, m = self.errors[0]
            return f"{'.'.join(map(str, loc))}: {m}" if loc else m
        return "; ".join(f"{'.'.join(map(str, loc))}: {m}" for loc, m in self.errors)


class InfeasibleRouteError(ProblemError):
    """No profile satisfies the route: ``s_m`` (where), ``constraint`` (what), ``needed``/``limit``."""

    def __init__(
        self,
        msg: str,
        *,
        s_m: float,
        constraint: str,
        needed: float | None = None,
        limit: float | None = None,
        segment_index: int | None = None,
        loc: Sequence[str | int] = ("route",),
        **details: Any,
    ) -> None:
        super().__init__(
            msg,
            loc,
            s_m=s_m,
            constraint=constraint,
            needed=needed,
            limit=limit,
            segment_index=segment_index,
            **details,
        )
        self.s_m = s_m
        self.constraint = constraint
        self.needed = needed
        self.limit = limit
        self.segment_index = segment_index


class TraceMissError(ProblemError):
    """A trace demands torque beyond the motor envelope (raised only under policy ``"raise"``)."""


class UnknownPlannerError(EcoplanError, ValueError):
    """A planner name or planner option that does not exist; the message lists the valid ones."""

    def __init__(self, msg: str, *, valid: Sequence[str], loc: Sequence[str | int] = ()) -> None:
        super().__init__(msg)
        self.valid = list(valid)
        self.loc: Loc = tuple(loc)


class PlannerError(EcoplanError, RuntimeError):
    """A numerical backend failed in a way that is not an expected status."""
