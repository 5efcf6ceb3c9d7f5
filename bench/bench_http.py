"""HTTP throughput and latency of the service (issue 7): analytical plans at 16 concurrent clients.

Starts ``ecoplan serve`` (SQLite in a temporary directory, the local pool with one worker per
core), warms it up, then keeps 16 clients busy for a fixed time. Reports throughput, p50/p99
latency and the planner's own solve time, so that the service overhead (latency minus queueing
and solve time) is visible. A second run does the same with ``/v1/simulate`` (no planner), which
measures the HTTP + pool overhead alone. Goal (issue 7): p99 <= 100 ms for analytical plans.
"""

from __future__ import annotations

import asyncio
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = 16
DURATION_S = 20.0
WARMUP_REQUESTS = 8
P99_GOAL_MS = 100.0
PLAN_REQUEST: dict[str, Any] = {
    "vehicle": "compact-ev",
    "route": {"segments": [{"length_m": 600, "speed_limit_kmh": 50}]},
    "planner": "analytical",
    "output_step_m": 20,
}
# A cycle driven as recorded is one vectorised evaluation (about a millisecond): this measures the
# HTTP + validation + pool round trip + serialisation overhead.
SIMULATE_REQUEST: dict[str, Any] = {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "output_step_m": 20}


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    k = min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))
    return s[k]


async def _load(url: str, path: str, body: dict[str, Any]) -> dict[str, Any]:
    latencies: list[float] = []
    solve_ms: list[float] = []
    errors: dict[str, int] = {}
    limits = httpx.Limits(max_connections=CLIENTS, max_keepalive_connections=CLIENTS)
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
        for _ in range(WARMUP_REQUESTS):
            (await client.post(path, json=body)).raise_for_status()
        stop_at = time.perf_counter() + DURATION_S

        async def one_client() -> None:
            while time.perf_counter() < stop_at:
                t0 = time.perf_counter()
                r = await client.post(path, json=body)
                dt = time.perf_counter() - t0
                if r.status_code == 200:
                    latencies.append(dt * 1e3)
                    solver = r.json().get("solver")
                    if solver:
                        solve_ms.append(float(solver["solve_time_ms"]))
                else:
                    errors[str(r.status_code)] = errors.get(str(r.status_code), 0) + 1

        t_start = time.perf_counter()
        await asyncio.gather(*(one_client() for _ in range(CLIENTS)))
        elapsed = time.perf_counter() - t_start
    out: dict[str, Any] = {
        "requests_ok": len(latencies),
        "errors": errors,
        "throughput_rps": len(latencies) / elapsed,
        "latency_ms_p50": _pct(latencies, 50),
        "latency_ms_p99": _pct(latencies, 99),
        "latency_ms_max": max(latencies, default=float("nan")),
    }
    if solve_ms:
        out["solve_time_ms_median"] = statistics.median(solve_ms)
        out["solve_time_ms_p99"] = _pct(solve_ms, 99)
    return out


def run() -> dict[str, Any]:
    """Both scenarios against one live server; figures in ms and requests per second."""
    port = 18000 + os.getpid() % 1000
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as data:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "ECOPLAN_DATA_DIR": data, "ECOPLAN_LOG_LEVEL": "warning",
               "ECOPLAN_QUEUE_SIZE": "256"}
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the server did not start")
                time.sleep(0.2)
            workers = httpx.get(url + "/metrics").status_code and (os.cpu_count() or 1)
            plans = asyncio.run(_load(url, "/v1/plans", PLAN_REQUEST))
            simulate = asyncio.run(_load(url, "/v1/simulate", SIMULATE_REQUEST))
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    return {
        "clients": CLIENTS,
        "duration_s": DURATION_S,
        "workers": workers,
        "analytical_plans": plans,
        "simulate_ece15": simulate,
        "p99_goal_ms": P99_GOAL_MS,
        "p99_goal_met": plans["latency_ms_p99"] <= P99_GOAL_MS,
        "note": "with 2 workers and ~100+ ms of solve per plan, 16 concurrent clients queue ~8 deep; latency is "
        "queueing + solve. simulate_ece15 shows the HTTP + pool overhead alone.",
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
