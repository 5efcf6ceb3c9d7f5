"""Against a live ``ecoplan serve``: jobs survive a killed server and complete with the same result."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import pytest

from app.live import live_server
from tests.app.conftest import PROBE, probe_request, wait_for


def _env(data: Path) -> dict[str, str]:
    # The same instance id after the restart: the server takes its own jobs back at once (another
    # server would wait for their leases to lapse, tests/app/test_lease.py).
    return {"ECOPLAN_DATA_DIR": str(data), "ECOPLAN_WORKERS": "1", "ECOPLAN_PLANNER_MODULES": PROBE,
            "ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_INSTANCE_ID": "restart-test"}


@pytest.mark.parametrize("how", ["kill"])
def test_job_survives_server_restart(tmp_path: Path, how: str) -> None:
    env = _env(tmp_path)
    with live_server(env) as (url, proc):
        with httpx.Client(base_url=url, timeout=30) as c:
            reference = c.post("/v1/plans", json=probe_request()).json()
            running = c.post("/v1/jobs", json=probe_request(sleep_s=4)).json()
            queued = c.post("/v1/jobs", json=probe_request(sleep_s=0.5)).json()
            wait_for(c, running["id"], ("running",), timeout_s=30)
        if how == "kill":
            os.kill(proc.pid, signal.SIGKILL)  # a crash: nothing gets to clean up
        else:
            proc.terminate()  # an orderly stop (deploy): unfinished jobs stay unfinished
        proc.wait(timeout=20)
    time.sleep(0.5)
    with live_server(env) as (url, _), httpx.Client(base_url=url, timeout=30) as c:
        for job in (running, queued):
            done = wait_for(c, job["id"], timeout_s=60)
            assert done["status"] == "succeeded", done
        result = c.get(f"/v1/jobs/{running['id']}/result").json()
        # Planning is deterministic: the resumed job gives the plan an uninterrupted run gives.
        assert result["summary"] == reference["summary"]
        assert result["profile"] == reference["profile"]
        # It ran twice: once before the restart, once after.
        assert c.get(f"/v1/jobs/{running['id']}").json()["attempts"] == 2


def test_finished_batch_items_are_not_run_again(tmp_path: Path) -> None:
    # Each item's outcome is stored as it finishes: after a crash the batch resumes with the items
    # that had none (the one that was running runs again, the finished ones do not).
    env = _env(tmp_path)
    marks = [tmp_path / f"item-{i}" for i in range(8)]
    batch = {"requests": [probe_request(sleep_s=0.4, mark=str(m)) for m in marks]}
    with live_server(env) as (url, proc):
        with httpx.Client(base_url=url, timeout=30) as c:
            job = c.post("/v1/jobs", json=batch).json()
            deadline = time.monotonic() + 60
            while sum(it["status"] == "succeeded" for it in c.get(f"/v1/jobs/{job['id']}").json()["items"]) < 3:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            finished_before = {i for i, it in enumerate(c.get(f"/v1/jobs/{job['id']}").json()["items"])
                               if it["status"] == "succeeded"}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=20)
    with live_server(env) as (url, _), httpx.Client(base_url=url, timeout=30) as c:
        done = wait_for(c, job["id"], timeout_s=90)
        assert done["status"] == "succeeded" and [it["status"] for it in done["items"]] == ["succeeded"] * 8
        runs = [len(m.read_text().splitlines()) for m in marks]
        assert all(runs[i] == 1 for i in finished_before), (finished_before, runs)
        # One worker: at most the item running at the kill ran twice.
        assert sum(runs) <= len(marks) + 1, runs
        result = c.get(f"/v1/jobs/{job['id']}/result").json()
        assert len(result) == 8 and all(p["planner"] == "probe" for p in result)


def test_a_server_stops_while_a_slow_request_is_being_checked(tmp_path: Path) -> None:
    # Converting this trace takes solvers about a minute (a speed-limit run per sample, merged one by
    # one); the check runs on a daemon thread and the graceful stop waits sync_timeout_s + 5 s at
    # most, so the server still stops promptly.
    env = {**_env(tmp_path), "ECOPLAN_SYNC_TIMEOUT_S": "1"}
    n = 40_000
    slow = {**probe_request(), "route": {"trace": {"time_s": [0.5 * i for i in range(n)],
                                                   "speed_kmh": [30.0 + i % 7 for i in range(n)]}}}
    with live_server(env) as (url, proc):
        client = httpx.Client(base_url=url, timeout=2)
        with pytest.raises(httpx.TimeoutException):
            client.post("/v1/jobs", json=slow)
        assert client.get("/healthz").status_code == 200  # the loop still answers meanwhile
        t0 = time.monotonic()
        proc.terminate()
        proc.wait(timeout=30)
        assert time.monotonic() - t0 < 20
        client.close()
