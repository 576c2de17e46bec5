"""What an engine's status does to its job (`frazil/v1/jobs/*/status`, proto/keys.md).

A status counts only when its assignment holds the job (assignments.py). Running brings
progress and ETA (buffered, progress_buffer.py); Finished, Failed, Cancelled and Queued
(interrupted) are written at once. A worker without DATA (file_transfer.py) has finished
once its result.h5 and result.xdmf are here. A late Running status of an assignment whose
job ended here is sent the Cancel again (Assignments.stop_ended); a status of an
assignment taken from its engine gets that engine a Cancel (Assignments.revoke_if_stale).
"""
from __future__ import annotations

import logging
from typing import Callable, Optional

from . import queue as q
from .assignments import LATE, count_event
from .models import Job
from .results import result_summary

log = logging.getLogger("frazil.dispatch")


class StatusUpdates:
    def __init__(self, settings, db, assignments, progress, transfers, metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.assignments, self.progress, self.transfers = assignments, progress, transfers

    def on_status(self, sample) -> None:
        from frazil_proto import codec
        a = self.assignments
        st = a.decode_bound(sample, "status", codec.decode_status)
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
                a.stop_ended(st.job_id, st.token)
        elif why is not None:
            a.revoke_if_stale(st.job_id, st.token)
            log.warning("dropped a %s status of job %s from engine %r: %s", st.state_name, st.job_id,
                        st.engine_id, why)

    def apply_status(self, job_id: str, state: str, progress: float, eta_s: float, message: str,
                     engine_id: Optional[str] = None, token: Optional[str] = None,
                     authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        """Applies an engine's status. With a token (every status from Zenoh) it counts only
        when (engine_id, token) holds the running job; returns the drop reason, or None.
        Without one it is trusted (in-process callers)."""
        a = self.assignments
        bound = token is not None
        if state == q.RUNNING:
            if bound:
                why = a.holds(job_id, engine_id or "", token, authentic)
                if why is not None:
                    return why if why == LATE else a.drop(why)
            self.progress.progress(job_id, token, progress, eta_s)
            return None
        deferred = False
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if bound:
                why = a.mismatch(job, engine_id or "", token, authentic)
                if why is not None:
                    return why if why == LATE else a.drop(why)
                a.heard(job_id, engine_id or "", job.engine_secret_hash)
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
                    self.finish(job, message)
                    count_event(self.metrics, "finished")
            elif state == q.FAILED:
                q.transition(job, q.FAILED, message=message or "failed")
                count_event(self.metrics, "failed")
            elif state == q.CANCELLED:
                q.transition(job, q.CANCELLED, message=message or "cancelled by the engine")
                count_event(self.metrics, "cancelled")
            elif state == q.QUEUED:
                if bound:
                    self.transfers.interrupted(job_id, token)
                q.requeue(job, counted=False, reason=message or "interrupted", max_attempts=self.settings.max_attempts)
                count_event(self.metrics, "requeued_interrupted")
        if deferred:
            log.info("job %s: engine says finished; fetching its result", job_id)
            self.transfers.finish_after_transfer(job_id, engine_id or "", token, message)
            return None
        a.ended(job_id)
        log.info("job %s: engine says %s %s", job_id, state, message)
        return None

    def finish_transferred(self, job_id: str, engine_id: str, token: str, message: str) -> bool:
        """The result of a worker without DATA is here: the job is finished, if that
        assignment still holds it."""
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if self.assignments.mismatch(job, engine_id, token) is not None:
                return False
            self.finish(job, message)
        self.assignments.ended(job_id)
        count_event(self.metrics, "finished")
        log.info("job %s: result fetched from engine %s; finished", job_id, engine_id)
        return True

    def finish(self, job: Job, message: str) -> None:
        """Inside a write transaction: the job is finished, its summary read from its
        result.h5 when it is there, its buffered statistics rows recorded."""
        res = self.settings.job_dir(job.id) / "result.h5"
        summary, wall, step = job.summary, job.wall_seconds, job.summary_step
        if res.is_file():
            try:
                summary, wall, step = result_summary(res)
            except Exception as e:  # noqa: BLE001
                log.warning("job %s: cannot read result.h5: %s", job.id, e)
        q.transition(job, q.FINISHED, message=message, summary=summary, wall_seconds=wall,
                     summary_step=max(step, job.summary_step))
        self.progress.finished(job.id)
