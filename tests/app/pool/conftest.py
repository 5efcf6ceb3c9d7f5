"""Fixtures of the pool's tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.pool import tasks
from solvers.planners import REGISTRY


@pytest.fixture()
def registry() -> Iterator[None]:
    """The planner registry (and the pool's record of loaded modules) restored after the test: a
    test that registers a deployment's planner must not leak it into the tests after it."""
    saved, seen, failed = dict(REGISTRY), dict(tasks._REGISTERED), dict(tasks._FAILED)
    yield
    REGISTRY.clear()
    REGISTRY.update(saved)
    tasks._REGISTERED.clear()
    tasks._REGISTERED.update(seen)
    tasks._FAILED.clear()
    tasks._FAILED.update(failed)
