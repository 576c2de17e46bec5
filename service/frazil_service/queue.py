"""The job state machine and the persistent queue.

    queued --dispatch--> running --Finished--> finished
      |  ^                 |  |--Failed / attempts exhausted--> failed
      |  +--requeue--------+  |
      +------cancel-----------+--cancel--> cancelled

requeue: the engine stopped on SIGTERM (status Queued: not counted), its liveliness token
vanished (counted: `lost` + 1, failed once `lost` reaches max_attempts), or it was gone
after a service restart. Terminal states (finished, failed, cancelled) are final.

Fair order (`pick_next`): among the users with queued jobs, the one with the fewest
running jobs, then the one served longest ago; within that user's queue, the highest
priority, then the oldest job. Each job is handed out once: the pick and the
queued -> running update are one write transaction, and the update is conditional on
the job still being queued.
"""
from __future__ import annotations

import secrets
import time
from typing import Optional

from frazil_proto import codec
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, object_session

from .models import Job, JobEvent, User

# The states of proto/v1/common.fbs (JobState), by their JSON names.
_N = codec.JOB_STATE_NAMES
QUEUED, RUNNING, FINISHED, FAILED, CANCELLED = (_N[codec.JobState.Queued], _N[codec.JobState.Running],
                                                _N[codec.JobState.Finished], _N[codec.JobState.Failed],
                                                _N[codec.JobState.Cancelled])
STATES = codec.JOB_STATES
ACTIVE = (QUEUED, RUNNING)
TERMINAL = (FINISHED, FAILED, CANCELLED)

ALLOWED = {
    QUEUED: {RUNNING, CANCELLED},
    RUNNING: {QUEUED, FINISHED, FAILED, CANCELLED, RUNNING},
    FINISHED: set(),
    FAILED: set(),
    CANCELLED: set(),
}


class TransitionError(RuntimeError):
    pass


def transition(job: Job, new: str, now: Optional[float] = None, **fields) -> None:
    if new not in ALLOWED[job.state]:
        raise TransitionError(f"job {job.id}: {job.state} -> {new} is not allowed")
    now = time.time() if now is None else now
    old = job.state
    job.state = new
    job.updated_at = now
    if new == QUEUED:
        # The assignment ends; the next one gets new tokens (docs/security.md). An ended
        # job keeps its tokens: the cancel of a running job is sent after the transaction
        # that ended it, and its engine's late messages are told from forgeries.
        job.assignment_token = None
        job.control_token = None
        job.engine_secret_hash = None
    if new == QUEUED:
        job.engine_id = None
        job.progress = job.progress if old == RUNNING else 0.0
        job.eta_s = -1.0
        job.requeues += 1
    elif new == RUNNING and old == QUEUED:
        job.started_at = now
    if new in TERMINAL:
        job.finished_at = now
        job.eta_s = -1.0 if new != FINISHED else 0.0
        if new == FINISHED:
            job.progress = 1.0
    for k, v in fields.items():
        setattr(job, k, v)
    if new != old:      # a state change, once (running -> running changes no state)
        record_event(job, now)


def record_event(job: Job, now: float, s: Optional[Session] = None) -> None:
    """The job's new state as a job_events row (issue 28: the events streams replay them),
    in the session that changes the job, so the change and its row commit together. A job
    in no session (a bare object in a unit test) has nowhere to write it."""
    s = s if s is not None else object_session(job)
    if s is None:
        return
    s.add(JobEvent(job_id=job.id, study_id=job.study_id, state=job.state, attempt=job.attempt or 0,
                   engine_id=job.engine_id, message=job.message or "", at=now))


def new_job_id() -> str:
    return f"job-{secrets.token_hex(6)}"


def new_token() -> str:
    """A per-assignment secret (128 bits): it binds an engine's messages to its job."""
    return secrets.token_hex(16)


def new_study_id() -> str:
    return f"st-{secrets.token_hex(6)}"


def pick_next(s: Session, engine_id: str, now: Optional[float] = None,
              engine_secret_hash: Optional[str] = None) -> Optional[Job]:
    """Takes the next job for engine_id (queued -> running) or returns None. Call inside a
    write transaction."""
    now = time.time() if now is None else now
    owners = s.execute(select(Job.owner_id).where(Job.state == QUEUED).distinct()).scalars().all()
    if not owners:
        return None
    running = dict(s.execute(select(Job.owner_id, func.count()).where(Job.state == RUNNING)
                             .group_by(Job.owner_id)).all())
    served = dict(s.execute(select(User.id, User.last_served_at).where(User.id.in_(owners))).all())
    for owner in sorted(owners, key=lambda o: (running.get(o, 0), served.get(o, 0.0), o)):
        candidates = s.execute(select(Job.id).where(Job.state == QUEUED, Job.owner_id == owner)
                               .order_by(Job.priority.desc(), Job.created_at, Job.id).limit(4)).scalars().all()
        for job_id in candidates:
            # Conditional: a concurrent dispatcher (another service process on PostgreSQL)
            # that took it first leaves rowcount 0 here.
            res = s.execute(update(Job).where(Job.id == job_id, Job.state == QUEUED)
                            .values(state=RUNNING, engine_id=engine_id, started_at=now, updated_at=now,
                                    attempt=Job.lost + 1, eta_s=-1.0, message="",
                                    assignment_token=new_token(), control_token=new_token(),
                                    engine_secret_hash=engine_secret_hash))
            if res.rowcount == 1:
                s.execute(update(User).where(User.id == owner).values(last_served_at=now))
                job = s.get(Job, job_id, populate_existing=True)
                record_event(job, now, s)
                return job
    return None


def requeue(job: Job, counted: bool, reason: str, max_attempts: int, now: Optional[float] = None) -> str:
    """Running job back to the queue (or failed when a counted loss exhausts the attempts).
    Returns the new state."""
    if counted:
        job.lost += 1
        if job.lost >= max_attempts:
            transition(job, FAILED, now, message=f"{reason}; gave up after {job.lost} attempts "
                       f"(max_attempts = {max_attempts})")
            return FAILED
    transition(job, QUEUED, now, message=reason)
    return QUEUED
