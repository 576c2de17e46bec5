"""A job's recording followed as the recorder writes it, and a study's recordings as one
Rerun stream (issue 28): `GET /v1/jobs/{id}/recording.rrd?follow=true` and
`GET /v1/studies/{id}/recording.rrd[?follow=true]`.

The recorder writes DATA/jobs/{id}/recording.rrd append-only and moves the committed
length in its index (frazil_proto.recording_index) past every whole message it adds. A
follower sends the committed prefix, then every newly committed byte, and ends once the
index says final and all of it is sent: the bytes it sends are the final file's, in order,
whatever moment it joined. A job re-queued or resumed elsewhere keeps its file (the
recorder appends a segment, whose messages carry the same recording id), so its follower
simply reads on. The index is watched by `stat` every POLL_S; it is replaced by rename on
each commit, so a change of inode or mtime says there is something to read.

The study stream is one Rerun stream (the framing: frazil_proto/rrd_stream.py): one stream
header (12 bytes, the same in every member's file, written by the same rerun), then whole
messages of each member. A member's committed bytes always end on a message boundary, so
sending each member's new committed bytes as one block, member after member, interleaves
the members at message boundaries without parsing them. Each member's messages carry their own recording id, so the viewer
shows one recording per member. A member file without an index (written whole by rerun's
own file sink) ends with an End message and footers, which would end the stream for a
reader: only its messages up to the End are sent (`whole_messages`, reading the 16-byte
message headers only). A member whose stream header differs from the first member's (another
rerun version) cannot share the stream and is left out, with a log line.

Reads are at most CHUNK_BYTES, done inline on the event loop: the bytes were just written
by the recorder and are in the page cache, and a thread per read would cost a thread hop
per chunk for every follower (streams.py says why no thread is held).
"""
from __future__ import annotations

import logging
import os
import pathlib
import time
from typing import AsyncIterator, Optional

import anyio
from sqlalchemy import select

from frazil_proto import rrd_stream
from frazil_proto.rrd_stream import STREAM_HEADER_BYTES
from frazil_proto.recording_index import RECORDING_NAME, complete_length, index_path

from . import queue as q
from .db import Database
from .models import Job
from .streams import LiveStream, StreamSlots

log = logging.getLogger("frazil.service")

POLL_S = 0.1                 # the recorder commits every 0.1 s (viewer/frazil_viewer/live.py housekeeping)
CHUNK_BYTES = 256 * 1024
STATE_POLL_S = 1.0           # how often the job rows are read again (members, ended jobs)
# An ended job whose recording does not exist by then will not get one (the recorder opens
# a job's file at its first message, long before its last status).
NO_RECORDING_GRACE_S = 10.0

def whole_messages(fd: int, size: int) -> int:
    """Bytes of an .rrd (size `size`) up to its last whole message before any End message:
    a footerless stream a reader can take whole. Reads only the message headers; 0 when the
    file does not start with a stream header, and it stops at a kind that is not rerun's."""
    try:
        return rrd_stream.whole_length(lambda pos, n: os.pread(fd, n, pos), size, strict=False)
    except rrd_stream.FramingError:
        return 0


class RecordingTail:
    """One recording file read as it grows: `length` committed bytes (of which `sent` are
    taken), `final` once the index says so. `cut_end`: a file without an index counts only
    up to its End message (for the study stream, whose reader must not meet an End)."""

    def __init__(self, path: pathlib.Path, cut_end: bool = False):
        self.path, self.index, self.cut_end = path, index_path(path), cut_end
        self.fd = -1
        self.sent = self.length = 0
        self.final = False
        self._seen: Optional[tuple] = None

    @property
    def exists(self) -> bool:
        return self.fd >= 0

    def poll(self) -> None:
        """Reads the committed length again if the index changed (or the file appeared)."""
        if self.fd < 0:
            try:
                self.fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
            except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
                return
        try:
            st = os.stat(self.index)
            seen = (st.st_ino, st.st_mtime_ns, st.st_size)
        except FileNotFoundError:
            seen = None
        if seen is not None and seen == self._seen:
            return
        size = os.fstat(self.fd).st_size     # after the index: every byte it counts is on disk
        try:
            length, final = complete_length(self.path, size)
        except (ValueError, OSError) as e:   # a half-made index cannot happen (rename); a broken one can
            log.warning("%s: %s; read again later", self.index, e)
            return
        if seen is None:
            if size == 0:
                # The recorder creates the file just before its first index: not a recording yet.
                length, final = 0, False
            elif self.cut_end:
                length = whole_messages(self.fd, size)
        self._seen = seen
        self.length, self.final = max(self.length, length), final

    def read(self) -> bytes:
        n = min(CHUNK_BYTES, self.length - self.sent)
        chunk = os.pread(self.fd, n, self.sent) if n > 0 else b""
        self.sent += len(chunk)
        return chunk

    @property
    def done(self) -> bool:
        return self.final and self.sent >= self.length

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def ended_long_ago(state: Optional[str], finished_at: Optional[float], now: float) -> bool:
    """Whether a job without a recording will not get one: gone, or ended NO_RECORDING_GRACE_S ago."""
    return state is None or (state in q.TERMINAL and now - (finished_at or 0.0) >= NO_RECORDING_GRACE_S)


class JobFollow(LiveStream):
    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, idle_s: float, db: Database,
                 job_dir: pathlib.Path, job_id: str):
        super().__init__(slots, user_id, send_timeout_s, media_type="application/octet-stream",
                         headers={"x-frazil-follow": "true",
                                  "content-disposition": f'attachment; filename="{job_id}.rrd"'})
        self.db, self.job_id, self.idle_s = db, job_id, idle_s
        self.tail = RecordingTail(job_dir / RECORDING_NAME)

    def _job_row(self):
        with self.db.engine.connect() as conn:
            return conn.execute(select(Job.state, Job.finished_at).where(Job.id == self.job_id)).first()

    async def source(self) -> AsyncIterator[bytes]:
        tail = self.tail
        last_new = time.monotonic()
        next_state = 0.0
        while True:
            tail.poll()
            while tail.sent < tail.length:
                chunk = tail.read()
                if not chunk:   # cut below its committed length: never by Frazil's recorder
                    log.warning("job %s: %s shrank below its committed length; follow ends", self.job_id,
                                tail.path)
                    return
                last_new = time.monotonic()
                yield chunk
            if tail.done:
                return
            now = time.monotonic()
            if not tail.exists and now >= next_state:
                next_state = now + STATE_POLL_S
                row = self._job_row()
                if ended_long_ago(row and row[0], row and row[1], time.time()):
                    return            # deleted, or ended without a recording
            if now - last_new >= self.idle_s:
                log.info("job %s: nothing new in its recording for stream_idle_s = %g s: follow ends",
                         self.job_id, self.idle_s)
                return
            await anyio.sleep(POLL_S)

    def close(self) -> None:
        self.tail.close()


class _Member:
    def __init__(self, job_id: str, path: pathlib.Path):
        self.job_id = job_id
        self.tail = RecordingTail(path, cut_end=True)
        self.state: Optional[str] = None
        self.finished_at: Optional[float] = None
        self.left_out = False


class StudyRecording(LiveStream):
    """Every member's recording in one Rerun stream; `follow`: until each member's
    recording is final (or the member ended without one), else what is committed now."""

    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, idle_s: float, db: Database,
                 jobs_dir: pathlib.Path, study_id: str, owner_id: int, follow: bool):
        super().__init__(slots, user_id, send_timeout_s, media_type="application/octet-stream",
                         headers={"x-frazil-follow": "true" if follow else "false",
                                  "content-disposition": f'attachment; filename="{study_id}.rrd"'})
        self.db, self.jobs_dir, self.study_id, self.owner_id = db, jobs_dir, study_id, owner_id
        self.idle_s, self.follow = idle_s, follow
        self.members: dict[str, _Member] = {}
        self.header: Optional[bytes] = None

    def refresh(self) -> None:
        """The study's members now (a continuation joins its parent's study). Only the
        study owner's jobs: nothing of another user's can reach this stream."""
        with self.db.engine.connect() as conn:
            rows = conn.execute(select(Job.id, Job.state, Job.finished_at)
                                .where(Job.study_id == self.study_id, Job.owner_id == self.owner_id)
                                .order_by(Job.study_index, Job.created_at, Job.id)).all()
        seen = set()
        for job_id, state, finished_at in rows:
            seen.add(job_id)
            m = self.members.get(job_id)
            if m is None:
                m = self.members[job_id] = _Member(job_id, self.jobs_dir / job_id / RECORDING_NAME)
            m.state, m.finished_at = state, finished_at
        for job_id in set(self.members) - seen:          # deleted meanwhile
            self.members.pop(job_id).tail.close()

    def _member_done(self, m: _Member, now: float) -> bool:
        if m.left_out or m.tail.done:
            return True
        return not m.tail.exists and ended_long_ago(m.state, m.finished_at, now)

    async def source(self) -> AsyncIterator[bytes]:
        last_new = time.monotonic()
        next_state = 0.0
        while True:
            now = time.monotonic()
            if now >= next_state:
                next_state = now + STATE_POLL_S
                self.refresh()
            for m in list(self.members.values()):
                if m.left_out:
                    continue
                t = m.tail
                t.poll()
                if t.sent == 0:
                    if t.length < STREAM_HEADER_BYTES:
                        continue
                    header = os.pread(t.fd, STREAM_HEADER_BYTES, 0)
                    if self.header is None:
                        self.header = header
                        yield header
                    elif header != self.header:
                        m.left_out = True
                        log.warning("study %s: %s has stream header %r, the stream %r (another rerun?): left out "
                                    "of the study's stream", self.study_id, t.path, header, self.header)
                        continue
                    t.sent = STREAM_HEADER_BYTES
                while t.sent < t.length:
                    chunk = t.read()
                    if not chunk:
                        m.left_out = True
                        log.warning("study %s: %s shrank below its committed length; left out", self.study_id,
                                    t.path)
                        break
                    last_new = time.monotonic()
                    yield chunk
            if not self.follow:
                return
            now = time.monotonic()
            if self.members and all(self._member_done(m, time.time()) for m in self.members.values()):
                return
            if now - last_new >= self.idle_s:
                log.info("study %s: nothing new in its recordings for stream_idle_s = %g s: follow ends",
                         self.study_id, self.idle_s)
                return
            await anyio.sleep(POLL_S)

    def close(self) -> None:
        for m in self.members.values():
            m.tail.close()
