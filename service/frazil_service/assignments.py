"""Which engine and which token hold which job: the checks every status, statistic, file
offer and input fetch from the fabric passes (docs/security.md), and what is owed to an
assignment that no longer holds its job.

- Every status and statistic is bound to its assignment: it counts only on its own job's
  key, naming the engine the job was handed to and carrying that assignment's token,
  while the job runs. Anything else is dropped and counted in
  `frazil_fabric_dropped_messages{reason}` (reasons: DROP_REASONS). No message deletes
  files.
- Statuses and statistics must carry the MAC of their fields under the assignment's
  control token (codec.status_authentic): the token alone is read by every viewer
  (issue 27, finding 10).
- A job handed out must hear from its engine within FIRST_STATUS_S, else it goes back to
  the queue (maintenance.py): no job waits for good at progress 0 (finding 1).
- A job taken from an engine (lost, cut off) is revoked there: should that engine speak
  for it again, it gets a Cancel with the old assignment's control token, which the new
  engine's assignment does not share.
"""
from __future__ import annotations

import hmac
import logging
import threading
import time
from typing import Callable, Optional

from sqlalchemy import select

from . import queue as q
from .models import Job

log = logging.getLogger("frazil.dispatch")

# Why a status or statistic was dropped: the fixed label set of frazil_fabric_dropped_messages.
DROP_REASONS = ("bad_key", "undecodable", "wrong_engine", "bad_token", "not_running")

LATE_CANCEL_S = 2.0   # a Cancel sent again to an assignment still running an ended job, at most this often
LATE = "late"  # a message of the job's own assignment after the job ended: ignored, not counted

# A job handed out whose engine sent no checked status or statistic in this long goes back
# to the queue (counted as an attempt): whoever took it is not running it.
FIRST_STATUS_S = 60.0

# How long a checked (job, engine, token) is trusted for statistics and progress without
# reading the database again; the flush's update is conditional on the token anyway.
_VERIFIED_S = 2.0


def count_event(metrics, event: str) -> None:
    """One more of frazil_dispatch_events{event}."""
    if metrics is not None:
        metrics.dispatch_events.labels(event).inc()


class Assignments:
    """The binding of a job's messages to its current assignment (engine, token, control
    token), the jobs awaiting their engine's first word, and the revoked and ended
    assignments owed a Cancel. `registry` is told of every checked message (its claim is
    fresh); `cancel(job_id, reason, control_token)` tells the engine of the job to stop
    (Dispatcher.cancel)."""

    def __init__(self, db, registry, metrics=None, cancel: Optional[Callable[..., None]] = None):
        self.db, self.registry, self.metrics = db, registry, metrics
        self.cancel = cancel
        # Serialises hand-outs (work_handout.py), and what must see a job's assignment and its
        # files as one: a fetched file is renamed into DATA under it (file_transfer.py).
        self.hand_out_lock = threading.Lock()
        # job -> (engine, token, control token, checked at, engine secret hash)
        self._verified: dict[str, tuple[str, str, str, float, Optional[str]]] = {}
        self._awaiting: dict[str, tuple[str, float]] = {}  # job -> (token, hand-out time): no word yet
        # (job, token) of assignments taken from their engine -> (control token, last Cancel sent)
        self._revoked: dict[tuple[str, str], list] = {}
        self._late_cancels: dict[tuple[str, str], float] = {}   # (job, token) -> last Cancel sent again

    # ------------------------------------------------------------------ drops

    def drop(self, reason: str) -> str:
        """Counts a dropped message (one of DROP_REASONS); returns the reason."""
        if self.metrics is not None:
            self.metrics.fabric_dropped.labels(reason).inc()
        return reason

    def decode_bound(self, sample, topic: str, decode):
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
            self.drop("bad_key")
            return None
        try:
            msg = decode(sample.payload.to_bytes())
        except (codec.WireError, Exception) as e:  # noqa: BLE001
            log.warning("dropped an undecodable %s on %s: %s", topic, key, e)
            self.drop("undecodable")
            return None
        if msg.job_id != key_job:
            log.warning("dropped a %s on %s naming job %r", topic, key, msg.job_id)
            self.drop("bad_key")
            return None
        return msg

    # ------------------------------------------------------------------ checks

    @staticmethod
    def mismatch(job: Optional[Job], engine_id: str, token: str,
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

    def holds(self, job_id: str, engine_id: str, token: str,
              authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        """As mismatch, from a recent check or the database (no write transaction). The MAC
        is checked on every message, the cached control token as key."""
        now = time.monotonic()
        seen = self._verified.get(job_id)
        if seen is not None and seen[0] == engine_id and seen[1] == token and now - seen[3] < _VERIFIED_S:
            if authentic is not None and not authentic(seen[2]):
                return "bad_token"
            self.heard(job_id, engine_id, seen[4])
            return None
        with self.db.read() as s:
            row = s.execute(select(Job.state, Job.engine_id, Job.assignment_token, Job.control_token,
                                   Job.engine_secret_hash).where(Job.id == job_id)).first()
        job = None if row is None else Job(state=row[0], engine_id=row[1], assignment_token=row[2],
                                           control_token=row[3], engine_secret_hash=row[4])
        why = self.mismatch(job, engine_id, token, authentic)
        if why is None:
            if len(self._verified) > 10000:
                self._verified.clear()
            self._verified[job_id] = (engine_id, token, job.control_token or "", now, job.engine_secret_hash)
            self.heard(job_id, engine_id, job.engine_secret_hash)
        return why

    def heard(self, job_id: str, engine_id: str, secret_hash: Optional[str]) -> None:
        """A checked message of the job's assignment: its engine runs it (no longer awaited)
        and its claim on the engine id is fresh (issue 27, finding 1)."""
        self._awaiting.pop(job_id, None)
        self.registry.claim_seen(engine_id, secret_hash)

    def ended(self, job_id: str) -> None:
        """The job's assignment ended (finished, failed, re-queued): no check of it is trusted
        from memory any more."""
        self._verified.pop(job_id, None)

    # ------------------------------------------------------------------ awaiting the first word

    def handed_out(self, job_id: str, token: str) -> None:
        """A job went to a worker that sent a secret: it must hear from it within FIRST_STATUS_S."""
        self._awaiting[job_id] = (token, time.monotonic())

    def unheard(self) -> list[tuple[str, str]]:
        """(job, token) of the assignments that sent no checked message within FIRST_STATUS_S
        of taking their job; no longer awaited."""
        now = time.monotonic()
        late = [(job_id, tok) for job_id, (tok, at) in list(self._awaiting.items()) if now - at > FIRST_STATUS_S]
        for job_id, _ in late:
            self._awaiting.pop(job_id, None)
        return late

    # ------------------------------------------------------------------ revoked and ended assignments

    def revoke(self, job: Job) -> None:
        """The job is taken from its engine (called before it is re-queued)."""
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
