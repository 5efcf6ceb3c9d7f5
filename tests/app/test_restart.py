"""Against a live ``ecoplan serve``: jobs survive a killed server and complete with the same result."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import pytest

from tests.app.conftest import PROBE, live_server, probe_request, wait_for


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
