"""Persistence of jobs: SQLAlchemy 2 rows (:mod:`app.store.models`), Alembic migrations
(``app/store/migrations``) and keyword-only helpers (:class:`app.store.jobs.JobStore`).
SQLite (a file in the data directory, WAL mode) by default; PostgreSQL via ``ECOPLAN_DATABASE_URL``."""
