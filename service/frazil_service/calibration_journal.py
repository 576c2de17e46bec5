"""Optuna's journal of one calibration study, kept in the service's database (issue 31).

Optuna's JournalStorage replays an append-only list of logs (each a JSON object: a study or
trial created, a parameter set, an intermediate value reported, a trial told); a backend
only stores them in order. This one stores them as rows of `calibration_logs` (models.
CalibrationLog), numbered from 0 per Frazil study, through the service's own SQLAlchemy
engine: the optimiser's whole state (the trials, their parameters and intermediate values,
CMA-ES's attributes) is then in the same SQLite or PostgreSQL database as the jobs, backed
up and migrated with them, and a restarted service resumes from it. Optuna's own RDBStorage
is not used: its tables (`studies`, `trials`, ...) would collide with the service's.

The service's one calibration driver appends (calibration_driver.py); routes only read.
Appends go through Database.write, which serialises writers in-process, so log numbers are
dense and in order.
"""
from __future__ import annotations

from typing import Any, Iterable

import optuna
from optuna.storages.journal import BaseJournalBackend, JournalStorage
from sqlalchemy import func, select

from .db import Database
from .models import CalibrationLog

optuna.logging.set_verbosity(optuna.logging.WARNING)


class DatabaseJournal(BaseJournalBackend):
    def __init__(self, db: Database, study_id: str):
        self.db, self.study_id = db, study_id

    def read_logs(self, log_number_from: int) -> Iterable[dict[str, Any]]:
        with self.db.read() as s:
            rows = s.execute(select(CalibrationLog.log)
                             .where(CalibrationLog.study_id == self.study_id, CalibrationLog.number >= log_number_from)
                             .order_by(CalibrationLog.number)).scalars().all()
        return list(rows)

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        with self.db.write() as s:
            n = s.execute(select(func.coalesce(func.max(CalibrationLog.number), -1))
                          .where(CalibrationLog.study_id == self.study_id)).scalar_one()
            s.add_all(CalibrationLog(study_id=self.study_id, number=n + 1 + k, log=log) for k, log in enumerate(logs))


def storage(db: Database, study_id: str) -> JournalStorage:
    """The study's Optuna storage (its logs replayed)."""
    return JournalStorage(DatabaseJournal(db, study_id))
