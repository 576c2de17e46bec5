"""The bound on one run's wall time (issue 27, finding 13): a job within every quota could
still hold a worker for about a year. A running job whose current run started more than
max_job_wall_s ago is cancelled, with a message that says why, and its engine is told to
stop (the Cancel carries the job's control token, as a user's cancel does)."""
from __future__ import annotations

import logging
import time

from sqlalchemy import select

from . import queue as q
from .models import Job

log = logging.getLogger("frazil.service")


def overrun_message(ran_s: float, limit_s: float) -> str:
    return (f"cancelled by the service: it ran {ran_s:.0f} s on its worker, past max_job_wall_s = {limit_s:g} s, "
            "the lab's bound on one run's wall time; split it into shorter jobs, or ask the lab's admin")


def cancel_overruns(dispatcher, now: float | None = None) -> list[str]:
    """Cancels every running job past max_job_wall_s; returns their ids."""
    settings, db = dispatcher.settings, dispatcher.db
    now = time.time() if now is None else now
    limit = settings.max_job_wall_s
    with db.read() as s:
        due = s.execute(select(Job.id).where(Job.state == q.RUNNING, Job.started_at < now - limit)).scalars().all()
    cancelled = []
    for job_id in due:
        with db.write() as s:
            job = s.get(Job, job_id)
            if job is None or job.state != q.RUNNING or job.started_at is None or job.started_at >= now - limit:
                continue
            message = overrun_message(now - job.started_at, limit)
            q.transition(job, q.CANCELLED, now, message=message)
        log.warning("job %s: %s", job_id, message)
        dispatcher.cancel(job_id, message)
        cancelled.append(job_id)
    return cancelled
