"""Live recording: subscribe over Zenoh to one job, a study or every job; one .rrd per job.

Threads: Zenoh's callbacks only queue (topic, job id, payload); one processing thread (the
caller of `run`) decodes, opens and closes recordings and logs. Frames are the one
droppable message (keys.md): when more than `max_pending_frames` of one job wait in the
queue the newest is dropped and counted; statistics and status are never dropped.

A job's recording opens at its first message, once the service has vouched for the job:
the recorder asks `frazil/v1/announce/jobs/{id}` (frazil_proto.announce) and records no job
the service does not know (messages for an id it refused are skipped and counted, and the
id is asked about again at most once a second). The reply's particle count bounds the
particle ids of the job's frames: a frame with a larger id is skipped, never sized for.
The recording is DATA/jobs/{id}/recording.rrd, written
append-only with its index recording.json (frazil_proto.recording_index): every few tenths
of a second what has been logged is committed, and a reader takes the committed prefix, a
valid .rrd at any moment. A recording that exists already (the recorder restarted, the job
was re-queued, or it resumes on another worker) gains a new segment; nothing committed is
ever dropped. Where another live recorder holds recording.rrd, this one writes
recording.1.rrd (.2, ...) instead. Before anything else the recorder asks the
engine for `latest_frame` (its reply carries radii) and logs it, so a recorder that joins
mid-run draws at once. A frame without radii for particles whose radii were never seen
makes it send `SendRadii` on the job's control key (at most once a second). The job
document comes from DATA/jobs/{id}/job.json, which the engine writes as it starts; it is
polled until it appears. A Finished, Failed or Cancelled status closes the file once no
message of the job has come for `linger_s` (frames may arrive after the status: ordering
holds per key only); the file is then flushed, complete, and its index says final.
"""
from __future__ import annotations

import json
import logging
import pathlib
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

from frazil_proto import announce, codec, keys
from frazil_proto.recording_index import RECORDING_NAME, complete_length

from . import colormap
from .recording import JobRecording
from .rrd_file import RecordingBusy

log = logging.getLogger("frazil_viewer")

TOPICS = ("frames", "stats", "status")
MAX_PARALLEL_RECORDINGS = 8                # recording.rrd, recording.1.rrd, ... of one job
REFUSED_RETRY_S = 1.0                      # ask the service again about an id it refused
MAX_REFUSED_IDS = 4096                     # the refused ids remembered (a flood of made-up ids)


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


@dataclass
class Counters:
    messages: int = 0
    skipped: int = 0                       # bad or unknown messages (one warning each)
    dropped_frames: int = 0                # frames dropped because the queue was full
    opened: int = 0
    closed: int = 0
    radii_requests: int = 0
    unannounced: int = 0                   # messages for jobs the service does not vouch for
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
                 job_json_poll_s: float = 0.5):
        self.scope = scope
        self.data_dir = pathlib.Path(data_dir)
        self.connect = connect
        self.speed_max = speed_max
        self.linger_s = linger_s
        self.max_pending_frames = max_pending_frames
        self.latest_timeout_s = latest_timeout_s
        self.job_json_poll_s = job_json_poll_s
        self.counters = Counters()
        self.jobs: dict[str, _Job] = {}
        self.closed: dict[str, pathlib.Path] = {}     # job id -> its finished recording
        self._queue: "queue.Queue" = queue.Queue()
        self._pending: dict[str, int] = {}
        self._dropped: dict[str, int] = {}   # frames key -> frames dropped there (the queue was full)
        self._pending_lock = threading.Lock()
        self._zenoh_config = zenoh_config
        self.announced: dict[str, announce.Announcement] = {}
        self._refused: dict[str, float] = {}       # job id -> when the service last said no
        self.session = session
        self._own_session = session is None
        self._subs = []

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
        for topic in TOPICS:
            self._subs.append(self.session.declare_subscriber(self.scope.key(topic), self._callback(topic)))
        log.info("subscribed to %s; recordings go to %s/jobs/{id}/%s",
                 ", ".join(self.scope.key(t) for t in TOPICS), self.data_dir, RECORDING_NAME)

    def _callback(self, topic: str):
        def on_sample(sample):
            try:
                key = str(sample.key_expr)
                data = sample.payload.to_bytes()
            except Exception as exc:  # never let a bad sample reach zenoh's thread
                self._queue.put(("bad", None, f"unreadable sample: {exc}"))
                return
            if topic == "frames":
                with self._pending_lock:
                    n = self._pending.get(key, 0)
                    if n >= self.max_pending_frames:
                        self.counters.dropped_frames += 1
                        self._dropped[key] = self._dropped.get(key, 0) + 1
                        return
                    self._pending[key] = n + 1
            self._queue.put((topic, key, data))
        return on_sample

    def query_latest_frame(self, job_id: str) -> Optional[codec.Frame]:
        if self.session is None:
            return None
        try:
            replies = self.session.get(keys.job_latest_frame(job_id), timeout=self.latest_timeout_s)
            for reply in replies:
                if reply.ok is not None:
                    return codec.decode_frame(reply.ok.payload.to_bytes())
                log.debug("job %s: latest_frame: %s", job_id, reply.err.payload.to_string())
        except codec.WireError as exc:
            self._skip(f"job {job_id}: latest_frame reply: {exc}")
        except Exception as exc:
            log.warning("job %s: latest_frame query failed: %s", job_id, exc)
        return None

    def query_announcement(self, job_id: str) -> Optional[announce.Announcement]:
        """The service's word on a job id; None if it does not know it (or cannot be asked)."""
        if self.session is None:
            return None
        try:
            for reply in self.session.get(keys.announce(job_id), timeout=self.latest_timeout_s):
                if reply.ok is not None:
                    a = announce.decode(reply.ok.payload.to_bytes())
                    if a.job_id == job_id:
                        return a
                    self._skip(f"announce/{job_id}: the reply is for job {a.job_id!r}")
                else:
                    log.debug("job %s: announce: %s", job_id, reply.err.payload.to_string())
        except ValueError as exc:
            self._skip(f"announce/{job_id}: {exc}")
        except Exception as exc:
            log.warning("job %s: announce query failed: %s", job_id, exc)
        return None

    def vouch(self, a: announce.Announcement) -> None:
        """Records a job without asking the service (the caller made the data: bench)."""
        self.announced[a.job_id] = a

    def _announcement(self, job_id: str, now: float) -> Optional[announce.Announcement]:
        a = self.announced.get(job_id)
        if a is not None:
            return a
        refused = self._refused.get(job_id)
        if refused is not None and now - refused < REFUSED_RETRY_S:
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
        self.session.put(keys.job_control(job_id), payload)

    # ------------------------------------------------------------------ processing side

    def _skip(self, why: str) -> None:
        self.counters.skipped += 1
        log.warning("skipped a message: %s", why)

    def handle(self, topic: str, key: str, data: bytes, now: Optional[float] = None) -> None:
        """Decodes and logs one message (the processing path; also fed directly by bench)."""
        now = time.monotonic() if now is None else now
        if topic == "bad":
            self._skip(data)
            return
        if topic == "frames":
            with self._pending_lock:
                self._pending[key] = max(0, self._pending.get(key, 1) - 1)
        self.counters.messages += 1
        try:
            job_id, key_topic = keys.parse_job_key(key)
        except ValueError as exc:
            self._skip(str(exc))
            return
        if key_topic != topic or not self.scope.matches(job_id):
            self._skip(f"{key}: not a {topic} key of {self.scope.key(topic)}")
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
        job.last_message = now
        if topic == "frames" and not self._ids_fit(key, job, msg):
            return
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
        except Exception as exc:
            self._skip(f"{key}: could not log it: {type(exc).__name__}: {exc}")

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

    def _job_for(self, job_id: str, msg, now: float) -> Optional[_Job]:
        job = self.jobs.get(job_id)
        if job is not None:
            return job
        is_status = isinstance(msg, codec.Status)
        restart = is_status and msg.state in (codec.JobState.Queued, codec.JobState.Running)
        if job_id in self.closed and not restart:
            n = self.counters.late.get(job_id, 0) + 1
            self.counters.late[job_id] = n
            if n == 1:
                log.warning("job %s: messages after its recording was closed are skipped", job_id)
            return None
        vouched = self._announcement(job_id, now)
        if vouched is None:
            self.counters.unannounced += 1
            return None
        jdir = self.data_dir / "jobs" / job_id
        path = jdir / RECORDING_NAME
        terminal = is_status and msg.state in (codec.JobState.Finished, codec.JobState.Failed,
                                               codec.JobState.Cancelled)
        if terminal and path.exists() and _is_final(path):
            # A finished job announced again (e.g. re-sent to a worker that found its result):
            # its recording is already complete, keep it.
            log.info("job %s: %s, and %s is final: kept", job_id, msg.state_name, path)
            self.closed[job_id] = path
            return None
        try:
            rec = open_recording(job_id, jdir, connect=self.connect, speed_max=self.speed_max)
        except (RecordingBusy, OSError, ValueError) as exc:
            self._skip(f"job {job_id}: cannot open its recording: {exc}")
            return None
        job = _Job(rec=rec, dir=jdir, particles=vouched.particles, opened=now, last_message=now)
        self.jobs[job_id] = job
        self.closed.pop(job_id, None)
        self.counters.opened += 1
        log.info("job %s: recording to %s (segment %d)", job_id, rec.path, rec.segments)
        self._load_job_doc(job_id, job, now)
        latest = self.query_latest_frame(job_id)
        if latest is not None and latest.job_id == job_id and self._ids_fit("latest_frame", job, latest):
            rec.log_frame(latest)
            log.info("job %s: joined at step %d (t = %.4g s) with the latest frame", job_id, latest.step, latest.time)
        return job

    def _load_job_doc(self, job_id: str, job: _Job, now: float) -> None:
        job.doc_next_check = now + self.job_json_poll_s
        path = job.dir / "job.json"
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:  # perhaps still being written: try again
            job.doc_failures += 1
            if job.doc_failures == 20:
                log.warning("job %s: %s unreadable: %s", job_id, path, exc)
            return
        if not isinstance(doc, dict):
            job.doc_failures += 1
            return
        job.rec.log_job(doc)
        job.doc_loaded = True

    def housekeeping(self, now: Optional[float] = None) -> None:
        now = time.monotonic() if now is None else now
        for job_id, job in list(self.jobs.items()):
            if not job.doc_loaded and now >= job.doc_next_check:
                self._load_job_doc(job_id, job, now)
            if job.terminal_at is not None and now - max(job.terminal_at, job.last_message) >= self.linger_s:
                self.close_job(job_id)
            else:
                job.rec.commit()

    def close_job(self, job_id: str) -> None:
        """Closes a job's recording: final if the job ended, else (the recorder stops while
        it runs) open for the next recorder to append to."""
        job = self.jobs.pop(job_id)
        if not job.doc_loaded:
            self._load_job_doc(job_id, job, time.monotonic())
        final = job.terminal_at is not None
        job.rec.close(final=final)
        self.announced.pop(job_id, None)      # asked again if the job comes back
        self.closed[job_id] = job.rec.path
        self.counters.closed += 1
        from frazil_proto import keys
        with self._pending_lock:
            dropped = self._dropped.pop(keys.job_frames(job_id), 0)
        # Frames are display data and may be dropped when the recorder falls behind
        # (proto/keys.md); say how many, so that none is lost silently.
        log.info("job %s: closed %s (%d frames, %d statistics, status %s, %s; %d frames dropped while behind)",
                 job_id, job.rec.path, job.rec.frames, job.rec.stats, job.rec.status_text or "none",
                 "final" if final else "not final: the job may still run", dropped)

    def run(self, stop: threading.Event, idle_s: float = 0.1) -> None:
        """Processes messages until `stop` is set; then drains what is queued."""
        next_house = 0.0
        while not stop.is_set():
            try:
                item = self._queue.get(timeout=idle_s)
            except queue.Empty:
                item = None
            if item is not None:
                self.handle(*item)
            now = time.monotonic()
            if now >= next_house:
                self.housekeeping(now)
                next_house = now + 0.1
        while True:
            try:
                self.handle(*self._queue.get_nowait())
            except queue.Empty:
                break

    def close(self) -> None:
        """Closes every open recording (flushed, complete) and the Zenoh session."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []
        for job_id in list(self.jobs):
            self.close_job(job_id)
        if self.session is not None and self._own_session:
            self.session.close()
            self.session = None
        if self.counters.dropped_frames:
            log.warning("%d frames dropped (the recorder fell behind)", self.counters.dropped_frames)
