"""One DP solve on a grid (solvers/planners/dp/solve.py): tables, a pass, the rollout, accounting."""

from __future__ import annotations

import pytest

from solvers import PlanningProblem, Preferences, evaluate
from solvers.planners.dp import kernel
from solvers.planners.dp.grid import key_bands, lay_out, subset
from solvers.planners.dp.solve import (
    PROGRESS_CHUNKS,
    CancelledError,
    backward,
    build_stages,
    gathered_stages,
    stages_bytes,
    trip_time_s,
)
from tests.conftest import SAME_MODEL_RTOL


@pytest.fixture()
def weighted(small_problem: PlanningProblem) -> PlanningProblem:
    return PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=2000.0))


def test_a_pass_and_its_rollout(weighted: PlanningProblem) -> None:
    pref = weighted.preferences
    layout = lay_out(weighted, 4.0, 0.05)
    bands = key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2)
    st = build_stages(weighted, layout, bands, 0.0)
    # The compact EV's tables are filled in one compiled pass: no chunk temporaries to account.
    assert not kernel.chunked(weighted.vehicle) and st.transient_bytes == 0
    assert st.memory_bytes == stages_bytes(layout, bands, evaluated=False)
    seen: list[float] = []
    sol = backward(weighted, st, 2000.0, seen.append, None)
    assert 0.8 * PROGRESS_CHUNKS <= len(seen) <= PROGRESS_CHUNKS and seen[-1] == 1.0  # chunks of ceil(n / 100)
    assert sol.speed_mps[0] == weighted.v0 and sol.speed_mps[-1] == weighted.vf
    ev = evaluate(weighted.vehicle, weighted.route, layout.grid.s_m, sol.speed_mps)
    assert trip_time_s(layout, sol.speed_mps) == pytest.approx(ev.summary.trip_time_s, rel=SAME_MODEL_RTOL)
    # The optimum is the evaluation model's energy + beta * moving time (the dwell is a constant).
    moving = ev.summary.trip_time_s - float(layout.grid.dwell_s.sum())
    aux = weighted.vehicle.battery.auxiliary_power_w * float(layout.grid.dwell_s.sum())
    assert sol.objective_j == pytest.approx(ev.summary.energy_j - aux + 2000.0 * moving, rel=SAME_MODEL_RTOL)


def test_cancel_is_polled_between_chunks(weighted: PlanningProblem) -> None:
    pref = weighted.preferences
    layout = lay_out(weighted, 4.0, 0.05)
    st = build_stages(weighted, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    seen: list[float] = []
    with pytest.raises(CancelledError):
        backward(weighted, st, 2000.0, seen.append, lambda: len(seen) >= 3)
    assert len(seen) == 3


def test_gathered_stages_hold_no_model_temporaries(weighted: PlanningProblem) -> None:
    pref = weighted.preferences
    layout = lay_out(weighted, 4.0, 0.05)
    st = build_stages(weighted, layout, key_bands(layout, pref.max_accel_mps2, pref.max_decel_mps2), 0.0)
    coarse, sub = subset(layout, 2)
    bands = key_bands(coarse, pref.max_accel_mps2, pref.max_decel_mps2)
    cst = gathered_stages(st, coarse, sub, bands)
    entries = int(cst.tables.energy_j.size)
    assert cst.chain is None  # the coarse grids keep the grid's paths only
    assert cst.memory_bytes == stages_bytes(coarse, bands, chain=False) - kernel.transient_bytes(entries)
    assert cst.policy.size == coarse.cells
