"""The database tables (SQLAlchemy 2 declarative models): users, studies, jobs, job events.

Times are float seconds since the epoch (UTC), portable across SQLite and PostgreSQL.
The schema is created and upgraded by the Alembic migrations in migrations/; the tables
below must match the newest migration. The API's request and response models are
pydantic, in schemas.py; the queries the routes make are in crud.py.
"""
from __future__ import annotations

import time
from typing import Optional

from sqlalchemy import JSON, BigInteger, Boolean, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    pass


class User(Base):
    __tablename__ = "users"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    token_hash: Mapped[Optional[str]] = mapped_column(String(64), unique=True, nullable=True)
    is_admin: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    # Fair share: when this user's last job was handed to a worker.
    last_served_at: Mapped[float] = mapped_column(Float, default=0.0)


class Study(Base):
    __tablename__ = "studies"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    preset: Mapped[Optional[str]] = mapped_column(String(32), nullable=True)
    size: Mapped[Optional[str]] = mapped_column(String(32), nullable=True)
    spec: Mapped[dict] = mapped_column(JSON)          # base + axes as submitted (or the preset's)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    # The owner's note, and whether every user may read it (migration 0006, issue 29).
    note: Mapped[str] = mapped_column(Text, default="")
    shared_everyone: Mapped[bool] = mapped_column(Boolean, default=False)


class Job(Base):
    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(140), primary_key=True)
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    study_id: Mapped[Optional[str]] = mapped_column(ForeignKey("studies.id"), nullable=True, index=True)
    study_index: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    label: Mapped[Optional[str]] = mapped_column(String(200), nullable=True)  # a study member's case
    name: Mapped[str] = mapped_column(String(200))
    state: Mapped[str] = mapped_column(String(16), index=True)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    document: Mapped[dict] = mapped_column(JSON)
    particles: Mapped[int] = mapped_column(BigInteger)
    steps: Mapped[int] = mapped_column(BigInteger)
    # For quotas: steps x (particles + cell_step_weight x cells), the charged particle-steps
    # (issue 27, finding 13); and the bytes its files are expected to take (migration 0004).
    cost: Mapped[float] = mapped_column(Float)
    output_bytes: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    started_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    finished_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    updated_at: Mapped[float] = mapped_column(Float, default=time.time)
    engine_id: Mapped[Optional[str]] = mapped_column(String(140), nullable=True, index=True)
    attempt: Mapped[int] = mapped_column(Integer, default=0)     # dispatches that counted (1 = first run)
    lost: Mapped[int] = mapped_column(Integer, default=0)        # times its engine vanished mid-run
    requeues: Mapped[int] = mapped_column(Integer, default=0)    # every return to the queue
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    eta_s: Mapped[float] = mapped_column(Float, default=-1.0)
    message: Mapped[str] = mapped_column(Text, default="")
    summary: Mapped[Optional[dict]] = mapped_column(JSON, nullable=True)  # latest statistics row
    summary_step: Mapped[int] = mapped_column(Integer, default=-1)
    wall_seconds: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    # The running assignment (migration 0002): what an engine's messages must carry.
    assignment_token: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    control_token: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    engine_secret_hash: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    # Where the job starts from when it starts from another job (migration 0003): {"kind":
    # "continue" | "branch", "parent", "parent_time", "patch"}; null otherwise.
    lineage: Mapped[Optional[dict]] = mapped_column(JSON, nullable=True)
    # The document with every default filled in, as the engine's validator returned it at
    # submission: what a branch from this job patches (null for jobs older than 0003).
    filled_document: Mapped[Optional[dict]] = mapped_column(JSON, nullable=True)
    # The engine's restitution profiles and labels at admission (migration 0007, issue 30;
    # jobdoc.py, "restitution profile"); null for older jobs.
    restitution: Mapped[Optional[dict]] = mapped_column(JSON, nullable=True)

    # The owner's note; sha256 of the canonical filled document and the engine commit (the
    # dedup key, content_hash.py); whether every user may read it (migration 0006, issue 29).
    note: Mapped[str] = mapped_column(Text, default="")
    content_hash: Mapped[Optional[str]] = mapped_column(String(64), nullable=True, index=True)
    shared_everyone: Mapped[bool] = mapped_column(Boolean, default=False)

    __table_args__ = (Index("ix_jobs_state_owner", "state", "owner_id"),)


# Tags and read-only shares of jobs and studies (migration 0006, issue 29): rows, so that
# `?tag=` and the visibility of shared jobs are indexed lookups on SQLite and PostgreSQL.
class JobTag(Base):
    __tablename__ = "job_tags"
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    tag: Mapped[str] = mapped_column(String(64), primary_key=True)
    __table_args__ = (Index("ix_job_tags_tag", "tag", "job_id"),)


class StudyTag(Base):
    __tablename__ = "study_tags"
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    tag: Mapped[str] = mapped_column(String(64), primary_key=True)
    __table_args__ = (Index("ix_study_tags_tag", "tag", "study_id"),)


class JobShare(Base):
    __tablename__ = "job_shares"
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), primary_key=True)
    __table_args__ = (Index("ix_job_shares_user", "user_id", "job_id"),)


class StudyShare(Base):
    __tablename__ = "study_shares"
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), primary_key=True)
    __table_args__ = (Index("ix_study_shares_user", "user_id", "study_id"),)


class JobEvent(Base):
    """One state change of a job (migration 0005; issue 28): written by queue.transition and
    queue.pick_next in the transaction that makes the change; the events streams replay them."""
    __tablename__ = "job_events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    study_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    state: Mapped[str] = mapped_column(String(16))
    attempt: Mapped[int] = mapped_column(Integer, default=0)
    engine_id: Mapped[Optional[str]] = mapped_column(String(140), nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")
    at: Mapped[float] = mapped_column(Float)

    __table_args__ = (Index("ix_job_events_job_id", "job_id", "id"), Index("ix_job_events_study_id", "study_id", "id"))


class Calibration(Base):
    """A calibration study's own state (migration 0008, issue 31; calibration_driver.py): one
    row per calibrate study. The optimiser's state is Optuna's journal, in CalibrationLog."""
    __tablename__ = "calibrations"
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    # running (trials), finishing (the calibrated run and sensitivities), finished, failed,
    # cancelled: proto/calibration.json "states".
    state: Mapped[str] = mapped_column(String(16), index=True)
    spec: Mapped[dict] = mapped_column(JSON)     # the CalibrationSpec, curves parsed
    base_full: Mapped[dict] = mapped_column(JSON)  # the base job with every default filled in
    members: Mapped[int] = mapped_column(Integer)  # member indexes planned: trials, calibrated run, sensitivities
    calibrated_job_id: Mapped[Optional[str]] = mapped_column(String(140), nullable=True)
    # [{"job_id", "field", "value", "side"}]: the one-at-a-time runs around the best point.
    sensitivity_jobs: Mapped[Optional[list]] = mapped_column(JSON, nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")
    updated_at: Mapped[float] = mapped_column(Float, default=time.time)


class CalibrationLog(Base):
    """Optuna's journal of one calibration (calibration_journal.py): its logs in order, so
    that the optimiser's state (trials, parameters, intermediate values, the sampler's own
    attributes) lives in this database, on SQLite and PostgreSQL alike, and survives a restart."""
    __tablename__ = "calibration_logs"
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    number: Mapped[int] = mapped_column(Integer, primary_key=True)
    log: Mapped[dict] = mapped_column(JSON)
