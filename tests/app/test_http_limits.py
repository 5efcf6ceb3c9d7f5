"""Slow and greedy clients against a live ``ecoplan serve`` (uvloop + httptools, as deployed): a
header past ``ECOPLAN_MAX_HEADER_BYTES`` gets 431, a request head or body that stalls past
``ECOPLAN_READ_TIMEOUT_S`` gets 408, and either way the connection is closed."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.live import live_server
from tests.app.conftest import PROBE

READ_TIMEOUT_S = 1.0
MAX_HEADER_BYTES = 16_384
WAIT_S = 8 * READ_TIMEOUT_S  # a closed connection shows well within this; a held one never does


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, int]]:
    data: Path = tmp_path_factory.mktemp("http")
    env = {"ECOPLAN_DATA_DIR": str(data), "ECOPLAN_WORKERS": "1", "ECOPLAN_PLANNER_MODULES": PROBE,
           "ECOPLAN_LOG_LEVEL": "warning", "ECOPLAN_READ_TIMEOUT_S": str(READ_TIMEOUT_S),
           "ECOPLAN_MAX_HEADER_BYTES": str(MAX_HEADER_BYTES)}
    with live_server(env) as (url, _proc):
        host, port = url.removeprefix("http://").split(":")
        yield host, int(port)


def _connect(server: tuple[str, int]) -> socket.socket:
    s = socket.create_connection(server, timeout=WAIT_S)
    return s


def _read_all(s: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (raises on a timeout: held open)."""
    out = b""
    while chunk := s.recv(65536):
        out += chunk
    return out


def _status(response: bytes) -> int:
    return int(response.split(b" ", 2)[1])


def test_a_normal_request_passes(server: tuple[str, int]) -> None:
    with _connect(server) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        assert _status(_read_all(s)) == 200


@pytest.mark.parametrize("size", [100_000, 50_000_000])
def test_an_oversize_header_is_431_and_closes(server: tuple[str, int], size: int) -> None:
    with _connect(server) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: ")
        sent = 0
        t0 = time.monotonic()
        try:  # the server stops reading once the limit is passed: the rest may never be taken
            while sent < size:
                s.sendall(b"a" * 65536)
                sent += 65536
            s.sendall(b"\r\n\r\n")
        except OSError:
            pass
        try:
            response = _read_all(s)
        except ConnectionResetError:
            response = b""
        assert time.monotonic() - t0 < WAIT_S
    if response:
        assert _status(response) == 431, response[:200]
        body = json.loads(response.split(b"\r\n\r\n", 1)[1])
        assert body["type"].endswith("headers-too-large") and str(MAX_HEADER_BYTES) in body["detail"]
    assert size > 1_000_000 or response, "a header just past the limit gets an answer"


def test_many_small_headers_in_one_read_are_counted(server: tuple[str, int]) -> None:
    head = b"GET /healthz HTTP/1.1\r\nHost: x\r\n" + b"".join(b"X-H%d: %s\r\n" % (i, b"v" * 90) for i in range(300))
    with _connect(server) as s:
        s.sendall(head + b"\r\n")
        assert _status(_read_all(s)) == 431


def test_a_large_body_is_not_a_large_header(server: tuple[str, int]) -> None:
    n = 50_000  # about 1 MB of JSON, sent with its head in the same reads
    body = json.dumps({"vehicle": "compact-ev", "route": {"trace": {
        "time_s": [i * 0.5 for i in range(n)], "speed_kmh": [30.0] * n}}, "output_step_m": 100}).encode()
    with _connect(server) as s:
        s.sendall(b"POST /v1/simulate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nConnection: close\r\n"
                  b"Content-Length: %d\r\n\r\n" % len(body) + body)
        assert _status(_read_all(s)) == 200


def test_a_stalled_request_head_is_cut_off(server: tuple[str, int]) -> None:
    with _connect(server) as s:
        t0 = time.monotonic()
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # never finishes its headers
        response = _read_all(s)
        assert READ_TIMEOUT_S * 0.9 <= time.monotonic() - t0 < WAIT_S
    assert _status(response) == 408


def test_a_silent_connection_is_closed(server: tuple[str, int]) -> None:
    with _connect(server) as s:
        t0 = time.monotonic()
        response = _read_all(s)  # sends nothing at all
        assert time.monotonic() - t0 < WAIT_S
    assert response == b"" or _status(response) == 408


def test_a_stalled_body_is_cut_off(server: tuple[str, int]) -> None:
    with _connect(server) as s:
        t0 = time.monotonic()
        s.sendall(b"POST /v1/simulate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 1000\r\n\r\n{\"vehicle\": ")
        response = _read_all(s)
        assert READ_TIMEOUT_S * 0.9 <= time.monotonic() - t0 < WAIT_S
    assert _status(response) == 408
    assert json.loads(response.split(b"\r\n\r\n", 1)[1])["type"].endswith("request-timeout")


def test_keep_alive_still_serves_several_requests(server: tuple[str, int]) -> None:
    with _connect(server) as s:
        for _ in range(3):
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            data = b""
            while b"\r\n\r\n" not in data or not data.endswith(b"}"):
                data += s.recv(65536)
            assert _status(data) == 200
            time.sleep(READ_TIMEOUT_S * 0.5)  # idle between requests is the keep-alive's business
