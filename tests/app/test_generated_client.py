"""An openapi-python-client client, generated from the committed document, plans and runs a job
against a live ``ecoplan serve`` (the "OpenAPI-generated clients" users)."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.live import live_server
from app.openapi import OPENAPI_PATH
from tests.app.conftest import PROBE, probe_request

GENERATOR = Path(sys.executable).parent / "openapi-python-client"
KEY = "client-test-key-0001"

pytestmark = pytest.mark.skipif(not GENERATOR.exists(), reason="openapi-python-client is not installed in .venv")


@pytest.fixture(scope="module")
def client_package(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    out = tmp_path_factory.mktemp("gen")
    env = {**os.environ, "PATH": f"{GENERATOR.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    subprocess.run([str(GENERATOR), "generate", "--path", str(OPENAPI_PATH), "--meta", "none", "--output-path",
                    str(out / "ecoplan_client")], check=True, capture_output=True, env=env, cwd=out, timeout=300)
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module("ecoplan_client")
    finally:
        sys.path.remove(str(out))
        for name in [m for m in sys.modules if m.split(".")[0] == "ecoplan_client"]:
            del sys.modules[name]
        shutil.rmtree(out, ignore_errors=True)


def test_generated_client_plans_and_runs_a_job(client_package: Any, tmp_path: Path) -> None:
    from ecoplan_client.api.jobs import create_job, get_job, get_job_result
    from ecoplan_client.api.plans import create_plan
    from ecoplan_client.models import JobResponse, PlanRequest, PlanResponse

    env = {"ECOPLAN_DATA_DIR": str(tmp_path), "ECOPLAN_WORKERS": "1", "ECOPLAN_PLANNER_MODULES": PROBE,
           "ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_API_KEYS": f"fleet:{KEY}"}
    with live_server(env) as (url, _):
        client = client_package.AuthenticatedClient(base_url=url, token=KEY, raise_on_unexpected_status=True)
        plan = create_plan.sync(client=client, body=PlanRequest.from_dict(probe_request()))
        assert isinstance(plan, PlanResponse)
        assert plan.status == "feasible" and plan.summary.distance_m == pytest.approx(1800.0, rel=1e-12)
        job = create_job.sync(client=client, body=PlanRequest.from_dict(probe_request(sleep_s=0.3)))
        assert isinstance(job, JobResponse) and job.status.value == "queued"
        deadline = time.monotonic() + 60
        while (state := get_job.sync(job.id, client=client)).status.value not in ("succeeded", "failed"):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        assert state.status.value == "succeeded" and state.progress == 1.0
        result = get_job_result.sync_detailed(job.id, client=client)
        assert result.status_code == 200
        body = json.loads(result.content)
        # The job computed the same plan as the synchronous call.
        assert body["summary"]["energy_kwh"] == pytest.approx(plan.summary.energy_kwh, rel=1e-12)
        unauth = client_package.AuthenticatedClient(base_url=url, token="not-a-key-123")
        assert create_plan.sync_detailed(client=unauth, body=PlanRequest.from_dict(probe_request())).status_code == 401
