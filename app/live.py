"""A live ``ecoplan serve`` in a subprocess, for the suite and the benchmarks (one launcher for both).

:func:`live_server` starts the service on a free port of 127.0.0.1 with the given environment,
waits until ``/readyz`` answers 200 (the workers have warmed every planner family up: seconds on
a quiet machine, a minute or more on a loaded one), yields its URL and process, and stops it at
the end (terminate, then kill). The server's stderr goes to a temporary file, never a pipe (a
pipe nobody reads fills up and stalls a chatty server); its tail is in the error when the server
exits or is not ready in time.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import httpx

__all__ = ["ROOT", "ServerNotReadyError", "free_port", "live_server"]

ROOT = Path(__file__).resolve().parents[1]
"""The checkout the server runs from (its ``PYTHONPATH``)."""


class ServerNotReadyError(RuntimeError):
    """The server exited, or did not answer ``/readyz`` with 200 in time; the message ends with its stderr."""


def free_port() -> int:
    """A TCP port of 127.0.0.1 free right now (the OS picks it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tail(log: IO[bytes], n: int = 2000) -> str:
    log.flush()
    log.seek(0)
    return log.read().decode(errors="replace")[-n:]


@contextmanager
def live_server(env: Mapping[str, str], port: int | None = None, *, ready_timeout_s: float = 120.0,
                stop_timeout_s: float = 20.0) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """``ecoplan serve`` with ``env`` over this process's environment; yields ``(base URL, process)``.

    ``port``: the port to serve on (a restart test reuses one), else a free one. Raises
    :class:`ServerNotReadyError` when the server exits or is not ready within ``ready_timeout_s``.
    """
    port = port or free_port()
    full = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], cwd=ROOT, env=full,
                                stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.monotonic() + ready_timeout_s
            while True:
                try:
                    if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if proc.poll() is not None:
                    raise ServerNotReadyError(f"the server exited with code {proc.returncode}: {_tail(log)}")
                if time.monotonic() > deadline:
                    raise ServerNotReadyError(f"the server was not ready in {ready_timeout_s:g} s: {_tail(log)}")
                time.sleep(0.1)
            yield url, proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=stop_timeout_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
