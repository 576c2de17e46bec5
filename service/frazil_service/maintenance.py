"""Running jobs whose engine is gone or never spoke go back to the queue; jobs past their
wall-time bound are cancelled.

- An engine's liveliness token that vanishes re-queues the running job of its engine,
  counting an attempt, after `lost_grace_s` (engine_registry.py sees it go).
- After a restart, running jobs whose engine does not reappear within `reattach_grace_s`
  are re-queued the same way; the others are simply re-attached.
- A job handed out must hear from its engine within FIRST_STATUS_S, else it goes back to
  the queue: no job waits for good at progress 0 (issue 27, finding 1).
- Every second: the sweep above, and max_job_wall_s (wall_time.py; finding 13).
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from sqlalchemy import select

from . import queue as q
from .assignments import FIRST_STATUS_S, count_event
from .models import Job

log = logging.getLogger("frazil.dispatch")


class Maintenance:
    """`cancel(job_id, reason, control_token=None)` tells a job's engine to stop
    (Dispatcher.cancel); `stop` ends the loop and the pending losses."""

    def __init__(self, settings, db, registry, assignments, transfers, cancel: Callable, stop: threading.Event,
                 metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.registry, self.assignments, self.transfers = registry, assignments, transfers
        self.cancel, self._stop = cancel, stop
        self.started_at = time.monotonic()  # the service's start: reattach_grace_s counts from it

    def loop(self) -> None:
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
        orphans = {eid for _, eid in rows if eid and not self.registry.is_alive(eid)}
        for eid in orphans:
            self.engine_lost(eid, f"engine {eid} is not alive (not seen since the service started)")
        self._requeue_unheard()

    def _requeue_unheard(self) -> None:
        """Jobs whose engine sent no checked message within FIRST_STATUS_S of taking them go
        back to the queue (issue 27, finding 1): whoever took the job is not running it, and
        the job must not wait at progress 0 for good."""
        for job_id, tok in self.assignments.unheard():
            with self.db.write() as s:
                job = s.get(Job, job_id)
                if job is None or job.state != q.RUNNING or job.assignment_token != tok:
                    continue
                eid = job.engine_id
                self.assignments.revoke(job)
                self.transfers.forget(job.id)
                new = q.requeue(job, counted=True, max_attempts=self.settings.max_attempts,
                                reason=f"engine {eid} took the job and sent no status within {FIRST_STATUS_S:.0f} s")
            self.assignments.ended(job_id)
            log.warning("job %s: engine %s sent no status within %.0f s of taking it -> %s",
                        job_id, eid, FIRST_STATUS_S, new)
            count_event(self.metrics, "requeued" if new == q.QUEUED else "failed_lost")

    def engine_gone(self, eid: str) -> None:
        """Its liveliness token vanished. A worker stopping on SIGTERM publishes status Queued
        ("interrupted") and then closes its session; its publisher thread may deliver that
        status just after the token goes. A short grace lets it arrive, so the stop is not
        counted."""
        t = threading.Timer(self.settings.lost_grace_s, self._engine_lost_if_gone,
                            args=(eid, f"engine {eid} vanished (liveliness token lost)"))
        t.daemon = True
        t.start()

    def _engine_lost_if_gone(self, eid: str, reason: str) -> None:
        if self._stop.is_set() or self.registry.is_alive(eid):
            return
        try:
            self.engine_lost(eid, reason)
        except Exception:  # noqa: BLE001
            log.exception("engine %s lost", eid)

    def engine_lost(self, eid: str, reason: str) -> None:
        """Every running job of eid goes back to the queue, counting an attempt; revoked there."""
        with self.db.write() as s:
            jobs = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            for job in jobs:
                self.assignments.revoke(job)
                self.transfers.forget(job.id)
                new = q.requeue(job, counted=True, reason=reason, max_attempts=self.settings.max_attempts)
                log.warning("job %s: %s -> %s", job.id, reason, new)
                count_event(self.metrics, "requeued" if new == q.QUEUED else "failed_lost")
