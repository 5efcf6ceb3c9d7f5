"""Job leases: the owning server and the lease expiry, for several servers on one database.

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # batch_alter_table: SQLite cannot ALTER much in place; on PostgreSQL these are plain ALTERs.
    # Jobs from before have no owner and no lease: any server may take them (as before, on start-up).
    with op.batch_alter_table("ecoplan_jobs") as batch:
        batch.add_column(sa.Column("owner", sa.String(64)))
        batch.add_column(sa.Column("lease_expires_at", sa.DateTime(timezone=True)))
    op.create_index("ix_ecoplan_jobs_owner", "ecoplan_jobs", ["owner"])


def downgrade() -> None:
    op.drop_index("ix_ecoplan_jobs_owner", "ecoplan_jobs")
    with op.batch_alter_table("ecoplan_jobs") as batch:
        batch.drop_column("lease_expires_at")
        batch.drop_column("owner")
