"""Planner ``mpc``: model predictive control, one subpackage per mode, chosen by ``options.mode``.

Modes: ``long_horizon`` (Hamednia et al., the default), ``car_following`` (Dehkordi et al.),
``path_following`` (Rocha et al.). The option ``mode`` is described by :class:`MpcOptions`; the
remaining options go to the mode's own options class (:data:`MODES`). Shared by the modes:
:mod:`.closed_loop` (the loop they specialise: step, plant, step log, statistics, plan tail),
:mod:`.fit` (the eq. (40) power fit and force limits), :mod:`.fuel_fit` (an engine's: eq. (37), (39)),
:mod:`.qp` (fixed-pattern sparse QPs) and
:mod:`.reach` (what the comfort limits let the vehicle reach). :func:`warm_up` runs each mode
package's own ``warm_up()`` where it has one (``long_horizon.warm``, ``car_following.warm``,
``path_following.warm``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from solvers.errors import ProblemError
from solvers.plan import CancelCheck, Plan, PlannerFamily, ProgressCallback, WorkEstimate
from solvers.planners.mpc import car_following, long_horizon, path_following
from solvers.planners.mpc.car_following import CarFollowingOptions
from solvers.planners.mpc.long_horizon import LongHorizonOptions
from solvers.planners.mpc.path_following import PathFollowingOptions
from solvers.planners.options import option, parse_options
from solvers.problem import PlanningProblem
from solvers.signals import refuse_signals

__all__ = [
    "DEFAULT_MODE",
    "ENGINE_MODES",
    "MODES",
    "NAME",
    "PLANNER",
    "SIGNAL_MODES",
    "CarFollowingOptions",
    "LongHorizonOptions",
    "MpcOptions",
    "PathFollowingOptions",
    "estimate",
    "plan",
    "warm_up",
]

NAME = "mpc"
DEFAULT_MODE = "long_horizon"
MODES: dict[str, type] = {
    "long_horizon": LongHorizonOptions,
    "car_following": CarFollowingOptions,
    "path_following": PathFollowingOptions,
}
_MODULES: dict[str, Any] = {"long_horizon": long_horizon, "car_following": car_following,
                            "path_following": path_following}


@dataclass(frozen=True, slots=True)
class MpcOptions:
    """The ``mpc`` planner's own option: which mode plans (the rest are the mode's options)."""

    mode: str = option(DEFAULT_MODE, "long_horizon: eco-driving over the whole route (Hamednia et al.); "
                                     "car_following: behind a lead vehicle (Dehkordi et al.); path_following: "
                                     "on a bicycle model along a centre line (Rocha et al.).",
                       choices=tuple(MODES))


def _split(options: Mapping[str, Any] | object | None) -> tuple[str, Mapping[str, Any] | object]:
    """The mode and the mode's own options (a mapping without ``mode``, or a mode options instance)."""
    for mode, cls in MODES.items():
        if isinstance(options, cls):
            return mode, options
    if options is not None and not isinstance(options, Mapping):
        raise ProblemError(f"must be an object of options; got {type(options).__name__}", ("options",))
    rest = dict(options or {})
    chosen = parse_options(MpcOptions, {"mode": rest.pop("mode")} if "mode" in rest else {})
    return chosen.mode, rest


ENGINE_MODES = frozenset({"long_horizon", "car_following"})
"""Modes that plan a conventional (engine) vehicle, with the fuel model of :mod:`.fuel_fit`."""


def _check_powertrain(problem: PlanningProblem, mode: str) -> None:
    """A :class:`ProblemError` (422) at ``vehicle.powertrain`` for an engine in a mode fitted to a battery only."""
    if mode not in ENGINE_MODES:
        problem.vehicle.electric(f"planner 'mpc' (mode {mode!r})")


SIGNAL_MODES = frozenset({"long_horizon", "car_following"})
"""Modes that plan through traffic signals (``route.signals``); the others refuse them with a 422."""


def _check_signals(problem: PlanningProblem, mode: str, rest: Mapping[str, Any] | object) -> None:
    """A :class:`ProblemError` (422) at ``route.signals`` for a mode that does not plan them, and at
    ``options.short_term_solver`` for car following's step DP (its lattice has no position bounds)."""
    if not problem.route.signals:
        return
    if mode not in SIGNAL_MODES:
        refuse_signals(problem.route.signals, f"mpc ({mode})")
    solver = rest.get("short_term_solver") if isinstance(rest, Mapping) else getattr(rest, "short_term_solver", None)
    if mode == "car_following" and solver == "dp":
        raise ProblemError("car following through traffic signals needs the QP step solver ('qp'); the step DP "
                           "has no per-step position bounds", ("options", "short_term_solver"))


def plan(
    problem: PlanningProblem,
    options: Mapping[str, Any] | None = None,
    *,
    progress: ProgressCallback | None = None,
    cancel: CancelCheck | None = None,
) -> Plan:
    """Plan with the MPC mode named in ``options["mode"]`` (default ``long_horizon``); an unknown
    mode is a :class:`ProblemError` at ``options.mode`` listing the modes."""
    mode, rest = _split(options)
    _check_powertrain(problem, mode)  # a 422 for an engine in an electric-only mode, before any work
    _check_signals(problem, mode, rest)
    result: Plan = _MODULES[mode].plan(problem, rest, progress=progress, cancel=cancel)
    return result


def warm_up(modes: tuple[str, ...] = tuple(MODES)) -> None:
    """Each mode's ``warm_up()`` (a tiny plan that loads its compiled kernels and solver
    workspaces), for the modes whose package defines one: the per-mode hook of
    :attr:`~solvers.plan.PlannerFamily.warm_up` (a mode without it is skipped)."""
    for mode in modes:
        hook = getattr(_MODULES[mode], "warm_up", None)
        if hook is not None:
            hook()


def estimate(problem: PlanningProblem, options: Mapping[str, Any] | None = None) -> WorkEstimate:
    """What the plan would cost (:class:`~solvers.plan.WorkEstimate`), by the mode's own estimate;
    validates the options as :func:`plan` does."""
    mode, rest = _split(options)
    _check_powertrain(problem, mode)
    _check_signals(problem, mode, rest)
    result: WorkEstimate = _MODULES[mode].estimate(problem, rest)
    return result


PLANNER = PlannerFamily(name=NAME, options=MpcOptions, plan=plan, estimate=estimate, modes=MODES, warm_up=warm_up)
