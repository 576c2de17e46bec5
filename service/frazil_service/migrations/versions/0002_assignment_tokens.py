"""Per-assignment tokens of running jobs (docs/security.md, "Every message is bound to its
assignment"): the token an engine's status and statistics must carry, and the control
token a Cancel must carry, set when a job is handed to an engine; and the hash of the
secret that engine sent with its work request, which a later request under the same
engine id must repeat before the service re-queues the job.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""
import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.add_column(sa.Column("assignment_token", sa.String(64), nullable=True))
        t.add_column(sa.Column("control_token", sa.String(64), nullable=True))
        t.add_column(sa.Column("engine_secret_hash", sa.String(64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as t:
        t.drop_column("engine_secret_hash")
        t.drop_column("control_token")
        t.drop_column("assignment_token")
