"""Each job's expected output bytes, for the per-user disk quota (issue 27, finding 12).

`output_bytes`: what the job's files (snapshots, checkpoints, series, the service's
stream record) are expected to take in DATA, from its particles, steps and output
intervals, as api/admission.py counts it at submission. Null for jobs submitted before
this revision: they count as nothing.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-24
"""
import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.add_column(sa.Column("output_bytes", sa.Float, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.drop_column("output_bytes")
