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

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "get_settings", "parse_api_keys"]


def parse_api_keys(text: str) -> dict[str, str]:
    """``"tenant-a:key1,tenant-b:key2"`` (commas or new lines) to ``{key: tenant}``."""
    out: dict[str, str] = {}
    for raw in text.replace("\n", ",").split(","):
        item = raw.strip()
        if not item or item.startswith("#"):
            continue
        tenant, sep, key = item.partition(":")
        tenant, key = tenant.strip(), key.strip()
        if not sep or not tenant or not key:
            raise ValueError(f"API keys are 'tenant:key' pairs separated by commas; got {item!r}")
        if len(key) < 8:
            raise ValueError(f"the API key of tenant {tenant!r} is shorter than 8 characters")
        if key in out:
            raise ValueError(f"the same API key is given to tenants {out[key]!r} and {tenant!r}")
        out[key] = tenant
    return out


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
    api_keys: str = Field("", description="`tenant-a:key1,tenant-b:key2`; empty = open service.")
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
        keys = self.api_key_map  # parses, so a malformed value fails at start-up
        if self.environment == "production" and not keys:
            raise ValueError("environment=production needs ECOPLAN_API_KEYS or ECOPLAN_API_KEYS_FILE")
        self.planner_module_map  # noqa: B018 - parse to validate
        return self

    @property
    def api_key_map(self) -> dict[str, str]:
        """``{key: tenant}`` from ``api_keys`` and ``api_keys_file``."""
        text = self.api_keys
        if self.api_keys_file is not None:
            text += "\n" + self.api_keys_file.read_text(encoding="utf-8")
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
    """The settings of this process, read from the environment once."""
    return Settings()  # type: ignore[call-arg]  # pydantic-settings fills the fields from the environment
