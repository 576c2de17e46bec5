"""Each job's restitution profiles and labels, as the engine's validator gave them (issue 30).

`restitution`: {"pair": {"model", "label", "speeds", "e"}, "wall": {...}} (wall only where
its model differs), from `frazil-engine validate --batch` at admission: the COR plots,
study labels and the viewer's profile (through announce/jobs/{id}/document) use it, so
e(v0) is computed by the engine alone. Null for jobs admitted before this revision: the
service asks the engine (`frazil-engine restitution`) when it needs theirs.

Revision ID: 0007
Revises: 0005 (issue 29's 0006 follows it)
Create Date: 2026-12-30
"""
import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.add_column(sa.Column("restitution", sa.JSON, nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.drop_column("restitution")
