"""A study's member jobs, stored: the one path by which a sweep's members, members added
later and a calibration's trials (calibration_driver.py) become queued jobs. Each member
whose content hash has a finished twin the owner may read is adopted (twins.py) instead of
queued; the staged inputs are placed before the rows commit (job_files.placed_inputs)."""
from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session

from . import crud, twins
from . import studies as st
from .auth import Principal
from .jobdoc import JobFacts
from .job_files import placed_inputs
from .models import Job


@dataclass
class NewMember:
    index: int
    job_id: str
    label: str
    facts: JobFacts


def insert(ctx, s: Session, user: Principal, study_id: str, study_name: str, members: list[NewMember],
           priority: int, twins_of: dict[int, Job], now: float) -> list[Job]:
    """Adds the members' rows in the caller's write transaction (twins_of: position in
    `members` -> the finished job it takes its results from); returns the jobs."""
    jobs, adopted = [], []
    # Tiny creation-time offsets put the members into the FIFO dearest first (index order
    # among equals): with several workers the study then ends when its dearest members
    # do, not with one long member started last on a worker while the others idle (a
    # longest-first list schedule; the paper study on two 1-thread workers, docs/paper-study.md).
    rank = {k: r for r, k in enumerate(sorted(range(len(members)), key=lambda k: (-members[k].facts.relative_cost, k)))}
    for k, m in enumerate(members):
        job = crud.new_job(user, m.facts, priority, now + rank[k] * 1e-6, job_id=m.job_id, study_id=study_id,
                           index=m.index, label=m.label, name=st.job_name(study_name, m.label))
        if k in twins_of:
            twins.adopt(job, twins_of[k], now)
            adopted.append((job, twins_of[k]))
        jobs.append(job)
    with placed_inputs(ctx.settings, [(j.id, m.facts) for k, (j, m) in enumerate(zip(jobs, members))
                                      if k not in twins_of]):
        s.add_all(jobs)
        s.flush()
    twins.finish_adopted(s, adopted, ctx.settings)
    ctx.metrics.jobs_deduplicated.inc(len(adopted))
    return jobs
