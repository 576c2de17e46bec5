"""What a submission (a job, or a study's members) must pass before its jobs are stored:
valid job documents with their input files staged (422 naming the field, 503 when the
validator cannot run), and the user's quota (429)."""
from __future__ import annotations

from fastapi import HTTPException
from fastapi.exceptions import RequestValidationError
from sqlalchemy.orm import Session

from .. import crud
from ..auth import Principal
from ..context import Context
from ..jobdoc import JobDocumentError, JobFacts, ValidatorUnavailable, analyse_many
from ..settings import Settings


def _invalid(e: JobDocumentError, loc_prefix: tuple) -> RequestValidationError:
    return RequestValidationError([{
        "type": "job_document",
        "loc": (*loc_prefix, *e.loc),
        "msg": e.why,
        "input": None,
        "field": e.field,
    }])


def analyse_all_or_422(ctx: Context, user: Principal, docs: list, loc_prefixes: list[tuple]) -> list[JobFacts]:
    """Stages each job's input file (insertion.packing, insertion.from_job: this user's
    only; a from_job document is merged on its parent's, branch.py), then validates all of
    them with one run of the engine's validator; a 422 names the first bad document's
    field (of the merged document, for a branch), a 503 says the validator could not run."""
    settings = ctx.settings
    from ..branch import stage_submission
    staged = []
    with ctx.db.read() as s:
        for doc, prefix in zip(docs, loc_prefixes):
            try:
                staged.append(stage_submission(settings, s, user, doc))
            except JobDocumentError as e:
                raise _invalid(e, prefix) from None
    try:
        facts = analyse_many([(st.document, st.input_file) for st in staged], str(settings.job_schema),
                             settings.engine_command(), settings.worker_memory_bytes)
    except JobDocumentError as e:
        raise _invalid(e, loc_prefixes[e.index]) from None
    except ValidatorUnavailable as e:
        raise HTTPException(503, f"cannot check jobs now: {e}") from None
    for f, st in zip(facts, staged):
        f.lineage = st.lineage
    return facts


def analyse_or_422(ctx: Context, user: Principal, doc, loc_prefix: tuple) -> JobFacts:
    return analyse_all_or_422(ctx, user, [doc], [loc_prefix])[0]


def analyse_as_is(ctx: Context, doc, input_file=None) -> JobFacts:
    """A document the service made itself (a continuation's: its parent's, already merged
    and staged), validated as it is, with input_file (the service's own) for an hdf5
    insertion; nothing is staged or merged again. JobDocumentError, or a 503."""
    settings = ctx.settings
    try:
        return analyse_many([(doc, input_file)], str(settings.job_schema), settings.engine_command(),
                            settings.worker_memory_bytes)[0]
    except ValidatorUnavailable as e:
        raise HTTPException(503, f"cannot check jobs now: {e}") from None


def check_quota(s: Session, user: Principal, settings: Settings, facts: list[JobFacts]) -> None:
    """429 if these new jobs would take the user past max_queued_jobs or max_particle_steps
    (admins have no quota); inside the write transaction that adds them."""
    if user.is_admin:
        return
    n, cost = crud.active_load(s, user.id)
    add = sum(f.particle_steps for f in facts)
    if n + len(facts) > settings.max_queued_jobs:
        raise HTTPException(429, f"quota: {n} queued or running jobs + {len(facts)} new exceed "
                            f"max_queued_jobs = {settings.max_queued_jobs}")
    if cost + add > settings.max_particle_steps:
        raise HTTPException(429, f"quota: particles x steps of your queued and running jobs ({cost:.3g}) + "
                            f"this request ({add:.3g}) exceed max_particle_steps = {settings.max_particle_steps:.3g}")
