"""Car following through traffic signals over HTTP (issue 16.2): the crossings from the returned
s_m/t_s columns are inside the green windows shrunk by the margin; clear 422s."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from solvers.signals import Signal

SIGNALS: list[dict[str, Any]] = [
    {"s_m": 350, "cycle_s": 80, "green_s": 35, "offset_s": 50},
    {"s_m": 800, "green_windows_s": [[0, 20], [75, 120]]},
]
ROUTE: dict[str, Any] = {"segments": [{"length_m": 1200, "speed_limit_kmh": 50}], "signals": SIGNALS}
LEAD = {"speed_kmh": 50, "initial_gap_m": 30}  # drives straight through, red or green
MARGIN_S = 1.5


def _body(**options: Any) -> dict[str, Any]:
    return {"vehicle": "compact-ev", "route": ROUTE, "planner": "mpc", "preferences": {"signal_margin_s": MARGIN_S},
            "options": {"mode": "car_following", "lead_vehicle": LEAD, **options}}


def test_car_following_crosses_on_green_only(client: TestClient) -> None:
    r = client.post("/v1/plans", json=_body())
    assert r.status_code == 200, r.text[:500]
    plan = r.json()
    assert plan["status"] == "feasible", plan.get("message")
    prof = plan["profile"]
    s, t = np.array(prof["s_m"]), np.array(prof["t_s"])
    assert np.all(np.diff(s) >= -1e-9) and np.all(np.diff(t) >= -1e-9)
    passages = plan["summary"]["signals"]
    assert [p["s_m"] for p in passages] == [350, 800]
    for sig, p in zip([Signal(350, 80, 35, 50), Signal(800, green_windows_s=((0, 20), (75, 120)))], passages,
                      strict=True):
        # The columns' own crossing (between the last row before the line and the first past
        # it, interpolated): on green; the reported crossing lies there, inside the shrunk green.
        k = int(np.searchsorted(s, sig.s_m, side="left"))
        t_cols = float(np.interp(sig.s_m, s[k - 1 : k + 1], t[k - 1 : k + 1]))
        assert sig.is_green(t_cols), (sig.s_m, t_cols)
        assert t[k - 1] - 1e-6 <= p["departure_s"] <= t[k] + 1e-6
        assert sig.is_green(p["departure_s"], MARGIN_S - 1e-6), p
    gaps = [g for g in prof["gap_m"] if g is not None]
    assert min(gaps) >= 5.0 - 1e-3


def test_car_following_with_the_step_dp_and_signals_is_a_422(client: TestClient) -> None:
    r = client.post("/v1/plans", json=_body(short_term_solver="dp"))
    assert r.status_code == 422, r.text
    assert "short_term_solver" in r.text and "signals" in r.text
