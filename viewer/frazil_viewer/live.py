"""Live recording: subscribe over Zenoh to one job, a study or every job; one .rrd per job.

Threads: Zenoh's callbacks only queue (topic, job id, payload); one processing thread (the
caller of `run`) decodes, opens and closes recordings and logs. Frames are the one
droppable message (keys.md): when more than `max_pending_frames` of one job wait in the
queue the newest is dropped and counted; statistics and status are never dropped.

A job's recording opens at its first message, once the service has vouched for the job:
the recorder asks `frazil/v1/announce/jobs/{id}` (frazil_proto.announce) and records no job
the service does not know (messages for an id it refused are skipped and counted, and the
id is asked about again at most once a second). Every half second it also asks the same
queryable on the scope's wildcard, which lists the running jobs: a job on that list is
known before its first message arrives.

Only the job's current assignment is recorded (issue 27, finding 6): the service's reply
names the assignment's token, and a frame, statistic or status counts only if it carries
that token. An engine certificate cannot read it (only the service and the assigned engine
know it; only the recorder role may ask the announce queryable), so messages it puts on
another job's keys are skipped. A job re-queued to another engine has a new assignment: once
the service's list shows its token (within LIST_POLL_S), only its messages count.

Memory is bounded across jobs (finding 8): messages of ids not yet vouched for share a small
lane (MAX_UNVOUCHED_PENDING messages, MAX_UNVOUCHED_BYTES), queued frames of all jobs
together at most MAX_QUEUED_FRAME_BYTES, and everything queued at most MAX_QUEUED_BYTES;
past these, messages are dropped in Zenoh's thread, before a copy is kept, and counted.
Ids the service has not listed cost at most NEW_ID_QUERIES_PER_S queries a second; the
listing thread asks about such an id as soon as a message comes for it (issue 28: a
recorder that is behind would otherwise leave a short job's messages in that small lane
until its processing thread got there, and drop them).

The reply's particle count bounds the particle ids of the job's frames: a frame with a
larger id is skipped, never sized for. The recording is DATA/jobs/{id}/recording.rrd, written
append-only with its index recording.json (frazil_proto.recording_index): every few tenths
of a second what has been logged is committed, and a reader takes the committed prefix, a
valid .rrd at any moment. A recording that exists already (the recorder restarted, the job
was re-queued, or it resumes on another worker) gains a new segment; nothing committed is
ever dropped. Where another live recorder holds recording.rrd, this one writes
recording.1.rrd (.2, ...) instead. The recorder never queries `latest_frame` (finding 7:
an engine certificate may serve that key for every job and would learn each id asked for):
a frame without radii for particles whose radii were never seen (a recorder that joins
mid-run) makes it send `SendRadii` on the job's control key (at most once a second). The
job document comes over the fabric from the service's `frazil/v1/announce/jobs/{id}/document`
(issue 28: a recorder on another host has no access to the server's DATA), asked again every
`doc_poll_s` until it comes. A Finished, Failed or Cancelled status closes the file once no
message of the job has come for `linger_s` (frames may arrive after the status: ordering
holds per key only); the file is then flushed, complete, and its index says final.

A recording is complete when it says final (issue 28). Frames the queue dropped are counted
per job, across segments, in the index (`dropped`). Before a Finished job's recording is
made final, the recorder asks the service's `frazil/v1/announce/jobs/{id}/snapshots` for the
snapshots of the job's result.h5, waiting (at most `fill_timeout_s`) while the service does
not have the result yet (a worker's files may still be in transfer), and logs every snapshot
the recording lacks in any segment, at its own time, as the engine's frame of that step
(`filled`); the index then says `complete` (every snapshot of the result has a frame). At
most FILL_PER_PASS snapshots are asked for per housekeeping pass over all jobs, so the
other jobs' messages wait at most that long. A failed or cancelled job is closed as it is
(`complete` null: there is no result to compare with).

A job folder that disappears (the job was deleted; findings 14, 15) abandons that job's
recording: the recorder goes on with every other job, never re-creates the folder, and
removes what it wrote for a job the service no longer knows.
"""
from __future__ import annotations

import hmac
import json
import logging
import os
import pathlib
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Optional

from frazil_proto import announce, codec, keys
from frazil_proto.recording_index import RECORDING_NAME, complete_length, index_path

from . import colormap
from .recording import JobRecording
from .rrd_file import RecordingBusy

log = logging.getLogger("frazil_viewer")

TOPICS = ("frames", "stats", "status")
MAX_PARALLEL_RECORDINGS = 8                # recording.rrd, recording.1.rrd, ... of one job
REFUSED_RETRY_S = 1.0                      # ask the service again about an id it refused
MAX_REFUSED_IDS = 4096                     # the refused ids remembered (a flood of made-up ids)
# Issue 27, finding 8: the queue's bounds across jobs (a per-key bound let made-up ids
# queue everything sent: 400-620 MB per 0.5 GB).
# Issue 28: a recorder that is behind holds a new job's first messages here until it has
# vouched for the id; at 64 a short job's every message (its Finished status included)
# could be dropped and the job never recorded. The bytes bound below is what bounds memory.
MAX_UNVOUCHED_PENDING = 512                # queued messages of ids the recorder does not know yet
MAX_UNVOUCHED_BYTES = 16 << 20
MAX_QUEUED_FRAME_BYTES = 256 << 20         # every job's queued frames together
MAX_QUEUED_BYTES = 512 << 20               # everything queued (statistics and status included)
NEW_ID_QUERIES_PER_S = 20.0                # announce queries for ids not on the service's list
MAX_WANTED_IDS = 256                       # ids waiting for the lister to ask about them
LIST_POLL_S = 0.5                          # how often the service's list of running jobs is asked for
TOKEN_RECHECK_S = 1.0                      # an unopened job's assignment asked again at most this often
MAX_CLOSED_REMEMBERED = 10000
# Issue 28: filling a finished job's recording in from its result before it is final.
FILL_TIMEOUT_S = 300.0                     # how long the service may take to hold the result
FILL_POLL_S = 0.5                          # how often the snapshot listing is asked for while not ready
FILL_PER_PASS = 4                          # snapshots asked for per housekeeping pass, all jobs together
SHUTDOWN_FILL_S = 10.0                     # a stopping recorder fills each finished job at most this long
MAX_DOC_BYTES = 1 << 20                    # a document reply
MAX_LISTING_BYTES = 8 << 20                # a snapshot listing reply
# A test setting, never for production: seconds slept before each live message is logged,
# so that a test can make the recorder fall behind and drop frames (docs/viewer.md).
RECORD_DELAY_ENV = "FRAZIL_RECORD_DELAY_S"


@dataclass(frozen=True)
class Scope:
    """What to record: kind 'job' (one id), 'study' (ids '<study>.<nn>') or 'all'."""
    kind: str
    ident: Optional[str] = None

    def __post_init__(self):
        if self.kind not in ("job", "study", "all"):
            raise ValueError(f"unknown scope {self.kind!r}")
        if self.kind != "all":
            keys.check_id(self.ident)

    def key(self, topic: str) -> str:
        if self.kind == "job":
            return keys.job(self.ident, topic)
        if self.kind == "study":
            return f"{keys.PREFIX}/jobs/{self.ident}.$*/{topic}"
        return keys.job_wildcard(topic)

    def matches(self, job_id: str) -> bool:
        if self.kind == "job":
            return job_id == self.ident
        if self.kind == "study":
            return job_id.startswith(self.ident + ".") and len(job_id) > len(self.ident) + 1
        return True

    def announce_key(self) -> str:
        """The service's announce queryable for this scope: one job, or a wildcard that
        lists the scope's running jobs."""
        if self.kind == "job":
            return keys.announce(self.ident)
        if self.kind == "study":
            return f"{keys.ANNOUNCE_JOBS}/{self.ident}.$*"
        return keys.ANNOUNCE_WILDCARD


@dataclass
class _Job:
    rec: JobRecording
    dir: pathlib.Path
    particles: int
    opened: float
    last_message: float
    terminal_at: Optional[float] = None
    doc_loaded: bool = False
    doc_next_check: float = 0.0
    doc_failures: int = 0
    radii_requested: float = -1e9
    radii_requests: int = 0
    token: str = ""                        # the assignment whose messages count
    fill: Optional["_Fill"] = None          # filling in from the result (a Finished job)


@dataclass
class _Fill:
    """Where filling a finished job's recording in from its result.h5 stands."""
    started: float
    next_ask: float = 0.0
    result_steps: Optional[list] = None    # the result's snapshot steps, once the service holds it
    missing: list = field(default_factory=list)
    unreadable: int = 0                    # snapshots the service could not give
    done: bool = False
    complete: Optional[bool] = None


@dataclass
class Counters:
    messages: int = 0
    skipped: int = 0                       # bad or unknown messages (one warning each)
    dropped_frames: int = 0                # frames dropped because the queue was full
    opened: int = 0
    closed: int = 0
    radii_requests: int = 0
    unannounced: int = 0                   # messages for jobs the service does not vouch for
    forged: int = 0                        # messages without the job's assignment token
    overflow: int = 0                      # messages dropped by the queue's bounds across jobs
    abandoned: int = 0                     # recordings whose folder disappeared
    late: dict = field(default_factory=dict)   # job id -> messages after its file was closed


def open_recording(job_id: str, jdir: pathlib.Path, **kw) -> JobRecording:
    """The job's recording.rrd, or recording.N.rrd while another recorder holds the first."""
    for n in range(MAX_PARALLEL_RECORDINGS):
        name = RECORDING_NAME if n == 0 else RECORDING_NAME.replace(".rrd", f".{n}.rrd")
        try:
            return JobRecording(job_id, jdir / name, **kw)
        except RecordingBusy as exc:
            log.warning("job %s: %s; trying the next name", job_id, exc)
    raise RecordingBusy(f"job {job_id}: {MAX_PARALLEL_RECORDINGS} recorders already write its recordings")


def _is_final(path: pathlib.Path) -> bool:
    try:
        return complete_length(path, path.stat().st_size)[1]
    except (OSError, ValueError):
        return False


class LiveRecorder:
    def __init__(self, scope: Scope, data_dir, *, zenoh_config=None, session=None,
                 connect: Optional[str] = None, speed_max: float = colormap.SPEED_MAX,
                 linger_s: float = 1.0, max_pending_frames: int = 8, latest_timeout_s: float = 2.0,
                 doc_poll_s: float = 0.5, list_poll_s: float = LIST_POLL_S,
                 fill_timeout_s: float = FILL_TIMEOUT_S, record_delay_s: Optional[float] = None):
        self.scope = scope
        self.data_dir = pathlib.Path(data_dir)
        self.connect = connect
        self.speed_max = speed_max
        self.linger_s = linger_s
        self.max_pending_frames = max_pending_frames
        self.latest_timeout_s = latest_timeout_s      # how long a query of the service waits
        self.doc_poll_s = doc_poll_s
        self.fill_timeout_s = fill_timeout_s
        if record_delay_s is None:
            record_delay_s = float(os.environ.get(RECORD_DELAY_ENV) or 0.0)
        self.record_delay_s = max(0.0, record_delay_s)
        if self.record_delay_s:
            log.warning("%s=%g: each live message waits that long before it is logged (a test setting)",
                        RECORD_DELAY_ENV, self.record_delay_s)
        self.list_poll_s = list_poll_s
        self.counters = Counters()
        self.jobs: dict[str, _Job] = {}
        self.closed: "OrderedDict[str, pathlib.Path]" = OrderedDict()   # job id -> its finished recording
        self._queue: "queue.Queue" = queue.Queue()
        self._pending: dict[str, int] = {}   # frames key -> its frames queued now
        self._dropped: dict[str, int] = {}   # frames key -> frames dropped there (the queue was full)
        self._pending_lock = threading.Lock()
        self._unvouched_n = 0                # queued messages of ids not vouched for, and their bytes
        self._unvouched_bytes = 0
        self._frame_bytes = 0                # queued frames' bytes (all jobs)
        self._queued_bytes = 0               # everything queued
        self._zenoh_config = zenoh_config
        self.announced: dict[str, announce.Announcement] = {}
        self._listed: dict[str, announce.Announcement] = {}   # the service's running jobs (replaced whole)
        self._refused: dict[str, float] = {}       # job id -> when the service last said no
        self._rechecked: dict[str, float] = {}     # job id -> when its assignment was last asked for
        self._trusted: set = set()                 # vouched for by the caller (bench), not the service
        self._gone: "OrderedDict[str, None]" = OrderedDict()   # abandoned: the folder disappeared
        self._query_budget = NEW_ID_QUERIES_PER_S
        self._query_budget_at = time.monotonic()
        self.session = session
        self._own_session = session is None
        self._subs = []
        self._stop_listing = threading.Event()
        self._wake_lister = threading.Event()
        self._wanted_lock = threading.Lock()
        self._wanted: "OrderedDict[str, None]" = OrderedDict()   # ids to ask about now (lister)
        self._prompt: "OrderedDict[str, announce.Announcement]" = OrderedDict()   # vouched by those asks
        self._lister: Optional[threading.Thread] = None

    # ------------------------------------------------------------------ zenoh side

    def start(self) -> None:
        import zenoh
        if self.session is None:
            conf = self._zenoh_config
            if conf is None:
                conf = zenoh.Config()
            elif not isinstance(conf, zenoh.Config):
                conf = zenoh.Config.from_file(str(conf))
            self.session = zenoh.open(conf)
        self.refresh_listed()
        for topic in TOPICS:
            self._subs.append(self.session.declare_subscriber(self.scope.key(topic), self._callback(topic)))
        self._lister = threading.Thread(target=self._list_loop, name="frazil-record-list", daemon=True)
        self._lister.start()
        log.info("subscribed to %s; recordings go to %s/jobs/{id}/%s",
                 ", ".join(self.scope.key(t) for t in TOPICS), self.data_dir, RECORDING_NAME)

    def _is_vouched(self, job_id: Optional[str]) -> bool:
        return job_id is not None and (job_id in self.announced or job_id in self._listed
                                       or job_id in self._prompt)

    def _want(self, job_id: str) -> None:
        """Issue 28: an id not vouched for yet is asked about by the lister thread at once
        (within the query budget), not only when the processing thread reaches its first
        message: a recorder that is behind would otherwise drop a short job's messages in
        the shared lane of unvouched ids, its Finished status with them, for as long as the
        job is not on the service's list."""
        with self._wanted_lock:
            if job_id in self._wanted or len(self._wanted) >= MAX_WANTED_IDS:
                return
            self._wanted[job_id] = None
        self._wake_lister.set()

    def _callback(self, topic: str):
        def on_sample(sample):
            try:
                key = str(sample.key_expr)
                size = len(sample.payload)
            except Exception as exc:  # never let a bad sample reach zenoh's thread
                self._put_bad(f"unreadable sample: {exc}")
                return
            try:
                job_id = keys.parse_job_key(key)[0]
            except ValueError:
                job_id = None
            vouched = self._is_vouched(job_id)
            if not vouched and job_id is not None:
                self._want(job_id)
            with self._pending_lock:
                # Issue 27, finding 8: bounds across jobs, applied before the payload is
                # even copied out of Zenoh's buffer.
                if not vouched:
                    if self._unvouched_n >= MAX_UNVOUCHED_PENDING or \
                            self._unvouched_bytes + size > MAX_UNVOUCHED_BYTES:
                        self.counters.overflow += 1
                        if topic == "frames" and (key in self._dropped or len(self._dropped) < MAX_REFUSED_IDS):
                            self._dropped[key] = self._dropped.get(key, 0) + 1   # the job's count, if it is one
                        return
                    self._unvouched_n += 1
                    self._unvouched_bytes += size
                elif topic == "frames":
                    n = self._pending.get(key, 0)
                    if n >= self.max_pending_frames or self._frame_bytes + size > MAX_QUEUED_FRAME_BYTES:
                        self.counters.dropped_frames += 1
                        if key in self._dropped or len(self._dropped) < MAX_REFUSED_IDS:
                            self._dropped[key] = self._dropped.get(key, 0) + 1
                        return
                    self._pending[key] = n + 1
                    self._frame_bytes += size
                elif self._queued_bytes + size > MAX_QUEUED_BYTES:
                    self.counters.overflow += 1
                    return
                self._queued_bytes += size
            try:
                data = sample.payload.to_bytes()
            except Exception as exc:
                data = b""
                self._put_bad(f"unreadable sample on {key}: {exc}")
            self._queue.put((topic, key, data, vouched, size))
        return on_sample

    def _put_bad(self, why: str) -> None:
        with self._pending_lock:
            if self._unvouched_n >= MAX_UNVOUCHED_PENDING:
                self.counters.overflow += 1
                return
            self._unvouched_n += 1
        self._queue.put(("bad", None, why.encode(), False, 0))

    def _release(self, topic: str, key: str, vouched: bool, size: int) -> None:
        """The queue's accounting of one item taken off it."""
        with self._pending_lock:
            self._queued_bytes -= size
            if not vouched:
                self._unvouched_n -= 1
                self._unvouched_bytes -= size
            elif topic == "frames":
                self._frame_bytes -= size
                n = self._pending.get(key, 1) - 1
                if n > 0:
                    self._pending[key] = n
                else:
                    self._pending.pop(key, None)

    def _ask(self, key: str) -> tuple[list, bool]:
        """The announcements the service replies with for `key`, and whether it said no
        (an error reply) rather than nothing at all."""
        found, refused = [], False
        if self.session is None:
            return found, refused
        try:
            for reply in self.session.get(key, timeout=self.latest_timeout_s):
                if reply.ok is None:
                    refused = True
                    log.debug("%s: %s", key, reply.err.payload.to_string())
                    continue
                try:
                    found.append(announce.decode(reply.ok.payload.to_bytes()))
                except ValueError as exc:
                    self._skip(f"{key}: {exc}")
        except Exception as exc:
            log.warning("%s: announce query failed: %s", key, exc)
        return found, refused

    def query_announcement(self, job_id: str) -> Optional[announce.Announcement]:
        """The service's word on a job id; None if it does not know it (or cannot be asked)."""
        found, _ = self._ask(keys.announce(job_id))
        for a in found:
            if a.job_id == job_id:
                return a
            self._skip(f"announce/{job_id}: the reply is for job {a.job_id!r}")
        return None

    def service_forgot(self, job_id: str) -> bool:
        """Whether the service says it has no such job (deleted), as opposed to no answer."""
        if self.session is None:
            return False
        found, refused = self._ask(keys.announce(job_id))
        return refused and not any(a.job_id == job_id for a in found)

    def _get(self, selector: str) -> tuple[list, list]:
        """(payloads of the good replies, texts of the error replies) of one query."""
        ok, errors = [], []
        if self.session is None:
            return ok, errors
        try:
            for reply in self.session.get(selector, timeout=self.latest_timeout_s):
                if reply.ok is None:
                    errors.append(reply.err.payload.to_string())
                else:
                    ok.append(reply.ok.payload.to_bytes())
        except Exception as exc:
            log.warning("%s: query failed: %s", selector, exc)
            errors.append(f"query failed: {exc}")
        return ok, errors

    def _json_reply(self, selector: str, job_id: str, max_bytes: int) -> Optional[dict]:
        ok, errors = self._get(selector)
        for data in ok:
            if len(data) > max_bytes:
                self._skip(f"{selector}: a reply of {len(data)} bytes (at most {max_bytes})")
                continue
            try:
                doc = json.loads(data.decode())
            except (UnicodeDecodeError, ValueError) as exc:
                self._skip(f"{selector}: the reply is not JSON: {exc}")
                continue
            if isinstance(doc, dict) and doc.get("job_id") == job_id:
                return doc
            self._skip(f"{selector}: the reply is not for job {job_id}")
        if errors:
            log.debug("%s: %s", selector, "; ".join(errors))
        return None

    def query_document(self, job_id: str) -> Optional[tuple[dict, Optional[dict]]]:
        """The job's filled document and the engine's restitution profiles (issue 30), from
        the service (None: not now)."""
        doc = self._json_reply(keys.announce_document(job_id), job_id, MAX_DOC_BYTES)
        document = doc.get("document") if doc is not None else None
        if not isinstance(document, dict):
            return None
        profiles = doc.get("restitution")
        return document, profiles if isinstance(profiles, dict) else None

    def query_snapshots(self, job_id: str) -> Optional[dict]:
        """The service's listing of the job's result snapshots: {"state", "ready", "steps",
        "times"}; None when it gives none now."""
        doc = self._json_reply(keys.announce_snapshots(job_id), job_id, MAX_LISTING_BYTES)
        if doc is None:
            return None
        steps = doc.get("steps")
        if not isinstance(doc.get("ready"), bool) or not isinstance(steps, list) or \
                not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in steps):
            self._skip(f"{keys.announce_snapshots(job_id)}: a malformed listing")
            return None
        return doc

    def query_snapshot(self, job_id: str, step: int) -> tuple[Optional[codec.Frame], str]:
        """One snapshot of the job's result as a frame; (None, why) when the service gives
        none (why starts with "busy" when it asks to be asked again)."""
        selector = keys.announce_snapshot_selector(job_id, step)
        ok, errors = self._get(selector)
        for data in ok:
            try:
                frame = codec.decode_frame(data)
            except Exception as exc:  # WireError, or a buffer flatbuffers cannot walk
                return None, f"not a frame: {type(exc).__name__}: {exc}"
            if frame.job_id != job_id or int(frame.step) != int(step):
                return None, f"a frame of job {frame.job_id!r} step {frame.step}"
            return frame, ""
        return None, "; ".join(errors) or "no reply"

    def can_fill(self, job_id: str) -> bool:
        """Whether a service can be asked for the job's result (not for data the caller made: bench)."""
        return self.session is not None and job_id not in self._trusted

    def refresh_listed(self) -> None:
        """Asks the service for the scope's running jobs (one reply per job)."""
        if self.session is None:
            return
        found, refused = self._ask(self.scope.announce_key())
        listed = {a.job_id: a for a in found if a.token and self.scope.matches(a.job_id)}
        if found or refused or not self._listed:
            self._listed = listed

    def _list_loop(self) -> None:
        next_list = time.monotonic() + self.list_poll_s
        while not self._stop_listing.is_set():
            self._wake_lister.wait(max(0.0, next_list - time.monotonic()))
            self._wake_lister.clear()
            if self._stop_listing.is_set():
                return
            try:
                self._vouch_wanted()
                if time.monotonic() >= next_list:
                    next_list = time.monotonic() + self.list_poll_s
                    self.refresh_listed()
            except Exception as exc:  # the session is closing
                log.debug("listing running jobs: %s", exc)

    def _vouch_wanted(self) -> None:
        """Asks the service about the ids messages came for that it has not vouched for,
        within the query budget (what the budget leaves is asked again on the next list)."""
        with self._wanted_lock:
            wanted, self._wanted = list(self._wanted), OrderedDict()
        for job_id in wanted:
            if self._is_vouched(job_id) or not self.scope.matches(job_id):
                continue
            now = time.monotonic()
            refused = self._refused.get(job_id)
            if refused is not None and now - refused < REFUSED_RETRY_S:
                continue
            if not self._query_allowed(now):
                return
            a = self.query_announcement(job_id)
            if a is not None and a.token:
                if len(self._prompt) >= MAX_REFUSED_IDS:
                    self._prompt.popitem(last=False)
                self._prompt[job_id] = a

    def vouch(self, a: announce.Announcement) -> None:
        """Records a job without asking the service (the caller made the data: bench);
        its messages must carry a.token (empty: none)."""
        self.announced[a.job_id] = a
        self._trusted.add(a.job_id)

    def _query_allowed(self, now: float) -> bool:
        """A token bucket for queries about ids that are not on the service's list (the
        processing thread's and the lister's together)."""
        with self._wanted_lock:
            return self._take_query(now)

    def _take_query(self, now: float) -> bool:
        elapsed = max(0.0, now - self._query_budget_at)     # callers may pass their own clock
        self._query_budget = min(NEW_ID_QUERIES_PER_S, self._query_budget + elapsed * NEW_ID_QUERIES_PER_S)
        self._query_budget_at = now
        if self._query_budget < 1.0:
            return False
        self._query_budget -= 1.0
        return True

    def _announcement(self, job_id: str, now: float, fresh: bool = False) -> Optional[announce.Announcement]:
        """The service's word on job_id: remembered, listed, or asked now (`fresh`: asked
        now, whatever is remembered)."""
        if not fresh:
            a = self.announced.get(job_id) or self._listed.get(job_id) or self._prompt.pop(job_id, None)
            if a is not None:
                self.announced[job_id] = a
                return a
        refused = self._refused.get(job_id)
        if refused is not None and now - refused < REFUSED_RETRY_S:
            return None
        if not self._query_allowed(now):
            return None
        a = self.query_announcement(job_id)
        if a is None:
            if len(self._refused) >= MAX_REFUSED_IDS:
                self._refused.clear()
            if refused is None:
                log.warning("job %s: the service does not know it: its messages are skipped", job_id)
            self._refused[job_id] = now
            return None
        self._refused.pop(job_id, None)
        self.announced[job_id] = a
        return a

    def send_radii_request(self, job_id: str) -> None:
        if self.session is None:
            return
        payload = codec.encode_control(job_id, codec.ControlCommand.SendRadii, "viewer bridge needs radii")
        self.session.put(keys.job_control(job_id), payload, **keys.put_qos(keys.job_control(job_id)))

    # ------------------------------------------------------------------ processing side

    def _skip(self, why: str) -> None:
        self.counters.skipped += 1
        log.warning("skipped a message: %s", why)

    def handle(self, topic: str, key: str, data: bytes, now: Optional[float] = None) -> None:
        """Decodes and logs one message (the processing path; also fed directly by bench)."""
        now = time.monotonic() if now is None else now
        if topic == "bad":
            self._skip(data.decode(errors="replace") if isinstance(data, bytes) else data)
            return
        self.counters.messages += 1
        try:
            job_id, key_topic = keys.parse_job_key(key)
        except ValueError as exc:
            self._skip(str(exc))
            return
        if key_topic != topic or not self.scope.matches(job_id):
            self._skip(f"{key}: not a {topic} key of {self.scope.key(topic)}")
            return
        if job_id not in self.jobs and job_id not in self.closed and job_id not in self._gone \
                and self._announcement(job_id, now) is None:
            self.counters.unannounced += 1      # not even decoded (finding 8: made-up ids cost little)
            return
        try:
            if topic == "frames":
                msg = codec.decode_frame(data)
            elif topic == "stats":
                msg = codec.decode_stats(data)
            else:
                msg = codec.decode_status(data)
        except Exception as exc:  # WireError, or a buffer flatbuffers cannot even walk
            self._skip(f"{key}: {type(exc).__name__}: {exc}")
            return
        if msg.job_id != job_id:
            self._skip(f"{key}: payload is for job {msg.job_id!r}")
            return
        job = self._job_for(job_id, msg, now)
        if job is None:
            return
        if not self._of_assignment(job_id, job, msg, now):
            return
        job.last_message = now
        if topic == "frames" and not self._ids_fit(key, job, msg):
            return
        if self.record_delay_s:
            time.sleep(self.record_delay_s)   # FRAZIL_RECORD_DELAY_S: a test setting
        try:
            if topic == "frames":
                if not job.rec.log_frame(msg):
                    self._maybe_request_radii(job_id, job, now)
            elif topic == "stats":
                job.rec.log_stats(msg)
            else:
                job.rec.log_status(msg)
                if msg.state in (codec.JobState.Finished, codec.JobState.Failed, codec.JobState.Cancelled):
                    job.terminal_at = now
                else:
                    job.terminal_at = None
                    job.fill = None           # it runs again: the fill starts over when it ends
        except Exception as exc:
            self._skip(f"{key}: could not log it: {type(exc).__name__}: {exc}")

    @staticmethod
    def _token_is(msg, token: str) -> bool:
        return hmac.compare_digest(str(msg.token).encode(), token.encode())

    def _forged(self, job_id: str, msg, why: str) -> None:
        self.counters.forged += 1
        if self.counters.forged <= 100 or self.counters.forged % 1000 == 0:
            log.warning("job %s: skipped a %s from engine %r: %s (%d so far)", job_id, type(msg).__name__.lower(),
                        msg.engine_id, why, self.counters.forged)

    def _of_assignment(self, job_id: str, job: _Job, msg, now: float) -> bool:
        """Issue 27, finding 6: whether msg carries the token of the job's current
        assignment. Another token counts only once the service lists it as the job's
        assignment (the job went to another engine); the processing path asks nothing
        for it, so forged messages cost no query."""
        if self._token_is(msg, job.token):
            return True
        listed = self._listed.get(job_id)
        if listed is not None and listed.token and listed.token != job.token and self._token_is(msg, listed.token):
            log.info("job %s: a new assignment (engine %s): only its messages count from now on",
                     job_id, listed.engine_id)
            job.token = listed.token
            self.announced[job_id] = listed
            return True
        self._forged(job_id, msg, "not the token of the job's current assignment")
        return False

    def _ids_fit(self, where: str, job: _Job, frame: codec.Frame) -> bool:
        top = int(frame.ids.max()) if frame.ids.shape[0] else -1
        if top >= job.particles:
            self._skip(f"{where}: particle id {top}, but job {frame.job_id} has {job.particles} particles")
            return False
        return True

    def _maybe_request_radii(self, job_id: str, job: _Job, now: float) -> None:
        if now - job.radii_requested < 1.0:
            return
        job.radii_requested = now
        job.radii_requests += 1
        self.counters.radii_requests += 1
        log.info("job %s: frame without known radii, sending SendRadii", job_id)
        try:
            self.send_radii_request(job_id)
        except Exception as exc:
            log.warning("job %s: SendRadii failed: %s", job_id, exc)

    def _remember_closed(self, job_id: str, path: pathlib.Path) -> None:
        self.closed[job_id] = path
        self.closed.move_to_end(job_id)
        while len(self.closed) > MAX_CLOSED_REMEMBERED:
            self.closed.popitem(last=False)

    def _job_for(self, job_id: str, msg, now: float) -> Optional[_Job]:
        job = self.jobs.get(job_id)
        if job is not None:
            return job
        is_status = isinstance(msg, codec.Status)
        restart = is_status and msg.state in (codec.JobState.Queued, codec.JobState.Running)
        if (job_id in self.closed and not restart) or job_id in self._gone:
            n = self.counters.late.get(job_id, 0) + 1
            if len(self.counters.late) >= MAX_REFUSED_IDS and job_id not in self.counters.late:
                self.counters.late.clear()
            self.counters.late[job_id] = n
            if n == 1:
                log.warning("job %s: messages after its recording was closed are skipped", job_id)
            return None
        vouched = self._announcement(job_id, now)
        listed = self._listed.get(job_id)
        if vouched is not None and listed is not None and self._token_is(msg, listed.token):
            vouched = self.announced[job_id] = listed
        elif vouched is not None and not self._token_is(msg, vouched.token) \
                and now - self._rechecked.get(job_id, -1e9) >= TOKEN_RECHECK_S:
            # Perhaps a newer assignment than the one remembered: the service's word now.
            if len(self._rechecked) >= MAX_REFUSED_IDS:
                self._rechecked.clear()
            self._rechecked[job_id] = now
            vouched = self._announcement(job_id, now, fresh=True) or vouched
        if vouched is None:
            self.counters.unannounced += 1
            return None
        if not (vouched.token or job_id in self._trusted) or not self._token_is(msg, vouched.token):
            # Issue 27, finding 6: no assignment (the job is queued), or another one's token.
            self._forged(job_id, msg, "not the token of the job's current assignment; no recording opened")
            return None
        jdir = self.data_dir / "jobs" / job_id
        if job_id not in self._trusted and not jdir.is_dir() and self._announcement(job_id, now, fresh=True) is None:
            # A recorder that is behind may take a job's first message off its queue after
            # the job was deleted (its folder removed): the remembered word is stale, and
            # opening a recording would make the folder again (issue 27, finding 14). A
            # recorder on another host has no folder yet for any job: one query each.
            self.counters.unannounced += 1
            return None
        path = jdir / RECORDING_NAME
        terminal = is_status and msg.state in (codec.JobState.Finished, codec.JobState.Failed,
                                               codec.JobState.Cancelled)
        if terminal and path.exists() and _is_final(path):
            # A finished job announced again (e.g. re-sent to a worker that found its result):
            # its recording is already complete, keep it.
            log.info("job %s: %s, and %s is final: kept", job_id, msg.state_name, path)
            self._remember_closed(job_id, path)
            return None
        try:
            rec = open_recording(job_id, jdir, connect=self.connect, speed_max=self.speed_max)
        except (RecordingBusy, OSError, ValueError) as exc:
            self._skip(f"job {job_id}: cannot open its recording: {exc}")
            return None
        job = _Job(rec=rec, dir=jdir, particles=vouched.particles, opened=now, last_message=now,
                   token=vouched.token)
        self.jobs[job_id] = job
        self.closed.pop(job_id, None)
        self.counters.opened += 1
        log.info("job %s: recording to %s (segment %d)", job_id, rec.path, rec.segments)
        self._load_job_doc(job_id, job, now)
        return job

    def _load_job_doc(self, job_id: str, job: _Job, now: float) -> None:
        """The job document from the service (issue 28: never from the server's disk)."""
        job.doc_next_check = now + self.doc_poll_s
        reply = self.query_document(job_id)
        if reply is None:
            job.doc_failures += 1
            if job.doc_failures == 20:
                log.warning("job %s: the service gives no job document yet (asked %d times); asking on",
                            job_id, job.doc_failures)
            return
        job.rec.log_job(*reply)
        job.doc_loaded = True

    def _move_drops(self, job_id: str, job: _Job) -> None:
        """The frames of the job that the queue dropped since the last pass, into its index."""
        with self._pending_lock:
            n = self._dropped.pop(keys.job_frames(job_id), 0)
        job.rec.count_dropped(n)

    def _fill_pass(self, job_id: str, job: _Job, now: float, budget: int) -> int:
        """Moves the fill of a Finished job on by at most `budget` snapshot queries; returns
        how many it asked. Sets job.fill.done once the recording may be made final."""
        f = job.fill
        if f is None:
            f = job.fill = _Fill(started=now)
            if job.rec.state != codec.JobState.Finished or not self.can_fill(job_id):
                f.done = True                 # no result to fill from (failed, cancelled; bench)
                return 0
        if f.done:
            return 0
        if f.result_steps is None:
            if now < f.next_ask:
                return 0
            f.next_ask = now + FILL_POLL_S
            listing = self.query_snapshots(job_id)
            if listing is not None and listing.get("state") in ("failed", "cancelled"):
                log.info("job %s: the service says %s: closed without a fill", job_id, listing["state"])
                f.done = True
                return 0
            if listing is not None and listing["ready"]:
                f.result_steps = sorted(set(listing["steps"]))
                f.missing = [st for st in f.result_steps if st not in job.rec.recorded_steps()]
                if f.missing:
                    log.info("job %s: %d of the result's %d snapshots are not in the recording: filling them in",
                             job_id, len(f.missing), len(f.result_steps))
            elif now - f.started >= self.fill_timeout_s:
                log.warning("job %s: the service has not held its result for %.0f s: closed without a fill, "
                            "not complete", job_id, now - f.started)
                f.done, f.complete = True, False
                return 0
            else:
                return 0
        used = 0
        while f.missing and used < budget:
            step = f.missing[0]
            used += 1
            frame, why = self.query_snapshot(job_id, step)
            if frame is None and why.startswith("busy") and now - f.started < self.fill_timeout_s:
                break                         # the service asks to be asked again
            f.missing.pop(0)
            if frame is None or not self._ids_fit(f"snapshot {step}", job, frame):
                f.unreadable += 1
                log.warning("job %s: snapshot %d of the result could not be filled in: %s", job_id, step,
                            why or "particle ids out of range")
                continue
            job.rec.log_filled_frame(frame)
        if not f.missing:
            f.done = True
            f.complete = set(f.result_steps) <= job.rec.recorded_steps()
        return used

    def _fill_until(self, job_id: str, job: _Job, deadline: float) -> None:
        while True:
            now = time.monotonic()
            self._fill_pass(job_id, job, now, FILL_PER_PASS)
            if job.fill.done:
                return
            if now >= deadline:
                log.warning("job %s: the recorder stops before the fill is done: closed final, not complete",
                            job_id)
                job.fill.done, job.fill.complete = True, False
                return
            time.sleep(0.05)

    def housekeeping(self, now: Optional[float] = None) -> None:
        now = time.monotonic() if now is None else now
        budget = FILL_PER_PASS
        for job_id, job in list(self.jobs.items()):
            try:
                self._move_drops(job_id, job)
                if not job.doc_loaded and now >= job.doc_next_check:
                    self._load_job_doc(job_id, job, now)
                if job.terminal_at is not None and now - max(job.terminal_at, job.last_message) >= self.linger_s:
                    budget -= self._fill_pass(job_id, job, now, budget)
                    if job.fill.done:
                        self.close_job(job_id)
                        continue
                job.rec.commit()
            except OSError as exc:
                # Issue 27, findings 14 and 15: the job's folder went (the job was deleted);
                # that job's recording ends here, every other one goes on.
                self._abandon(job_id, exc)

    def _abandon(self, job_id: str, exc: BaseException) -> None:
        """Ends a recording whose file cannot be written (its folder disappeared): closes
        it without re-creating anything, and removes what is left of it if the service no
        longer knows the job."""
        job = self.jobs.pop(job_id, None)
        if job is None:
            return
        try:
            job.rec.close(final=False)
        except Exception as close_exc:  # noqa: BLE001  the file is gone: nothing more to write
            log.debug("job %s: closing an abandoned recording: %s", job_id, close_exc)
        self.announced.pop(job_id, None)
        self._gone[job_id] = None
        while len(self._gone) > MAX_CLOSED_REMEMBERED:
            self._gone.popitem(last=False)
        self.counters.abandoned += 1
        log.warning("job %s: its recording %s cannot be written (%s: %s): the job's folder was removed "
                    "(deleted?); that recording ends, the others go on", job_id, job.rec.path,
                    type(exc).__name__, exc)
        self._remove_if_forgotten(job_id, job)

    def _remove_if_forgotten(self, job_id: str, job: _Job) -> None:
        """A job deleted while it was recorded: the recording must not outlive it (nor
        leave a folder behind that the service removed)."""
        if not self.service_forgot(job_id):
            return
        for p in (job.rec.path, index_path(job.rec.path)):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                log.warning("job %s: cannot remove %s: %s", job_id, p, exc)
        try:
            job.dir.rmdir()          # only if empty: never anything but the recorder's own files
        except OSError:
            pass
        log.info("job %s: the service no longer knows it: its recording is removed", job_id)

    def close_job(self, job_id: str) -> None:
        """Closes a job's recording: final if the job ended, else (the recorder stops while
        it runs) open for the next recorder to append to."""
        job = self.jobs[job_id]
        if not job.doc_loaded:
            self._load_job_doc(job_id, job, time.monotonic())
        final = job.terminal_at is not None
        self._move_drops(job_id, job)
        complete = job.fill.complete if final and job.fill is not None else None
        try:
            job.rec.close(final=final, complete=complete)
        except OSError as exc:
            self._abandon(job_id, exc)
            return
        del self.jobs[job_id]
        self.announced.pop(job_id, None)      # asked again if the job comes back
        self._remember_closed(job_id, job.rec.path)
        self.counters.closed += 1
        # Frames are display data and may be dropped when the recorder falls behind
        # (proto/keys.md); say how many, and how many were filled in from the result.
        log.info("job %s: closed %s (%d frames, %d statistics, status %s, %s; %d frames dropped while behind "
                 "in all segments, %d filled in from the result, complete %s)",
                 job_id, job.rec.path, job.rec.frames, job.rec.stats, job.rec.status_text or "none",
                 "final" if final else "not final: the job may still run", job.rec.dropped, job.rec.filled,
                 {True: "yes", False: "no", None: "not known"}[complete])
        if not job.dir.is_dir():
            self._remove_if_forgotten(job_id, job)

    def _take(self, item) -> None:
        topic, key, data, vouched, size = item
        self._release(topic, key, vouched, size)
        self.handle(topic, key, data)

    def run(self, stop: threading.Event, idle_s: float = 0.1) -> None:
        """Processes messages until `stop` is set; then drains what is queued."""
        next_house = 0.0
        while not stop.is_set():
            try:
                item = self._queue.get(timeout=idle_s)
            except queue.Empty:
                item = None
            if item is not None:
                self._take(item)
            now = time.monotonic()
            if now >= next_house:
                self.housekeeping(now)
                next_house = now + 0.1
        while True:
            try:
                self._take(self._queue.get_nowait())
            except queue.Empty:
                break

    def close(self) -> None:
        """Closes every open recording (flushed, complete) and the Zenoh session."""
        self._stop_listing.set()
        self._wake_lister.set()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []
        if self._lister is not None:
            self._lister.join(timeout=self.latest_timeout_s + 1)
            self._lister = None
        for job_id, job in list(self.jobs.items()):
            if job.terminal_at is not None:
                # A finished job is filled in before it is made final, for a bounded time:
                # its recording would otherwise stay without its last frames for good.
                try:
                    self._fill_until(job_id, job, time.monotonic() + SHUTDOWN_FILL_S)
                except OSError as exc:
                    self._abandon(job_id, exc)
            if job_id in self.jobs:
                self.close_job(job_id)
        if self.session is not None and self._own_session:
            self.session.close()
            self.session = None
        if self.counters.dropped_frames:
            log.warning("%d frames dropped (the recorder fell behind)", self.counters.dropped_frames)
        if self.counters.overflow or self.counters.forged:
            log.warning("%d messages dropped by the queue's bounds, %d without their job's assignment token",
                        self.counters.overflow, self.counters.forged)
