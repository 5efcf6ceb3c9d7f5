"""Options of the DP planner (solvers/planners/dp/options.py): described once, validated at their field."""

from __future__ import annotations

import pytest

from solvers import PlanningProblem, Preferences, ProblemError
from solvers.planners import dp
from solvers.planners.options import describe_options, options_schema, parse_options


def test_every_option_is_documented_with_unit_and_bounds() -> None:
    rows = {r["name"]: r for r in describe_options(dp.DPOptions)}
    assert list(rows) == ["ds_m", "dv_mps", "accel_weight", "refine_speed_grid", "fastest_profile", "grid_error",
                          "time_step_s", "signal_ds_m", "signal_dv_mps", "gear_search", "shift_penalty_g"]
    assert (rows["shift_penalty_g"]["unit"], rows["shift_penalty_g"]["default"]) == ("g", None)
    assert (rows["shift_penalty_g"]["minimum"], rows["shift_penalty_g"]["maximum"]) == (0.0, 1000.0)
    assert rows["gear_search"]["choices"] == ["table", "exhaustive"] and rows["gear_search"]["default"] == "table"
    assert "memory_limit_mb" not in rows  # a limit is the operator's setting, never the client's
    assert (rows["ds_m"]["unit"], rows["ds_m"]["minimum"], rows["ds_m"]["maximum"]) == ("m", 0.01, 1000.0)
    assert (rows["dv_mps"]["unit"], rows["dv_mps"]["minimum"], rows["dv_mps"]["maximum"]) == ("m/s", 1e-3, 5.0)
    assert rows["refine_speed_grid"]["type"] == "int"
    assert rows["grid_error"]["type"] == "bool" == rows["fastest_profile"]["type"]
    for name in ("ds_m", "dv_mps", "accel_weight", "refine_speed_grid"):
        assert rows[name]["minimum"] is not None and rows[name]["maximum"] is not None, name
    assert all(r["description"] for r in rows.values())
    schema = options_schema(dp.DPOptions)
    assert schema["additionalProperties"] is False and schema["properties"]["dv_mps"]["default"] == 0.05
    assert "operator" in (dp.DPOptions.__doc__ or "")
    assert dp.PLANNER.options is dp.DPOptions and dp.PLANNER.name == "dp"


@pytest.mark.parametrize(
    ("options", "name", "text"),
    [
        ({"ds_m": 0.001}, "ds_m", ">= 0.01"),
        ({"ds_m": 10**400}, "ds_m", "digits"),
        ({"dv_mps": float("nan")}, "dv_mps", "finite"),
        ({"dv_mps": 10}, "dv_mps", "<= 5"),
        ({"accel_weight": -1}, "accel_weight", ">= 0"),
        ({"refine_speed_grid": 7}, "refine_speed_grid", "<= 6"),
        ({"refine_speed_grid": 1.5}, "refine_speed_grid", "whole number"),
        ({"grid_error": "yes"}, "grid_error", "true or false"),
        ({"memory_limit_mb": 1e6}, "memory_limit_mb", "unknown option"),
    ],
)
def test_a_bad_option_is_a_problem_at_options_name(
    small_problem: PlanningProblem, options: dict[str, object], name: str, text: str
) -> None:
    problem = PlanningProblem(small_problem.vehicle, small_problem.route, Preferences(time_weight_w=1000.0))
    for call in (dp.plan, dp.estimate):
        with pytest.raises(ProblemError, match=text) as err:
            call(problem, options)
        assert err.value.loc == ("options", name)


def test_defaults() -> None:
    opts = parse_options(dp.DPOptions, {})
    assert (opts.ds_m, opts.dv_mps, opts.accel_weight, opts.refine_speed_grid, opts.grid_error) == (
        4.0, 0.05, 0.0, 3, True)
    assert parse_options(dp.DPOptions, {"refine_speed_grid": 2.0}).refine_speed_grid == 2
