"""Jobs through HTTP: lifecycle, progress, cancel, failures the pool must survive, 429, idempotency,
tenants, pagination, batches, plot."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.app.conftest import probe_request, wait_for


def test_job_lifecycle_progress_and_result(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    r = c.post("/v1/jobs", json=probe_request(sleep_s=1.5))
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["status"] == "queued" and r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert c.get(f"/v1/jobs/{job['id']}/result").status_code == 409
    # Progress reported by the planner reaches the job while it runs.
    seen: list[float] = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        body = c.get(f"/v1/jobs/{job['id']}").json()
        if body["status"] == "running" and 0 < body["progress"] < 1:
            seen.append(body["progress"])
        if body["status"] == "succeeded":
            break
        time.sleep(0.05)
    assert seen, "no intermediate progress observed"
    done = wait_for(c, job["id"])
    assert done["status"] == "succeeded" and done["progress"] == 1.0
    assert done["started_at"] is not None and done["finished_at"] >= done["started_at"]
    plan = c.get(f"/v1/jobs/{job['id']}/result").json()
    assert plan["planner"] == "probe" and plan["status"] == "feasible"
    # The probe plans the heuristic driver, so it matches its own baseline exactly.
    assert plan["summary"]["baseline"]["savings_pct"] == pytest.approx(0.0, abs=1e-9)
    svg = c.get(f"/v1/jobs/{job['id']}/plot.svg")
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in svg.content[:500]


def test_cancel_running_job(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    job = c.post("/v1/jobs", json=probe_request(sleep_s=20)).json()
    wait_for(c, job["id"], ("running",))
    r = c.delete(f"/v1/jobs/{job['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    time.sleep(0.5)
    assert c.get(f"/v1/jobs/{job['id']}").json()["status"] == "cancelled"
    # The worker stopped (the planner polls cancel), so the pool serves the next job promptly.
    nxt = c.post("/v1/jobs", json=probe_request()).json()
    assert wait_for(c, nxt["id"], timeout_s=20)["status"] == "succeeded"


@pytest.mark.parametrize(("fail", "problem_type"), [("raise", "planner-failed"), ("exit", "worker-crashed")])
def test_failing_planner_fails_the_job_and_pool_keeps_serving(
    make_client: Callable[..., TestClient], fail: str, problem_type: str
) -> None:
    c = make_client(workers=1)
    bad = c.post("/v1/jobs", json=probe_request(fail=fail)).json()
    done = wait_for(c, bad["id"])
    assert done["status"] == "failed"
    assert done["error"]["type"].endswith(problem_type)
    # No result: 409 naming the job's own problem.
    r = c.get(f"/v1/jobs/{bad['id']}/result")
    assert r.status_code == 409 and r.json()["type"].endswith("job-failed")
    assert r.json()["error"]["type"].endswith(problem_type) and r.json()["job_status"] == "failed"
    good = c.post("/v1/jobs", json=probe_request()).json()
    assert wait_for(c, good["id"], timeout_s=30)["status"] == "succeeded"


def test_a_task_whose_worker_died_runs_once_more(make_client: Callable[..., TestClient], tmp_path: Path) -> None:
    # A worker killed from outside (the OOM killer, an operator) costs no request: the task runs
    # again on a fresh worker. A planner that kills every worker it runs on still fails (above).
    c = make_client(workers=1)
    job_mark, plan_mark = tmp_path / "job", tmp_path / "plan"
    job = c.post("/v1/jobs", json=probe_request(fail="exit-first", mark=str(job_mark))).json()
    assert wait_for(c, job["id"], timeout_s=30)["status"] == "succeeded"
    assert len(job_mark.read_text().splitlines()) == 2
    r = c.post("/v1/plans", json=probe_request(fail="exit-first", mark=str(plan_mark)))
    assert r.status_code == 200, r.text
    assert len(plan_mark.read_text().splitlines()) == 2
    assert "ecoplan_worker_restarts_total 2" in c.get("/metrics").text


def test_hanging_planner_hits_time_limit(make_client: Callable[..., TestClient]) -> None:
    # The limit leaves the good job room on a busy machine (it takes well under a second alone).
    c = make_client(workers=1, job_time_limit_s=4.0)
    bad = c.post("/v1/jobs", json=probe_request(fail="hang")).json()
    done = wait_for(c, bad["id"], timeout_s=30)
    assert done["status"] == "failed" and done["error"]["type"].endswith("time-limit")
    good = c.post("/v1/jobs", json=probe_request()).json()
    assert wait_for(c, good["id"], timeout_s=30)["status"] == "succeeded"
    assert "ecoplan_worker_restarts_total 1" in c.get("/metrics").text


def test_full_queue_is_429_and_accepted_work_is_kept(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, queue_size=2)
    accepted, refused = [], []
    for _ in range(6):
        r = c.post("/v1/jobs", json=probe_request(sleep_s=1.5))  # long enough that none ends meanwhile
        (accepted if r.status_code == 202 else refused).append(r)
    assert refused, "the queue never filled"
    assert all(r.status_code == 429 and int(r.headers["retry-after"]) >= 1 for r in refused)
    assert refused[0].json()["type"].endswith("queue-full")
    # One running and queue_size waiting are accepted; each of them completes.
    assert len(accepted) == 3
    for r in accepted:
        assert wait_for(c, r.json()["id"], timeout_s=60)["status"] == "succeeded"


def test_idempotency_key(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    h = {"Idempotency-Key": "k-1"}
    a = c.post("/v1/jobs", json=probe_request(), headers=h)
    b = c.post("/v1/jobs", json=probe_request(), headers=h)
    assert a.status_code == 202 and b.status_code == 200
    assert a.json()["id"] == b.json()["id"]
    other = c.post("/v1/jobs", json=probe_request(sleep_s=0.1), headers=h)
    assert other.status_code == 422 and other.json()["type"].endswith("idempotency-mismatch")
    assert other.json()["job_id"] == a.json()["id"]


def test_tenants_are_isolated(make_client: Callable[..., TestClient]) -> None:
    c = make_client(api_keys="tenant-a:key-aaaa-1111,tenant-b:key-bbbb-2222")
    assert c.get("/v1/jobs").status_code == 401
    assert c.get("/v1/jobs", headers={"Authorization": "Bearer wrong-key-123"}).status_code == 401
    assert c.get("/healthz").status_code == 200  # operations stay open
    ha, hb = {"Authorization": "Bearer key-aaaa-1111"}, {"Authorization": "Bearer key-bbbb-2222"}
    job = c.post("/v1/jobs", json=probe_request(), headers=ha).json()
    assert c.get(f"/v1/jobs/{job['id']}", headers=hb).status_code == 404
    assert c.delete(f"/v1/jobs/{job['id']}", headers=hb).status_code == 404
    assert c.get("/v1/jobs", headers=hb).json()["items"] == []
    assert wait_for(c, job["id"], headers=ha)["status"] == "succeeded"
    # The same idempotency key in two tenants names two jobs.
    k = {"Idempotency-Key": "shared"}
    ja = c.post("/v1/jobs", json=probe_request(), headers=ha | k).json()
    jb = c.post("/v1/jobs", json=probe_request(), headers=hb | k).json()
    assert ja["id"] != jb["id"]


def test_pagination_newest_first(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    ids = [c.post("/v1/jobs", json=probe_request()).json()["id"] for _ in range(5)]
    for i in ids:
        wait_for(c, i)
    seen: list[str] = []
    cursor = None
    pages = 0
    while True:
        params: dict[str, str | int] = {"limit": 2}
        if cursor:
            params["cursor"] = cursor
        page = c.get("/v1/jobs", params=params).json()
        seen += [j["id"] for j in page["items"]]
        pages += 1
        cursor = page["next_cursor"]
        if not cursor:
            break
    assert seen == ids[::-1] and pages == 3
    assert len(c.get("/v1/jobs", params={"status": "succeeded"}).json()["items"]) == 5
    assert c.get("/v1/jobs", params={"status": "queued"}).json()["items"] == []
    assert c.get("/v1/jobs", params={"cursor": "garbage!"}).status_code == 422


def test_batch_has_per_item_status(make_client: Callable[..., TestClient]) -> None:
    c = make_client()
    batch = [probe_request(), probe_request(fail="raise"), probe_request(sleep_s=0.2)]
    r = c.post("/v1/jobs", json={"requests": batch})
    assert r.status_code == 202, r.text
    done = wait_for(c, r.json()["id"])
    assert done["kind"] == "batch" and done["status"] == "succeeded"
    assert [it["status"] for it in done["items"]] == ["succeeded", "failed", "succeeded"]
    assert done["items"][1]["error"]["type"].endswith("planner-failed")
    result = c.get(f"/v1/jobs/{done['id']}/result").json()
    assert result[1] is None and result[0]["planner"] == "probe" and result[2]["planner"] == "probe"
    assert c.get(f"/v1/jobs/{done['id']}/plot.svg", params={"index": 2}).status_code == 200
    # The plot of the failed item says that it failed, and why.
    failed = c.get(f"/v1/jobs/{done['id']}/plot.svg", params={"index": 1})
    assert failed.status_code == 409, failed.text
    body = failed.json()
    assert body["type"].endswith("job-failed") and body["item_status"] == "failed" and body["index"] == 1
    assert body["error"]["type"].endswith("planner-failed") and "failed on purpose" in body["detail"]
    assert c.get(f"/v1/jobs/{done['id']}/plot.svg", params={"index": 3}).status_code == 404
    too_many = c.post("/v1/jobs", json={"requests": [probe_request()] * 101})
    assert too_many.status_code == 413


def test_unknown_job_is_404(client: TestClient) -> None:
    r = client.get("/v1/jobs/00000000-0000-0000-0000-000000000000")
    assert r.status_code == 404 and r.json()["type"].endswith("not-found")


def test_a_batch_larger_than_the_queue_is_fed_to_it(make_client: Callable[..., TestClient]) -> None:
    # 9 items against a queue of 2 and one worker: accepted (not a 429 that could never come
    # true), fed to the queue as room frees, every item run once.
    c = make_client(workers=1, queue_size=2)
    r = c.post("/v1/jobs", json={"requests": [probe_request(sleep_s=0.05) for _ in range(9)]})
    assert r.status_code == 202, r.text
    done = wait_for(c, r.json()["id"], timeout_s=60)
    assert done["status"] == "succeeded" and [it["status"] for it in done["items"]] == ["succeeded"] * 9
    assert len(c.get(f"/v1/jobs/{done['id']}/result").json()) == 9


def test_jobs_are_validated_before_202(make_client: Callable[..., TestClient]) -> None:
    c = make_client(workers=1, max_output_nodes=1000)
    off_route = probe_request()
    off_route["route"] = {"segments": [{"length_m": 500, "speed_limit_kmh": 50}], "stops": [{"s_m": 900}]}
    unknown = probe_request()
    unknown["planner"] = "simulated-annealing"
    fine_grid = probe_request()
    fine_grid["output_step_m"] = 0.5  # 1800 m / 0.5 m = 3601 points > 1000
    cases = [
        (off_route, "validation", ["body", "route", "stops", 0, "s_m"]),
        (probe_request(speed=3), "validation", ["body", "options", "speed"]),
        (probe_request(sleep_s=-1), "validation", ["body", "options", "sleep_s"]),
        (unknown, "unknown-planner", ["body", "planner"]),
        (fine_grid, "limit-exceeded", ["body", "output_step_m"]),
        ({"requests": [probe_request(), off_route]}, "validation", ["body", "requests", 1, "route", "stops", 0, "s_m"]),
    ]
    for body, slug, loc in cases:
        r = c.post("/v1/jobs", json=body)
        assert r.status_code == 422, r.text
        assert r.json()["type"].endswith(slug) and r.json()["errors"][0]["loc"] == loc, r.text
    two_bad = c.post("/v1/jobs", json={"requests": [off_route, probe_request(), unknown]}).json()
    assert [e["loc"][:3] for e in two_bad["errors"]] == [["body", "requests", 0], ["body", "requests", 2]]
    assert "limit" in c.post("/v1/jobs", json=fine_grid).json() and "ECOPLAN_MAX_OUTPUT_NODES" in c.post(
        "/v1/jobs", json=fine_grid).json()["detail"]
    assert c.get("/v1/jobs").json()["items"] == []  # nothing was stored


def test_status_and_list_read_no_request_or_result(make_client: Callable[..., TestClient]) -> None:
    from sqlalchemy import event

    c = make_client(workers=1)
    job = c.post("/v1/jobs", json=probe_request()).json()
    wait_for(c, job["id"])
    statements: list[str] = []
    engine = c.app.state.store.engine  # type: ignore[attr-defined]

    def record(conn: object, cursor: object, statement: str, *args: object) -> None:
        statements.append(statement)

    event.listen(engine, "before_cursor_execute", record)
    try:
        assert c.get(f"/v1/jobs/{job['id']}").status_code == 200
        assert c.get("/v1/jobs").status_code == 200
    finally:
        event.remove(engine, "before_cursor_execute", record)
    selects = [s for s in statements if s.lstrip().upper().startswith("SELECT")]
    assert selects
    for s in selects:
        columns = s.split("FROM", 1)[0]
        assert "ecoplan_jobs.request," not in columns and "ecoplan_jobs.request " not in columns, s
        assert ".result" not in columns, s


def test_idempotency_keys_of_jobs_stored_before_the_hash_changed(make_client: Callable[..., TestClient]) -> None:
    from app.jobs import legacy_request_hash
    from app.schemas.plan import PlanRequest

    c = make_client(workers=1)
    data = PlanRequest.model_validate(probe_request()).model_dump(mode="json")
    store = c.app.state.store  # type: ignore[attr-defined]
    old, _ = store.create(tenant="public", kind="plan", planner="probe", request=data,
                          request_hash=legacy_request_hash(data), idempotency_key="from-before", status="running")
    r = c.post("/v1/jobs", json=probe_request(), headers={"Idempotency-Key": "from-before"})
    assert r.status_code == 200 and r.json()["id"] == old.id
    other = c.post("/v1/jobs", json=probe_request(sleep_s=0.1), headers={"Idempotency-Key": "from-before"})
    assert other.status_code == 422 and other.json()["type"].endswith("idempotency-mismatch")


def test_a_job_is_validated_with_its_options_in_api_units(make_client: Callable[..., TestClient]) -> None:
    # The lead's speed is `speed_kmh` in the API (`speed_mps` for the planner): the check before 202
    # once estimated with the API's names and refused a valid car-following job.
    c = make_client(workers=1)
    req = {"vehicle": "compact-ev", "route": {"segments": [{"length_m": 400, "speed_limit_kmh": 50}]},
           "planner": "mpc", "output_step_m": 20,
           "options": {"mode": "car_following", "short_term_solver": "qp",
                       "lead_vehicle": {"initial_gap_m": 30, "speed_kmh": 40}}}
    r = c.post("/v1/jobs", json=req)
    assert r.status_code == 202, r.text[:300]
    assert wait_for(c, r.json()["id"], timeout_s=120)["status"] == "succeeded"
    bad = {**req, "options": {**req["options"], "lead_vehicle": {"initial_gap_m": 30, "speed_mps": 11}}}
    r = c.post("/v1/jobs", json=bad)
    assert r.status_code == 422 and "the API gives this value as 'speed_kmh'" in r.json()["errors"][0]["msg"], r.text
