"""Calibration studies (issue 31): each one's state, and Optuna's journal of its optimiser.

`calibrations`: one row per calibrate study (state, the parsed spec, the filled base job,
the calibrated run and the sensitivity runs). `calibration_logs`: Optuna's JournalStorage
logs of that study, numbered from 0 (calibration_journal.py), so that the optimiser's state
is in the service's own database and a restart resumes it.

Revision ID: 0008
Revises: 0006
Create Date: 2026-12-25
"""
import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "calibrations",
        sa.Column("study_id", sa.String(64), sa.ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("spec", sa.JSON, nullable=False),
        sa.Column("base_full", sa.JSON, nullable=False),
        sa.Column("members", sa.Integer, nullable=False),
        sa.Column("calibrated_job_id", sa.String(140), nullable=True),
        sa.Column("sensitivity_jobs", sa.JSON, nullable=True),
        sa.Column("message", sa.Text, nullable=False, server_default=""),
        sa.Column("updated_at", sa.Float, nullable=False),
    )
    op.create_index("ix_calibrations_state", "calibrations", ["state"])
    op.create_table(
        "calibration_logs",
        sa.Column("study_id", sa.String(64), sa.ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("number", sa.Integer, primary_key=True),
        sa.Column("log", sa.JSON, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("calibration_logs")
    op.drop_index("ix_calibrations_state", "calibrations")
    op.drop_table("calibrations")
