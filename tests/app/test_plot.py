"""Plots (app/plot.py): a plan's four panels with stops and a title; ``POST /v1/plans/plot.svg``; drawn in the
plot process (app/render.py), which is replaced when it dies."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import threading
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.plot import describe_request
from app.render import PlotRenderer
from tests.app.conftest import SMALL_ROUTE, probe_request, wait_for


def test_describe_request_names_vehicle_and_route() -> None:
    assert describe_request({"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}}) == \
        "compact-ev on cycle wltc_class3b"
    assert describe_request({"vehicle": {"name": "van"}, "route": SMALL_ROUTE}) == "van on 2 segments, 1.80 km"
    assert describe_request({"vehicle": "ev-truck-40t", "route": {"name": "hilly_118km"}}) == \
        "ev-truck-40t on route hilly_118km"


def test_sync_plan_plot_has_every_panel_the_stop_and_the_title(client: TestClient) -> None:
    r = client.post("/v1/plans/plot.svg", json={**probe_request(), "planner": "analytical"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("image/svg+xml")
    svg = r.content.decode()
    for text in ("compact-ev on 2 segments, 1.80 km", "elevation (m)", "grade (%)", "battery power (kW)",
                 "SOC (%)", "stop", "baseline"):
        assert text in svg, text


def test_a_bad_request_is_a_problem_not_a_plot(client: TestClient) -> None:
    req = {**probe_request(), "planner": "analytical"}
    req["route"] = {"segments": [{"length_m": 800, "speed_limit_kmh": -5}]}
    r = client.post("/v1/plans/plot.svg", json=req)
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")


# --- plots are drawn outside the API process (issue 13: matplotlib held the GIL ~0.3 s a plot) ------


def _boom(*args: Any, **kwargs: Any) -> bytes:
    raise AssertionError("the API process drew a plot")


def test_plots_are_drawn_in_the_plot_process_not_the_api_process(
        client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    # The drawing functions of this (the API) process fail: every plot still comes, from the plot
    # process, which imports app.plot afresh.
    monkeypatch.setattr("app.plot.plan_svg", _boom)
    monkeypatch.setattr("app.plot.tradeoff_svg", _boom)
    r = client.post("/v1/plans/plot.svg", json={**probe_request(), "planner": "analytical"})
    assert r.status_code == 200 and b"compact-ev on 2 segments" in r.content, r.text
    job = client.post("/v1/jobs", json=probe_request()).json()
    assert wait_for(client, job["id"])["status"] == "succeeded"
    r = client.get(f"/v1/jobs/{job['id']}/plot.svg")
    assert r.status_code == 200 and b"<svg" in r.content[:500], r.text
    tradeoff = {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "analytical", "points": 3}
    r = client.post("/v1/tradeoff/plot.svg", json=tradeoff)
    assert r.status_code == 200 and b"baseline" in r.content, r.text
    plots = client.app.state.plots  # type: ignore[attr-defined]
    assert plots.pids() and os.getpid() not in plots.pids()


def test_a_plot_costs_the_api_process_little_cpu(client: TestClient) -> None:
    # Drawing costs ~0.3 s of CPU (measured: 289 ms for this plan); the API process's share of a
    # plot (a job read, a hand-off) is milliseconds. CPU time of this process (the app runs in it),
    # least of 3 warm plots, so other sessions' load does not count.
    job = client.post("/v1/jobs", json=probe_request()).json()
    assert wait_for(client, job["id"])["status"] == "succeeded"
    costs = []
    for _ in range(4):
        t0 = time.process_time()
        assert client.get(f"/v1/jobs/{job['id']}/plot.svg").status_code == 200
        costs.append(time.process_time() - t0)
    assert min(costs[1:]) < 0.05, costs


def test_a_killed_plot_process_is_replaced_and_the_plot_drawn(client: TestClient) -> None:
    req = {**probe_request(), "planner": "analytical"}
    assert client.post("/v1/plans/plot.svg", json=req).status_code == 200
    plots = client.app.state.plots  # type: ignore[attr-defined]
    before = plots.restarts
    for pid in plots.pids():
        os.kill(pid, signal.SIGKILL)
    r = client.post("/v1/plans/plot.svg", json=req)
    assert r.status_code == 200 and b"<svg" in r.content[:500], r.text
    assert plots.restarts == before + 1


def test_a_plot_whose_process_keeps_dying_is_a_worker_crashed_problem(client: TestClient) -> None:
    plots = client.app.state.plots  # type: ignore[attr-defined]
    stop = threading.Event()

    def killer() -> None:  # every plot process dies as soon as it is seen, so each try fails
        while not stop.is_set():
            for pid in plots.pids():
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.002)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        r = client.post("/v1/plans/plot.svg", json={**probe_request(), "planner": "analytical"})
    finally:
        stop.set()
        thread.join()
    assert r.status_code == 500 and r.headers["content-type"].startswith("application/problem+json"), r.text
    body = r.json()
    assert body["type"].endswith("worker-crashed") and "2 processes" in body["detail"]
    # The next plot gets a fresh process.
    assert client.post("/v1/plans/plot.svg", json={**probe_request(), "planner": "analytical"}).status_code == 200


def test_an_error_while_drawing_reaches_the_caller_as_raised() -> None:
    # A stored plan the figure cannot be drawn from (no profile): the exception raised in the plot
    # process reaches the route as raised (and so is the internal problem, as when this process drew).
    renderer = PlotRenderer()
    try:
        with pytest.raises(KeyError, match="profile"):
            asyncio.run(renderer.svg("plan", b'{"planner": "x"}'))
        assert asyncio.run(renderer.svg("plan", b"[1, 2]")) is None  # not an object: nothing to draw
    finally:
        renderer.close()
