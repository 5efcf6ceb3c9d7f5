"""The fuel map: the compiled lookup equals scipy's LinearNDInterpolator; bad maps are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solvers import Vehicle
from solvers.errors import ProblemError
from solvers.powertrain import FuelMap
from tests.conftest import SAME_MODEL_RTOL

RPM = 2 * math.pi / 60
G_PER_H = 1 / 3.6e6


def test_compiled_lookup_equals_linear_nd_interpolator(diesel_truck: Vehicle) -> None:
    fm = diesel_truck.powertrain.engine.fuel_map  # type: ignore[attr-defined]
    rng = np.random.default_rng(3)
    w = rng.uniform(400 * RPM, 2100 * RPM, 50_000)  # beyond the map on both sides
    t = rng.uniform(-500, 2600, 50_000)
    ours, ref = fm(w, t), fm.reference()(w, t)
    assert np.array_equal(np.isnan(ours), np.isnan(ref))  # outside is outside, never extrapolated
    assert np.isnan(ours).any() and np.isfinite(ours).any()
    ok = np.isfinite(ref)
    np.testing.assert_allclose(ours[ok], ref[ok], rtol=SAME_MODEL_RTOL, atol=1e-12)


def test_map_vertices_and_an_edge_by_hand(diesel_truck: Vehicle) -> None:
    """VECTO's spot check (1203.6 rpm, 1067 N m: 25176.6 g/h) and the midpoint of the edge to the
    next point of that row (1280.4 N m: 29782.22 g/h), linear along the edge."""
    fm = diesel_truck.powertrain.engine.fuel_map  # type: ignore[attr-defined]
    assert float(fm(1203.6 * RPM, 1067.0)) == pytest.approx(25176.6 * G_PER_H, rel=1e-12)
    assert float(fm(1203.6 * RPM, 1173.7)) == pytest.approx(0.5 * (25176.6 + 29782.22) * G_PER_H, rel=1e-12)


def test_bad_maps_are_refused() -> None:
    with pytest.raises(ProblemError, match="at least 3 points"):
        FuelMap((1.0, 2.0), (0.0, 1.0), (0.0, 0.0))
    with pytest.raises(ProblemError, match=">= 0"):
        FuelMap((1.0, 2.0, 1.0), (0.0, 0.0, 5.0), (0.0, -1.0, 0.0))
    with pytest.raises(ProblemError, match="repeated"):
        FuelMap((1.0, 1.0, 2.0, 2.0), (0.0, 0.0, 0.0, 5.0), (0.0, 0.0, 1.0, 1.0))
    with pytest.raises(ProblemError, match="span"):
        FuelMap((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 2.0))
