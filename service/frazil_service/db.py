"""The database engine (SQLite WAL or PostgreSQL) and its sessions; the tables are in
models.py, created and upgraded by the Alembic migrations in migrations/ (see migrate()).
"""
from __future__ import annotations

import contextlib
import threading
from typing import Iterator

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker


def make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        from .private_data_dir import private_sqlite_file, sqlite_file_of
        path = sqlite_file_of(url)
        if path is not None:
            # Made 0600 before SQLite opens it, whoever opens it first (issue 27, finding 16).
            private_sqlite_file(path)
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
