"""Database: SQLAlchemy 2 tables, the engine (SQLite WAL or PostgreSQL) and sessions.

Times are float seconds since the epoch (UTC), portable across both databases.
The schema is created and upgraded by the Alembic migrations in migrations/ (see
migrate()); the tables below must match the newest migration.
"""
from __future__ import annotations

import contextlib
import pathlib
import threading
import time
from typing import Iterator, Optional

from sqlalchemy import (JSON, BigInteger, Boolean, Float, ForeignKey, Index, Integer, String, Text, create_engine,
                        event)
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker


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
    cost: Mapped[float] = mapped_column(Float)                   # particles x steps, for quotas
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

    __table_args__ = (Index("ix_jobs_state_owner", "state", "owner_id"),)


def make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
        eng = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                            pool_size=20, max_overflow=40)

        @event.listens_for(eng, "connect")
        def _on_connect(dbapi_conn, _record):
            # Let SQLAlchemy, not the driver, open transactions (so BEGIN IMMEDIATE works).
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        @event.listens_for(eng, "begin")
        def _on_begin(conn):
            mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
            conn.exec_driver_sql(f"BEGIN {mode}")

        return eng
    return create_engine(url, pool_size=20, max_overflow=40, pool_pre_ping=True)


class Database:
    """The engine plus two session factories: reads, and writes serialised in-process.

    SQLite allows one writer; writes take BEGIN IMMEDIATE (no late lock upgrade, so no
    SQLITE_BUSY mid-transaction) behind one process-wide lock. PostgreSQL needs neither,
    the lock is then only a cheap mutex around short transactions.
    """

    def __init__(self, url: str):
        self.url = url
        self.engine = make_engine(url)
        self.is_sqlite = url.startswith("sqlite")
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        write_bind = self.engine.execution_options(sqlite_begin="IMMEDIATE") if self.is_sqlite else self.engine
        self._write = sessionmaker(write_bind, expire_on_commit=False)
        self.write_lock = threading.RLock()

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        with self._read() as s:
            yield s

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        with self.write_lock:
            with self._write() as s, s.begin():
                yield s

    def migrate(self) -> None:
        from .migrations import upgrade
        upgrade(self.engine)

    def dispose(self) -> None:
        self.engine.dispose()
