"""Fixtures of the service tests: an app per settings (temporary SQLite, two workers), small requests."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from tests.app.faults import PG_URL

ROOT = Path(__file__).resolve().parents[2]
PROBE = "probe=tests.app.probe_planner"

SMALL_ROUTE: dict[str, Any] = {
    "segments": [{"length_m": 800, "speed_limit_kmh": 50}, {"length_m": 1000, "speed_limit_kmh": 70, "grade_pct": 2}],
    "stops": [{"s_m": 1200, "dwell_s": 20}],
}


def probe_request(**options: Any) -> dict[str, Any]:
    """A plan request for the probe planner on the small route."""
    return {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "probe", "options": options,
            "output_step_m": 50}


def settings_for(tmp: Path, **overrides: Any) -> Settings:
    # freeze_heap off: the app runs inside pytest's process, which must keep collecting its garbage.
    values: dict[str, Any] = {"data_dir": tmp, "workers": 2, "planner_modules": PROBE, "log_level": "warning",
                              "freeze_heap": False}
    values.update(overrides)
    return Settings(**values)


@pytest.fixture()
def make_client(tmp_path: Path) -> Iterator[Callable[..., TestClient]]:
    """``make_client(**settings)``: a TestClient around a fresh app (lifespan run); closed at the end."""
    opened: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        client = TestClient(create_app(settings_for(tmp_path, **overrides)))
        client.__enter__()
        opened.append(client)
        return client

    yield make
    for c in reversed(opened):
        c.__exit__(None, None, None)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One app for a test module's read-mostly tests."""
    with TestClient(create_app(settings_for(tmp_path_factory.mktemp("app")))) as c:
        yield c


@pytest.fixture()
def pg_schema() -> Iterator[str]:
    """A PostgreSQL schema name of this test's own (the service creates it), dropped after."""
    name = f"ecoplan_test_{uuid.uuid4().hex[:12]}"
    yield name
    with psycopg.connect(PG_URL, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{name}" CASCADE')


def wait_for(client: Any, job_id: str, statuses: tuple[str, ...] = ("succeeded", "failed", "cancelled"),
             timeout_s: float = 60.0, headers: dict[str, str] | None = None) -> dict[str, Any]:
    """Poll ``GET /v1/jobs/{id}`` until its status is one of ``statuses``."""
    deadline = time.monotonic() + timeout_s
    while True:
        body: dict[str, Any] = client.get(f"/v1/jobs/{job_id}", headers=headers or {}).json()
        if body.get("status") in statuses:
            return body
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {body.get('status')} after {timeout_s} s")
        time.sleep(0.05)
