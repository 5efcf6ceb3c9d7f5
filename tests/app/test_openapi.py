"""The committed OpenAPI document is the app's; fuzzing from it never gets a 500."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings

from app.openapi import OPENAPI_PATH, render
from tests.app.conftest import PROBE, live_server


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


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[schemathesis.BaseSchema]:
    data: Path = tmp_path_factory.mktemp("fuzz")
    env = {"ECOPLAN_DATA_DIR": str(data), "ECOPLAN_WORKERS": "2", "ECOPLAN_PLANNER_MODULES": PROBE,
           "ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_MAX_ROUTE_LENGTH_M": "50000", "ECOPLAN_MAX_ROUTE_POINTS": "5000",
           "ECOPLAN_SYNC_TIMEOUT_S": "60", "ECOPLAN_JOB_TIME_LIMIT_S": "60"}
    with live_server(env) as (url, _proc):
        yield schemathesis.openapi.from_url(url + "/openapi.json")


# schemathesis' pytest plugin does not run under pytest 9, so the cases are drawn with Hypothesis here.
EXAMPLES_PER_OPERATION = 15


def test_no_input_gives_a_server_error(api_schema: schemathesis.BaseSchema) -> None:
    failures: list[str] = []
    codes: Counter[int] = Counter()
    operations = [r.ok() for r in api_schema.get_all_operations()]
    assert len(operations) >= 17
    for op in operations:
        label = op.label

        @given(case=op.as_strategy())
        @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, suppress_health_check=list(HealthCheck),
                  derandomize=True, database=None, phases=[Phase.explicit, Phase.generate])
        def run(case: schemathesis.Case) -> None:
            response = case.call(timeout=120)
            codes[response.status_code] += 1
            if response.status_code >= 500:
                failures.append(f"{label}: {response.status_code} for {case.body!r:.300} "  # noqa: B023 - run() runs now
                                f"{case.path_parameters} {case.query}: {response.text[:500]}")

        run()
    assert not failures, "\n".join(failures[:10])
    # The run did exercise the API: valid calls succeeded and invalid ones were refused.
    print(dict(codes))
    assert sum(codes.values()) >= 10 * len(operations)
    assert codes[200] > 0 and codes[422] > 0
