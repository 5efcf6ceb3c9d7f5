"""Soak under faults (issue 13): mixed traffic at 16 clients while workers are killed and the
database connections are cut; nothing may be lost, stranded or answered with a server error.

A live ``ecoplan serve`` (2 local workers) keeps its jobs in the machine's PostgreSQL, reached
through a TCP proxy (``tests/app/faults.py``) so that the cuts are real. For ``SOAK_DURATION_S``
seconds (600 in ``make bench``; ``python -m bench.bench_soak 60`` for a quick check) 16 clients
send a mix: synchronous analytical plans and simulations, single-plan and batch jobs (analytical
and a probe planner that sleeps), status and list polls, result and plot fetches, cancels,
invalid requests and requests far over the cost limits (refused with 422 before any work). Meanwhile:

- a planner worker process is killed (SIGKILL) every tenth of the run (every minute in 10);
- the database is cut twice, at a third and at two thirds of the run, for ``CUT_S`` each: first
  refused (a stopped server), then swallowed (a vanished host: connects hang until their timeout);
- ``/healthz`` is probed every 0.2 s by a process of its own (:func:`probe_healthz`: one keep-alive
  connection, blocking calls), as a load balancer would, so that the figure is the server's
  answer time and not the lag of the 16 clients' event loop; the same probe from that loop is
  kept for comparison (``healthz_in_client_loop``).

After the traffic stops, every accepted job must reach a final state within ``SETTLE_S`` without
a restart (none stranded) and be known to the server (none lost). Goals: 0 lost or stranded jobs,
0 5xx other than 503 within a cut (plus ``CUT_GRACE_S``), server and worker RSS growth < 10 %
after the warm-up (the first fifth of the run), ``/healthz`` p99 <= 100 ms.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import psutil

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from app.live import live_server  # noqa: E402 - after the path is set
from tests.app.faults import PG_URL, TcpProxy, pg_reachable  # noqa: E402

CLIENTS = 16
DURATION_S = float(os.environ.get("SOAK_DURATION_S", "600"))
CUT_S = 6.0
CUT_GRACE_S = 8.0  # requests that started during a cut may answer 503 a little after it
SETTLE_S = 180.0
WARMUP_SHARE = 0.2
THINK_S = (0.02, 0.2)  # a client's pause between requests
RSS_GOAL = 0.10
HEALTHZ_P99_GOAL_MS = 100.0
SEED = 13

ROUTE = {"segments": [{"length_m": 600, "speed_limit_kmh": 50}, {"length_m": 900, "speed_limit_kmh": 70,
                                                                 "grade_pct": 1.5}],
         "stops": [{"s_m": 600, "dwell_s": 5}]}
PLAN = {"vehicle": "compact-ev", "route": ROUTE, "planner": "analytical", "output_step_m": 20}
SIMULATE = {"vehicle": "compact-ev", "route": {"cycle": "ece15"}, "output_step_m": 20}
INVALID = {"vehicle": "compact-ev", "route": {"segments": [{"length_m": -5, "speed_limit_kmh": 50}]},
           "planner": "analytical"}
# Far over the operator limits (a DP grid of ~1e11 cells): refused with 422 before any work.
TOO_COSTLY = {**PLAN, "planner": "dp", "options": {"ds_m": 0.01, "dv_mps": 0.001}}


def _probe(sleep_s: float) -> dict[str, Any]:
    return {**PLAN, "planner": "probe", "options": {"sleep_s": sleep_s}}


def probe_healthz(url: str, interval_s: float, duration_s: float) -> dict[str, Any]:
    """``GET /healthz`` every ``interval_s`` for ``duration_s`` on one keep-alive connection:
    the answer times (ms) and the failures (a new connection after each)."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(url)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    request = f"GET /healthz HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode()
    times: list[float] = []
    failures: Counter[str] = Counter()
    sock: socket.socket | None = None
    stop_at = time.monotonic() + duration_s
    while time.monotonic() < stop_at:
        t0 = time.perf_counter()
        try:
            if sock is None:
                sock = socket.create_connection((host, port), timeout=30)
            sock.sendall(request)
            data = b""
            while b"\r\n\r\n" not in data:
                chunk = sock.recv(65536)
                if not chunk:
                    raise ConnectionError("closed")
                data += chunk
            head, _, body = data.partition(b"\r\n\r\n")
            length = next((int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")[1:]
                           if line.lower().startswith(b"content-length:")), 0)
            while len(body) < length:
                chunk = sock.recv(65536)
                if not chunk:
                    raise ConnectionError("closed")
                body += chunk
            if head[9:12] == b"200":
                times.append((time.perf_counter() - t0) * 1e3)
            else:
                failures[f"status {head[9:12].decode()}"] += 1
        except OSError as exc:
            failures[type(exc).__name__] += 1
            if sock is not None:
                sock.close()
            sock = None
        time.sleep(interval_s)
    if sock is not None:
        sock.close()
    return {"times_ms": times, "failures": dict(failures)}


def _percentiles(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    if not v:
        return {"probes": 0, "p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {"probes": len(v), "p50_ms": v[len(v) // 2], "p99_ms": v[min(len(v) - 1, int(0.99 * len(v)))],
            "max_ms": v[-1]}


class Soak:
    """The traffic, the faults and the bookkeeping of one run."""

    def __init__(self, url: str, duration_s: float) -> None:
        self.url = url
        self.duration_s = duration_s
        self.rng = random.Random(SEED)
        self.t0 = 0.0
        self.statuses: Counter[str] = Counter()
        self.server_errors: list[dict[str, Any]] = []
        self.transport_errors: Counter[str] = Counter()
        self.cuts: list[tuple[float, float]] = []
        self.jobs: list[str] = []
        self.healthz_ms: list[float] = []
        self.latency_ms: dict[str, list[float]] = {}
        self.kills = 0
        self.stop = False

    def _now(self) -> float:
        return time.monotonic() - self.t0

    def _in_cut(self, t_start: float, t_end: float) -> bool:
        return any(t_end >= a and t_start <= b + CUT_GRACE_S for a, b in self.cuts)

    async def _call(self, client: httpx.AsyncClient, op: str, method: str, path: str,
                    body: Any = None) -> httpx.Response | None:
        t_start = self._now()
        try:
            r = await client.request(method, path, json=body)
        except httpx.HTTPError as exc:
            self.transport_errors[f"{op}: {type(exc).__name__}"] += 1
            return None
        t_end = self._now()
        self.statuses[f"{op} {r.status_code}"] += 1
        self.latency_ms.setdefault(op, []).append((t_end - t_start) * 1e3)
        if r.status_code >= 500:  # judged at the end, against the cuts' windows
            self.server_errors.append({"op": op, "status": r.status_code, "t_s": round(t_start, 2),
                                       "t_end_s": round(t_end, 2), "body": r.text[:300]})
        return r

    def unexpected_5xx(self) -> list[dict[str, Any]]:
        """The 5xx answers other than a 503 to a request that overlapped a cut (or its grace)."""
        return [e for e in self.server_errors
                if not (e["status"] == 503 and self._in_cut(e["t_s"], e["t_end_s"]))]

    async def client(self, client: httpx.AsyncClient) -> None:
        ops = ["plan", "simulate", "job", "batch", "status", "list", "result", "plot", "cancel", "invalid",
               "too_costly"]
        weights = [30, 12, 14, 4, 20, 4, 8, 1, 2, 5, 2]
        while not self.stop:
            op = self.rng.choices(ops, weights)[0]
            known = self.jobs[-200:]
            if op == "plan":
                await self._call(client, op, "POST", "/v1/plans", PLAN)
            elif op == "simulate":
                await self._call(client, op, "POST", "/v1/simulate", SIMULATE)
            elif op in ("job", "batch"):
                if op == "job":
                    body: Any = PLAN if self.rng.random() < 0.5 else _probe(self.rng.uniform(0.05, 0.6))
                else:
                    body = {"requests": [PLAN if self.rng.random() < 0.5 else _probe(self.rng.uniform(0.05, 0.3))
                                         for _ in range(self.rng.randint(2, 8))]}
                r = await self._call(client, op, "POST", "/v1/jobs", body)
                if r is not None and r.status_code == 202:
                    self.jobs.append(r.json()["id"])
            elif op == "status" and known:
                await self._call(client, op, "GET", f"/v1/jobs/{self.rng.choice(known)}")
            elif op == "list":
                await self._call(client, op, "GET", "/v1/jobs?limit=20")
            elif op == "result" and known:
                await self._call(client, op, "GET", f"/v1/jobs/{self.rng.choice(known)}/result")
            elif op == "plot" and known:
                await self._call(client, op, "GET", f"/v1/jobs/{self.rng.choice(known)}/plot.svg")
            elif op == "cancel" and known:
                await self._call(client, op, "DELETE", f"/v1/jobs/{self.rng.choice(known)}")
            elif op == "invalid":
                await self._call(client, op, "POST", "/v1/plans", INVALID)
            elif op == "too_costly":
                await self._call(client, op, "POST", "/v1/plans" if self.rng.random() < 0.5 else "/v1/jobs", TOO_COSTLY)
            await asyncio.sleep(self.rng.uniform(*THINK_S))

    async def healthz(self, client: httpx.AsyncClient) -> None:
        while not self.stop:
            t0 = time.perf_counter()
            try:
                r = await client.get("/healthz")
                if r.status_code == 200:
                    self.healthz_ms.append((time.perf_counter() - t0) * 1e3)
                else:
                    self.transport_errors[f"healthz {r.status_code}"] += 1
            except httpx.HTTPError as exc:
                self.transport_errors[f"healthz: {type(exc).__name__}"] += 1
            await asyncio.sleep(0.2)

    async def settle(self, client: httpx.AsyncClient) -> dict[str, Any]:
        """Wait until every accepted job is final; count the stranded (still unfinished) and lost (unknown)."""
        deadline = time.monotonic() + SETTLE_S
        pending = list(dict.fromkeys(self.jobs))
        final: Counter[str] = Counter()
        lost: list[str] = []
        while pending and time.monotonic() < deadline:
            still = []
            for job_id in pending:
                try:
                    r = await client.get(f"/v1/jobs/{job_id}")
                except httpx.HTTPError:
                    still.append(job_id)
                    continue
                if r.status_code == 404:
                    lost.append(job_id)
                elif r.status_code == 200 and r.json()["status"] in ("succeeded", "failed", "cancelled"):
                    final[r.json()["status"]] += 1
                else:
                    still.append(job_id)
            pending = still
            if pending:
                await asyncio.sleep(1.0)
        return {"accepted": len(self.jobs), "final": dict(final), "stranded": len(pending), "lost": len(lost),
                "stranded_ids": pending[:10], "settled_within_s": SETTLE_S}


def _workers(server: psutil.Process) -> list[psutil.Process]:
    """The planner worker processes: children of the pool's forkserver (grandchildren of the server)."""
    out: list[psutil.Process] = []
    for child in server.children():
        with contextlib.suppress(psutil.Error):
            out += child.children()
    return out


def _rss_mb(proc: psutil.Process) -> float:
    try:
        return float(proc.memory_info().rss) / 1e6
    except psutil.Error:
        return float("nan")


async def _faults(soak: Soak, proxy: TcpProxy, server: psutil.Process, samples: list[dict[str, float]]) -> None:
    """Kill a worker every tenth of the run, cut the database at a third and two thirds; sample RSS."""
    kill_every = soak.duration_s / 10
    cuts = [(soak.duration_s / 3, "refuse"), (2 * soak.duration_s / 3, "blackhole")]
    next_kill = kill_every * 0.5
    next_sample = 0.0
    while not soak.stop:
        now = soak._now()
        if now >= next_kill:
            workers = _workers(server)
            if workers:
                victim = soak.rng.choice(workers)
                try:
                    victim.send_signal(signal.SIGKILL)
                    soak.kills += 1
                except psutil.Error:
                    pass
            next_kill += kill_every
        if cuts and now >= cuts[0][0]:
            _, mode = cuts.pop(0)
            start = soak._now()
            proxy.outage(mode)  # type: ignore[arg-type]
            await asyncio.sleep(CUT_S)
            proxy.restore()
            soak.cuts.append((start, soak._now()))
        if now >= next_sample:
            # The largest live worker: a replacement starts smaller and grows to the others' size
            # with its first tasks, which a mean would read as growth.
            rss = [r for r in (_rss_mb(w) for w in _workers(server)) if r == r]
            samples.append({"t_s": now, "server_mb": _rss_mb(server), "worker_mb": max(rss, default=float("nan"))})
            next_sample += 5.0
        await asyncio.sleep(0.2)


def _growth(samples: list[dict[str, float]], key: str, duration_s: float) -> dict[str, float]:
    """RSS right after the warm-up against the end of the run (means over a tenth of the run each)."""
    warm = WARMUP_SHARE * duration_s
    window = max(10.0, duration_s / 10)
    after = [s[key] for s in samples if warm <= s["t_s"] < warm + window and s[key] == s[key]]
    end = [s[key] for s in samples if s["t_s"] >= duration_s - window and s[key] == s[key]]
    if not after or not end:
        return {"after_warmup_mb": float("nan"), "end_mb": float("nan"), "growth": float("nan")}
    a, e = statistics.fmean(after), statistics.fmean(end)
    return {"after_warmup_mb": a, "end_mb": e, "growth": (e - a) / a}


async def _run(url: str, proxy: TcpProxy, server: psutil.Process, duration_s: float) -> dict[str, Any]:
    soak = Soak(url, duration_s)
    samples: list[dict[str, float]] = []
    # Idle connections are dropped by the client before the server's keep-alive closes them (a request
    # sent on a connection the server is closing at that moment fails; no client should do that).
    limits = httpx.Limits(max_connections=CLIENTS + 2, max_keepalive_connections=CLIENTS + 2, keepalive_expiry=3.0)
    prober = subprocess.Popen([sys.executable, "-m", "bench.bench_soak", "healthz", url, "0.2", str(duration_s)],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
        soak.t0 = time.monotonic()
        tasks = [asyncio.create_task(soak.client(client)) for _ in range(CLIENTS)]
        tasks += [asyncio.create_task(soak.healthz(client)), asyncio.create_task(_faults(soak, proxy, server, samples))]
        await asyncio.sleep(duration_s)
        soak.stop = True
        await asyncio.gather(*tasks)
        jobs = await soak.settle(client)
    server_rss = _growth(samples, "server_mb", duration_s)
    worker_rss = _growth(samples, "worker_mb", duration_s)
    out, _ = await asyncio.to_thread(prober.communicate)
    probed = json.loads(out)
    healthz = {**_percentiles(probed["times_ms"]), "failures": probed["failures"],
               "how": "a process of its own, one keep-alive connection (what the goal is judged on)"}
    in_loop = {**_percentiles(soak.healthz_ms), "how": "from the 16 clients' event loop (includes its lag)"}
    unexpected = soak.unexpected_5xx()
    goals = {
        "no_lost_or_stranded_jobs": jobs["lost"] == 0 and jobs["stranded"] == 0,
        "no_5xx_but_503_in_cuts": not unexpected and not soak.transport_errors,
        "server_rss_growth_below_10_pct": server_rss["growth"] < RSS_GOAL,
        "worker_rss_growth_below_10_pct": worker_rss["growth"] < RSS_GOAL,
        "healthz_p99_within_100_ms": healthz["p99_ms"] <= HEALTHZ_P99_GOAL_MS,
    }
    return {
        "duration_s": duration_s, "clients": CLIENTS, "requests": sum(soak.statuses.values()),
        "statuses": dict(sorted(soak.statuses.items())), "unexpected_5xx": unexpected[:20],
        "unexpected_5xx_count": len(unexpected), "503_in_cuts": len(soak.server_errors) - len(unexpected),
        "transport_errors": dict(soak.transport_errors),
        # Per operation: median and largest answer time (ms); `too_costly` is refused before any work.
        "latency_ms": {op: {"p50": round(statistics.median(v), 1), "max": round(max(v), 1)}
                       for op, v in sorted(soak.latency_ms.items())},
        "worker_kills": soak.kills, "database_cuts_s": [[round(a, 1), round(b, 1)] for a, b in soak.cuts],
        "jobs": jobs, "healthz": healthz, "healthz_in_client_loop": in_loop,
        "server_rss": server_rss, "worker_rss": worker_rss,
        "rss_samples": len(samples), "goals": goals, "goals_met": all(goals.values()),
        # The trend, for telling growth that levels off from a leak: every 30 s of the run.
        "rss_mb_every_30_s": [[round(s["t_s"]), round(s["server_mb"], 1), round(s["worker_mb"], 1)]
                              for s in samples if int(s["t_s"]) % 30 < 5],
    }


def run(duration_s: float | None = None) -> dict[str, Any]:
    """The soak against one live server on PostgreSQL (through the cutting proxy)."""
    duration_s = float(duration_s or DURATION_S)
    if not pg_reachable():
        return {"skipped": f"no PostgreSQL server at {PG_URL}"}
    import psycopg

    schema = f"ecoplan_soak_{uuid.uuid4().hex[:10]}"
    with tempfile.TemporaryDirectory() as data, TcpProxy() as proxy:
        env = {"ECOPLAN_DATA_DIR": data, "ECOPLAN_LOG_LEVEL": "error",
               "ECOPLAN_WORKERS": "2", "ECOPLAN_DATABASE_URL": proxy.url, "ECOPLAN_DATABASE_SCHEMA": schema,
               "ECOPLAN_PLANNER_MODULES": "probe=tests.app.probe_planner", "ECOPLAN_JOB_LEASE_S": "10",
               "ECOPLAN_DATABASE_TIMEOUT_S": "2", "ECOPLAN_INSTANCE_ID": "soak"}
        try:
            with live_server(env, ready_timeout_s=300) as (url, proc):
                result = asyncio.run(_run(url, proxy, psutil.Process(proc.pid), duration_s))
        finally:
            with psycopg.connect(PG_URL, autocommit=True) as conn:
                conn.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
    result["note"] = ("PostgreSQL through a TCP proxy; cuts: refused, then swallowed (connects hang until "
                      "ECOPLAN_DATABASE_TIMEOUT_S); a worker SIGKILLed every tenth of the run. The 2 cores are "
                      "shared by server, workers, PostgreSQL and the client.")
    return result


if __name__ == "__main__":
    if sys.argv[1:2] == ["healthz"]:  # the probe's process: URL INTERVAL_S DURATION_S
        print(json.dumps(probe_healthz(sys.argv[2], float(sys.argv[3]), float(sys.argv[4]))))
    else:
        print(json.dumps(run(float(sys.argv[1]) if len(sys.argv) > 1 else None), indent=2))
