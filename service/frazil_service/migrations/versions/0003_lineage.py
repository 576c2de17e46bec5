"""Lineage of continued and branched jobs (issue 26), and each job's filled document.

`lineage`: where a job starts from, when it starts from another job: {"kind": "continue"
or "branch", "parent": job id, "parent_time": s, "patch": the merge patch or null}; null
for a job that starts from t = 0 of its own document. `filled_document`: the job document
with every default filled in, as the engine's validator returned it at submission, so a
branch from this job merges its patch on it without running the validator again (null for
jobs submitted before this revision: it is then recomputed).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-24
"""
import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.add_column(sa.Column("lineage", sa.JSON, nullable=True))
        t.add_column(sa.Column("filled_document", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.drop_column("filled_document")
        t.drop_column("lineage")
