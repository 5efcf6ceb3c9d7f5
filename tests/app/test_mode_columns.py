"""Car-following and path-following columns of api.md reach the plan's profile and summary."""

from __future__ import annotations

import pytest

from app.convert import _mode_profile
from app.schemas.plan import ProfileResponse, SummaryResponse


def test_following_and_path_columns_are_held_onto_the_output_grid() -> None:
    extras = {
        "following": {
            "s_m": [0.0, 10.0, 20.0],
            "lead_speed_mps": [10.0, 12.0, 14.0],
            "gap_m": [30.0, 28.0, 25.0],
            "tiv_s": [3.0, 2.5, 2.2],
            "ttc_s": [None, 14.0, None],
        },
        "s_m": [0.0, 20.0],
        "lateral_offset_m": [0.1, -0.2],
        "steering_rad": [0.01, 0.02],
    }
    out = _mode_profile(extras, [0.0, 5.0, 10.0, 20.0])
    assert out["lead_speed_kmh"] == pytest.approx([36.0, 36.0, 43.2, 50.4])
    assert out["gap_m"] == [30.0, 30.0, 28.0, 25.0]
    assert out["ttc_s"] == [None, None, 14.0, None]
    assert out["lateral_offset_m"] == [0.1, 0.1, 0.1, -0.2]
    assert "heading_error_rad" not in out  # absent in the extras: absent in the profile


def test_schemas_document_the_mode_fields() -> None:
    for name in ("lead_speed_kmh", "gap_m", "tiv_s", "ttc_s", "lateral_offset_m", "heading_error_rad",
                 "steering_rad", "lateral_accel_mps2"):
        assert name in ProfileResponse.model_fields
    for name in ("mad_lateral_offset_m", "energy_by_source_kwh"):
        assert name in SummaryResponse.model_fields


def test_centerline_route_through_simulate(client) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    # A circle of radius 100 m: the route's curvature must come out as 1/100 1/m.
    th = np.linspace(0.0, np.pi, 200)
    body = {
        "vehicle": "compact-ev",
        "route": {"centerline": {"x_m": (100 * np.sin(th)).tolist(), "y_m": (100 - 100 * np.cos(th)).tolist(),
                                 "speed_limit_kmh": 50, "half_width_m": 3.5}},
    }
    r = client.post("/v1/simulate", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["distance_m"] == pytest.approx(100 * np.pi, rel=1e-3)
    bad = client.post("/v1/simulate", json={**body, "route": {"centerline": {"x_m": [0, 1], "y_m": [0, 1],
                                                                             "speed_limit_kmh": 50}}})
    assert bad.status_code == 422
    assert any("centerline" in ".".join(map(str, e["loc"])) for e in bad.json()["errors"])
