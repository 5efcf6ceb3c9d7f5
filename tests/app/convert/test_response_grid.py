"""The output grid of the profile (app/convert/response.py ``output_grid``): stops appear twice, a grid
point on a stop gives way to its two copies, each row's interval, and the values between nodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.convert.response import evaluation_profile, output_grid
from solvers import Evaluation, Route, Segment, evaluate, load_preset
from solvers.route import Stop
from tests.conftest import EXACT_RTOL


def _two_stops() -> tuple[Route, Evaluation]:
    """300 m with a 5 s stop at 100 m (on the 50 m grid) and a 3 s stop at 220 m (between grid points)."""
    route = Route.from_segments([Segment(300, 50 / 3.6)], stops=[Stop(100, 5.0), Stop(220, 3.0)])
    ev = evaluate(load_preset("compact-ev"), route, np.array([0.0, 50.0, 100.0, 160.0, 220.0, 260.0, 300.0]),
                  np.array([0.0, 8.0, 0.0, 9.0, 0.0, 6.0, 0.0]))
    assert ev.s_m.tolist() == [0, 50, 100, 100, 160, 220, 220, 260, 300]  # each stop's node twice
    return route, ev


def test_stops_appear_twice_with_their_own_intervals() -> None:
    _, ev = _two_stops()
    pos, k, node = output_grid(ev, 50.0)
    assert pos.tolist() == [0, 50, 100, 100, 150, 200, 220, 220, 250, 300]
    # Arrival and departure copies are the nodes themselves and start their own interval (the
    # dwell, then the departure); a grid point lies in the interval of the last node before it;
    # the end lies in the last interval.
    assert node.tolist() == [-1, -1, 2, 3, -1, -1, 5, 6, -1, -1]
    assert k.tolist() == [0, 1, 2, 3, 3, 4, 5, 6, 6, 7]
    assert k.dtype == np.int64 and node.dtype == np.int64


def test_a_grid_point_on_a_stop_gives_way_within_a_nanometre() -> None:
    _, ev = _two_stops()
    near, _, _ = output_grid(ev, 50.0, [100.0 + 1e-10])
    assert near.tolist() == [0, 50, 100, 100, 150, 200, 220, 220, 250, 300]
    apart, k, node = output_grid(ev, 50.0, [100.0 + 1e-6])
    assert apart.tolist() == [0, 50, 100, 100, 100.0 + 1e-6, 150, 200, 220, 220, 250, 300]
    assert (k[4], node[4]) == (3, -1)


def test_a_profile_without_stops_is_the_plain_grid() -> None:
    route = Route.from_segments([Segment(230, 50 / 3.6)])
    ev = evaluate(load_preset("compact-ev"), route, np.array([0.0, 60.0, 170.0, 230.0]),
                  np.array([0.0, 9.0, 9.0, 0.0]))
    pos, k, node = output_grid(ev, 50.0)
    assert pos.tolist() == [0, 50, 100, 150, 200, 230]
    assert k.tolist() == [0, 0, 1, 1, 2, 2] and node.tolist() == [-1] * 6


def test_rows_between_nodes_accelerate_uniformly_and_nodes_are_exact() -> None:
    route, ev = _two_stops()
    prof = evaluation_profile(ev, 50.0, route)
    # 150 m: 50 m into 100 -> 160 m (0 -> 9 m/s), v^2 linear in s, time from the mean speed.
    v150 = math.sqrt(81.0 * 50.0 / 60.0)
    assert prof.speed_kmh[4] == pytest.approx(v150 * 3.6, rel=EXACT_RTOL)
    assert prof.t_s[4] == pytest.approx(ev.t_s[3] + 2 * 50.0 / v150, rel=EXACT_RTOL)
    # The stop's copies carry the nodes' own time, energy and SOC; the dwell between them.
    assert [prof.t_s[i] for i in (2, 3, 6, 7)] == [ev.t_s[i] for i in (2, 3, 5, 6)]
    assert prof.t_s[3] - prof.t_s[2] == pytest.approx(5.0) and prof.t_s[7] - prof.t_s[6] == pytest.approx(3.0)
    assert [prof.energy_kwh[i] * 3.6e6 for i in (2, 3)] == pytest.approx([ev.energy_j[2], ev.energy_j[3]],
                                                                         rel=EXACT_RTOL)
    assert [prof.soc[i] for i in (2, 3)] == [ev.soc[2], ev.soc[3]]
    # Held interval values: the arrival copy holds the dwell (standing), the departure copy the launch.
    assert prof.accel_mps2[2] == 0.0 and prof.accel_mps2[3] == ev.intervals.accel_mps2[3] > 0
