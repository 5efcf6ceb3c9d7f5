"""Keyword-only helpers over the jobs table (the template's ``crud.py``)."""

from __future__ import annotations

import base64
import uuid
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import Engine, and_, delete, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import sessionmaker

from app.store.db import make_engine, migrate
from app.store.models import JobRow

__all__ = ["FINISHED", "UNFINISHED", "JobStore", "decode_cursor", "encode_cursor"]

FINISHED = ("succeeded", "failed", "cancelled")
UNFINISHED = ("queued", "running")


def now_utc() -> datetime:
    return datetime.now(UTC)


def encode_cursor(seq: int) -> str:
    return base64.urlsafe_b64encode(f"s{seq}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> int | None:
    """The sequence number in a cursor, or None if the cursor is not one of ours."""
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
    except (ValueError, UnicodeDecodeError):
        return None
    if not raw.startswith("s") or not raw[1:].isdigit() or len(raw) > 20:
        return None
    return int(raw[1:])


def _aware(dt: datetime | None) -> datetime | None:
    # SQLite returns naive datetimes; every stored time is UTC.
    return dt.replace(tzinfo=UTC) if dt is not None and dt.tzinfo is None else dt


class JobStore:
    """Jobs in a SQL database (the schema comes from the Alembic migrations)."""

    def __init__(self, url: str, *, schema: str | None = None) -> None:
        self.engine: Engine = make_engine(url, schema)
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def migrate(self) -> None:
        migrate(self.engine)

    def close(self) -> None:
        self.engine.dispose()

    def ping(self) -> bool:
        with self.engine.connect() as conn:
            return bool(conn.execute(select(1)).scalar() == 1)

    @staticmethod
    def _fix(row: JobRow | None) -> JobRow | None:
        if row is not None:
            row.created_at = _aware(row.created_at)  # type: ignore[assignment]
            row.started_at = _aware(row.started_at)
            row.finished_at = _aware(row.finished_at)
            row.lease_expires_at = _aware(row.lease_expires_at)
        return row

    def create(
        self,
        *,
        tenant: str,
        kind: str,
        planner: str | None,
        request: Any,
        request_hash: str,
        idempotency_key: str | None = None,
        status: str = "queued",
        job_id: str | None = None,
        items: list[dict[str, Any]] | None = None,
        owner: str | None = None,
        lease_s: float | None = None,
    ) -> tuple[JobRow, bool]:
        """Insert a job (leased to ``owner`` for ``lease_s`` seconds when given); with an idempotency
        key already used by this tenant, return that job and False."""
        now = now_utc()
        row = JobRow(
            id=job_id or str(uuid.uuid4()), tenant=tenant, kind=kind, planner=planner, status=status, progress=0.0,
            request=request, request_hash=request_hash, idempotency_key=idempotency_key, items=items, attempts=0,
            created_at=now, started_at=now if status == "running" else None,
            owner=owner, lease_expires_at=now + timedelta(seconds=lease_s) if owner and lease_s else None,
        )
        with self._session() as s:
            try:
                s.add(row)
                s.commit()
                return row, True
            except IntegrityError:
                s.rollback()
                if idempotency_key is None:
                    raise
        existing = self.by_idempotency_key(tenant=tenant, key=idempotency_key)
        if existing is None:  # pragma: no cover - the unique constraint says it exists
            raise RuntimeError("idempotency conflict without a row")
        return existing, False

    def get(self, *, job_id: str, tenant: str | None = None) -> JobRow | None:
        with self._session() as s:
            q = select(JobRow).where(JobRow.id == job_id)
            if tenant is not None:
                q = q.where(JobRow.tenant == tenant)
            return self._fix(s.scalars(q).first())

    def by_idempotency_key(self, *, tenant: str, key: str) -> JobRow | None:
        with self._session() as s:
            q = select(JobRow).where(JobRow.tenant == tenant, JobRow.idempotency_key == key)
            return self._fix(s.scalars(q).first())

    def page(self, *, tenant: str, status: str | None, limit: int, before_seq: int | None) -> list[JobRow]:
        """Newest first; ``before_seq`` continues after a cursor."""
        with self._session() as s:
            q = select(JobRow).where(JobRow.tenant == tenant)
            if status is not None:
                q = q.where(JobRow.status == status)
            if before_seq is not None:
                q = q.where(JobRow.seq < before_seq)
            q = q.order_by(JobRow.seq.desc()).limit(limit)
            return [r for r in (self._fix(x) for x in s.scalars(q)) if r is not None]

    def unfinished(self) -> Sequence[JobRow]:
        """Queued and running jobs, oldest first (to resume after a restart)."""
        with self._session() as s:
            q = select(JobRow).where(JobRow.status.in_(UNFINISHED)).order_by(JobRow.seq)
            return [r for r in (self._fix(x) for x in s.scalars(q)) if r is not None]

    def update(self, *, job_id: str, only_unfinished: bool = True, owner: str | None = None, **values: Any) -> bool:
        """Set columns; by default only while the job is not finished (a cancel is final); with
        ``owner``, only while that server holds the job (a server that lost its lease writes nothing)."""
        with self._session() as s:
            q = update(JobRow).where(JobRow.id == job_id)
            if only_unfinished:
                q = q.where(JobRow.status.in_(UNFINISHED))
            if owner is not None:
                q = q.where(JobRow.owner == owner)
            n = s.execute(q.values(**values)).rowcount  # type: ignore[attr-defined]
            s.commit()
            return bool(n)

    def mark_running(self, *, job_id: str, owner: str | None = None) -> bool:
        with self._session() as s:
            q = update(JobRow).where(JobRow.id == job_id, JobRow.status.in_(UNFINISHED))
            if owner is not None:
                q = q.where(JobRow.owner == owner)
            n = s.execute(
                q.values(status="running", started_at=now_utc(), attempts=JobRow.attempts + 1)
            ).rowcount  # type: ignore[attr-defined]
            s.commit()
            return bool(n)

    def finish(
        self, *, job_id: str, status: str, result: Any = None, error: Any = None, items: Any = None,
        owner: str | None = None,
    ) -> bool:
        values: dict[str, Any] = {"status": status, "finished_at": now_utc(), "result": result, "error": error}
        if status == "succeeded":
            values["progress"] = 1.0
        if items is not None:
            values["items"] = items
        return self.update(job_id=job_id, owner=owner, **values)

    # --- leases (several servers on one database) ----------------------------------------------

    @staticmethod
    def _takeable(owner: str | None, now: datetime) -> Any:
        """Unfinished and either unleased, lapsed, or (``owner``: at its start-up) that server's own."""
        free = or_(JobRow.lease_expires_at.is_(None), JobRow.lease_expires_at < now)
        if owner is not None:
            free = or_(free, JobRow.owner == owner)
        return and_(JobRow.status.in_(UNFINISHED), free)

    def claimable(self, *, own: str | None = None) -> Sequence[JobRow]:
        """Unfinished jobs another server may take (lease lapsed or none), plus ``own``'s, oldest first."""
        with self._session() as s:
            q = select(JobRow).where(self._takeable(own, now_utc())).order_by(JobRow.seq)
            return [r for r in (self._fix(x) for x in s.scalars(q)) if r is not None]

    def claim(self, *, job_id: str, owner: str, lease_s: float, own: bool = False) -> bool:
        """Take a job for ``owner`` (queued again, progress 0) if it is still takeable; atomic.

        One ``UPDATE ... WHERE`` the lease has lapsed: of several servers racing for a job, the
        database lets exactly one change the row (rowcount 1); the others see 0 and leave it.
        """
        now = now_utc()
        with self._session() as s:
            n = s.execute(
                update(JobRow).where(JobRow.id == job_id, self._takeable(owner if own else None, now))
                .values(owner=owner, lease_expires_at=now + timedelta(seconds=lease_s), status="queued", progress=0.0)
            ).rowcount  # type: ignore[attr-defined]
            s.commit()
            return bool(n)

    def renew_leases(self, *, owner: str, lease_s: float) -> int:
        """Extend the lease of every unfinished job ``owner`` holds; returns how many."""
        with self._session() as s:
            n = s.execute(
                update(JobRow).where(JobRow.owner == owner, JobRow.status.in_(UNFINISHED))
                .values(lease_expires_at=now_utc() + timedelta(seconds=lease_s))
            ).rowcount  # type: ignore[attr-defined]
            s.commit()
            return int(n or 0)

    def release_leases(self, *, owner: str) -> int:
        """Let the leases of ``owner``'s unfinished jobs lapse now (an orderly stop): others may take them."""
        with self._session() as s:
            n = s.execute(
                update(JobRow).where(JobRow.owner == owner, JobRow.status.in_(UNFINISHED))
                .values(lease_expires_at=now_utc())
            ).rowcount  # type: ignore[attr-defined]
            s.commit()
            return int(n or 0)

    def held(self, *, owner: str, job_ids: Sequence[str]) -> set[str]:
        """Which of ``job_ids`` are unfinished and still held by ``owner``."""
        if not job_ids:
            return set()
        with self._session() as s:
            q = select(JobRow.id).where(JobRow.id.in_(list(job_ids)), JobRow.owner == owner,
                                        JobRow.status.in_(UNFINISHED))
            return {str(x) for x in s.scalars(q)}

    def count_by_status(self) -> dict[str, int]:
        with self._session() as s:
            rows = s.execute(select(JobRow.status, func.count()).group_by(JobRow.status)).all()
            return {str(k): int(v) for k, v in rows}

    def purge_finished(self, *, older_than_s: float) -> int:
        """Delete finished jobs that finished more than ``older_than_s`` ago."""
        cutoff = now_utc() - timedelta(seconds=older_than_s)
        with self._session() as s:
            n = s.execute(
                delete(JobRow).where(JobRow.status.in_(FINISHED), JobRow.finished_at < cutoff)
            ).rowcount  # type: ignore[attr-defined]
            s.commit()
            return int(n or 0)

    def seq_of(self, row: JobRow) -> int:
        return int(row.seq)
