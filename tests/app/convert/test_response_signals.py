"""Signal fields of the response (app/convert/response.py): summary.signals and signal_state."""

from __future__ import annotations

import numpy as np
import pytest

from app.convert.problem import Prices
from app.convert.response import evaluation_profile, evaluation_summary
from solvers import Preferences, Route, Segment, evaluate, load_preset
from solvers.signals import Signal


def test_a_wait_at_red_reads_red_then_green_and_null_elsewhere() -> None:
    route = Route.from_segments([Segment(200, 50 / 3.6)], signals=[Signal(100, cycle_s=60, green_s=20, offset_s=30)])
    ev = evaluate(load_preset("compact-ev"), route, np.array([0.0, 50.0, 100.0, 150.0, 200.0]),
                  np.array([0.0, 10.0, 0.0, 10.0, 0.0]), signal_margin_s=1.0)
    prof = evaluation_profile(ev, 30.0, route)
    rows = [i for i, s in enumerate(prof.s_m) if abs(s - 100.0) < 1e-9]
    assert len(rows) == 2 and [prof.signal_state[i] for i in rows] == ["red", "green"]
    assert prof.t_s[rows[1]] - prof.t_s[rows[0]] == pytest.approx(11.0)
    assert all(x is None for i, x in enumerate(prof.signal_state) if i not in rows)
    summary = evaluation_summary(ev, Preferences(), Prices(energy_per_kwh=0.18))
    (p,) = summary.signals or []
    assert (p.s_m, p.stopped) == (100, True) and p.wait_s == pytest.approx(11.0)
    assert p.departure_s == pytest.approx(31.0)
