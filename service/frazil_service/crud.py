"""The database queries of the API's routes (as the FastAPI full-stack template's
app/crud.py): reads and writes of users, jobs and studies in a session the caller holds
(api/deps.py's SessionDep for reads, Database.write() for writes). No HTTP here: a
missing or another user's row is None, and the route answers 404."""
from __future__ import annotations

from typing import Iterable, Optional

from sqlalchemy import bindparam, delete, func, or_, select
from sqlalchemy.engine import Connection, Row
from sqlalchemy.orm import Session

from . import queue as q
from . import sharing
from .auth import Principal
from .jobdoc import JobFacts
from .models import Calibration, CalibrationLog, Job, JobTag, Study, StudyTag, User
from .sharing import Access


def visible_job(s: Session, job_id: str, user: Principal, need: Access = Access.READ) -> Optional[Job]:
    """The job if this user may see it (sharing.job_access: their own, one shared with them,
    any for an admin) with at least `need`; None otherwise."""
    job = s.get(Job, job_id)
    return job if sharing.job_access(s, job, user) >= need else None


def visible_study(s: Session, study_id: str, user: Principal, need: Access = Access.READ) -> Optional[Study]:
    st = s.get(Study, study_id)
    return st if sharing.study_access(s, st, user) >= need else None


def owner_names(s: Session, ids: Iterable[int]) -> dict[int, str]:
    ids = set(ids)
    if not ids:
        return {}
    return dict(s.execute(select(User.id, User.name).where(User.id.in_(ids))).all())


def owner_name(s: Session, owner_id: int) -> str:
    return owner_names(s, [owner_id]).get(owner_id, "?")


def active_load(s: Session, owner_id: int) -> tuple[int, float]:
    """(queued or running jobs, their particles x steps) of one user, for quotas."""
    n, cost = s.execute(select(func.count(), func.coalesce(func.sum(Job.cost), 0.0))
                        .where(Job.owner_id == owner_id, Job.state.in_(q.ACTIVE))).one()
    return int(n), float(cost)


def new_job(user: Principal, facts: JobFacts, priority: int, now: float, job_id: Optional[str] = None,
            study_id: Optional[str] = None, index: Optional[int] = None, label: Optional[str] = None,
            name: Optional[str] = None) -> Job:
    """A queued job's row (not added to any session)."""
    doc = facts.document
    return Job(id=job_id or q.new_job_id(), owner_id=user.id, study_id=study_id, study_index=index, label=label,
               name=(name or str(doc.get("name", "job")))[:200], state=q.QUEUED, priority=priority, document=doc,
               particles=facts.particles, steps=facts.steps,
               cost=facts.particle_steps if facts.charged_cost is None else facts.charged_cost,
               output_bytes=facts.output_bytes, created_at=now,
               updated_at=now, attempt=0, lost=0, requeues=0, progress=0.0, eta_s=-1.0, message="",
               summary=None, summary_step=-1, lineage=facts.lineage, filled_document=facts.full,
               restitution=facts.restitution, content_hash=facts.content_hash, note="", shared_everyone=False)


def list_jobs(s: Session, user: Principal, states: Optional[list[str]], owner: Optional[str],
              study: Optional[str], limit: int, offset: int, where=None, tags: Optional[list[str]] = None,
              shared: bool = False) -> tuple[int, list[Job]]:
    """(how many match, one page of them, newest first): this user's (with `shared`, also the
    ones shared with them), or anyone's for an admin; `where`: an SQL condition on the
    filled document (record_query.where_clause); `tags`: jobs with every one of them."""
    cond = [sharing.visible_jobs(user, shared)]
    if where is not None:
        cond.append(where)
    for tag in tags or ():
        cond.append(Job.id.in_(select(JobTag.job_id).where(JobTag.tag == tag)))
    if owner is not None:
        uid = s.execute(select(User.id).where(User.name == owner)).scalar_one_or_none()
        cond.append(Job.owner_id == (uid if uid is not None else -1))
    if states:
        cond.append(Job.state.in_(states))
    if study is not None:
        cond.append(Job.study_id == study)
    # One pass for the page's ids and the count (a window count: a `where` on the filled
    # document then evaluates its JSON paths once per row, not twice), carrying ids only
    # through the sort (whole rows made it twice as slow on 10,000 jobs: bench --only
    # where); then the page's rows by id. A page past the end counts apart.
    got = s.execute(select(Job.id, func.count().over().label("total")).where(*cond)
                    .order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset)).all()
    if not got:
        return s.execute(select(func.count()).select_from(Job).where(*cond)).scalar_one(), []
    ids = [row.id for row in got]
    by_id = {j.id: j for j in s.execute(select(Job).where(Job.id.in_(ids))).scalars()}
    return int(got[0].total), [by_id[i] for i in ids if i in by_id]


# Core (not ORM) select of one job with its owner's name: a third of the ORM's cost.
_JOB_BY_ID = (select(*Job.__table__.columns, User.name.label("owner_name"))
              .join(User, User.id == Job.owner_id).where(Job.id == bindparam("id")))


def job_row_with_owner(conn: Connection, job_id: str) -> Optional[Row]:
    """The job's columns and `owner_name`, as a plain row (the status-polling path)."""
    return conn.execute(_JOB_BY_ID, {"id": job_id}).first()


def running_job_by_engine(s: Session) -> dict[str, str]:
    """engine id -> the id of the job it runs."""
    return dict(s.execute(select(Job.engine_id, Job.id).where(Job.state == q.RUNNING)).all())


def study_members(s: Session, study_id: str) -> list[Job]:
    return list(s.execute(select(Job).where(Job.study_id == study_id).order_by(Job.study_index, Job.id)).scalars())


def next_member_index(s: Session, study_id: str) -> int:
    """The study index a member added now gets: one past the highest (indices stay unique,
    so member ids do, and a sweep's members keep theirs)."""
    top = s.execute(select(func.max(Job.study_index)).where(Job.study_id == study_id)).scalar()
    return 0 if top is None else int(top) + 1


def list_studies(s: Session, user: Principal, limit: int, offset: int, tags: Optional[list[str]] = None,
                 shared: bool = False) -> tuple[int, list[Study]]:
    cond = [sharing.visible_studies(user, shared)]
    for tag in tags or ():
        cond.append(Study.id.in_(select(StudyTag.study_id).where(StudyTag.tag == tag)))
    total = s.execute(select(func.count()).select_from(Study).where(*cond)).scalar_one()
    rows = s.execute(select(Study).where(*cond).order_by(Study.created_at.desc(), Study.id)
                     .limit(limit).offset(offset)).scalars().all()
    return total, list(rows)


def delete_study(s: Session, study: Study, members: list[Job]) -> None:
    """The study's row and its members' (members first: they reference it)."""
    for j in members:
        s.delete(j)
    # A calibration's state and optimiser journal (issue 31) go with it.
    s.execute(delete(CalibrationLog).where(CalibrationLog.study_id == study.id))
    s.execute(delete(Calibration).where(Calibration.study_id == study.id))
    s.flush()
    s.delete(study)


# ----------------------------------------------------------------------------- tags (issue 29)

def job_tags(s, ids: Iterable[str]) -> dict[str, list[str]]:
    """job id -> its tags (sorted), for a page of jobs in one query."""
    ids = list(set(ids))
    out: dict[str, list[str]] = {i: [] for i in ids}
    if ids:
        for jid, tag in s.execute(select(JobTag.job_id, JobTag.tag).where(JobTag.job_id.in_(ids)).order_by(JobTag.tag)):
            out[jid].append(tag)
    return out


def study_tags(s, ids: Iterable[str]) -> dict[str, list[str]]:
    ids = list(set(ids))
    out: dict[str, list[str]] = {i: [] for i in ids}
    if ids:
        for sid, tag in s.execute(select(StudyTag.study_id, StudyTag.tag).where(StudyTag.study_id.in_(ids))
                                  .order_by(StudyTag.tag)):
            out[sid].append(tag)
    return out


def set_job_tags(s: Session, job_id: str, tags: list[str]) -> None:
    s.execute(delete(JobTag).where(JobTag.job_id == job_id))
    s.add_all([JobTag(job_id=job_id, tag=t) for t in dict.fromkeys(tags)])


def set_study_tags(s: Session, study_id: str, tags: list[str]) -> None:
    s.execute(delete(StudyTag).where(StudyTag.study_id == study_id))
    s.add_all([StudyTag(study_id=study_id, tag=t) for t in dict.fromkeys(tags)])


# ----------------------------------------------------------------------------- dedup (issue 29)

def finished_twin(s: Session, user: Principal, content_hash: Optional[str]) -> Optional[Job]:
    """The newest finished job with this content hash that the user may read (their own, or
    one shared with them; an admin's own first), or None: another user's unshared job never
    matches."""
    if not content_hash:
        return None
    own_first = (Job.owner_id == user.id).desc()
    # An admin too: their own or shared with them, not everyone's (they may see them all,
    # but nobody chose to make their run the answer to an admin's submission).
    return s.execute(select(Job).where(Job.content_hash == content_hash, Job.state == q.FINISHED,
                                       or_(Job.owner_id == user.id, sharing.readable_jobs(user)))
                     .order_by(own_first, Job.finished_at.desc(), Job.id).limit(1)).scalar_one_or_none()
