"""A diesel truck through HTTP: simulate with fuel, plan with dp, presets with overrides, clear 422s."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from solvers import load_cycle, load_preset, route_from_cycle
from solvers.evaluate import evaluate_trace

REL_TOL = 1e-9
SHORT_TRACE = {"time_s": list(range(0, 121)), "speed_kmh": [min(t * 1.2, 60.0) for t in range(0, 121)]}


def test_simulate_a_cycle_reports_fuel_and_flags_misses(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": "diesel-truck-40t", "route": {"cycle": "wltc_class3b"},
                                          "preferences": {"fuel_price_per_l": 2.0}})
    assert r.status_code == 200, r.text
    body = r.json()
    cyc = load_cycle("wltc_class3b")
    ev = evaluate_trace(load_preset("diesel-truck-40t"), cyc.time_s, cyc.speed_mps, route=route_from_cycle(cyc),
                        max_accel_mps2=1.5, max_decel_mps2=2.5)
    sm = body["summary"]
    assert ev.summary.fuel_l is not None
    assert sm["fuel_l"] == pytest.approx(ev.summary.fuel_l, rel=REL_TOL)
    assert sm["fuel_kg"] == pytest.approx(ev.summary.fuel_kg, rel=REL_TOL)
    assert sm["co2_kg"] == pytest.approx(ev.summary.co2_kg, rel=REL_TOL)
    assert sm["fuel_l_per_100km"] == pytest.approx(ev.summary.fuel_l_per_100km, rel=REL_TOL)
    assert sm["fuel_cost"] == pytest.approx(2.0 * ev.summary.fuel_l, rel=REL_TOL)
    assert sm["energy_cost"] == pytest.approx(sm["fuel_cost"], rel=REL_TOL)
    assert sm["final_soc"] is None and sm["min_soc"] is None
    # A 40 t truck cannot follow the WLTC: flagged, never clipped.
    assert body["trace_miss"] is True
    assert {m["constraint"] for m in body["trace_misses"]} == {"torque_envelope", "engine_speed"}
    prof = body["profile"]
    n = len(prof["s_m"])
    for col in ("gear", "engine_speed_rpm", "engine_torque_nm", "fuel_rate_g_per_s", "fuel_l"):
        assert len(prof[col]) == n, col
    assert prof["soc"] == [None] * n and prof["motor_torque_nm"] == [None] * n
    assert prof["fuel_l"][0] == 0.0 and prof["fuel_l"][-1] == pytest.approx(sm["fuel_l"], rel=1e-9)
    assert set(prof["gear"]) <= set(range(13)) and max(prof["gear"]) == 12
    assert np.all(np.diff(prof["fuel_l"]) >= 0)


def test_simulate_a_trace_with_a_preset_override(client: TestClient) -> None:
    light = client.post("/v1/simulate", json={"vehicle": {"preset": "diesel-truck-40t", "mass_kg": 32000},
                                              "route": {"trace": SHORT_TRACE}})
    full = client.post("/v1/simulate", json={"vehicle": "diesel-truck-40t", "route": {"trace": SHORT_TRACE}})
    assert light.status_code == 200 and full.status_code == 200, light.text
    assert light.json()["summary"]["fuel_l"] < full.json()["summary"]["fuel_l"]
    ev_light = evaluate_trace(
        _override_truck(32000), SHORT_TRACE["time_s"], np.asarray(SHORT_TRACE["speed_kmh"]) / 3.6)
    assert ev_light.summary.fuel_l is not None
    assert light.json()["summary"]["fuel_l"] == pytest.approx(ev_light.summary.fuel_l, rel=1e-6)


def _override_truck(mass_kg: float):  # type: ignore[no-untyped-def]
    from solvers.vehicle_spec import preset_spec, vehicle_from_spec

    spec = preset_spec("diesel-truck-40t")
    spec["mass_kg"] = mass_kg
    return vehicle_from_spec(spec)


def test_electric_preset_override_and_nested_merge(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": {"preset": "compact-ev", "battery": {"auxiliary_power_w": 0}},
                                          "route": {"cycle": "wltc_class3b"}})
    base = client.post("/v1/simulate", json={"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 200, r.text
    aux = load_preset("compact-ev").battery.auxiliary_power_w  # type: ignore[union-attr]
    gap = base.json()["summary"]["energy_kwh"] - r.json()["summary"]["energy_kwh"]
    assert gap == pytest.approx(aux * 1800.0 / 3.6e6, rel=1e-6)
    assert "fuel_l" not in r.json()["summary"] or r.json()["summary"]["fuel_l"] is None


def test_unknown_preset_and_bad_override_are_422(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": {"preset": "nope"}, "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 422 and "diesel-truck-40t" in r.text
    r = client.post("/v1/simulate", json={"vehicle": {"preset": "diesel-truck-40t",
                                                      "engine": {"max_speed_rpm": 2150}},
                                          "route": {"cycle": "wltc_class3b"}})
    assert r.status_code == 422 and "fuel_map" in r.text and "1957 rpm" in r.text


@pytest.mark.parametrize("mode", ["path_following"])
def test_mpc_modes_without_an_engine_model_refuse_with_422(client: TestClient, mode: str) -> None:
    r = client.post("/v1/plans", json={"vehicle": "diesel-truck-40t", "planner": "mpc", "options": {"mode": mode},
                                       "route": {"segments": [{"length_m": 2000, "speed_limit_kmh": 70}]}})
    assert r.status_code == 422, r.text
    assert "electric vehicles only" in r.text and "conventional" in r.text and "long_horizon" in r.text


@pytest.mark.parametrize("planner", ["analytical", "dp", "mpc"])
def test_the_truck_plans_with_every_family(client: TestClient, planner: str) -> None:
    r = client.post("/v1/plans", json={"vehicle": "diesel-truck-40t", "planner": planner,
                                       "route": {"segments": [{"length_m": 2000, "speed_limit_kmh": 70}]}})
    assert r.status_code == 200, r.text[:500]
    body = r.json()
    assert body["status"] in ("optimal", "feasible"), body["status"]
    assert body["summary"]["fuel_l"] > 0 and body["summary"]["final_soc"] is None
    assert all(g is None or 1 <= g <= 12 for g in body["profile"]["gear"])


def test_inline_conventional_vehicle_is_accepted(client: TestClient) -> None:
    from solvers.vehicle_spec import preset_spec

    spec = preset_spec("diesel-truck-40t")
    for key in ("id", "source", "assumed"):
        spec.pop(key)
    r = client.post("/v1/simulate", json={"vehicle": spec, "route": {"trace": SHORT_TRACE}})
    assert r.status_code == 200, r.text
    assert math.isfinite(r.json()["summary"]["fuel_l"])


def test_overrides_meet_the_inline_schema_bounds(client: TestClient) -> None:
    r = client.post("/v1/simulate", json={"vehicle": {"preset": "diesel-truck-40t",
                                                      "engine": {"fuel_map": {"speed_rpm": [1000.0] * 6000}}},
                                          "route": {"trace": SHORT_TRACE}})
    assert r.status_code == 422, r.text
    assert "engine" in r.text and "fuel_map" in r.text
    r = client.post("/v1/simulate", json={"vehicle": {"preset": "compact-ev", "motor": {"loss": 5}},
                                          "route": {"trace": SHORT_TRACE}})
    assert r.status_code == 422, r.text


def test_the_truck_follows_a_cycle_lead_through_http(client: TestClient) -> None:
    # Issue 15.3: car following with the fitted fuel model; the lead drives the ECE-15 (km/h in the API).
    cyc = load_cycle("ece15")
    lead = {"trace": {"time_s": cyc.time_s.tolist(), "speed_kmh": (cyc.speed_mps * 3.6).tolist()},
            "initial_gap_m": 20.0}
    length = float(cyc.distance_m[-1]) - 25.0
    r = client.post("/v1/plans", json={"vehicle": "diesel-truck-40t", "planner": "mpc",
                                       "options": {"mode": "car_following", "lead_vehicle": lead},
                                       "route": {"segments": [{"length_m": length, "speed_limit_kmh": 90}]}})
    assert r.status_code == 200, r.text[:500]
    body = r.json()
    assert body["status"] == "feasible", body.get("message")
    assert body["summary"]["fuel_l"] > 0 and body["summary"]["final_soc"] is None
    gaps = [g for g in body["profile"]["gap_m"] if g is not None]
    assert gaps and min(gaps) >= 5.0 - 1e-3
    assert all(g is None or 0 <= g <= 12 for g in body["profile"]["gear"])
    # "feasible" means no violation (the service refuses a success with one): none above full load.


def test_the_gear_state_through_http(client: TestClient) -> None:
    """``options.shift_penalty_g``: a truck's DP plan with the gear as a state shifts less than with
    the rule, and reports its gears; an EV is told the option is an engine's."""
    route = {"segments": [{"length_m": 1500, "speed_limit_kmh": 60, "grade_pct": 2},
                          {"length_m": 1500, "speed_limit_kmh": 80, "grade_pct": -1}], "stops": [{"s_m": 1500}]}
    req = {"vehicle": "diesel-truck-40t", "planner": "dp", "route": route,
           "options": {"ds_m": 20, "dv_mps": 0.25, "shift_penalty_g": 50}, "preferences": {"time_weight_w": 5000}}
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 200, r.text[:500]
    body = r.json()
    gears = [g for g in body["profile"]["gear"] if g is not None]
    rule = client.post("/v1/plans", json={**req, "options": {"ds_m": 20, "dv_mps": 0.25}}).json()
    rule_gears = [g for g in rule["profile"]["gear"] if g is not None]
    shifts = sum(a != b for a, b in itertools.pairwise(gears))
    rule_shifts = sum(a != b for a, b in itertools.pairwise(rule_gears))
    assert shifts < rule_shifts and body["solver"]["gear_state"], (shifts, rule_shifts)
    ev = client.post("/v1/plans", json={**req, "vehicle": "compact-ev"})
    assert ev.status_code == 422 and ev.json()["errors"][0]["loc"] == ["body", "options", "shift_penalty_g"], ev.text
