"""HTTP throughput and latency of the service (issue 7): analytical plans at 16 concurrent clients.

Starts ``ecoplan serve`` (SQLite in a temporary directory, the local pool with one worker per
core), warms it up, then keeps 16 clients busy for a fixed time. The load generator runs in a
separate process with 16 raw keep-alive HTTP/1.1 connections (asyncio streams, the request bytes
built once), so it costs the 2 shared cores as little as a Python client can; for comparison the
old generator (httpx ``AsyncClient``) is run too. Reports throughput, p50/p99/max latency, the
planner's own solve time, and CPU time per request (``psutil``, user + system) of the server
process (event loop: HTTP, validation, hand-off), of its planner workers and of the client, so
that what the server alone costs is visible. A run of ``/v1/simulate`` (about a millisecond of
evaluation) measures the HTTP + pool overhead alone. Goal (issue 7): p99 <= 100 ms for
analytical plans.

``python -m bench.bench_http client URL PATH BODY_FILE CLIENTS DURATION_S OUT_FILE`` is the load
generator's entry point (the benchmark starts it).
"""

from __future__ import annotations

import asyncio
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = 16
DURATION_S = 20.0
WARMUP_REQUESTS = 16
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


def _figures(latencies_ms: list[float], solve_ms: list[float], errors: dict[str, int],
             elapsed_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "requests_ok": len(latencies_ms),
        "errors": errors,
        "throughput_rps": len(latencies_ms) / elapsed_s,
        "latency_ms_p50": _pct(latencies_ms, 50),
        "latency_ms_p99": _pct(latencies_ms, 99),
        "latency_ms_max": max(latencies_ms, default=float("nan")),
    }
    if solve_ms:
        out["solve_time_ms_median"] = statistics.median(solve_ms)
        out["solve_time_ms_p99"] = _pct(solve_ms, 99)
    return out


# --- the light load generator (its own process) ---------------------------------------------------


async def _raw_load(url: str, path: str, body: bytes, clients: int, duration_s: float) -> dict[str, Any]:
    """``clients`` keep-alive connections, each sending the same POST as soon as the last answer is in."""
    u = urlsplit(url)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    request = (f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json\r\n"
               f"Content-Length: {len(body)}\r\n\r\n").encode() + body
    latencies: list[float] = []
    solve_ms: list[float] = []
    errors: dict[str, int] = {}

    async def one(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> tuple[int, bytes]:
        writer.write(request)
        head = await reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        length = 0
        for line in head.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        return status, await reader.readexactly(length)

    window = {"start": 0.0, "stop": 0.0}
    ready = [0]
    opened = asyncio.Event()

    async def client(warmup: int) -> None:
        reader, writer = await asyncio.open_connection(host, port)
        try:
            for _ in range(warmup):
                await one(reader, writer)
            # The timed window opens once every connection is warm, for all of them at once.
            ready[0] += 1
            if ready[0] == clients:
                window["start"] = time.perf_counter()
                window["stop"] = window["start"] + duration_s
                opened.set()
            await opened.wait()
            while time.perf_counter() < window["stop"]:
                t0 = time.perf_counter()
                status, data = await one(reader, writer)
                dt = (time.perf_counter() - t0) * 1e3
                if status == 200:
                    latencies.append(dt)
                    # Only the solve time is read, without parsing the whole answer.
                    k = data.find(b'"solve_time_ms":')
                    if k >= 0:
                        end = k + 16
                        while data[end:end + 1] not in (b",", b"}"):
                            end += 1
                        solve_ms.append(float(data[k + 16:end]))
                else:
                    errors[str(status)] = errors.get(str(status), 0) + 1
        finally:
            writer.close()

    await asyncio.gather(*(client(max(1, WARMUP_REQUESTS // clients)) for _ in range(clients)))
    return _figures(latencies, solve_ms, errors, time.perf_counter() - window["start"])


def _client_main(argv: list[str]) -> int:
    url, path, body_file, clients, duration, out_file = argv
    body = Path(body_file).read_bytes()
    res = asyncio.run(_raw_load(url, path, body, int(clients), float(duration)))
    res["client_cpu_s"] = time.process_time()  # the whole client process, start-up included
    Path(out_file).write_text(json.dumps(res))
    return 0


# --- the old load generator (httpx, in the benchmark's process) ----------------------------------


async def _httpx_load(url: str, path: str, body: dict[str, Any]) -> dict[str, Any]:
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
    return _figures(latencies, solve_ms, errors, elapsed)


# --- the benchmark ------------------------------------------------------------------------------


def _cpu_s(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return float(t.user + t.system)


def _tree_cpu_s(server: psutil.Process) -> tuple[float, float]:
    """CPU seconds of the server process itself and of all its descendants (forkserver, workers)."""
    own = _cpu_s(server)
    rest = 0.0
    for child in server.children(recursive=True):
        try:
            t = child.cpu_times()
            # A worker's finished children are not ours; its own time is what it used for us.
            rest += float(t.user + t.system)
        except psutil.Error:
            pass
    return own, rest


def _start_server(port: int, data_dir: str, extra_env: dict[str, str]) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ECOPLAN_DATA_DIR": data_dir, "ECOPLAN_LOG_LEVEL": "warning",
           "ECOPLAN_QUEUE_SIZE": "256", **extra_env}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline or proc.poll() is not None:
            proc.kill()
            raise RuntimeError("the server did not start")
        time.sleep(0.2)


def _measured(server: psutil.Process, load: Any) -> dict[str, Any]:
    """Run ``load() -> (figures, client_cpu_s)`` and add CPU per request of server, workers and client."""
    own0, rest0 = _tree_cpu_s(server)
    wall0 = time.perf_counter()
    figures, client_cpu_s = load()
    wall = time.perf_counter() - wall0
    own1, rest1 = _tree_cpu_s(server)
    n = max(1, figures["requests_ok"] + sum(figures["errors"].values()))
    figures["cpu_ms_per_request"] = {
        "server_process": (own1 - own0) / n * 1e3,
        "planner_workers": (rest1 - rest0) / n * 1e3,
        "client": client_cpu_s / n * 1e3,
    }
    # Warm-up requests are in the CPU totals too; they are few (16 of thousands).
    figures["cpu_busy_cores"] = {"server_process": (own1 - own0) / wall, "planner_workers": (rest1 - rest0) / wall,
                                 "client": client_cpu_s / wall}
    return figures


def _raw_client(url: str, path: str, body: dict[str, Any]) -> Any:
    def load() -> tuple[dict[str, Any], float]:
        with tempfile.TemporaryDirectory() as tmp:
            body_file, out_file = Path(tmp) / "body.json", Path(tmp) / "out.json"
            body_file.write_text(json.dumps(body))
            client = subprocess.Popen([sys.executable, "-m", "bench.bench_http", "client", url, path, str(body_file),
                                   str(CLIENTS), str(DURATION_S), str(out_file)], cwd=ROOT,
                                  env={**os.environ, "PYTHONPATH": str(ROOT)})
            if client.wait() != 0:
                raise RuntimeError("the load generator failed")
            res = json.loads(out_file.read_text())
            return res, float(res.pop("client_cpu_s"))

    return load


def _httpx_client(url: str, path: str, body: dict[str, Any]) -> Any:
    def load() -> tuple[dict[str, Any], float]:
        me = psutil.Process()
        c0 = _cpu_s(me)
        res = asyncio.run(_httpx_load(url, path, body))
        return res, _cpu_s(me) - c0

    return load


def run() -> dict[str, Any]:
    """The scenarios against one live server; figures in ms, requests per second and CPU ms per request."""
    port = 18000 + os.getpid() % 1000
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as data:
        proc = _start_server(port, data, {})
        try:
            server = psutil.Process(proc.pid)
            workers = os.cpu_count() or 1
            plans = _measured(server, _raw_client(url, "/v1/plans", PLAN_REQUEST))
            plans_httpx = _measured(server, _httpx_client(url, "/v1/plans", PLAN_REQUEST))
            simulate = _measured(server, _raw_client(url, "/v1/simulate", SIMULATE_REQUEST))
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    # What the CPU cost alone allows on 2 cores of our own: at most 2000 / (CPU ms per request)
    # requests per second, so by Little's law a mean latency of at least 16 clients / that rate.
    # Derived from the measured CPU per request, not measured (the cores here are shared).
    cpu_ms = sum(plans["cpu_ms_per_request"].values())
    ceiling_rps = 2 * 1e3 / cpu_ms
    return {
        "clients": CLIENTS,
        "duration_s": DURATION_S,
        "workers": workers,
        "analytical_cpu_ms_per_request_total": cpu_ms,
        "analytical_cpu_bound_ceiling_rps_on_2_cores": ceiling_rps,
        "analytical_min_mean_latency_ms_at_ceiling": CLIENTS / ceiling_rps * 1e3,
        "analytical_plans": plans,
        "analytical_plans_httpx_client": plans_httpx,
        "simulate_ece15": simulate,
        "p99_goal_ms": P99_GOAL_MS,
        "p99_goal_met": plans["latency_ms_p99"] <= P99_GOAL_MS,
        "note": "analytical_plans and simulate_ece15: raw keep-alive client in its own process; "
        "analytical_plans_httpx_client: the httpx client in the benchmark's process (heavier, shares the cores). "
        "The 2 cores are shared by server, workers and client (and other sessions; cpu_busy_cores says how much "
        "of them the benchmark got): latency is queueing behind the CPU; cpu_ms_per_request says what each part "
        "costs, and the analytical_*ceiling* figures what that cost allows on 2 cores of our own.",
    }


if __name__ == "__main__":
    if sys.argv[1:2] == ["client"]:
        sys.exit(_client_main(sys.argv[2:]))
    print(json.dumps(run(), indent=2))
