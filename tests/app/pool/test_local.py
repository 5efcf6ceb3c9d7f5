"""The local pool's cost classes and warm workers (``app.pool.local``, ``app.pool.preload``)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from concurrent.futures import Future
from typing import Any

import pytest

from app.pool.classes import FAST, SLOW
from app.pool.local import LocalPool
from app.pool.tasks import decode
from tests.app.conftest import PROBE, SMALL_ROUTE

MODULES = dict([PROBE.split("=", 1)])


def _probe(sleep_s: float = 0.0) -> dict[str, Any]:
    request = {"vehicle": "compact-ev", "route": SMALL_ROUTE, "planner": "probe", "options": {"sleep_s": sleep_s},
               "output_step_m": 50}
    return {"request": request, "limits": {}, "planner_modules": MODULES}


def _ready(pool: LocalPool, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not all(s is not None for s in pool.warm_states()):
        assert time.monotonic() < deadline, "the workers did not start"
        time.sleep(0.05)


@pytest.fixture()
def pool_of() -> Iterator[Any]:
    made: list[LocalPool] = []

    def make(size: int, **kw: Any) -> LocalPool:
        pool = LocalPool(size, **kw)
        pool.start()
        made.append(pool)
        _ready(pool)
        return pool

    yield make
    for p in made:
        p.close()


def _wait_running(pool: LocalPool, n: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while pool.running() < n:
        assert time.monotonic() < deadline
        time.sleep(0.01)


def test_fast_work_passes_slow_work_on_the_fast_worker(pool_of: Any) -> None:
    pool = pool_of(2, fast_workers=1)
    slow = [pool.submit("plan", _probe(3.0), task_id=f"slow-{i}") for i in range(2)]
    _wait_running(pool, 1)
    # The fast worker does not take the second slow task: it waits for the other worker.
    assert pool.running() == 1 and pool.pending_by_class() == {FAST: 0, SLOW: 1}
    fast: list[Future[dict[str, Any]]] = [pool.submit("plan", _probe(), task_id=f"fast-{i}") for i in range(3)]
    for f in fast:
        assert decode(f.result(timeout=60))["planner"] == "probe"
    # All three ran (one after another, on the fast worker) while the first slow one still ran.
    assert not slow[0].done() and not slow[1].done()
    for f in slow:
        f.result(timeout=60)


def test_without_fast_workers_fast_work_waits_behind_slow(pool_of: Any) -> None:
    pool = pool_of(1, fast_workers=1)  # one worker: it must take slow work, so none is kept
    assert pool.fast_workers == 0
    slow = pool.submit("plan", _probe(2.0), task_id="slow")
    _wait_running(pool, 1)
    fast = pool.submit("plan", _probe(), task_id="fast")
    fast.result(timeout=60)
    assert slow.done(), "one worker, FIFO: the fast task ran after the slow one"


def test_fast_workers_may_lend_themselves_to_slow_work(pool_of: Any) -> None:
    pool = pool_of(2, fast_workers=1, fast_workers_take_slow=True)
    slow = [pool.submit("plan", _probe(2.0), task_id=f"slow-{i}") for i in range(2)]
    _wait_running(pool, 2)  # no fast work waits: the fast worker takes the second slow task
    for f in slow:
        f.result(timeout=60)


def test_a_cancelled_waiting_task_leaves_its_class_queue(pool_of: Any) -> None:
    pool = pool_of(2, fast_workers=1)
    first = pool.submit("plan", _probe(2.0), task_id="a")
    _wait_running(pool, 1)
    second = pool.submit("plan", _probe(2.0), task_id="b")
    assert pool.pending_by_class()[SLOW] == 1 and pool.cancel("b")
    assert pool.pending() == 0 and second.exception(timeout=5) is not None
    first.result(timeout=60)


WLTC = {"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"}, "output_step_m": 50}


def _solve_ms(fut: Future[dict[str, Any]]) -> float:
    body = decode(fut.result(timeout=300))
    return float(body["solver"]["solve_time_ms"])


def test_a_fresh_worker_serves_its_first_request_warm(pool_of: Any) -> None:
    pool = pool_of(1)
    (state,) = pool.warm_states()
    assert state is not None
    # Every planner family's warm_up ran before the worker said it was ready (in the forkserver
    # the worker was forked from: the state, like the compiled code, came with its memory).
    families = state["families"]
    assert {"analytical", "dp", "mpc"} <= set(families), families
    assert all(f["ok"] for f in families.values()), families
    assert state["pid"] != state["warmed_in_pid"]
    # Its start-up heap (the numerics) is frozen out of the collector's full passes (app.heap).
    assert state["frozen_objects"] > 50_000, state["frozen_objects"]
    # The solver's own timing: a cold first call loads Numba's kernels (about 1 s of it on the
    # analytical and DP planners, measured); warm, the first costs what the second does.
    for planner, options in (("analytical", {}), ("dp", {"ds_m": 10.0, "dv_mps": 0.25})):
        payload = {"request": {**WLTC, "planner": planner, "options": options}, "limits": {}, "encode": True}
        first = _solve_ms(pool.submit("plan", payload, task_id=f"{planner}-1"))
        second = _solve_ms(pool.submit("plan", payload, task_id=f"{planner}-2"))
        assert first < 2 * second + 250.0, (planner, first, second)



@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice values are Linux's")
def test_slow_tasks_run_at_a_lower_os_priority_fast_ones_at_the_workers(pool_of: Any) -> None:
    pool = pool_of(2, fast_workers=1, slow_nice=7)
    base = os.getpriority(os.PRIO_PROCESS, 0)
    slow = pool.submit("plan", _probe(0.5), task_id="slow")
    fast = pool.submit("plan", _probe(0.0), task_id="fast")
    assert pool.pending_by_class() == {FAST: 0, SLOW: 0}
    nice_slow = decode(slow.result(timeout=60))["solver"]["nice"]
    nice_fast = decode(fast.result(timeout=60))["solver"]["nice"]
    assert (nice_fast, nice_slow) == (base, min(19, base + 7))
    # The general worker, lowered for its slow task, runs a fast one at its own priority again.
    again = [pool.submit("plan", _probe(0.0), task_id=f"fast-{i}") for i in range(4)]
    assert {decode(f.result(timeout=60))["solver"]["nice"] for f in again} == {base}
    # 0: one priority for every task.
    same = pool_of(2, fast_workers=1, slow_nice=0).submit("plan", _probe(0.5), task_id="slow-same")
    assert decode(same.result(timeout=60))["solver"]["nice"] == base
