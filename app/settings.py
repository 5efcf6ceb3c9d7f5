"""Service settings, read once from ``ECOPLAN_*`` environment variables (pydantic-settings).

Every field carries its unit in its name; ``docs/service.md`` has the table. ``solvers/`` reads no
environment: what a planner needs arrives as arguments.
"""

from __future__ import annotations

import os
import socket
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "SettingsError", "get_settings", "parse_api_keys", "settings_error_text"]


def parse_api_keys(text: str) -> dict[str, str]:
    """``"tenant-a:key1,tenant-b:key2"`` (commas or new lines) to ``{key: tenant}``."""
    # Messages name an entry by its position and tenant, never by its text: it holds a key.
    out: dict[str, str] = {}
    n = 0
    for raw in text.replace("\n", ",").split(","):
        item = raw.strip()
        if not item or item.startswith("#"):
            continue
        n += 1
        tenant, sep, key = item.partition(":")
        tenant, key = tenant.strip(), key.strip()
        if not sep or not tenant or not key:
            raise ValueError(f"API keys are 'tenant:key' pairs separated by commas; entry {n} is not one")
        if len(key) < 8:
            raise ValueError(f"the API key of tenant {tenant!r} (entry {n}) is shorter than 8 characters")
        if key in out:
            raise ValueError(f"the same API key is given to tenants {out[key]!r} and {tenant!r}")
        out[key] = tenant
    return out


class SettingsError(ValueError):
    """Invalid ``ECOPLAN_*`` settings; the message names the variables and never echoes their values."""


def settings_error_text(err: ValidationError) -> str:
    """What was wrong, one line per variable, without the values given (they may hold API keys or
    database passwords; pydantic's own message repeats every input)."""
    lines = []
    for e in err.errors(include_input=False, include_url=False):
        loc = [str(x) for x in e.get("loc", ())]
        msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
        lines.append(f"  ECOPLAN_{loc[0].upper()}: {msg}" if loc else f"  {msg}")
    return "invalid settings:\n" + "\n".join(lines)


class Settings(BaseSettings):
    """The service's settings (environment variables ``ECOPLAN_<FIELD>``, case-insensitive)."""

    model_config = SettingsConfigDict(env_prefix="ECOPLAN_", extra="ignore")

    environment: Literal["development", "production"] = Field(
        "development", description="`production` refuses an open service (no API keys)."
    )
    host: str = Field("127.0.0.1", description="Address `ecoplan serve` binds to.")
    port: int = Field(8000, ge=1, le=65535, description="TCP port `ecoplan serve` listens on.")
    data_dir: Path = Field(Path("data"), description="Directory of the default SQLite database.")
    database_url: str | None = Field(
        None,
        description="SQLAlchemy URL; default `sqlite:///<data_dir>/ecoplan.db`. PostgreSQL: "
        "`postgresql+psycopg://user@host:5432/db`.",
    )
    database_schema: str | None = Field(
        None, pattern=r"^[a-z_][a-z0-9_]{0,62}$", description="PostgreSQL schema to keep the tables in (created)."
    )
    executor: str = Field(
        "process", description="`process` (local worker processes) or `dask://host:8786` (a Dask scheduler)."
    )
    workers: int = Field(
        default_factory=lambda: os.cpu_count() or 1, ge=1, le=256,
        description="Local worker processes (default: cores).",
    )
    queue_size: int = Field(64, ge=1, le=100_000, description="Work waiting for a worker before new work gets 429.")
    fast_workers: int | None = Field(
        None, ge=0, le=256,
        description="Workers that take only fast work (requests estimated at most `fast_max_s`: analytical plans, "
        "simulate), so it never waits behind DP or MPC runs; default 1 with 2 or more workers, else 0. At least one "
        "worker always takes slow work. With Dask: workers started with `--resources fast=1` (the others "
        "`fast=1,slow=1`).",
    )
    fast_workers_take_slow: bool = Field(
        False,
        description="The fast workers also take slow work while no fast work waits (more throughput for slow work; "
        "a fast request may then wait up to one slow run). Local pool only.",
    )
    slow_nice: int = Field(
        10, ge=0, le=19,
        description="Slow work (DP, MPC) runs this many nice steps below the workers' OS priority (per thread, "
        "Linux), so that it takes the CPU fast work, the event loop and the clients leave; 0 keeps one "
        "priority. Local pool only.",
    )
    freeze_heap: bool = Field(
        True,
        description="Once started, the API process and each local worker freeze their heap out of the garbage "
        "collector's full passes (`gc.freeze`: a full pass over the imported numerics paused the event loop "
        "for ~170 ms). Off only for a process that embeds the app and keeps running other work (tests).",
    )
    fast_max_s: float = Field(
        0.25, ge=0, le=86_400,
        description="Requests whose planner estimate is at most this (s) are in the fast class (a comparison: the "
        "sum of its planners' estimates).",
    )
    sync_timeout_s: float = Field(
        30.0, gt=0, le=3600, description="`POST /v1/plans` waits this long, then answers 504 pointing to the job."
    )
    job_time_limit_s: float = Field(
        600.0, gt=0, le=86_400, description="A planner run longer than this is killed and its job fails."
    )
    cancel_grace_s: float = Field(
        2.0, gt=0, le=600, description="After a cancel, a planner that has not stopped by then is killed."
    )
    instance_id: str | None = Field(
        None, min_length=1, max_length=64,
        description="This server's name in the job table (lease owner); unique among servers sharing a database. "
        "Default `<hostname>:<port>`. On start-up a server takes back its own unfinished jobs at once.",
    )
    job_lease_s: float = Field(
        30.0, gt=0, le=3600,
        description="A server renews the lease of the jobs it runs every third of this; another server takes over "
        "a job whose lease has lapsed this long.",
    )
    retention_s: float = Field(
        7 * 86_400.0, gt=0, description="Finished jobs older than this are deleted (checked hourly)."
    )
    max_body_bytes: int = Field(8_000_000, ge=1_000, description="Larger request bodies get 413.")
    max_route_points: int = Field(
        100_000, ge=10, description="Most segments, trace samples, profile or GeoJSON points in one route (413)."
    )
    max_route_length_m: float = Field(2_000_000.0, gt=0, description="Longest route accepted (422).")
    max_batch_size: int = Field(100, ge=1, le=10_000, description="Most plan requests in one batch job (413).")
    max_output_nodes: int = Field(
        200_000, ge=100, le=100_000_000,
        description="Most points in a returned profile (route length / `output_step_m`); more is refused (422).",
    )
    max_result_bytes: int = Field(
        100_000_000, ge=100_000, le=1_000_000_000,
        description="Largest stored job result (JSON bytes, each batch item on its own); a larger one fails its "
        "job or item (`too-large`).",
    )
    max_memory_mb: float = Field(
        2048.0, gt=0, le=1_000_000,
        description="Most memory one planner run (or simulation) may be estimated to need (MB of 2^20 bytes); "
        "more is refused before it starts (422 `limit-exceeded`; from the planner's `estimate`).",
    )
    max_work_seconds: float = Field(
        300.0, gt=0, le=86_400,
        description="Longest one request may be estimated to take (s, on the 2-core reference machine; a compare "
        "sums its planners); more is refused before it starts (422 `limit-exceeded`). `job_time_limit_s` still "
        "bounds the real run.",
    )
    max_batch_work_seconds: float = Field(
        3600.0, gt=0, le=10_000_000,
        description="Most estimated seconds the requests of one batch job may take together; more is refused "
        "before anything is queued (422 `limit-exceeded`).",
    )
    max_tradeoff_seconds: float = Field(
        600.0, gt=0, le=86_400,
        description="Longest a trade-off (`POST /v1/tradeoff`) may be estimated to take (s): the planner's estimate "
        "for each point; more is refused before it starts (422 `limit-exceeded`).",
    )
    max_header_bytes: int = Field(
        65_536, ge=4096, le=16_777_216,
        description="Largest request line plus headers (bytes); more gets 431 and the connection is closed.",
    )
    read_timeout_s: float = Field(
        10.0, gt=0, le=3600,
        description="A client must send a request's headers within this long, and may pause a body no longer "
        "than this (408, connection closed).",
    )
    keep_alive_s: float = Field(5.0, gt=0, le=3600, description="An idle keep-alive connection is closed after this.")
    max_connections: int = Field(
        1000, ge=1, le=1_000_000, description="Open connections beyond this get 503 (uvicorn `limit_concurrency`)."
    )
    database_timeout_s: float = Field(
        5.0, gt=0, le=600,
        description="Connecting to the database or waiting for a pooled connection gives up after this; the "
        "request then gets 503 with `Retry-After`.",
    )
    api_keys: SecretStr = Field(SecretStr(""), description="`tenant-a:key1,tenant-b:key2`; empty = open service.")
    api_keys_file: Path | None = Field(None, description="A file of `tenant:key` lines, read in addition.")
    planner_modules: str = Field(
        "",
        description="Extra planners from outside `solvers`: `name=package.module,...` (each module follows the "
        "planner protocol).",
    )
    log_level: Literal["debug", "info", "warning", "error"] = Field("info", description="Log level (JSON logs).")

    @field_validator("executor")
    @classmethod
    def _executor(cls, value: str) -> str:
        if value != "process" and not value.startswith(("dask://", "tcp://", "inproc://")):
            raise ValueError("must be 'process' or a Dask scheduler address 'dask://host:port'")
        return value

    @model_validator(mode="after")
    def _safe(self) -> Settings:
        try:
            keys = self.api_key_map  # parses, so a malformed value fails at start-up
        except ValueError as err:
            raise ValueError(f"ECOPLAN_API_KEYS{'_FILE' if self.api_keys_file else ''}: {err}") from None
        if self.environment == "production" and not keys:
            raise ValueError("ECOPLAN_ENVIRONMENT=production needs ECOPLAN_API_KEYS or ECOPLAN_API_KEYS_FILE")
        try:
            self.planner_module_map  # noqa: B018 - parse to validate
        except ValueError as err:
            raise ValueError(f"ECOPLAN_PLANNER_MODULES: {err}") from None
        return self

    @property
    def api_key_map(self) -> dict[str, str]:
        """``{key: tenant}`` from ``api_keys`` and ``api_keys_file``."""
        text = self.api_keys.get_secret_value()
        if self.api_keys_file is not None:
            try:
                text += "\n" + self.api_keys_file.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as err:
                raise ValueError(f"cannot read the API keys file: {getattr(err, 'strerror', None) or err}") from None
        return parse_api_keys(text)

    @property
    def planner_module_map(self) -> dict[str, str]:
        """``{planner name: module path}`` from ``planner_modules``."""
        out: dict[str, str] = {}
        for item in filter(None, (x.strip() for x in self.planner_modules.split(","))):
            name, sep, module = item.partition("=")
            if not sep or not name.strip() or not module.strip():
                raise ValueError(f"planner_modules entries are 'name=package.module'; got {item!r}")
            out[name.strip()] = module.strip()
        return out

    @property
    def resolved_fast_workers(self) -> int:
        """``fast_workers``, or its default: 1 worker kept for fast work once there are 2 or more."""
        if self.fast_workers is not None:
            return self.fast_workers
        return 1 if self.workers >= 2 else 0

    @property
    def resolved_database_url(self) -> str:
        """The database URL, the SQLite default filled in."""
        if self.database_url:
            url = self.database_url
            if url.startswith("postgresql://"):
                url = "postgresql+psycopg://" + url[len("postgresql://") :]
            return url
        return f"sqlite:///{(self.data_dir / 'ecoplan.db').resolve()}"

    @property
    def resolved_instance_id(self) -> str:
        """``instance_id``, or ``<hostname>:<port>`` (a restarted server on the same port is the same owner)."""
        return self.instance_id or f"{socket.gethostname()}:{self.port}"[:64]

    @property
    def dask_address(self) -> str | None:
        """The scheduler address (``tcp://host:port``) when the executor is Dask."""
        if self.executor == "process":
            return None
        if self.executor.startswith("dask://"):
            return "tcp://" + self.executor[len("dask://") :]
        return self.executor


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read from the environment once; :class:`SettingsError` (values
    left out) when they are invalid."""
    try:
        return Settings()  # type: ignore[call-arg]  # pydantic-settings fills the fields from the environment
    except ValidationError as err:
        raise SettingsError(settings_error_text(err)) from None
