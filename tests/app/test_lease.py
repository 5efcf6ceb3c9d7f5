"""Several servers on one database (SQLite file and the real PostgreSQL): job leases.

Each job runs exactly once while its owner lives (the owner renews its lease), and the jobs of a
server that dies are taken over, each by exactly one of the servers left, once its lease lapses.
How often a job ran is counted by the probe planner itself (``mark``: a line per run in a file),
not by the database that the servers under test write.
"""

from __future__ import annotations

import os
import signal
import time
import uuid
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient

from app.live import live_server
from app.main import create_app
from app.store.jobs import JobStore
from tests.app.conftest import PROBE, probe_request, settings_for, wait_for
from tests.app.faults import PG_URL, pg_reachable

LEASE_S = 1.0


@pytest.fixture(params=["sqlite", "postgres"])
def database(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[dict[str, str]]:
    """Settings naming one shared database: ``{}`` (SQLite in the data dir) or a PostgreSQL schema."""
    if request.param == "sqlite":
        yield {}
        return
    if not pg_reachable():
        pytest.skip(f"no PostgreSQL server at {PG_URL}")
    schema = f"ecoplan_lease_{uuid.uuid4().hex[:12]}"
    yield {"database_url": PG_URL, "database_schema": schema}
    with psycopg.connect(PG_URL, autocommit=True) as conn:
        conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')


def _server(tmp: Path, name: str, database: dict[str, str]) -> TestClient:
    return TestClient(create_app(settings_for(tmp, workers=1, instance_id=name, job_lease_s=LEASE_S, **database)))


def _runs(mark: Path) -> int:
    return len(mark.read_text().splitlines()) if mark.exists() else 0


def _job(c: Any, mark: Path, sleep_s: float) -> str:
    r = c.post("/v1/jobs", json=probe_request(sleep_s=sleep_s, mark=str(mark)))
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def test_two_servers_run_each_job_once(tmp_path: Path, database: dict[str, str]) -> None:
    with ExitStack() as stack:
        a = stack.enter_context(_server(tmp_path, "server-a", database))
        b = stack.enter_context(_server(tmp_path, "server-b", database))
        # One worker each and 4 x 0.3 s of work each: the last jobs wait longer than a lease, so
        # only the owners' renewals keep the other server from taking them.
        marks = [tmp_path / f"run-{i}" for i in range(8)]
        ids = [_job(a if i % 2 else b, m, 0.3) for i, m in enumerate(marks)]
        for job_id in ids:
            assert wait_for(a, job_id, timeout_s=60)["status"] == "succeeded"
        time.sleep(2 * LEASE_S)  # give a wrong take-over the time to happen
        assert [_runs(m) for m in marks] == [1] * len(marks)
        for job_id in ids:  # one database: either server answers for every job
            assert b.get(f"/v1/jobs/{job_id}").json()["attempts"] == 1


def test_jobs_of_a_dead_server_are_taken_over_once(tmp_path: Path, database: dict[str, str]) -> None:
    env = {"ECOPLAN_DATA_DIR": str(tmp_path), "ECOPLAN_WORKERS": "1", "ECOPLAN_PLANNER_MODULES": PROBE,
           "ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_INSTANCE_ID": "server-c", "ECOPLAN_JOB_LEASE_S": str(LEASE_S),
           **{f"ECOPLAN_{k.upper()}": v for k, v in database.items()}}
    with ExitStack() as stack:
        b = stack.enter_context(_server(tmp_path, "server-b", database))
        running_mark, queued_marks = tmp_path / "run-long", [tmp_path / f"run-q{i}" for i in range(3)]
        with live_server(env) as (url, proc), httpx.Client(base_url=url, timeout=30) as c:
            running = _job(c, running_mark, 3.0)
            queued = [_job(c, m, 0.2) for m in queued_marks]
            wait_for(c, running, ("running",), timeout_s=30)
            os.kill(proc.pid, signal.SIGKILL)  # no clean-up: its leases just stop being renewed
            proc.wait(timeout=20)
        assert b.get(f"/v1/jobs/{running}").json()["status"] == "running"  # not taken while the lease holds
        time.sleep(LEASE_S)
        # A third server starting now (its start-up resumption) races server-b (its lease keeper)
        # for the lapsed jobs.
        stack.enter_context(_server(tmp_path, "server-a", database))
        for job_id in [running, *queued]:
            done = wait_for(b, job_id, timeout_s=60)
            assert done["status"] == "succeeded", done
        time.sleep(2 * LEASE_S)
        # Ran once on server-c before it died, then once more on server-a or server-b; the queued
        # ones never started on server-c, so once in all.
        assert _runs(running_mark) == 2
        assert [_runs(m) for m in queued_marks] == [1, 1, 1]
        assert b.get(f"/v1/jobs/{running}").json()["attempts"] == 2


def test_a_lapsed_job_is_claimed_by_exactly_one_server(tmp_path: Path, database: dict[str, str]) -> None:
    # Two servers that both saw the job as takeable (the race at start-up): one UPDATE wins.
    settings = settings_for(tmp_path, **database)
    one, two = (JobStore(settings.resolved_database_url, schema=settings.database_schema) for _ in range(2))
    try:
        one.migrate()
        row, _ = one.create(tenant="t", kind="plan", planner="probe", request={}, request_hash="h",
                            owner="dead", lease_s=0.05)
        assert row.id not in {r.id for r in one.claimable()}  # leased
        assert {r.id for r in one.claimable(own="dead")} == {row.id}  # its owner's restart takes it back
        time.sleep(0.1)
        assert [r.id for r in one.claimable()] == [r.id for r in two.claimable()] == [row.id]
        wins = [one.claim(job_id=row.id, owner="server-a", lease_s=60),
                two.claim(job_id=row.id, owner="server-b", lease_s=60)]
        assert wins == [True, False]
        assert two.get(job_id=row.id).owner == "server-a"  # type: ignore[union-attr]
        assert two.renew_leases(owner="server-b", lease_s=60, job_ids=[row.id]) == 0
        assert one.renew_leases(owner="server-a", lease_s=60, job_ids=[]) == 0  # renewed only while worked on
        assert one.renew_leases(owner="server-a", lease_s=60, job_ids=[row.id]) == 1
        assert not two.finish(job_id=row.id, status="succeeded", owner="server-b")  # a loser writes nothing
        assert one.finish(job_id=row.id, status="succeeded", owner="server-a")
        assert one.claimable() == []
    finally:
        one.close()
        two.close()


def test_progress_and_cancel_reach_the_owner_through_another_server(tmp_path: Path,
                                                                    database: dict[str, str]) -> None:
    with ExitStack() as stack:
        a = stack.enter_context(_server(tmp_path, "server-a", database))
        b = stack.enter_context(_server(tmp_path, "server-b", database))
        slow = _job(a, tmp_path / "run-slow", 30.0)  # 20 progress steps of 1.5 s
        deadline = time.monotonic() + 30
        while (body := b.get(f"/v1/jobs/{slow}").json())["progress"] <= 0:
            assert time.monotonic() < deadline, body  # server-a stores its progress every lease tick
            time.sleep(0.1)
        assert body["status"] == "running" and 0 < body["progress"] < 1
        assert b.delete(f"/v1/jobs/{slow}").json()["status"] == "cancelled"
        # server-a sees the cancel at its next tick and stops the planner: its only worker is free
        # long before the 30 s the job would have taken.
        quick = _job(a, tmp_path / "run-quick", 0.0)
        assert wait_for(a, quick, timeout_s=15)["status"] == "succeeded"
        assert a.get(f"/v1/jobs/{slow}").json()["status"] == "cancelled"
        assert _runs(tmp_path / "run-slow") == 1
