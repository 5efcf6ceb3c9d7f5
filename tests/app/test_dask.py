"""Plans through the HTTP API on a real ``distributed.LocalCluster`` with two worker processes."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import dask
import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import probe_request, wait_for


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    from distributed import LocalCluster

    # A task whose worker died runs once more, then fails (as compose configures, and as the local pool).
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as c:
        yield c


def _warmed_up() -> bool:
    import sys

    # Set at the end of app.pool.preload (the warm-up), so a warm-up still running does not count.
    return getattr(sys.modules.get("app.pool.preload"), "_WARMED_IN_S", None) is not None


def _wait_all_warm(cluster: Any, timeout_s: float = 180.0) -> None:
    from distributed import Client

    with Client(cluster.scheduler_address, set_as_default=False) as client:  # type: ignore[no-untyped-call]
        client.wait_for_workers(2, timeout=timeout_s)
        deadline = time.monotonic() + timeout_s
        while True:
            # A worker the nanny is restarting may not answer the broadcast yet: not warm yet, ask again.
            warm = client.run(_warmed_up, on_error="return")
            if all(v is True for v in warm.values()):
                return
            assert time.monotonic() < deadline, f"Dask workers not warmed up: {warm}"
            time.sleep(0.2)


def test_workers_warm_up_when_they_join(cluster: Any, make_client: Callable[..., TestClient]) -> None:
    make_client(executor=cluster.scheduler_address)  # registers the warm-up plugin
    _wait_all_warm(cluster)


def test_plans_and_jobs_on_dask(cluster: Any, make_client: Callable[..., TestClient]) -> None:
    # Generous limit: Dask workers on 2 busy cores are slow; the time limit is tested on its own app below.
    c = make_client(executor=cluster.scheduler_address, job_time_limit_s=120.0)
    assert c.get("/readyz").json()["checks"]["executor"] == "ok"
    plan = c.post("/v1/plans", json=probe_request())
    assert plan.status_code == 200, plan.text
    local = make_client(workers=1).post("/v1/plans", json=probe_request()).json()
    # The same planner on a Dask worker or a local worker gives the same plan.
    assert plan.json()["summary"] == local["summary"]

    job = c.post("/v1/jobs", json=probe_request(sleep_s=3.0)).json()
    seen = []
    while (body := c.get(f"/v1/jobs/{job['id']}").json())["status"] not in ("succeeded", "failed"):
        if 0 < body["progress"] < 1:
            seen.append(body["progress"])
    assert body["status"] == "succeeded" and seen, "progress from the Dask worker did not arrive"

    crash = c.post("/v1/jobs", json=probe_request(fail="exit")).json()
    done = wait_for(c, crash["id"], timeout_s=60)
    assert done["status"] == "failed" and done["error"]["type"].endswith("worker-crashed")
    # The worker the nanny started in its place warms up (imports, Numba kernels) before any task.
    _wait_all_warm(cluster)
    # So a tight limit measures the planner alone (a warm probe run takes ~0.1 s; a cold worker
    # spends ~3 s importing and compiling). Both workers take one of these.
    tight = make_client(executor=cluster.scheduler_address, job_time_limit_s=1.5)
    quick = [tight.post("/v1/jobs", json=probe_request(sleep_s=0.2)).json()["id"] for _ in range(4)]
    for i in quick:
        assert wait_for(tight, i, timeout_s=60)["status"] == "succeeded"

    short = make_client(executor=cluster.scheduler_address, job_time_limit_s=2.0)
    hang = short.post("/v1/jobs", json=probe_request(fail="hang")).json()
    done = wait_for(short, hang["id"], timeout_s=60)
    assert done["status"] == "failed" and done["error"]["type"].endswith("time-limit")

    slow = c.post("/v1/jobs", json=probe_request(sleep_s=30)).json()
    wait_for(c, slow["id"], ("running",), timeout_s=30)
    assert c.delete(f"/v1/jobs/{slow['id']}").json()["status"] == "cancelled"

    # After a crash, a kill at the time limit and a cancel, the cluster still serves.
    after = [c.post("/v1/jobs", json=probe_request()).json()["id"] for _ in range(3)]
    for i in after:
        assert wait_for(c, i, timeout_s=60)["status"] == "succeeded"


def _probe_payload(sleep_s: float) -> dict[str, Any]:
    from tests.app.conftest import PROBE

    return {"request": probe_request(sleep_s=sleep_s), "limits": {}, "planner_modules": dict([PROBE.split("=", 1)])}


def test_cost_classes_map_to_worker_resources() -> None:
    """A real cluster of two Dask workers (nanny processes): one declares ``fast=1`` only, the
    other ``fast=1,slow=1``; slow work runs on the second alone, fast work passes it on the first."""
    from distributed import Nanny, Scheduler, SpecCluster

    from app.pool.dask import DaskExecutor
    from app.pool.preload import warm_state

    workers = {name: {"cls": Nanny, "options": {"nthreads": 1, "resources": res}}
               for name, res in (("fast", {"fast": 1}), ("general", {"fast": 1, "slow": 1}))}
    scheduler = {"cls": Scheduler, "options": {"dashboard_address": None}}
    with SpecCluster(workers=workers, scheduler=scheduler) as cluster:
        pool = DaskExecutor(cluster.scheduler_address, time_limit_s=120.0)
        pool.start()
        try:
            assert pool.class_resources
            # Each worker ran every planner family's warm_up when it joined (the plugin).
            for state in pool.client.run(warm_state).values():
                assert {"analytical", "dp", "mpc"} <= set(state["families"])
                assert all(f["ok"] for f in state["families"].values()), state
            slow = [pool.submit("plan", _probe_payload(4.0), task_id=f"slow-{i}") for i in range(2)]
            deadline = time.monotonic() + 60
            while pool.running() < 1:
                assert time.monotonic() < deadline
                time.sleep(0.02)
            fast = [pool.submit("plan", _probe_payload(0.0), task_id=f"fast-{i}") for i in range(3)]
            for f in fast:
                f.result(timeout=60)
            # The three fast tasks ran on the fast worker while the first slow task still ran and
            # the second still waited for the one worker that takes slow work.
            assert not slow[0].done() and not slow[1].done()
            assert pool.running() == 1 and pool.pending() == 1
            for f in slow:
                f.result(timeout=60)
        finally:
            pool.close()


def test_classes_are_used_only_when_both_resources_are_declared() -> None:
    from app.pool.dask import _has_class_resources

    assert _has_class_resources({"a": {"resources": {"fast": 1}}, "b": {"resources": {"fast": 1, "slow": 1}}})
    assert not _has_class_resources({"a": {"resources": {}}, "b": {}})  # a cluster without them
    assert not _has_class_resources({"a": {"resources": {"slow": 1}}})  # fast work would never run
    assert not _has_class_resources({"a": {"resources": {"fast": 1}}})  # slow work would never run
