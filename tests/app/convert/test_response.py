"""``app/convert/response.py``: typed responses that match the committed OpenAPI document, the extras
table, the mode columns held onto the output grid, and the encoding."""

from __future__ import annotations

import json
import math
from functools import cache
from typing import Any

import jsonschema_rs
import numpy as np
import orjson
import pytest
from fastapi.testclient import TestClient

from app.convert.response import EXTRAS_TO_API, SUMMARY_FROM_EXTRAS, _mode_profile, api_extras, jsonable
from app.openapi import OPENAPI_PATH
from app.pool.tasks import encode
from app.schemas.plan import (
    BaselineResponse,
    CompareResponse,
    PlanResponse,
    ProfileResponse,
    SimulateResponse,
    SummaryResponse,
)
from tests.app.conftest import SMALL_ROUTE
from tests.conftest import EXACT_RTOL, KMH

SHORT_ROUTE: dict[str, Any] = {"segments": [{"length_m": 600, "speed_limit_kmh": 50},
                                            {"length_m": 400, "speed_limit_kmh": 70, "grade_pct": 3}]}


@cache
def _validator(component: str) -> Any:
    doc = json.loads(OPENAPI_PATH.read_text(encoding="utf-8"))
    return jsonschema_rs.Draft202012Validator({"$ref": f"#/components/schemas/{component}",
                                               "components": doc["components"]})


def _check(body: dict[str, Any], component: str) -> None:
    """``body`` is valid against the committed document, and every summary/profile key is declared
    (the models allow extras, so a misspelt key would pass the schema alone)."""
    errors = [f"{e.instance_path}: {e.message}" for e in _validator(component).iter_errors(body)]
    assert not errors, errors[:5]
    for part, model in (("summary", SummaryResponse), ("profile", ProfileResponse)):
        if isinstance(body.get(part), dict):
            assert set(body[part]) <= set(model.model_fields), set(body[part]) - set(model.model_fields)
    if isinstance(body.get("summary", {}).get("baseline"), dict):
        assert set(body["summary"]["baseline"]) == set(BaselineResponse.model_fields)


@pytest.mark.parametrize(
    ("planner", "options"),
    [("analytical", {}), ("dp", {}), ("mpc", {}), ("probe", {})],
)
def test_plans_match_the_committed_schema(client: TestClient, planner: str, options: dict[str, Any]) -> None:
    r = client.post("/v1/plans", json={"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": planner,
                                       "options": options, "output_step_m": 20})
    assert r.status_code == 200, r.text[:500]
    body = r.json()
    _check(body, "PlanResponse")
    assert body["planner"] == planner and body["baseline_profile"]["s_m"] == body["profile"]["s_m"]


def test_simulate_and_compare_match_the_committed_schema(client: TestClient) -> None:
    for route in ({"cycle": "wltc_class3b"}, SMALL_ROUTE):
        r = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": route})
        assert r.status_code == 200
        _check(r.json(), "SimulateResponse")
    # A profile that breaks limits: violations in the API's units (km/h), SI in the message first.
    prof = {"vehicle": "compact-ev", "route": {"segments": [{"length_m": 300, "speed_limit_kmh": 36}]},
            "profile": {"s_m": [0, 150, 300], "speed_kmh": [0, 54, 0]}}
    body = client.post("/v1/simulate", json=prof).json()
    _check(body, "SimulateResponse")
    lim = next(v for v in body["violations"] if v["constraint"] == "speed_limit")
    assert lim["unit"] == "km/h" and lim["value"] == pytest.approx(54.0) and lim["limit"] == pytest.approx(36.0)
    assert "15 m/s (54 km/h)" in lim["message"]
    r = client.post("/v1/compare", json={"vehicle": "compact-ev", "route": SHORT_ROUTE,
                                         "planners": ["analytical", "probe", "no-such"]})
    assert r.status_code == 200
    body = r.json()
    _check(body, "CompareResponse")
    rows = {row["planner"]: row for row in body["rows"]}
    assert rows["no-such"]["status"] == "failed" and rows["analytical"]["summary"]["baseline"]["energy_kwh"] == \
        pytest.approx(body["baseline"]["energy_kwh"], rel=EXACT_RTOL)


def test_extras_table_gives_the_api_names() -> None:
    si = {"fit_rmse_w": 1500.0, "peak_memory_bytes": 3 * 2**20, "savings_vs_lead": 0.125,
          "energy_j_per_m": 540.0, "lead_energy_j_per_m": 720.0, "mean_speed_mps": 10.0,
          "mad_speed_error_mps": np.float64(0.5), "energy_by_source_j": {"drag": 3.6e6, "rolling": 7.2e5},
          "energy_by_source_cumulative_j": {"drag": np.array([0.0, 3.6e6])}, "mechanical_energy_j": 3.6e6,
          "electric_loss_j": 1.8e6, "auxiliary_energy_j": 0.0, "model_battery_energy_j": 5.4e6,
          "grid": {"ds_m": 4.0, "dv_mps": 0.05}, "objective_j": 12.0, "updates": 7}
    out = api_extras(si)
    assert set(si) - set(EXTRAS_TO_API) <= set(out)  # other keys as they are (objective_j stays SI)
    assert out["objective_j"] == 12.0 and out["grid"] == si["grid"] and out["updates"] == 7
    expect = {"fit_rmse_kw": 1.5, "peak_memory_mb": 3.0, "savings_vs_lead_pct": 12.5, "energy_wh_per_km": 150.0,
              "lead_energy_wh_per_km": 200.0, "mean_speed_kmh": 36.0, "mad_speed_error_kmh": 1.8,
              "mechanical_energy_kwh": 1.0, "electric_loss_kwh": 0.5, "auxiliary_energy_kwh": 0.0,
              "model_battery_energy_kwh": 1.5}
    for key, value in expect.items():
        assert out[key] == pytest.approx(value, rel=EXACT_RTOL), key
    assert out["energy_by_source_kwh"] == pytest.approx({"drag": 1.0, "rolling": 0.2}, rel=EXACT_RTOL)
    assert list(out["energy_by_source_cumulative_kwh"]["drag"]) == pytest.approx([0.0, 1.0], rel=EXACT_RTOL)
    assert {api for api, _ in EXTRAS_TO_API.values()} >= set(SUMMARY_FROM_EXTRAS) - {"mad_lateral_offset_m"}
    # Today's planners' keys (already in the API's names) pass unchanged.
    assert api_extras({"fit_rmse_kw": 1.5, "peak_memory_mb": 3.0}) == {"fit_rmse_kw": 1.5, "peak_memory_mb": 3.0}


def test_following_and_path_columns_are_held_onto_the_output_grid() -> None:
    extras = {
        "following": {
            "s_m": [0.0, 10.0, 20.0],
            "lead_speed_mps": [10.0, 12.0, 14.0],
            "gap_m": [30.0, 28.0, 25.0],
            "tiv_s": [3.0, 2.5, 2.2],
            "ttc_s": [None, 14.0, math.inf],
        },
        "s_m": [0.0, 20.0],
        "lateral_offset_m": [0.1, -0.2],
        "steering_rad": [0.01, 0.02],
    }
    out = _mode_profile(extras, [0.0, 5.0, 10.0, 20.0])
    assert out["lead_speed_kmh"] == pytest.approx([10 / KMH, 10 / KMH, 12 / KMH, 14 / KMH], rel=EXACT_RTOL)
    assert out["gap_m"] == [30.0, 30.0, 28.0, 25.0]
    assert out["ttc_s"] == [None, None, 14.0, None]  # not closing in: null (an infinite TTC too)
    assert out["lateral_offset_m"] == [0.1, 0.1, 0.1, -0.2]
    assert "heading_error_rad" not in out  # absent in the extras: absent in the profile


def test_schemas_document_the_mode_fields() -> None:
    for name in ("lead_speed_kmh", "gap_m", "tiv_s", "ttc_s", "lateral_offset_m", "heading_error_rad",
                 "steering_rad", "lateral_accel_mps2"):
        assert name in ProfileResponse.model_fields
    for name in ("mad_lateral_offset_m", "energy_by_source_kwh"):
        assert name in SummaryResponse.model_fields


def test_encoding_writes_the_fields_given_and_null_for_nan() -> None:
    base = BaselineResponse.model_construct(energy_kwh=math.nan, trip_time_s=1.0, savings_pct=0.0)
    body = CompareResponse.model_construct(baseline=base, rows=[])
    assert orjson.loads(encode(body)) == {"baseline": {"energy_kwh": None, "trip_time_s": 1.0, "savings_pct": 0.0},
                                          "rows": []}
    # A model built without an optional field leaves it out, as before (no new null keys).
    sim = SimulateResponse.model_construct(summary=None, profile=None, trace_miss=False, trace_misses=[],
                                           violations=[])
    assert "warnings" not in jsonable(sim)
    plan = PlanResponse.model_construct(planner="x", solver={"name": "x", "n": np.int64(3)})
    assert jsonable(plan) == {"planner": "x", "solver": {"name": "x", "n": 3}}


def test_profile_columns_encode_as_the_lists_of_their_floats() -> None:
    # The profile's float columns are NumPy arrays that orjson writes itself: the bytes must be those
    # of the list of Python floats, with NaN and inf as null (what the list-based encoding gave).
    from app.convert.response import evaluation_profile
    from solvers import Route, Segment, evaluate, load_preset

    route = Route.from_segments([Segment(300.0, 50 * KMH), Segment(200.0, 30 * KMH, grade_rad=0.02)])
    s = np.linspace(0.0, 500.0, 51)
    v = np.minimum(np.sqrt(2 * 1.0 * s), np.sqrt(2 * 1.0 * (500.0 - s)))
    v = np.minimum(v, np.where(s < 300, 50 * KMH, 30 * KMH))
    ev = evaluate(load_preset("compact-ev"), route, s, v)
    prof = evaluation_profile(ev, 7.0, route)
    cols = {k: val for k, val in prof.__dict__.items() if k in prof.model_fields_set}
    assert any(isinstance(val, np.ndarray) for val in cols.values())

    def as_list(val: Any) -> Any:
        if not isinstance(val, np.ndarray):
            return val
        return [x if math.isfinite(x) else None for x in val.tolist()]

    assert encode(prof) == orjson.dumps({k: as_list(val) for k, val in cols.items()})
    odd = np.array([0.1 + 0.2, -0.0, 1e-320, 1e300, math.nan, math.inf, -math.inf, 2.5e-7])
    tail = ProfileResponse.model_construct(s_m=odd)
    assert encode(tail) == orjson.dumps({"s_m": as_list(odd)})
    assert orjson.loads(encode(tail))["s_m"][4:7] == [None, None, None]
