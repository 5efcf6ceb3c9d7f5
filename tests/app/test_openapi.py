"""The committed OpenAPI document is the app's and documents every status; schemathesis finds nothing."""

from __future__ import annotations

import json
import re
from pathlib import Path

from app.live import live_server
from app.openapi import OPENAPI_PATH, render
from tests.app.conftest import PROBE


def test_committed_document_matches_the_app() -> None:
    assert OPENAPI_PATH.read_text(encoding="utf-8") == render(), "stale openapi/openapi.json: python -m app.openapi"


def test_document_names_the_contract() -> None:
    doc = json.loads(OPENAPI_PATH.read_text(encoding="utf-8"))
    ops = {op["operationId"] for path in doc["paths"].values() for op in path.values()}
    assert {"create_plan", "simulate", "compare_planners", "create_job", "get_job", "get_job_result", "cancel_job",
            "list_jobs", "list_vehicles", "get_vehicle", "list_cycles", "get_cycle", "healthz", "readyz",
            "metrics"} <= ops
    summary = doc["components"]["schemas"]["SummaryResponse"]["properties"]
    for name in ("energy_kwh", "energy_wh_per_km", "trip_time_s", "distance_m", "mean_speed_kmh", "regen_kwh",
                 "friction_brake_kwh", "max_accel_mps2", "max_decel_mps2", "rms_jerk_mps3", "energy_cost",
                 "drivability_cost", "baseline"):
        assert name in summary, name


# What each operation can answer besides its success (issue 13 item 6): the document must list
# at least these, each as a problem with an example.
EXPECTED_STATUSES = {
    ("post", "/v1/plans"): {400, 401, 408, 409, 413, 415, 422, 429, 500, 503, 504},
    ("post", "/v1/simulate"): {400, 401, 408, 413, 415, 422, 429, 500, 503, 504},
    ("post", "/v1/compare"): {400, 401, 408, 413, 415, 422, 429, 500, 503, 504},
    ("post", "/v1/jobs"): {400, 401, 408, 413, 415, 422, 429, 503},
    ("get", "/v1/jobs"): {401, 422, 503},
    ("get", "/v1/jobs/{job_id}"): {401, 404, 503},
    ("delete", "/v1/jobs/{job_id}"): {401, 404, 503},
    ("get", "/v1/jobs/{job_id}/result"): {401, 404, 409, 503},
    ("get", "/v1/jobs/{job_id}/plot.svg"): {401, 404, 409, 422, 503},
    ("get", "/v1/vehicles/{vehicle_id}"): {401, 404},
    ("get", "/v1/cycles/{cycle_id}"): {401, 404},
    ("get", "/readyz"): {503},
}


def test_every_status_is_documented_as_a_problem_with_an_example() -> None:
    doc = json.loads(OPENAPI_PATH.read_text(encoding="utf-8"))
    for (method, path), codes in EXPECTED_STATUSES.items():
        responses = doc["paths"][path][method]["responses"]
        assert codes <= {int(c) for c in responses}, (method, path, codes - {int(c) for c in responses})
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for code, resp in op["responses"].items():
                if int(code) < 400:
                    continue
                content = resp["content"]
                assert set(content) == {"application/problem+json"}, (method, path, code)
                entry = content["application/problem+json"]
                assert entry["schema"] == {"$ref": "#/components/schemas/ProblemResponse"}, (method, path, code)
                assert entry["example"]["status"] == int(code), (method, path, code)
                assert entry["example"]["type"].startswith("urn:ecoplan:problem:")
    assert "HTTPValidationError" not in doc["components"]["schemas"]  # a shape the service never sends


# The live API fuzzed by schemathesis' own runner, every phase: examples (the documented ones),
# coverage (boundary and near-boundary values of every constraint), fuzzing (random valid and
# invalid data) and stateful (links: create a job, then read, cancel, plot it). Each phase is a run
# of its own with its own time budget: with one budget for the whole run, a slow machine spent it
# before the stateful phase, which then ran no test at all. The seed makes a failure reproducible
# (the output names the case and a curl to replay it).
PHASE_SECONDS = {"examples": 60, "coverage": 60, "fuzzing": 55, "stateful": 35}  # each may fill its budget
FUZZ_CHECKS = "not_a_server_error,status_code_conformance,response_schema_conformance,content_type_conformance"
# One schemathesis worker: Hypothesis describes strategies with ``ast.parse``, whose recursion counter
# CPython 3.11 keeps per interpreter, so two threads parsing at once raise a spurious SystemError
# ("AST constructor recursion depth mismatch", CPython gh-106905). The coverage phase also recurses
# deeply through the job body's nested schemas: a larger recursion limit and thread stack.
_RUNNER = ("import sys, threading; sys.setrecursionlimit(20000); threading.stack_size(256 * 1024 * 1024); "
           "from schemathesis.cli import schemathesis; sys.exit(schemathesis(sys.argv[1:]))")


def test_schemathesis_finds_nothing_on_the_live_api(tmp_path: Path) -> None:
    import subprocess
    import sys

    env = {"ECOPLAN_DATA_DIR": str(tmp_path), "ECOPLAN_WORKERS": "2", "ECOPLAN_PLANNER_MODULES": PROBE,
           "ECOPLAN_LOG_LEVEL": "error", "ECOPLAN_MAX_ROUTE_LENGTH_M": "20000", "ECOPLAN_MAX_ROUTE_POINTS": "5000",
           "ECOPLAN_SYNC_TIMEOUT_S": "60", "ECOPLAN_JOB_TIME_LIMIT_S": "60", "ECOPLAN_MAX_WORK_SECONDS": "20"}
    with live_server(env) as (url, _proc):
        for phase, seconds in PHASE_SECONDS.items():
            args = ["run", f"{url}/openapi.json", "--phases", phase, "--checks", FUZZ_CHECKS, "--max-examples", "10",
                    "--max-time", str(seconds), "--seed", "1", "--workers", "1", "--request-timeout", "90",
                    "--report", "junit", "--report-dir", str(tmp_path / "report" / phase)]
            out = subprocess.run([sys.executable, "-c", _RUNNER, *args], capture_output=True, text=True,
                                 cwd=tmp_path, timeout=seconds + 240)
            text = out.stdout + out.stderr
            print(text[-3000:])
            assert out.returncode == 0, text[-20000:]
            name = phase.capitalize()
            assert f"✅ {name}" in text, f"phase {name} did not pass:\n{text[-5000:]}"
            selected = re.search(r"Selected: (\d+)/(\d+)", text)
            assert selected and selected.group(1) == selected.group(2) and int(selected.group(1)) >= 17, text[-3000:]
