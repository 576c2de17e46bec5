"""Server-Sent Events of a job and of a study (issue 28): `GET /v1/jobs/{id}/events`,
`GET /v1/studies/{id}/events`; the encoding is FastAPI's (fastapi.sse).

A job's stream:
    event: state     {"job_id", "state", "attempt", "engine_id", "message", "at"}  every state
                     change once, from the job's history (the job_events table, migration
                     0005; the first is the submission, `queued` at created_at)
    event: summary   {"job_id", "step", "time", "values"}  each statistics row as the
                     service records it (stream_series.py's record, as its flush appends it)
    event: progress  {"job_id", "state", "progress", "eta_s"}  when it changed
    event: end       {"job_id", "state"}  once the job ended; then the stream closes
A study's stream: `state` of every member, `summary` of each member when it finishes (its
final summary), `study` {"study_id", "counts", "progress", "eta_s"} when it changed, and
`end` {"study_id", "state"} once every member ended. A calibration study's `study` also has
`calibration` {"state", "trials", "trials_ended"}, its progress is trials ended over the
budget, and its `end` comes when the calibration ends (finished, failed or cancelled).

Sources, read every POLL_S on the event loop (short indexed reads, as GET /v1/jobs/{id}):
the job row (state, progress, ETA; the dispatcher writes progress every stats_flush_s), the
job_events rows after the last one sent (read only when the job row's updated_at moved:
every state change moves it), and the statistics record (read from the byte offset of the
last row sent, when the file grew).

Event ids are cursors, opaque to clients: `j.<event row>.<record offset>.<progress key>`
(job) and `s.<event row>.<summary sent>.<study key>` (study). Each id says how far every
source has been sent, so a reconnect with `Last-Event-ID` sends what came after it in each
source and nothing before: no state change or statistics row is repeated or lost; progress
and the study's counts are values, sent again only if they differ from the ones the id
names.

The answer is an events.LiveStream (streams.py), not FastAPI's generator route with
`response_class=EventSourceResponse`: that path has no send timeout, pings on one
module-wide interval, and a dependency cannot hold the per-user slot for exactly the life
of the stream; the wire format is FastAPI's own (`format_sse_event`, `KEEPALIVE_COMMENT`).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import pathlib
import re
import time
from dataclasses import dataclass
from typing import AsyncIterator, Optional

import anyio
from fastapi.sse import KEEPALIVE_COMMENT, format_sse_event
from sqlalchemy import select

from . import queue as q
from . import stream_series
from .db import Database
from .models import Calibration, Job, JobEvent
from .streams import LiveStream, StreamSlots
from .studies import study_state

CALIBRATION_ENDED = ("finished", "failed", "cancelled")

POLL_S = 0.25
PING_S = 15.0                 # a heartbeat comment after this long without an event
READ_BYTES = 1 << 20          # of the statistics record per read
_JOB_ID = re.compile(r"^j\.(-1|\d+)\.(\d+)\.([0-9a-f]{1,16}|x)$")
_STUDY_ID = re.compile(r"^s\.(-1|\d+)\.([01])\.([0-9a-f]{1,16}|x)$")


class BadEventId(ValueError):
    pass


@dataclass
class JobCursor:
    event: int = -1            # last job_events id sent (0: the submission, which has no row)
    record: int = 0            # bytes of the statistics record sent
    progress: str = "x"        # key of the progress last sent

    def __str__(self) -> str:
        return f"j.{self.event}.{self.record}.{self.progress}"

    @classmethod
    def parse(cls, text: Optional[str]) -> "JobCursor":
        if not text:
            return cls()
        m = _JOB_ID.match(text.strip())
        if not m:
            raise BadEventId(f"Last-Event-ID {text[:80]!r} is not an event id of a job's stream")
        return cls(int(m.group(1)), int(m.group(2)), m.group(3))


@dataclass
class StudyCursor:
    event: int = -1
    summary_sent: int = 1      # 0: the last event was a member's finish whose summary is not sent yet
    study: str = "x"

    def __str__(self) -> str:
        return f"s.{self.event}.{self.summary_sent}.{self.study}"

    @classmethod
    def parse(cls, text: Optional[str]) -> "StudyCursor":
        if not text:
            return cls()
        m = _STUDY_ID.match(text.strip())
        if not m:
            raise BadEventId(f"Last-Event-ID {text[:80]!r} is not an event id of a study's stream")
        return cls(int(m.group(1)), int(m.group(2)), m.group(3))


def _key(value) -> str:
    return hashlib.blake2b(json.dumps(value, sort_keys=True).encode(), digest_size=8).hexdigest()


def _finite(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _event(name: str, data: dict, cursor) -> bytes:
    return format_sse_event(data_str=json.dumps(data, allow_nan=False), event=name, id=str(cursor))


def _state_data(job_id: str, e) -> dict:
    return {"job_id": job_id, "state": e.state, "attempt": e.attempt, "engine_id": e.engine_id,
            "message": e.message, "at": e.at}


def _summary_data(job_id: str, row: dict) -> dict:
    values = {k: _finite(v) for k, v in row.items() if k not in ("time", "step", stream_series.IMPACTS)}
    step = row.get("step")
    return {"job_id": job_id, "step": int(step) if isinstance(step, (int, float)) and math.isfinite(step) else None,
            "time": _finite(row.get("time")), "values": values}


def _progress_data(job_id: str, state: str, progress: float, eta_s: float) -> dict:
    return {"job_id": job_id, "state": state, "progress": round(float(progress or 0.0), 4),
            "eta_s": round(float(eta_s), 1) if eta_s is not None and eta_s >= 0 else None}


class _Events(LiveStream):
    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, idle_s: float, db: Database):
        super().__init__(slots, user_id, send_timeout_s, media_type="text/event-stream")
        self.db, self.idle_s = db, idle_s

    def ticks(self) -> AsyncIterator[list]:  # pragma: no cover - abstract
        raise NotImplementedError

    async def source(self) -> AsyncIterator[bytes]:
        """Each tick's events (a list; None: the stream ends), heartbeats while idle, and the
        idle limit."""
        last_new = last_sent = time.monotonic()
        async for batch in self.ticks():
            now = time.monotonic()
            if batch is None:
                return
            for chunk in batch:
                yield chunk
            if batch:
                last_new = last_sent = time.monotonic()
            elif now - last_new >= self.idle_s:
                return
            elif now - last_sent >= PING_S:
                last_sent = now
                yield KEEPALIVE_COMMENT


class JobEvents(_Events):
    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, idle_s: float, db: Database,
                 job_dir: pathlib.Path, job_id: str, cursor: JobCursor, stats_flush_s: float = 0.5):
        super().__init__(slots, user_id, send_timeout_s, idle_s, db)
        self.job_id, self.record = job_id, stream_series.record_path(job_dir)
        self.cursor = cursor
        # The dispatcher's flush may take a job's last rows just before the job ends and
        # append them just after (progress_buffer.py `flush`, a transaction behind the finish):
        # the end waits that long past finished_at, reading rows meanwhile.
        self.end_linger_s = 2 * stats_flush_s + 0.5

    def _rows(self) -> tuple[list[tuple[dict, int]], bool]:
        """Statistics rows appended after the cursor, (row, offset past its line), and
        whether that is all there is now (False: more than one read behind)."""
        try:
            size = os.stat(self.record).st_size
        except FileNotFoundError:
            return [], True
        start = self.cursor.record
        if size <= start:
            return [], True
        with open(self.record, "rb") as f:
            f.seek(start)
            data = f.read(min(READ_BYTES, size - start))
        out, pos = [], 0
        while True:
            nl = data.find(b"\n", pos)
            if nl < 0:
                break                      # a partial last line: the next tick takes it whole
            line = data[pos:nl]
            pos = nl + 1
            try:
                row = json.loads(line)
            except ValueError:
                row = None
            # A line that is not a row (never written by the service) is skipped.
            out.append((row if isinstance(row, dict) else {}, start + pos))
        if len(data) == READ_BYTES and pos == 0:
            out.append(({}, start + len(data)))   # one line longer than a read: skipped, not stalled on
        return out, start + len(data) >= size

    async def ticks(self):
        c, job_id = self.cursor, self.job_id
        updated = None
        while True:
            with self.db.engine.connect() as conn:
                job = conn.execute(select(Job.state, Job.progress, Job.eta_s, Job.updated_at, Job.created_at,
                                          Job.finished_at)
                                   .where(Job.id == job_id)).first()
                events = []
                if job is not None and job.updated_at != updated:
                    updated = job.updated_at
                    events = conn.execute(select(JobEvent).where(JobEvent.job_id == job_id, JobEvent.id > max(c.event, 0))
                                          .order_by(JobEvent.id)).all()
            if job is None:
                yield [_event("end", {"job_id": job_id, "state": "deleted"}, c)]
                yield None
                return
            out = []
            if c.event < 0:
                c.event = 0
                out.append(_event("state", {"job_id": job_id, "state": q.QUEUED, "attempt": 0, "engine_id": None,
                                            "message": "submitted", "at": job.created_at}, c))
            for e in events:
                c.event = e.id
                out.append(_event("state", _state_data(job_id, e), c))
            rows, caught_up = self._rows()
            for row, offset in rows:
                c.record = offset
                if row:
                    out.append(_event("summary", _summary_data(job_id, row), c))
            data = _progress_data(job_id, job.state, job.progress, job.eta_s)
            key = _key([data["progress"], data["eta_s"], data["state"]])
            if key != c.progress:
                c.progress = key
                out.append(_event("progress", data, c))
            if job.state in q.TERMINAL and caught_up and time.time() >= (job.finished_at or 0.0) + self.end_linger_s:
                out.append(_event("end", {"job_id": job_id, "state": job.state}, c))
                yield out
                yield None
                return
            yield out
            await anyio.sleep(POLL_S if caught_up else 0)


class StudyEvents(_Events):
    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, idle_s: float, db: Database,
                 study_id: str, owner_id: int, cursor: StudyCursor):
        super().__init__(slots, user_id, send_timeout_s, idle_s, db)
        self.study_id, self.owner_id, self.cursor = study_id, owner_id, cursor

    def _summary(self, job) -> bytes:
        s = dict(job.summary or {})
        self.cursor.summary_sent = 1
        return _event("summary", _summary_data(job.id, s), self.cursor)

    async def ticks(self):
        c, sid = self.cursor, self.study_id
        updated = None
        while True:
            last = None
            with self.db.engine.connect() as conn:
                # Only the study owner's jobs: nothing of another user's reaches this stream.
                members = conn.execute(select(Job.id, Job.state, Job.progress, Job.eta_s, Job.updated_at, Job.summary,
                                              Job.study_index)
                                       .where(Job.study_id == sid, Job.owner_id == self.owner_id)).all()
                # A calibration (issue 31) ends when its driver says so, not when its members
                # so far have: between trials they all may have ended.
                cal = conn.execute(select(Calibration.state, Calibration.spec)
                                   .where(Calibration.study_id == sid)).first()
                stamp = sorted((m.id, m.updated_at) for m in members)
                events = []
                if stamp != updated:
                    updated = stamp
                    events = conn.execute(select(JobEvent).join(Job, Job.id == JobEvent.job_id)
                                          .where(JobEvent.study_id == sid, Job.owner_id == self.owner_id,
                                                 JobEvent.id > max(c.event, 0))
                                          .order_by(JobEvent.id)).all()
                    if c.summary_sent == 0 and c.event > 0:
                        last = conn.execute(select(JobEvent.job_id, JobEvent.state)
                                            .where(JobEvent.id == c.event)).first()
            by_id = {m.id: m for m in members}
            out = []
            if c.summary_sent == 0:
                # Resumed after a member's finish whose summary was not taken yet.
                if last is not None and last.state == q.FINISHED and last.job_id in by_id:
                    out.append(self._summary(by_id[last.job_id]))
                c.summary_sent = 1
            for e in events:
                c.event, c.summary_sent = e.id, 1
                finished = e.state == q.FINISHED and e.job_id in by_id
                if finished:
                    c.summary_sent = 0
                out.append(_event("state", _state_data(e.job_id, e), c))
                if finished:
                    out.append(self._summary(by_id[e.job_id]))
            counts = {k: 0 for k in q.STATES}
            for m in members:
                counts[m.state] = counts.get(m.state, 0) + 1
            progress = sum(1.0 if m.state == q.FINISHED else (m.progress or 0.0) for m in members) / max(len(members), 1)
            etas = [m.eta_s for m in members if m.state == q.RUNNING and m.eta_s is not None and m.eta_s >= 0]
            eta = None if counts[q.QUEUED] or not etas else round(max(etas), 1)
            data = {"study_id": sid, "counts": counts, "progress": round(progress, 4), "eta_s": eta}
            ended = bool(members) and all(m.state in q.TERMINAL for m in members)
            state = study_state(counts)
            if cal is not None:
                planned = int(cal.spec["trials"])
                done = sum(1 for m in members if m.study_index is not None and m.study_index < planned
                           and m.state in q.TERMINAL)
                ended = cal.state in CALIBRATION_ENDED
                state = cal.state
                data["progress"] = 1.0 if ended else round(min(0.9 * done / max(planned, 1), 0.99), 4)
                data["eta_s"] = None
                data["calibration"] = {"state": cal.state, "trials": planned, "trials_ended": done}
            key = _key([counts, data["progress"], eta, data.get("calibration")])
            if key != c.study:
                c.study = key
                out.append(_event("study", data, c))
            if ended:
                out.append(_event("end", {"study_id": sid, "state": state}, c))
                yield out
                yield None
                return
            yield out
            await anyio.sleep(POLL_S)
