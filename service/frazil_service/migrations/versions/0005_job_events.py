"""Every state change of a job, in order: what the events streams replay (issue 28).

`job_events`: one row per state change (queue.transition, and the queued -> running hand-out
of queue.pick_next), written in the transaction that changes the state, so a change and its
row are committed together. `id` orders them across jobs; a stream's event id names the
last row it sent, and a reconnect with Last-Event-ID takes the rows after it. `study_id`
is the job's, so a study's stream reads its members' rows with one indexed query. The rows
go with their job (ON DELETE CASCADE). Jobs older than this revision have none.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-29
"""
import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "job_events",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("job_id", sa.String(140), sa.ForeignKey("jobs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("study_id", sa.String(64), nullable=True),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("attempt", sa.Integer, nullable=False, server_default="0"),
        sa.Column("engine_id", sa.String(140), nullable=True),
        sa.Column("message", sa.Text, nullable=False, server_default=""),
        sa.Column("at", sa.Float, nullable=False),
    )
    op.create_index("ix_job_events_job_id", "job_events", ["job_id", "id"])
    op.create_index("ix_job_events_study_id", "job_events", ["study_id", "id"])


def downgrade() -> None:
    op.drop_index("ix_job_events_study_id", "job_events")
    op.drop_index("ix_job_events_job_id", "job_events")
    op.drop_table("job_events")
