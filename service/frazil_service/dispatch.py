"""Dispatch over Zenoh (proto/keys.md): the work queryable, job status and statistics,
engine liveliness, and job control.

One Zenoh session. Callbacks run on Zenoh's threads:

- `frazil/v1/work/request?engine_id=E` (queryable): one lock and one write transaction
  take the next fairly-chosen queued job for E and reply with its envelope; an empty
  payload means no work. An engine that asks for work is running nothing, so a job the
  database still gives it lost its final status (e.g. sent while the service was down):
  it becomes finished if its result.h5 exists, else it goes back to the queue.
- `frazil/v1/jobs/*/status`: state changes are written at once; progress and ETA, and
  the statistics of `.../stats` (the latest row is the job's summary), are coalesced in
  memory and written every `stats_flush_s`; every statistics row also goes into the job's
  record of the stream (stream_series.py), which answers its series until result.h5 is
  there.
- Every status and statistic is bound to its assignment (docs/security.md): it counts
  only on its own job's key, naming the engine the job was handed to and carrying that
  assignment's token, while the job runs. Anything else is dropped and counted in
  `frazil_fabric_dropped_messages{reason}` (reasons: DROP_REASONS). No message deletes
  files.
- A work request under an engine id that still holds running jobs re-queues them only if
  it repeats the secret that engine sent when it got them (so a peer posing as that
  engine cannot take its job away).
- An engine id is bound to the secret of its first work request (a claim) for as long as
  that process asks for work or reports on its job; a request under a bound id with
  another secret is refused with an error reply and gets nothing, idle worker or busy
  (issue 27, finding 1). A job handed out must hear from its engine within
  FIRST_STATUS_S, else it goes back to the queue: no job waits for good at progress 0.
- /v1/engines lists to users only engines that proved themselves (alive and holding a
  claim), at most MAX_LISTED; the service tracks at most MAX_ENGINES (finding 9).
- Statuses and statistics must carry the MAC of their fields under the assignment's
  control token (codec.status_authentic): the token alone is read by every viewer
  (finding 10).
- The session is the closed fabric of fabric_config.py: mutual TLS with the role
  certificates of fabric_credentials.py (made under DATA on first start) and the
  access-control rules of the roles.
- Workers that do not share DATA (their work requests carry no matching `data_id`) get
  their inputs and send their files over the fabric (file_transfer.py); such a job counts
  as finished once its result.h5 and result.xdmf are here.
- A job taken from an engine (lost, cut off) is revoked there: should that engine speak
  for it again, it gets a Cancel with the old assignment's control token, which the new
  engine's assignment does not share.
- `frazil/v1/engines/*` liveliness (with history, so tokens alive at start-up are seen):
  a token that vanishes re-queues the running job of its engine, counting an attempt.
  After a restart, running jobs whose engine does not reappear within
  `reattach_grace_s` are re-queued the same way; the others are simply re-attached.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import pathlib
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

from sqlalchemy import select, update

from . import fabric_config
from . import queue as q
from . import stream_series
from .announce import declare_announcer
from .db import Database
from .fabric_credentials import FabricCredentials
from .file_transfer import FileTransfers
from .models import Job
from .results import clean, result_summary
from .settings import Settings

log = logging.getLogger("frazil.dispatch")

# Why a status or statistic was dropped: the fixed label set of frazil_fabric_dropped_messages.
DROP_REASONS = ("bad_key", "undecodable", "wrong_engine", "bad_token", "not_running")

LATE_CANCEL_S = 2.0   # a Cancel sent again to an assignment still running an ended job, at most this often
LATE = "late"  # a message of the job's own assignment after the job ended: ignored, not counted

# Issue 27, finding 1: how long an engine id stays bound to its process's secret without a
# work request or a checked status or statistic from it. An idle worker asks every poll
# interval (1 s by default), a busy one reports about every second.
CLAIM_IDLE_S = 30.0
# A job handed out whose engine sent no checked status or statistic in this long goes back
# to the queue (counted as an attempt): whoever took it is not running it.
FIRST_STATUS_S = 60.0
# Issue 27, finding 9: engines tracked (liveliness tokens and claims), and listed to users.
MAX_ENGINES = 1024
MAX_LISTED = 256


class WorkRefused(Exception):
    """A work request the service refuses; its text is the error reply the worker logs."""


# How long a checked (job, engine, token) is trusted for statistics and progress without
# reading the database again; the flush's update is conditional on the token anyway.
_VERIFIED_S = 2.0


def ensure_data_id(data_dir: pathlib.Path) -> str:
    """DATA/data-id: random, made once. A worker whose data dir holds the same one shares
    this DATA (proto/keys.md, files over the fabric)."""
    import secrets
    from frazil_proto.file_transfer import DATA_ID_FILE
    path = pathlib.Path(data_dir) / DATA_ID_FILE
    try:
        return path.read_text().strip()
    except FileNotFoundError:
        tmp = path.with_name(path.name + f".{secrets.token_hex(4)}.tmp")
        tmp.write_text(secrets.token_hex(16) + "\n")
        try:
            os.link(tmp, path)  # never replaces one another process made first
        except FileExistsError:
            pass
        tmp.unlink()
        return path.read_text().strip()


def secret_hash(secret: str) -> Optional[str]:
    return hashlib.sha256(secret.encode()).hexdigest() if secret else None


@dataclass
class EngineInfo:
    engine_id: str
    alive_since: float
    host: str = ""
    version: str = ""
    commit: str = ""
    threads: int = 0
    last_request: Optional[float] = None


@dataclass
class _Claim:
    """An engine id bound to one process: the hash of its secret, and when it last spoke."""
    secret_hash: str
    seen: float  # time.monotonic()


@dataclass
class _Pending:
    progress: Optional[float] = None
    eta_s: Optional[float] = None
    stats: Optional[dict] = None
    step: int = -1
    rows: list = field(default_factory=list)  # every statistics row since the last flush, as they came
    at: float = field(default_factory=time.time)
    token: Optional[str] = None   # the assignment it came with (None: a trusted in-process call)


class Dispatcher:
    def __init__(self, settings: Settings, db: Database, metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.session = None
        self.engines: dict[str, EngineInfo] = {}
        self._gone: set[str] = set()
        # Jobs handed out per engine id since the service started. Kept apart from
        # self.engines: a worker's first work request can arrive before its liveliness
        # token is seen (two Zenoh paths), and that job must count too.
        self._jobs_run: dict[str, int] = {}
        self._lock = threading.RLock()        # engines dict
        self._work_lock = threading.Lock()    # serialises hand-outs
        self._pending: dict[str, _Pending] = {}
        self._pending_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._decls = []
        self.started_at = time.monotonic()
        self.ready = threading.Event()
        # job -> (engine, token, control token, checked at)
        self._verified: dict[str, tuple[str, str, str, float]] = {}
        self._claims: dict[str, _Claim] = {}              # engine id -> its process (finding 1)
        self._awaiting: dict[str, tuple[str, float]] = {}  # job -> (token, hand-out time): no word yet
        self.credentials = FabricCredentials(settings.fabric_dir)
        self.transfers = FileTransfers(self)
        self.data_id = ""
        # (job, token) of assignments taken from their engine -> (control token, last Cancel sent)
        self._revoked: dict[tuple[str, str], list] = {}
        self._late_cancels: dict[tuple[str, str], float] = {}   # (job, token) -> last Cancel sent again

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        import zenoh
        from frazil_proto import keys

        self.started_at = time.monotonic()
        self.credentials.ensure(self.settings.fabric_hosts or None)
        self.data_id = ensure_data_id(self.settings.data_dir)
        self.transfers.load()
        if self.settings.zenoh_config:
            conf = zenoh.Config.from_file(str(self.settings.zenoh_config))
        else:
            conf = zenoh.Config.from_json5(json.dumps(self.session_config()))
        self.session = zenoh.open(conf)
        s = self.session
        self._decls = [
            s.declare_subscriber(keys.job_wildcard("status"), self._on_status),
            s.declare_subscriber(keys.job_wildcard("stats"), self._on_stats),
            s.liveliness().declare_subscriber(keys.ENGINES_WILDCARD, self._on_liveliness, history=True),
            s.declare_queryable(keys.WORK_REQUEST, self._on_work),
            *declare_announcer(s, self.db, self.settings),
            *self.transfers.declarations(s),
        ]
        self.transfers.start()
        for target in (self._initial_engines, self._flush_loop, self._maintenance_loop):
            t = threading.Thread(target=target, name=f"frazil-{target.__name__}", daemon=True)
            t.start()
            self._threads.append(t)
        self.ready.set()
        log.info("zenoh session open (%s): %s", "own config" if self.settings.zenoh_config else "closed fabric",
                 self.settings.zenoh_config or self.settings.zenoh_endpoints())

    def stop(self) -> None:
        self._stop.set()
        self.transfers.stop()
        for t in self._threads:
            t.join(timeout=5)
        self._flush()
        for d in self._decls:
            try:
                d.undeclare()
            except Exception:  # noqa: BLE001
                pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
            self.session = None

    # ------------------------------------------------------------------ engines

    def alive_engines(self) -> list[EngineInfo]:
        with self._lock:
            return list(self.engines.values())

    def jobs_run(self, engine_id: str) -> int:
        """Jobs handed out to engine_id since the service started."""
        with self._lock:
            return self._jobs_run.get(engine_id, 0)

    def is_alive(self, engine_id: str) -> bool:
        """Its liveliness token is seen, or (when too many engines are tracked for its token to
        be) its claim is fresh."""
        with self._lock:
            # A token seen to go (self._gone) outweighs a claim: the service's own checks of
            # offers still in transfer refresh a claim after its engine has gone.
            return engine_id in self.engines or (engine_id not in self._gone and self._claim_fresh(engine_id))

    def _claim_fresh(self, engine_id: str) -> bool:
        claim = self._claims.get(engine_id)
        return claim is not None and time.monotonic() - claim.seen < CLAIM_IDLE_S

    def _room_for_engine(self) -> bool:
        """Under self._lock: whether one more engine may be tracked; when full, an engine
        that never proved itself (no fresh claim) makes room, the oldest first (finding 9)."""
        if len(self.engines) < MAX_ENGINES:
            return True
        unproven = [e for e in self.engines.values() if not self._claim_fresh(e.engine_id)]
        if not unproven:
            return False
        del self.engines[min(unproven, key=lambda e: e.alive_since).engine_id]
        return True

    def proven(self, engine_id: str) -> bool:
        """Alive and bound to a process that asks for work or reports on its job: what users
        see in /v1/engines (issue 27, finding 9)."""
        with self._lock:
            return engine_id in self.engines and self._claim_fresh(engine_id)

    def listed_engines(self, everyone: bool) -> list[EngineInfo]:
        """/v1/engines: for an admin every tracked engine (at most MAX_ENGINES), else the
        MAX_LISTED longest-alive proven ones; sorted by id."""
        with self._lock:
            alive = list(self.engines.values())
            if not everyone:
                alive = sorted((e for e in alive if self._claim_fresh(e.engine_id)),
                               key=lambda e: e.alive_since)[:MAX_LISTED]
        return sorted(alive, key=lambda e: e.engine_id)

    def _claim_seen(self, engine_id: str, secret_hash: Optional[str]) -> None:
        """A checked message of a job handed to (engine_id, secret_hash): its claim is fresh
        (made again after a service restart, from the job's stored secret hash)."""
        if not secret_hash:
            return
        with self._lock:
            claim = self._claims.get(engine_id)
            if claim is None and engine_id in self._gone:
                return  # its process went (liveliness): nothing to make again
            if claim is None and len(self._claims) < MAX_ENGINES:
                self._claims[engine_id] = _Claim(secret_hash, time.monotonic())
            elif claim is not None and claim.secret_hash == secret_hash:
                claim.seen = time.monotonic()

    def _on_liveliness(self, sample) -> None:
        import zenoh
        from frazil_proto import keys
        try:
            eid = keys.parse_engine_key(str(sample.key_expr))
        except ValueError:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._gone.discard(eid)
                if eid not in self.engines and not self._room_for_engine():
                    log.warning("engine %s: not tracked, %d engines are (MAX_ENGINES); its work requests "
                                "still count", eid, len(self.engines))
                    return
                if eid not in self.engines:
                    self.engines[eid] = EngineInfo(eid, time.time())
            log.info("engine %s alive", eid)
            threading.Thread(target=self._fetch_announcement, args=(eid,), daemon=True).start()
        else:
            with self._lock:
                self.engines.pop(eid, None)
                # Its process is gone: the id is free for the next process that asks (a
                # worker restarted with the same --engine-id).
                self._claims.pop(eid, None)
                if len(self._gone) > MAX_ENGINES:
                    self._gone.clear()
                self._gone.add(eid)  # so a late start-up liveliness get does not revive it
            log.warning("engine %s gone", eid)
            # A worker stopping on SIGTERM publishes status Queued ("interrupted") and then
            # closes its session; its publisher thread may deliver that status just after
            # the token goes. A short grace lets it arrive, so the stop is not counted.
            t = threading.Timer(self.settings.lost_grace_s, self._engine_lost_if_gone,
                                args=(eid, f"engine {eid} vanished (liveliness token lost)"))
            t.daemon = True
            t.start()
        self._gauge()

    def _initial_engines(self) -> None:
        """The liveliness get at start-up (the subscriber's history gives the same tokens;
        this also covers a router that does not replay them)."""
        from frazil_proto import keys
        try:
            replies = list(self.session.liveliness().get(keys.ENGINES_WILDCARD, timeout=2.0))
        except Exception as e:  # noqa: BLE001
            log.debug("liveliness get: %s", e)
            return
        for r in replies:
            if r.ok is None:
                continue
            try:
                eid = keys.parse_engine_key(str(r.ok.key_expr))
            except ValueError:
                continue
            with self._lock:
                new = eid not in self.engines and eid not in self._gone and self._room_for_engine()
                if new:
                    self.engines[eid] = EngineInfo(eid, time.time())
            if new:
                log.info("engine %s alive (liveliness get)", eid)
                self._fetch_announcement(eid)
        self._gauge()

    def _fetch_announcement(self, eid: str) -> None:
        from frazil_proto import codec, keys
        try:
            for reply in self.session.get(keys.engine(eid), timeout=3.0):
                if reply.ok is None:
                    continue
                try:
                    ann = codec.decode_announcement(reply.ok.payload.to_bytes())
                except codec.WireError:
                    continue
                with self._lock:
                    info = self.engines.get(eid)
                    if info is not None:
                        info.host, info.version, info.threads, info.commit = ann.host, ann.version, ann.threads, ann.commit
                return
        except Exception as e:  # noqa: BLE001 - the session may be closing
            log.debug("announcement of %s: %s", eid, e)

    def _engine_lost_if_gone(self, eid: str, reason: str) -> None:
        if self._stop.is_set() or self.is_alive(eid):
            return
        try:
            self._engine_lost(eid, reason)
        except Exception:  # noqa: BLE001
            log.exception("engine %s lost", eid)

    def _engine_lost(self, eid: str, reason: str) -> None:
        with self.db.write() as s:
            jobs = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            for job in jobs:
                self._revoke(job)
                self.transfers.forget(job.id)
                new = q.requeue(job, counted=True, reason=reason, max_attempts=self.settings.max_attempts)
                log.warning("job %s: %s -> %s", job.id, reason, new)
                self._count("requeued" if new == q.QUEUED else "failed_lost")

    def _gauge(self) -> None:
        if self.metrics is not None:
            self.metrics.engines_alive.set(len(self.engines))

    def _count(self, event: str) -> None:
        if self.metrics is not None:
            self.metrics.dispatch_events.labels(event).inc()

    # ------------------------------------------------------------------ work requests

    def _on_work(self, query) -> None:
        from frazil_proto import keys
        try:
            eid = keys.check_id(query.parameters.get("engine_id") or "")
        except ValueError:
            query.reply(keys.WORK_REQUEST, b"")
            return
        secret = query.parameters.get("secret") or ""
        try:
            if not secret:
                self._drop("wrong_engine")
                raise WorkRefused(f"a work request must carry the worker's secret (engine_id={eid};secret=...); "
                                  "frazil-engine serve sends one")
            payload = self.hand_out(eid, secret, query.parameters.get("data_id") or "")
        except WorkRefused as e:
            query.reply_err(str(e).encode())
            return
        except Exception:  # noqa: BLE001 - never leave a worker without an answer
            log.exception("work request of %s", eid)
            payload = b""
        query.reply(keys.WORK_REQUEST, payload)

    def hand_out(self, eid: str, secret: str = "", data_id: str = "") -> bytes:
        """The envelope of the next job for engine eid (now running there), or b''.

        `secret` is what the engine sends with every work request (random per process):
        jobs still running on eid are resolved as stale only when it matches the one they
        were handed out with; otherwise the request is dropped (someone else asks under
        eid) and answered with no work. `data_id` is what the engine found in its data dir's
        data-id: this DATA's means a shared DATA, anything else that files travel over the
        fabric (the envelope then lists the job's inputs)."""
        now = time.time()
        with self._lock:
            info = self.engines.get(eid)
            if info is not None:
                info.last_request = now
        presented = secret_hash(secret)
        with self._work_lock, self.db.write() as s:
            stale = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            if any(not hmac.compare_digest((job.engine_secret_hash or "").encode(), (presented or "").encode())
                   for job in stale):
                log.warning("work request under engine id %s does not repeat that engine's secret: dropped "
                            "(its running jobs %s stay)", eid, ", ".join(j.id for j in stale))
                self._drop("wrong_engine")
                # The running job's process holds the id (also just after a service restart).
                self._claim_seen(eid, stale[0].engine_secret_hash)
                if presented is None:
                    return b""
                raise WorkRefused(f"engine id {eid} is running a job handed to another worker process; start this "
                                  "worker with an --engine-id of its own")
            if presented is not None:
                self._claim(eid, presented)  # WorkRefused when another process holds eid
            for job in stale:
                self._resolve_stale(job, eid)
            job = q.pick_next(s, eid, now, engine_secret_hash=presented)
            if job is None:
                return b""
            if presented is not None:
                self._awaiting[job.id] = (job.assignment_token, time.monotonic())
            envelope = {"schema_version": 1, "job_id": job.id, "job": job.document,
                        "token": job.assignment_token, "control_token": job.control_token}
            # A new assignment: what an earlier one had begun to send is void.
            self.transfers.forget(job.id)
            if not (self.data_id and hmac.compare_digest(data_id.encode(), self.data_id.encode())):
                envelope["transfer"] = "fabric"
                envelope["files"] = self.transfers.input_files(job.id)
            log.info("job %s -> engine %s (attempt %d)", job.id, eid, job.attempt)
        self._count("dispatched")
        with self._lock:
            self._jobs_run[eid] = self._jobs_run.get(eid, 0) + 1
        return json.dumps(envelope, separators=(",", ":")).encode()

    def _claim(self, eid: str, presented: str) -> None:
        """Binds eid to this secret if it is free, refreshes it if it is this secret's, and
        raises WorkRefused if another process holds it (issue 27, finding 1: a peer asking
        under an idle worker's id got that worker's job and stranded it)."""
        now = time.monotonic()
        with self._lock:
            claim = self._claims.get(eid)
            if claim is not None and claim.secret_hash != presented and now - claim.seen < CLAIM_IDLE_S:
                refused = True
            else:
                refused = False
                if claim is None and len(self._claims) >= MAX_ENGINES:
                    for other in [k for k, c in self._claims.items() if now - c.seen >= CLAIM_IDLE_S]:
                        del self._claims[other]
                    if len(self._claims) >= MAX_ENGINES:
                        self._drop("wrong_engine")
                        raise WorkRefused(f"engine id {eid}: {MAX_ENGINES} engines are serving this service "
                                          "already (MAX_ENGINES); try again later")
                self._claims[eid] = _Claim(presented, now)
        if refused:
            log.warning("work request under engine id %s with another secret than the process that holds that "
                        "id: refused (someone else asks under %s)", eid, eid)
            self._drop("wrong_engine")
            raise WorkRefused(f"engine id {eid} is held by another worker process (its work requests carry another "
                              f"secret); start this worker with an --engine-id of its own")

    def _resolve_stale(self, job: Job, eid: str) -> None:
        if self.transfers.finishing(job.id):
            return  # finished there; its result is on its way (file_transfer.py)
        res = self.settings.job_dir(job.id) / "result.h5"
        if res.is_file():
            self._finish(job, "")
            log.info("job %s: engine %s is idle and the result exists: finished", job.id, eid)
        else:
            q.requeue(job, counted=False, reason=f"engine {eid} asked for work while running it (status lost)",
                      max_attempts=self.settings.max_attempts)
            log.warning("job %s: engine %s asked for work while running it: re-queued", job.id, eid)

    # ------------------------------------------------------------------ status and statistics

    def _drop(self, reason: str) -> str:
        if self.metrics is not None:
            self.metrics.fabric_dropped.labels(reason).inc()
        return reason

    def _decode_bound(self, sample, topic: str, decode):
        """The message of a status or stats sample, or None (dropped and counted) when its
        key is not its own job's."""
        from frazil_proto import codec, keys
        key = str(sample.key_expr)
        try:
            key_job, key_topic = keys.parse_job_key(key)
        except ValueError:
            key_job, key_topic = "", ""
        if key_topic != topic:
            log.warning("dropped a message on %s: not a job %s key", key, topic)
            self._drop("bad_key")
            return None
        try:
            msg = decode(sample.payload.to_bytes())
        except (codec.WireError, Exception) as e:  # noqa: BLE001
            log.warning("dropped an undecodable %s on %s: %s", topic, key, e)
            self._drop("undecodable")
            return None
        if msg.job_id != key_job:
            log.warning("dropped a %s on %s naming job %r", topic, key, msg.job_id)
            self._drop("bad_key")
            return None
        return msg

    @staticmethod
    def _mismatch(job: Optional[Job], engine_id: str, token: str,
                  authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        """Why (engine_id, token) does not hold job now (one of DROP_REASONS), LATE for a
        late message of the job's own, ended assignment (ignored, not counted), or None.
        `authentic(control_token)` checks the message's MAC (every status and statistic
        from the fabric: the token alone is read by every viewer; issue 27, finding 10)."""
        if job is None or not job.assignment_token:
            return "not_running"
        if job.engine_id != engine_id:
            return "wrong_engine"
        if not hmac.compare_digest(job.assignment_token.encode(), token.encode()):
            return "bad_token"
        if authentic is not None and not authentic(job.control_token or ""):
            return "bad_token"
        if job.state != q.RUNNING:
            return LATE
        return None

    def _holds(self, job_id: str, engine_id: str, token: str,
               authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        """As _mismatch, from a recent check or the database (no write transaction). The MAC
        is checked on every message, the cached control token as key."""
        now = time.monotonic()
        seen = self._verified.get(job_id)
        if seen is not None and seen[0] == engine_id and seen[1] == token and now - seen[3] < _VERIFIED_S:
            if authentic is not None and not authentic(seen[2]):
                return "bad_token"
            self._heard(job_id, engine_id, seen[4])
            return None
        with self.db.read() as s:
            row = s.execute(select(Job.state, Job.engine_id, Job.assignment_token, Job.control_token,
                                   Job.engine_secret_hash).where(Job.id == job_id)).first()
        job = None if row is None else Job(state=row[0], engine_id=row[1], assignment_token=row[2],
                                           control_token=row[3], engine_secret_hash=row[4])
        why = self._mismatch(job, engine_id, token, authentic)
        if why is None:
            if len(self._verified) > 10000:
                self._verified.clear()
            self._verified[job_id] = (engine_id, token, job.control_token or "", now, job.engine_secret_hash)
            self._heard(job_id, engine_id, job.engine_secret_hash)
        return why

    def _heard(self, job_id: str, engine_id: str, secret_hash: Optional[str]) -> None:
        """A checked message of the job's assignment: its engine runs it (no longer awaited)
        and its claim on the engine id is fresh (issue 27, finding 1)."""
        self._awaiting.pop(job_id, None)
        self._claim_seen(engine_id, secret_hash)

    def _on_status(self, sample) -> None:
        from frazil_proto import codec
        st = self._decode_bound(sample, "status", codec.decode_status)
        if st is None:
            return
        try:
            why = self.apply_status(st.job_id, st.state_name, st.progress, st.eta_s, st.message,
                                    engine_id=st.engine_id, token=st.token,
                                    authentic=lambda control_token: codec.status_authentic(st, control_token))
        except Exception:  # noqa: BLE001
            log.exception("status of %s", st.job_id)
            return
        if why == LATE:
            log.info("job %s: late %s status of its ended assignment ignored", st.job_id, st.state_name)
            if st.state_name == q.RUNNING:
                self.stop_ended(st.job_id, st.token)
        elif why is not None:
            self.revoke_if_stale(st.job_id, st.token)
            log.warning("dropped a %s status of job %s from engine %r: %s", st.state_name, st.job_id,
                        st.engine_id, why)

    def apply_status(self, job_id: str, state: str, progress: float, eta_s: float, message: str,
                     engine_id: Optional[str] = None, token: Optional[str] = None,
                     authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        """Applies an engine's status. With a token (every status from Zenoh) it counts only
        when (engine_id, token) holds the running job; returns the drop reason, or None.
        Without one it is trusted (in-process callers)."""
        bound = token is not None
        if state == q.RUNNING:
            if bound:
                why = self._holds(job_id, engine_id or "", token, authentic)
                if why is not None:
                    return why if why == LATE else self._drop(why)
            with self._pending_lock:
                p = self._pending.get(job_id)
                if p is None or p.token != token:
                    p = self._pending[job_id] = _Pending(token=token, rows=p.rows if p else [])
                p.progress, p.eta_s = progress, eta_s
            return None
        deferred = False
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if bound:
                why = self._mismatch(job, engine_id or "", token, authentic)
                if why is not None:
                    return why if why == LATE else self._drop(why)
                self._heard(job_id, engine_id or "", job.engine_secret_hash)
            if job is None:
                return None  # deleted here; its files are the API's to remove, never a message's
            if job.state != q.RUNNING:
                return None  # e.g. cancelled here before the engine confirmed, or re-queued
            if state == q.FINISHED:
                if bound and not (self.settings.job_dir(job_id) / "result.h5").is_file():
                    # A worker without DATA: finished once its result files are here (after
                    # this transaction: finishing writes one of its own).
                    deferred = True
                else:
                    self._finish(job, message)
                    self._count("finished")
            elif state == q.FAILED:
                q.transition(job, q.FAILED, message=message or "failed")
                self._count("failed")
            elif state == q.CANCELLED:
                q.transition(job, q.CANCELLED, message=message or "cancelled by the engine")
                self._count("cancelled")
            elif state == q.QUEUED:
                if bound:
                    self.transfers.interrupted(job_id, token)
                q.requeue(job, counted=False, reason=message or "interrupted", max_attempts=self.settings.max_attempts)
                self._count("requeued_interrupted")
        if deferred:
            log.info("job %s: engine says finished; fetching its result", job_id)
            self.transfers.finish_after_transfer(job_id, engine_id or "", token, message)
            return None
        self._verified.pop(job_id, None)
        log.info("job %s: engine says %s %s", job_id, state, message)
        return None

    def finish_transferred(self, job_id: str, engine_id: str, token: str, message: str) -> bool:
        """The result of a worker without DATA is here: the job is finished, if that
        assignment still holds it."""
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if self._mismatch(job, engine_id, token) is not None:
                return False
            self._finish(job, message)
        self._verified.pop(job_id, None)
        self._count("finished")
        log.info("job %s: result fetched from engine %s; finished", job_id, engine_id)
        return True

    def _revoke(self, job: Job) -> None:
        if job.assignment_token and job.control_token:
            if len(self._revoked) > 10000:
                self._revoked.pop(next(iter(self._revoked)))
            self._revoked[(job.id, job.assignment_token)] = [job.control_token, 0.0]

    def revoke_if_stale(self, job_id: str, token: str) -> None:
        """A message of an assignment taken from its engine: tell that engine to stop the
        job (a Cancel with the old control token; the job's new engine ignores it)."""
        entry = self._revoked.get((job_id, token))
        if entry is None or time.monotonic() - entry[1] < 2.0:
            return
        entry[1] = time.monotonic()
        log.warning("job %s: its former engine still runs it; sending that assignment a Cancel", job_id)
        try:
            self.cancel(job_id, reason="revoked: the job was given to another engine", control_token=entry[0])
        except Exception as e:  # noqa: BLE001
            log.debug("revoking %s: %s", job_id, e)

    def stop_ended(self, job_id: str, token: str) -> None:
        """An assignment says it is running a job that ended here (cancelled, failed on its
        wall-time bound): its Cancel was lost (put before the worker subscribed to the job's
        control key, or dropped on the way). Sent again, at most every LATE_CANCEL_S per
        assignment, with the control token its messages were checked against; otherwise the
        worker runs a cancelled job to its end and the lab's queue waits on it."""
        now = time.monotonic()
        last = self._late_cancels.get((job_id, token))
        if last is not None and now - last < LATE_CANCEL_S:
            return
        with self.db.read() as s:
            row = s.execute(select(Job.state, Job.assignment_token, Job.control_token)
                            .where(Job.id == job_id)).first()
        if row is None or row[0] == q.RUNNING or not row[1] or not hmac.compare_digest(row[1].encode(), token.encode()):
            return
        if len(self._late_cancels) > 10000:
            self._late_cancels.clear()
        self._late_cancels[(job_id, token)] = now
        log.warning("job %s is %s here, and its engine still runs it: sending the Cancel again", job_id, row[0])
        try:
            self.cancel(job_id, reason=f"the job is {row[0]} on the service", control_token=row[2] or "")
        except Exception as e:  # noqa: BLE001 - the session may be closing
            log.debug("cancelling %s again: %s", job_id, e)

    def _finish(self, job: Job, message: str) -> None:
        res = self.settings.job_dir(job.id) / "result.h5"
        summary, wall, step = job.summary, job.wall_seconds, job.summary_step
        if res.is_file():
            try:
                summary, wall, step = result_summary(res)
            except Exception as e:  # noqa: BLE001
                log.warning("job %s: cannot read result.h5: %s", job.id, e)
        q.transition(job, q.FINISHED, message=message, summary=summary, wall_seconds=wall,
                     summary_step=max(step, job.summary_step))
        with self._pending_lock:
            p = self._pending.pop(job.id, None)
        if p is not None and p.rows:
            self._record(job.id, p.rows)

    def _record(self, job_id: str, rows: list[dict]) -> None:
        """Appends statistics rows (each checked against its assignment when it came) to the
        job's record of the stream. Called inside a write transaction that found the job's
        row: a job deleted meanwhile (its folder removed after its row) gets no folder back."""
        try:
            stream_series.append(self.settings.job_dir(job_id), rows)
        except OSError as e:
            log.warning("job %s: cannot record %d statistics rows: %s", job_id, len(rows), e)

    def _on_stats(self, sample) -> None:
        from frazil_proto import codec
        st = self._decode_bound(sample, "stats", codec.decode_stats)
        if st is None:
            return
        why = self._holds(st.job_id, st.engine_id, st.token,
                          lambda control_token: codec.stats_authentic(st, control_token))
        if why == LATE:
            return
        if why is not None:
            self._drop(why)
            self.revoke_if_stale(st.job_id, st.token)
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

    def _flush(self) -> None:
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

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.settings.stats_flush_s):
            try:
                self._flush()
            except Exception:  # noqa: BLE001
                log.exception("flushing progress")

    # ------------------------------------------------------------------ maintenance

    def _maintenance_loop(self) -> None:
        from .wall_time import cancel_overruns
        while not self._stop.wait(1.0):
            try:
                self.sweep()
                cancel_overruns(self)  # max_job_wall_s (issue 27, finding 13)
            except Exception:  # noqa: BLE001
                log.exception("maintenance")

    def sweep(self) -> None:
        """Running jobs whose engine is not alive, once the start-up grace is over."""
        if time.monotonic() - self.started_at < self.settings.reattach_grace_s:
            return
        with self.db.read() as s:
            rows = s.execute(select(Job.id, Job.engine_id).where(Job.state == q.RUNNING)).all()
        orphans = {eid for _, eid in rows if eid and not self.is_alive(eid)}
        for eid in orphans:
            self._engine_lost(eid, f"engine {eid} is not alive (not seen since the service started)")
        self._requeue_unheard()

    def _requeue_unheard(self) -> None:
        """Jobs whose engine sent no checked message within FIRST_STATUS_S of taking them go
        back to the queue (issue 27, finding 1): whoever took the job is not running it, and
        the job must not wait at progress 0 for good."""
        now = time.monotonic()
        late = [(job_id, tok) for job_id, (tok, at) in list(self._awaiting.items()) if now - at > FIRST_STATUS_S]
        for job_id, tok in late:
            self._awaiting.pop(job_id, None)
            with self.db.write() as s:
                job = s.get(Job, job_id)
                if job is None or job.state != q.RUNNING or job.assignment_token != tok:
                    continue
                eid = job.engine_id
                self._revoke(job)
                self.transfers.forget(job.id)
                new = q.requeue(job, counted=True, max_attempts=self.settings.max_attempts,
                                reason=f"engine {eid} took the job and sent no status within {FIRST_STATUS_S:.0f} s")
            self._verified.pop(job_id, None)
            log.warning("job %s: engine %s sent no status within %.0f s of taking it -> %s",
                        job_id, eid, FIRST_STATUS_S, new)
            self._count("requeued" if new == q.QUEUED else "failed_lost")

    # ------------------------------------------------------------------ control

    def cancel(self, job_id: str, reason: str = "cancelled by the user", control_token: Optional[str] = None) -> None:
        """Tells the engine to stop; the Cancel carries the job's control token (the engine
        ignores a Cancel without it). Callers that deleted the row pass the token."""
        from frazil_proto import codec, keys
        import zenoh
        if self.session is None:
            return
        if control_token is None:
            with self.db.read() as s:
                control_token = s.execute(select(Job.control_token).where(Job.id == job_id)).scalar() or ""
        payload = codec.encode_control(job_id, codec.ControlCommand.Cancel, reason, token=control_token)
        self.session.put(keys.job_control(job_id), payload,
                         congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.INTERACTIVE_HIGH,
                         express=True)

    # ------------------------------------------------------------------ fabric configs

    def session_config(self) -> dict:
        """The service's own session: the listening peer with the ACL, or (FRAZIL_ZENOH_CONNECT)
        a client of a zenohd router that enforces the same rules."""
        if self.settings.zenoh_connect:
            return fabric_config.client(self.credentials.role("service"),
                                        fabric_config.tls_endpoints(self.settings.zenoh_connect, "FRAZIL_ZENOH_CONNECT"))
        return fabric_config.listening_peer(self.credentials,
                                            fabric_config.tls_endpoints(self.settings.zenoh_listen, "FRAZIL_ZENOH_LISTEN"))

    def client_config_path(self, role: str = "recorder") -> pathlib.Path:
        """DATA/zenoh-ROLE.json5: the Zenoh config of a worker (role engine) or of the recorder
        or a viewer (role recorder), with that role's certificate (0600, like DATA itself)."""
        self.credentials.ensure(self.settings.fabric_hosts or None)
        connect = list(self.settings.zenoh_connect) or fabric_config.default_connect(self.settings.zenoh_listen)
        conf = fabric_config.client(self.credentials.role(role), connect)
        return fabric_config.write_config(self.settings.data_dir / f"zenoh-{role}.json5", conf)
