"""A study member that has already run (issue 29, "same job, same result"): a member whose
content hash equals a finished job's that its submitter may read is not run again. Its row
is made finished at once, with the twin's summary and wall time, and its folder holds hard
links to the twin's files (result.h5, result.xdmf, the final checkpoint, the recording, the
series record): the same bytes, no copy, and each job's files stay its own to delete (a
link outlives the twin's deletion). The study's plots, summary and branches then treat it
as any finished member. A POST /v1/jobs with a twin needs none of this: it answers with the
twin itself (api/routes/jobs.py, create_job).
"""
from __future__ import annotations

import os
import time

from . import queue as q
from .models import Job


def link_files(settings, twin: Job, job: Job) -> None:
    """Hard links to every regular file at the top of the twin's folder (not its plot cache,
    which is drawn with the twin's label)."""
    src, dst = settings.job_dir(twin.id), settings.job_dir(job.id)
    dst.mkdir(parents=True, exist_ok=True)
    try:
        names = os.listdir(src)
    except OSError:
        return
    for name in names:
        path = src / name
        if path.is_file() and not path.is_symlink() and not name.endswith(".tmp"):
            try:
                os.link(path, dst / name)
            except FileExistsError:
                pass


def adopt(job: Job, twin: Job, now: float) -> None:
    """Makes the (new, still unflushed) member `job` the finished twin of `twin`: its state,
    summary and wall time; nothing to dispatch, nothing charged (its files are links)."""
    job.state = q.FINISHED
    job.started_at, job.finished_at, job.updated_at = twin.started_at or now, now, now
    job.progress, job.eta_s = 1.0, 0.0
    job.summary, job.summary_step, job.wall_seconds = twin.summary, twin.summary_step, twin.wall_seconds
    job.output_bytes = 0.0
    job.message = f"the same job as {twin.id} (content hash {(twin.content_hash or '')[:12]}): not run again"


def finish_adopted(s, jobs_and_twins: list[tuple[Job, Job]], settings) -> None:
    """After the members are flushed: their state change as events, and their files."""
    now = time.time()
    for job, twin in jobs_and_twins:
        q.record_event(job, now, s)
        link_files(settings, twin, job)
