"""The service measured at its front door: requests through the HTTP API of a live server.

Starts ``ecoplan serve`` (SQLite in a temporary directory, the local pool with one worker per
core and its default cost classes) on 127.0.0.1 and measures, as a user sends them (compact-ev,
routes from the cycles, trip time matched to the cycle as by default):

- **requests** (issue 14): one at a time, round trip (a lean keep-alive client: the standard
  library's ``http.client``; httpx's figure beside it) and the solver's ``solve_time_ms`` (median):
  DP WLTC at the paper grid (ds 4 m, dv 0.02 m/s; goal <= 4 s) and at the default grid
  (goal <= 1 s), analytical WLTC (goal <= 5 ms solve, <= 10 ms round trip), MPC long horizon on
  EUDC and WLTC (goal <= 2 s).
- **mixed** (issue 14): 16 keep-alive clients for ``duration_s`` (default 40 s), each request drawn
  at random: 5 % DP (WLTC, default grid), 5 % MPC long horizon (WLTC), 45 % short analytical
  plans, 45 % ``/v1/simulate`` (ECE-15); analytical and simulate p50/p99 (goal p99 <= 100 ms)
  and completed counts per kind, and the same figures for the requests sent after the first
  ``START_S`` (``after_start``: the start is a race of 16 clients sending fast requests at once).
  The clients wait for each answer (closed loop), so the fast requests completed are bounded by
  about 9x the slow ones (a client that drew a DP waits for it).
  ``variants`` adds servers with other pool settings for comparison: ``no_classes``
  (``ECOPLAN_FAST_WORKERS=0``: one FIFO) and ``lend`` (``ECOPLAN_FAST_WORKERS_TAKE_SLOW=true``).
- **throughput** (issue 7): analytical plans and ``/v1/simulate`` at 16 clients for 20 s each,
  with CPU time per request (``psutil``, user + system) of the server process (event loop: HTTP,
  validation, hand-off), of its planner workers and of the client; and the old httpx client.

The load generator runs in a separate process with raw keep-alive HTTP/1.1 connections (asyncio
streams, the request bytes built once), so it costs the 2 shared cores as little as a Python
client can.

``python -m bench http --duration_s 40 --parts requests,mixed,throughput --variants classes``
runs it into ``bench/results.json`` (those are the defaults; ``--repeats N`` caps the repetitions
of the one-at-a-time requests); ``python -m bench.bench_http client
URL SPEC_FILE CLIENTS DURATION_S OUT_FILE`` is the load generator's entry point.
"""

from __future__ import annotations

import asyncio
import http.client
import json
import os
import random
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

from app.live import live_server

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = 16
DURATION_S = 20.0
MIXED_DURATION_S = 40.0
WARMUP_REQUESTS = 16
P99_GOAL_MS = 100.0
START_S = 5.0  # the mixed load's start: every client sends fast requests until it draws a slow one
PLAN_REQUEST: dict[str, Any] = {
    "vehicle": "compact-ev",
    "route": {"segments": [{"length_m": 600, "speed_limit_kmh": 50}]},
    "planner": "analytical",
    "output_step_m": 20,
}
# A cycle driven as recorded is one vectorised evaluation (about a millisecond): this measures the
# HTTP + validation + pool round trip + serialisation overhead.
SIMULATE_REQUEST: dict[str, Any] = {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "output_step_m": 20}


def _cycle_plan(cycle: str, planner: str, options: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"vehicle": "compact-ev", "route": {"cycle": cycle}, "planner": planner, "options": options or {},
            "output_step_m": 50}


def _trace_plan(cycle: str, planner: str) -> dict[str, Any]:
    """The cycle sent as a recorded trace (its samples in the body): nothing a server derives from a
    shipped cycle once (its reference samples, sub-trips, legs) can be reused for it."""
    from solvers.cycles import load_cycle

    c = load_cycle(cycle)
    trace = {"time_s": [float(t) for t in c.time_s], "speed_kmh": [round(float(v) * 3.6, 6) for v in c.speed_mps]}
    return {"vehicle": "compact-ev", "route": {"trace": trace}, "planner": planner, "options": {}, "output_step_m": 50}


DP_DEFAULT_WLTC = _cycle_plan("wltc_class3b", "dp")
MPC_LH_WLTC = _cycle_plan("wltc_class3b", "mpc", {"mode": "long_horizon"})
# name: (request, repetitions, goal on the median round trip in ms, goal on the median solve time in ms)
REQUESTS: dict[str, tuple[dict[str, Any], int, float | None, float | None]] = {
    "dp_wltc_paper_grid": (_cycle_plan("wltc_class3b", "dp", {"ds_m": 4.0, "dv_mps": 0.02}), 3, 4000.0, None),
    "dp_wltc_default_grid": (DP_DEFAULT_WLTC, 3, 1000.0, None),
    "analytical_wltc": (_cycle_plan("wltc_class3b", "analytical"), 9, 10.0, 5.0),
    # The same cycle as a user's recorded trace: no goal of its own, the figure without per-process reuse.
    "analytical_wltc_as_trace": (_trace_plan("wltc_class3b", "analytical"), 9, None, None),
    "mpc_long_horizon_eudc": (_cycle_plan("eudc", "mpc", {"mode": "long_horizon"}), 3, 2000.0, None),
    "mpc_long_horizon_wltc": (MPC_LH_WLTC, 3, 2000.0, None),
}
# The mixed load: (name, path, body, share of the requests).
MIXED: tuple[tuple[str, str, dict[str, Any], float], ...] = (
    ("dp_wltc_default_grid", "/v1/plans", DP_DEFAULT_WLTC, 0.05),
    ("mpc_long_horizon_wltc", "/v1/plans", MPC_LH_WLTC, 0.05),
    ("analytical", "/v1/plans", PLAN_REQUEST, 0.45),
    ("simulate", "/v1/simulate", SIMULATE_REQUEST, 0.45),
)
VARIANTS: dict[str, dict[str, str]] = {
    "classes": {},
    "no_classes": {"ECOPLAN_FAST_WORKERS": "0"},
    "lend": {"ECOPLAN_FAST_WORKERS_TAKE_SLOW": "true"},
}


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


async def _raw_load(url: str, scenarios: list[dict[str, Any]], clients: int, duration_s: float,
                    seed: int = 14) -> dict[str, dict[str, Any]]:
    """``clients`` keep-alive connections, each sending a POST as soon as the last answer is in:
    of ``scenarios`` (``name``, ``path``, ``body``, ``share``) one drawn at random by its share.
    Figures per scenario name."""
    u = urlsplit(url)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    names = [sc["name"] for sc in scenarios]
    shares = [float(sc.get("share", 1.0)) for sc in scenarios]
    requests = {sc["name"]: (f"POST {sc['path']} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json"
                             f"\r\nContent-Length: {len(sc['body'])}\r\n\r\n").encode() + sc["body"].encode()
                for sc in scenarios}
    latencies: dict[str, list[float]] = {n: [] for n in names}
    started_s: dict[str, list[float]] = {n: [] for n in names}  # when each answered request was sent
    solve_ms: dict[str, list[float]] = {n: [] for n in names}
    errors: dict[str, dict[str, int]] = {n: {} for n in names}

    async def one(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, name: str) -> tuple[int, bytes]:
        writer.write(requests[name])
        head = await reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        length = 0
        for line in head.split(b"\r\n")[1:]:
            key, _, value = line.partition(b":")
            if key.strip().lower() == b"content-length":
                length = int(value)
        return status, await reader.readexactly(length)

    window = {"start": 0.0, "stop": 0.0}
    ready = [0]
    opened = asyncio.Event()

    async def client(i: int, warmup: int) -> None:
        rng = random.Random(seed * 1000 + i)
        fast = min(range(len(names)), key=lambda k: len(requests[names[k]]))  # warm-up: the smallest request
        reader, writer = await asyncio.open_connection(host, port, limit=2**24)
        try:
            for _ in range(warmup):
                await one(reader, writer, names[fast])
            # The timed window opens once every connection is warm, for all of them at once.
            ready[0] += 1
            if ready[0] == clients:
                window["start"] = time.perf_counter()
                window["stop"] = window["start"] + duration_s
                opened.set()
            await opened.wait()
            while time.perf_counter() < window["stop"]:
                name = rng.choices(names, shares)[0]
                t0 = time.perf_counter()
                status, data = await one(reader, writer, name)
                dt = (time.perf_counter() - t0) * 1e3
                if status == 200:
                    latencies[name].append(dt)
                    started_s[name].append(t0 - window["start"])
                    # Only the solve time is read, without parsing the whole answer.
                    k = data.find(b'"solve_time_ms":')
                    if k >= 0:
                        end = k + 16
                        while data[end:end + 1] not in (b",", b"}"):
                            end += 1
                        solve_ms[name].append(float(data[k + 16:end]))
                else:
                    errors[name][str(status)] = errors[name].get(str(status), 0) + 1
        finally:
            writer.close()

    await asyncio.gather(*(client(i, max(1, WARMUP_REQUESTS // clients)) for i in range(clients)))
    elapsed = time.perf_counter() - window["start"]
    out = {n: _figures(latencies[n], solve_ms[n], errors[n], elapsed) for n in names}
    for n in names:
        # The same figures for the requests sent after the first START_S of the window, and how many
        # were sent within it (the mixed load's start: see _mixed).
        late = [dt for dt, t in zip(latencies[n], started_s[n], strict=True) if t >= START_S]
        out[n]["after_start"] = {"after_s": START_S, "requests_ok": len(late), "latency_ms_p50": _pct(late, 50),
                                 "latency_ms_p99": _pct(late, 99), "latency_ms_max": max(late, default=float("nan"))}
        out[n]["requests_ok_in_start"] = len(latencies[n]) - len(late)
    return out


def _client_main(argv: list[str]) -> int:
    url, spec_file, clients, duration, out_file = argv
    scenarios = json.loads(Path(spec_file).read_text())
    res: dict[str, Any] = asyncio.run(_raw_load(url, scenarios, int(clients), float(duration)))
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


def _cpu_figures(server: psutil.Process, load: Any) -> tuple[Any, dict[str, Any]]:
    """Run ``load() -> (figures, client_cpu_s, requests)``; the figures and the CPU per request of
    server, workers and client."""
    own0, rest0 = _tree_cpu_s(server)
    wall0 = time.perf_counter()
    figures, client_cpu_s, n = load()
    wall = time.perf_counter() - wall0
    own1, rest1 = _tree_cpu_s(server)
    n = max(1, n)
    # Warm-up requests are in the CPU totals too; they are few (16 of thousands).
    return figures, {
        "cpu_ms_per_request": {"server_process": (own1 - own0) / n * 1e3, "planner_workers": (rest1 - rest0) / n * 1e3,
                               "client": client_cpu_s / n * 1e3},
        "cpu_busy_cores": {"server_process": (own1 - own0) / wall, "planner_workers": (rest1 - rest0) / wall,
                           "client": client_cpu_s / wall},
    }


def _measured(server: psutil.Process, load: Any) -> dict[str, Any]:
    """One scenario's figures with the CPU per request of server, workers and client."""
    figures, cpu = _cpu_figures(server, load)
    return {**figures, **cpu}


def _done(figures: dict[str, Any]) -> int:
    return int(figures["requests_ok"] + sum(figures["errors"].values()))


def _raw_client(url: str, scenarios: list[tuple[str, str, dict[str, Any], float]], duration_s: float,
                single: bool = True) -> Any:
    """The load generator in its own process; with ``single`` the one scenario's figures."""
    def load() -> tuple[dict[str, Any], float, int]:
        with tempfile.TemporaryDirectory() as tmp:
            spec_file, out_file = Path(tmp) / "spec.json", Path(tmp) / "out.json"
            spec_file.write_text(json.dumps([{"name": n, "path": p, "body": json.dumps(b), "share": w}
                                             for n, p, b, w in scenarios]))
            client = subprocess.Popen([sys.executable, "-m", "bench.bench_http", "client", url, str(spec_file),
                                       str(CLIENTS), str(duration_s), str(out_file)], cwd=ROOT,
                                      env={**os.environ, "PYTHONPATH": str(ROOT)})
            if client.wait() != 0:
                raise RuntimeError("the load generator failed")
            res = json.loads(out_file.read_text())
            cpu = float(res.pop("client_cpu_s"))
            n = sum(_done(f) for f in res.values())
            return (res[scenarios[0][0]] if single else res), cpu, n

    return load


def _httpx_client(url: str, path: str, body: dict[str, Any]) -> Any:
    def load() -> tuple[dict[str, Any], float, int]:
        me = psutil.Process()
        c0 = _cpu_s(me)
        res = asyncio.run(_httpx_load(url, path, body))
        return res, _cpu_s(me) - c0, _done(res)

    return load


def _follow_job(client: httpx.Client, job_id: str) -> httpx.Response:
    """Poll a job until it ends; its result (or the last status answer when it failed)."""
    while True:
        r = client.get(f"/v1/jobs/{job_id}")
        if r.status_code != 200 or r.json()["status"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.05)
    return client.get(f"/v1/jobs/{job_id}/result") if r.status_code == 200 and r.json()["status"] == "succeeded" \
        else r


def _lean_post(conn: http.client.HTTPConnection, path: str, body: bytes) -> tuple[int, bytes]:
    """One POST on a keep-alive stdlib connection: the status and the whole body (bytes)."""
    conn.request("POST", path, body=body, headers={"Content-Type": "application/json"})
    resp = conn.getresponse()
    return resp.status, resp.read()


def _one_by_one(url: str, repeats: int | None = None) -> dict[str, Any]:
    """Each request of :data:`REQUESTS` alone, one at a time (``repeats``: at most this many of
    each, after the first): round trip and solver figures.

    The round trip is timed with a lean client (the standard library's keep-alive
    ``http.client``: request sent to the last body byte received), so it is the service's time and
    not a Python client's; ``round_trip_ms_median_httpx`` is the same request through httpx, whose
    own parsing of a large body adds a few ms on this machine."""
    out: dict[str, Any] = {}
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname or "127.0.0.1", parts.port or 80, timeout=300)
    with httpx.Client(base_url=url, timeout=300) as client:
        for name, (body, reps, goal_ms, goal_solve_ms) in REQUESTS.items():
            reps = min(reps, repeats) if repeats else reps
            raw = json.dumps(body).encode()
            trips: list[float] = []
            trips_httpx: list[float] = []
            solves: list[float] = []
            solver: dict[str, Any] = {}
            errors: list[str] = []
            via_job = 0
            for k in range(reps + 1):  # the first warms the connection and the caches: not counted
                t0 = time.perf_counter()
                status, data = _lean_post(conn, "/v1/plans", raw)
                dt = (time.perf_counter() - t0) * 1e3
                answer = json.loads(data) if data else {}
                if status == 504 and answer.get("job_id"):
                    # Past sync_timeout_s the plan continues as a job: wait for it as a user would (and
                    # so the next request does not queue behind it).
                    via_job += 1
                    r = _follow_job(client, answer["job_id"])
                    dt = (time.perf_counter() - t0) * 1e3
                    status, answer = r.status_code, (r.json() if r.status_code == 200 else {})
                if status != 200 or "solver" not in answer:  # an error, or a job that failed
                    errors.append(f"{status}: {data[:300]!r}")
                    continue
                solver = answer["solver"]
                if k > 0:
                    trips.append(dt)
                    solves.append(float(solver["solve_time_ms"]))
                if k > 0 and goal_ms is not None and goal_ms <= 100.0:  # the fast request: httpx beside it
                    t0 = time.perf_counter()
                    r = client.post("/v1/plans", json=body)
                    if r.status_code == 200:
                        trips_httpx.append((time.perf_counter() - t0) * 1e3)
            row: dict[str, Any] = {
                "requests": len(trips),
                "round_trip_ms_median": statistics.median(trips) if trips else None,
                "solve_time_ms_median": statistics.median(solves) if solves else None,
                "round_trip_ms": [round(t, 2) for t in trips],
                "iterations": solver.get("iterations"),
                "passes": (solver.get("extras") or {}).get("passes"),
                "errors": errors,
                "answered_as_job": via_job,
                "goal_round_trip_ms": goal_ms,
                "client": "http.client (stdlib, keep-alive)",
            }
            if trips_httpx:
                row["round_trip_ms_median_httpx"] = statistics.median(trips_httpx)
            if goal_solve_ms is not None:
                row["goal_solve_time_ms"] = goal_solve_ms
            row["goal_met"] = bool(trips) and (goal_ms is None or row["round_trip_ms_median"] <= goal_ms) and (
                goal_solve_ms is None or row["solve_time_ms_median"] <= goal_solve_ms)
            out[name] = row
    conn.close()
    return out


def _mixed(url: str, server: psutil.Process, duration_s: float) -> dict[str, Any]:
    figures, cpu = _cpu_figures(server, _raw_client(url, list(MIXED), duration_s, single=False))
    fast = [figures[n]["latency_ms_p99"] for n in ("analytical", "simulate")]
    after = [figures[n]["after_start"]["latency_ms_p99"] for n in ("analytical", "simulate")]
    return {
        "clients": CLIENTS,
        "duration_s": duration_s,
        "shares": {n: w for n, _, _, w in MIXED},
        "by_request": figures,
        "completed": {n: f["requests_ok"] for n, f in figures.items()},
        "fast_p99_ms": max(fast),
        "p99_goal_ms": P99_GOAL_MS,
        "p99_goal_met": max(fast) <= P99_GOAL_MS,
        # The clients wait for each answer, so within the first seconds all 16 send fast requests at
        # once (a client leaves that race when it draws a DP or MPC request, which holds it up to
        # sync_timeout_s); over half the fast requests of a run are sent then (measured: 316 of 557
        # in the first 5 s of a 30 s run, 215 of 417 in the first second of another). Their queueing
        # at up to 16-fold concurrency, not waiting behind dear work, sets the p99 above (the 12
        # longest waits of a traced run all began within 0.2 s of the start): the figures after
        # START_S say what the rest saw.
        "fast_p99_ms_after_start": max(after),
        **cpu,
    }


def _throughput(url: str, server: psutil.Process) -> dict[str, Any]:
    plans = _measured(server, _raw_client(url, [("analytical", "/v1/plans", PLAN_REQUEST, 1.0)], DURATION_S))
    plans_httpx = _measured(server, _httpx_client(url, "/v1/plans", PLAN_REQUEST))
    simulate = _measured(server, _raw_client(url, [("simulate", "/v1/simulate", SIMULATE_REQUEST, 1.0)],
                                             DURATION_S))
    # What the CPU cost alone allows on 2 cores of our own: at most 2000 / (CPU ms per request)
    # requests per second, so by Little's law a mean latency of at least 16 clients / that rate.
    # Derived from the measured CPU per request, not measured (the cores here are shared).
    cpu_ms = sum(plans["cpu_ms_per_request"].values())
    ceiling_rps = 2 * 1e3 / cpu_ms
    return {
        "clients": CLIENTS,
        "duration_s": DURATION_S,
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


def run(duration_s: float = MIXED_DURATION_S, parts: str = "requests,mixed,throughput",
        variants: str = "classes", repeats: int = 0) -> dict[str, Any]:
    """``parts`` (comma-separated: ``requests``, ``mixed``, ``throughput``) against a live server
    with the default settings; the mixed load (``duration_s`` long) also against a server for each
    further name in ``variants`` (:data:`VARIANTS`); ``repeats`` > 0 caps the repetitions of each
    one-at-a-time request. Figures in ms, requests per second, CPU ms."""
    wanted = {p.strip() for p in parts.split(",") if p.strip()}
    names = [v.strip() for v in variants.split(",") if v.strip()]
    unknown = (wanted - {"requests", "mixed", "throughput"}) | (set(names) - set(VARIANTS))
    if unknown:
        raise ValueError(f"unknown parts or variants: {sorted(unknown)}")
    out: dict[str, Any] = {"workers": os.cpu_count() or 1, "machine_load_1min_before": os.getloadavg()[0]}
    for variant in names or ["classes"]:
        env = {"ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_QUEUE_SIZE": "256", **VARIANTS[variant]}
        # Every worker warms every planner family up before it is ready (a few s of CPU; far longer on
        # a loaded machine).
        with tempfile.TemporaryDirectory() as data, live_server({**env, "ECOPLAN_DATA_DIR": data},
                                                                ready_timeout_s=300) as (url, proc):
            server = psutil.Process(proc.pid)
            if variant == "classes":
                if "requests" in wanted:
                    out["requests"] = _one_by_one(url, repeats or None)
                if "throughput" in wanted:
                    out["throughput"] = _throughput(url, server)
            if "mixed" in wanted:
                out.setdefault("mixed", {})[variant] = {"settings": VARIANTS[variant],
                                                        **_mixed(url, server, float(duration_s))}
    out["machine_load_1min_after"] = os.getloadavg()[0]
    out["note"] = ("Measured on the shared 2-core machine while other sessions ran (machine_load_* is the "
                   "1-minute load average): latencies include queueing for the CPU. requests: one at a time, the "
                   "first of each kind not counted. mixed: the analytical and simulate p99 are the goal's figures.")
    return out


if __name__ == "__main__":
    if sys.argv[1:2] == ["client"]:
        sys.exit(_client_main(sys.argv[2:]))
    print(json.dumps(run(), indent=2))
