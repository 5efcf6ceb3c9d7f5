"""Alembic environment: runs on the connection the app hands over (``app.store.db.migrate``),
or on ``ECOPLAN_DATABASE_URL`` when run from the ``alembic`` command line."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from app.store.models import Base

config = context.config
target_metadata = Base.metadata


def _run(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=target_metadata, version_table="ecoplan_alembic_version")
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    _run(connection)
else:
    from app.settings import Settings
    from app.store.db import make_engine

    s = Settings()  # type: ignore[call-arg]  # from the environment
    with make_engine(s.resolved_database_url, s.database_schema).begin() as conn:
        _run(conn)
