"""Database outages and refused writes: every accepted job still ends, the API keeps answering and
says what is wrong without naming the database.

The outages are real: the service talks to the machine's PostgreSQL through a TCP proxy that
cuts every connection and then refuses (or swallows) new ones for a few seconds, or its
connections are killed with ``pg_terminate_backend``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.exc import DataError

from app.store.jobs import JobStore
from tests.app.conftest import probe_request, wait_for
from tests.app.faults import PG_URL, TcpProxy, pg_reachable, terminate_backends

needs_pg = pytest.mark.skipif(not pg_reachable(), reason=f"no PostgreSQL server at {PG_URL}")
OUTAGE_DB_TIMEOUT_S = 2.0
# A stall (the event loop waiting on the database) lasts the whole database timeout; the bound sits
# well under it and far above the goal (100 ms, measured by bench/bench_soak.py), so that a loaded
# CI runner (0.59 s seen once) does not fail it while a real stall still does.
HEALTHZ_MAX_S = 0.75 * OUTAGE_DB_TIMEOUT_S


def _batch(n: int, sleep_s: float) -> dict[str, Any]:
    return {"requests": [probe_request(sleep_s=sleep_s) for _ in range(n)]}


def _healthz_s(c: TestClient) -> float:
    t0 = time.perf_counter()
    assert c.get("/healthz").status_code == 200
    return time.perf_counter() - t0


@needs_pg
@pytest.mark.parametrize("fault", ["refuse", "blackhole", "terminate"])
def test_every_job_ends_after_a_database_outage(make_client: Callable[..., TestClient], pg_schema: str,
                                                fault: str) -> None:
    with TcpProxy() as proxy:
        c = make_client(database_url=proxy.url, database_schema=pg_schema, workers=2, job_lease_s=1.5,
                        database_timeout_s=OUTAGE_DB_TIMEOUT_S, instance_id=f"outage-{fault}")
        ids = []
        for _ in range(4):
            r = c.post("/v1/jobs", json=_batch(3, 0.4))
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        wait_for(c, ids[0], ("running",), timeout_s=30)
        slowest = 0.0
        if fault == "terminate":
            for _ in range(6):  # kill the connections again and again while items finish
                terminate_backends(f"ecoplan outage-{fault}")
                slowest = max(slowest, _healthz_s(c))
                time.sleep(0.5)
        else:
            proxy.outage(fault)  # type: ignore[arg-type]
            t_end = time.monotonic() + 4.0  # longer than a lease: renewals fail too
            while time.monotonic() < t_end:
                slowest = max(slowest, _healthz_s(c))
                r = c.get(f"/v1/jobs/{ids[0]}")
                if r.status_code >= 500:
                    # Truthful and discreet: retry later, no host, port or database name.
                    assert r.status_code == 503 and int(r.headers["retry-after"]) >= 1, r.text
                    assert r.json()["type"].endswith("unavailable")
                    for secret in ("127.0.0.1", str(proxy.port), "postgres", pg_schema, "psycopg"):
                        assert secret not in r.text
                time.sleep(0.2)
            proxy.restore()
        assert slowest < HEALTHZ_MAX_S, f"/healthz took {slowest:.2f} s during the outage"
        # No restart: every accepted job reaches a final state, each item once.
        for job_id in ids:
            done = wait_for(c, job_id, timeout_s=90)
            assert done["status"] == "succeeded", done
            assert [it["status"] for it in done["items"]] == ["succeeded"] * 3
            result = c.get(f"/v1/jobs/{job_id}/result")
            assert result.status_code == 200 and all(p["planner"] == "probe" for p in result.json())


@needs_pg
def test_database_down_is_503_without_naming_it(make_client: Callable[..., TestClient], pg_schema: str) -> None:
    with TcpProxy() as proxy:
        c = make_client(database_url=proxy.url, database_schema=pg_schema, workers=1, database_timeout_s=1.0)
        job = c.post("/v1/jobs", json=probe_request()).json()
        wait_for(c, job["id"])
        proxy.outage("refuse")
        calls = [("GET", "/v1/jobs"), ("GET", f"/v1/jobs/{job['id']}"), ("GET", f"/v1/jobs/{job['id']}/result"),
                 ("DELETE", f"/v1/jobs/{job['id']}"), ("POST", "/v1/jobs"), ("GET", "/readyz")]
        for method, path in calls:
            r = c.request(method, path, json=probe_request() if method == "POST" else None)
            assert r.status_code == 503, (method, path, r.status_code, r.text)
            assert int(r.headers["retry-after"]) >= 1
            assert r.headers["content-type"].startswith("application/problem+json")
            for secret in ("127.0.0.1", str(proxy.port), "postgres", pg_schema, "psycopg", "OperationalError"):
                assert secret not in r.text, (path, secret, r.text)
        assert c.get("/healthz").status_code == 200
        assert "ecoplan_database_up 0" in c.get("/metrics").text
        proxy.restore()
        assert wait_for(c, c.post("/v1/jobs", json=probe_request()).json()["id"])["status"] == "succeeded"


def test_a_result_the_database_refuses_fails_the_job(make_client: Callable[..., TestClient],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    # SQLite's "string or blob too big" (or PostgreSQL's program limit): not an outage, a refusal
    # that a retry repeats. The job must end failed with the reason, not stay running.
    real = JobStore.finish

    def refuse_results(self: JobStore, **kw: Any) -> bool:
        if kw.get("result") is not None:
            raise DataError("INSERT ...", {}, Exception("string or blob too big"))
        return real(self, **kw)

    monkeypatch.setattr(JobStore, "finish", refuse_results)
    c = make_client(workers=1)
    job = c.post("/v1/jobs", json=probe_request()).json()
    done = wait_for(c, job["id"], timeout_s=30)
    assert done["status"] == "failed", done
    assert done["error"]["type"].endswith("result-not-stored") and done["error"]["status"] == 500
    assert "blob" not in str(done["error"])  # the reason class, not the database's text
    assert c.get(f"/v1/jobs/{job['id']}/result").status_code == 409


def test_a_result_past_the_size_limit_fails_the_job_or_item(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_result_bytes=100_000)
    job = c.post("/v1/jobs", json=probe_request(pad_bytes=300_000)).json()
    done = wait_for(c, job["id"], timeout_s=30)
    assert done["status"] == "failed" and done["error"]["type"].endswith("too-large"), done
    assert done["error"]["errors"][0]["loc"] == ["body", "output_step_m"]
    batch = c.post("/v1/jobs", json={"requests": [probe_request(), probe_request(pad_bytes=300_000)]}).json()
    done = wait_for(c, batch["id"], timeout_s=30)
    assert done["status"] == "succeeded" and [it["status"] for it in done["items"]] == ["succeeded", "failed"]
    assert done["items"][1]["error"]["type"].endswith("too-large")
    result = c.get(f"/v1/jobs/{batch['id']}/result").json()
    assert result[0]["planner"] == "probe" and result[1] is None


def test_a_job_nobody_works_on_is_taken_again(make_client: Callable[..., TestClient]) -> None:
    # A job row of this server's that no run here works on (its run died without a final write):
    # its lease must not be renewed, so it lapses and the job is taken again and ends.
    c = make_client(workers=1, job_lease_s=1.0, instance_id="orphans")
    store: JobStore = c.app.state.store  # type: ignore[attr-defined]
    row, _ = store.create(tenant="public", kind="plan", planner="probe", request=probe_request(),
                          request_hash="h", status="running", owner="orphans", lease_s=1.0)
    done = wait_for(c, row.id, timeout_s=30)
    assert done["status"] == "succeeded", done
    assert c.get(f"/v1/jobs/{row.id}/result").json()["planner"] == "probe"
