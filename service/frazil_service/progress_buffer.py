"""The progress and statistics of running jobs, held in memory between database writes.

Progress and ETA (from `frazil/v1/jobs/*/status`), and the statistics of
`frazil/v1/jobs/*/stats` (the latest row is the job's summary), are coalesced in memory
and written every `stats_flush_s`; every statistics row also goes into the job's record
of the stream (stream_series.py), which answers its series until result.h5 is there.
Each is checked against its assignment when it comes (assignments.py), and written only
into the running assignment it was checked against.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

from sqlalchemy import update

from . import queue as q
from . import stream_series
from .assignments import LATE
from .models import Job
from .results import clean

log = logging.getLogger("frazil.dispatch")


@dataclass
class _Pending:
    progress: Optional[float] = None
    eta_s: Optional[float] = None
    stats: Optional[dict] = None
    step: int = -1
    rows: list = field(default_factory=list)  # every statistics row since the last flush, as they came
    at: float = field(default_factory=time.time)
    token: Optional[str] = None   # the assignment it came with (None: a trusted in-process call)


class ProgressBuffer:
    def __init__(self, settings, db, assignments):
        self.settings, self.db, self.assignments = settings, db, assignments
        self._pending: dict[str, _Pending] = {}
        self._pending_lock = threading.Lock()

    def progress(self, job_id: str, token: Optional[str], progress: float, eta_s: float) -> None:
        """A Running status (checked against its assignment, or trusted when token is None)."""
        with self._pending_lock:
            p = self._pending.get(job_id)
            if p is None or p.token != token:
                p = self._pending[job_id] = _Pending(token=token, rows=p.rows if p else [])
            p.progress, p.eta_s = progress, eta_s

    def on_stats(self, sample) -> None:
        from frazil_proto import codec
        a = self.assignments
        st = a.decode_bound(sample, "stats", codec.decode_stats)
        if st is None:
            return
        why = a.holds(st.job_id, st.engine_id, st.token,
                      lambda control_token: codec.stats_authentic(st, control_token))
        if why == LATE:
            return
        if why is not None:
            a.drop(why)
            a.revoke_if_stale(st.job_id, st.token)
            log.warning("dropped statistics of job %s from engine %r: %s", st.job_id, st.engine_id, why)
            return
        values = dict(st.values)
        values.setdefault("time", st.time)
        values.setdefault("step", float(st.step))
        with self._pending_lock:
            p = self._pending.get(st.job_id)
            if p is None or p.token != st.token:
                # A new assignment: its progress and summary start afresh; the rows already
                # taken stay to be recorded (the record's own rule orders a resume's repeats).
                p = self._pending[st.job_id] = _Pending(token=st.token, rows=p.rows if p else [])
            if st.step >= p.step:
                p.stats, p.step = values, st.step
            # The record's row: the values, and the window's impact statistics when the
            # message carries them (stream_series.py; not part of the summary).
            p.rows.append(values if st.impacts is None else {**values, stream_series.IMPACTS: st.impacts})

    def finished(self, job_id: str) -> None:
        """The job is finished (inside the write transaction that finished it): its buffered
        rows go into its record now; its progress and summary are the result's."""
        with self._pending_lock:
            p = self._pending.pop(job_id, None)
        if p is not None and p.rows:
            self._record(job_id, p.rows)

    def _record(self, job_id: str, rows: list[dict]) -> None:
        """Appends statistics rows (each checked against its assignment when it came) to the
        job's record of the stream. Called inside a write transaction that found the job's
        row: a job deleted meanwhile (its folder removed after its row) gets no folder back."""
        try:
            stream_series.append(self.settings.job_dir(job_id), rows)
        except OSError as e:
            log.warning("job %s: cannot record %d statistics rows: %s", job_id, len(rows), e)

    def flush(self) -> None:
        with self._pending_lock:
            pending, self._pending = self._pending, {}
        if not pending:
            return
        now = time.time()
        with self.db.write() as s:
            for job_id, p in pending.items():
                vals: dict = {"updated_at": now}
                if p.progress is not None:
                    vals["progress"] = float(p.progress)
                    vals["eta_s"] = float(p.eta_s)
                # Only into the running assignment the messages were checked against.
                held = [Job.id == job_id, Job.state == q.RUNNING]
                if p.token is not None:
                    held.append(Job.assignment_token == p.token)
                if vals.keys() - {"updated_at"}:
                    s.execute(update(Job).where(*held).values(**vals))
                if p.stats is not None:
                    s.execute(update(Job).where(*held, Job.summary_step <= p.step)
                              .values(summary=clean(p.stats), summary_step=p.step))
                if p.rows and s.get(Job, job_id) is not None:
                    self._record(job_id, p.rows)

    def flush_loop(self, stop: threading.Event) -> None:
        while not stop.wait(self.settings.stats_flush_s):
            try:
                self.flush()
            except Exception:  # noqa: BLE001
                log.exception("flushing progress")
