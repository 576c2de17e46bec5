"""Who may do what with a job or a study (issue 29, "sharing within the lab"): the one
place that decides it. Every route of a job or a study asks job_access / study_access
(through api/deps.py: visible_* for reading, owned_* for changing), and every list asks
readable_jobs / readable_studies, so no route has an ownership test of its own to forget.

- OWNER: the owner, or an admin: everything.
- READ: a job shared with the user by name or with everyone, or a member of a study so
  shared (a member the study's owner owns: a shared study exposes its own members, nothing
  else of its owner's). See, fetch, plot, follow, branch and rerun; never cancel, delete,
  patch, re-share or add to the owner's study.
- NONE: anything else, answered as if it did not exist (404: ids do not leak).

Shares are rows read at every request (job_shares, study_shares; migration 0006), so an
unshare takes effect at the next request.
"""
from __future__ import annotations

import enum
from typing import Any, Optional

from sqlalchemy import delete, exists, or_, select, true

from .auth import Principal
from .models import Job, JobShare, Study, StudyShare, User


class Access(enum.IntEnum):
    NONE = 0
    READ = 1
    OWNER = 2


def _study_shared_with(s, study_id: str, owner_id: Optional[int], user: Principal) -> bool:
    cond = [Study.id == study_id, or_(Study.shared_everyone.is_(True),
                                      exists().where(StudyShare.study_id == Study.id, StudyShare.user_id == user.id))]
    if owner_id is not None:
        cond.append(Study.owner_id == owner_id)
    return s.execute(select(Study.id).where(*cond)).first() is not None


def job_access(s, job: Any, user: Principal) -> Access:
    """What this user may do with this job (a Job, or a row with its columns). `s` is a
    Session or a Connection; the owner's case costs no query (the status-polling path)."""
    if job is None:
        return Access.NONE
    if user.is_admin or job.owner_id == user.id:
        return Access.OWNER
    if job.shared_everyone:
        return Access.READ
    if s.execute(select(JobShare.job_id).where(JobShare.job_id == job.id, JobShare.user_id == user.id)).first():
        return Access.READ
    if job.study_id is not None and _study_shared_with(s, job.study_id, job.owner_id, user):
        return Access.READ
    return Access.NONE


def study_access(s, study: Optional[Study], user: Principal) -> Access:
    if study is None:
        return Access.NONE
    if user.is_admin or study.owner_id == user.id:
        return Access.OWNER
    if study.shared_everyone or _study_shared_with(s, study.id, None, user):
        return Access.READ
    return Access.NONE


def readable_jobs(user: Principal):
    """SQL condition on jobs: the ones shared with this user (not their own)."""
    via_study = exists().where(Study.id == Job.study_id, Study.owner_id == Job.owner_id,
                               or_(Study.shared_everyone.is_(True),
                                   exists().where(StudyShare.study_id == Study.id, StudyShare.user_id == user.id)))
    return or_(Job.shared_everyone.is_(True),
               exists().where(JobShare.job_id == Job.id, JobShare.user_id == user.id),
               via_study)


def readable_studies(user: Principal):
    """SQL condition on studies: the ones shared with this user (not their own)."""
    return or_(Study.shared_everyone.is_(True),
               exists().where(StudyShare.study_id == Study.id, StudyShare.user_id == user.id))


def visible_jobs(user: Principal, shared: bool):
    """SQL condition on jobs: the user's own, and with `shared` those shared with them;
    every job for an admin."""
    if user.is_admin:
        return true()
    own = Job.owner_id == user.id
    return or_(own, readable_jobs(user)) if shared else own


def visible_studies(user: Principal, shared: bool):
    if user.is_admin:
        return true()
    own = Study.owner_id == user.id
    return or_(own, readable_studies(user)) if shared else own


# ----------------------------------------------------------------------------- reading and setting

class UnknownUser(ValueError):
    def __init__(self, name: str, index: int):
        super().__init__(name)
        self.name, self.index = name, index


def _names(s, table, key, object_id: str) -> list[str]:
    return list(s.execute(select(User.name).join(table, table.user_id == User.id)
                          .where(key == object_id).order_by(User.name)).scalars())


def job_sharing(s, job) -> dict:
    return {"users": _names(s, JobShare, JobShare.job_id, job.id), "everyone": bool(job.shared_everyone)}


def study_sharing(s, study) -> dict:
    return {"users": _names(s, StudyShare, StudyShare.study_id, study.id), "everyone": bool(study.shared_everyone)}


def _user_ids(s, names: list[str]) -> list[int]:
    ids = dict(s.execute(select(User.name, User.id).where(User.name.in_(set(names)))).all())
    out = []
    for k, n in enumerate(names):
        if n not in ids:
            raise UnknownUser(n, k)
        if ids[n] not in out:
            out.append(ids[n])
    return out


def set_job_sharing(s, job: Job, users: list[str], everyone: bool) -> None:
    """Replaces who the job is shared with (inside the caller's write transaction)."""
    ids = [i for i in _user_ids(s, users) if i != job.owner_id]
    s.execute(delete(JobShare).where(JobShare.job_id == job.id))
    s.add_all([JobShare(job_id=job.id, user_id=i) for i in ids])
    job.shared_everyone = bool(everyone)


def set_study_sharing(s, study: Study, users: list[str], everyone: bool) -> None:
    ids = [i for i in _user_ids(s, users) if i != study.owner_id]
    s.execute(delete(StudyShare).where(StudyShare.study_id == study.id))
    s.add_all([StudyShare(study_id=study.id, user_id=i) for i in ids])
    study.shared_everyone = bool(everyone)


__all__ = ["Access", "job_access", "study_access", "readable_jobs", "readable_studies", "visible_jobs",
           "visible_studies", "UnknownUser", "job_sharing", "study_sharing", "set_job_sharing", "set_study_sharing"]
