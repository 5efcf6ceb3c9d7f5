"""SQLAlchemy rows. Kept apart from the Pydantic schemas even where the fields look alike."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, BigInteger, DateTime, Float, Index, Integer, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    pass


class JobRow(Base):
    """One job: a plan request or a batch, its state and its result."""

    __tablename__ = "ecoplan_jobs"
    __table_args__ = (
        UniqueConstraint("tenant", "idempotency_key", name="uq_ecoplan_jobs_tenant_idem"),
        Index("ix_ecoplan_jobs_tenant_seq", "tenant", "seq"),
        Index("ix_ecoplan_jobs_status", "status"),
        Index("ix_ecoplan_jobs_owner", "owner"),
    )

    seq: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True, autoincrement=True)
    id: Mapped[str] = mapped_column(String(36), unique=True, nullable=False)
    tenant: Mapped[str] = mapped_column(String(200), nullable=False)
    kind: Mapped[str] = mapped_column(String(16), nullable=False)  # plan | batch | tradeoff | compare
    planner: Mapped[str | None] = mapped_column(String(100))
    status: Mapped[str] = mapped_column(String(16), nullable=False)
    progress: Mapped[float] = mapped_column(Float, nullable=False, default=0.0)
    request: Mapped[Any] = mapped_column(JSON, nullable=False)
    request_hash: Mapped[str] = mapped_column(String(64), nullable=False)
    idempotency_key: Mapped[str | None] = mapped_column(String(200))
    result: Mapped[Any | None] = mapped_column(JSON)
    error: Mapped[Any | None] = mapped_column(JSON)
    items: Mapped[Any | None] = mapped_column(JSON)
    attempts: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    # The lease: the server running the job (its instance id) and until when it has promised to
    # renew; another server may take over an unfinished job once the lease has lapsed.
    owner: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class JobResultRow(Base):
    """The outcome of one plan of a job (index 0 of a single plan; item ``idx`` of a batch), stored as
    it finishes: a resumed batch runs only the items without one."""

    __tablename__ = "ecoplan_job_results"

    job_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    idx: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    status: Mapped[str] = mapped_column(String(16), nullable=False)  # succeeded | failed
    result: Mapped[bytes | None] = mapped_column(LargeBinary)  # the Plan as JSON bytes (encoded by the worker)
    error: Mapped[Any | None] = mapped_column(JSON)
    finished_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), nullable=False)
