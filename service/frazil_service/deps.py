"""Shared FastAPI dependencies: context, current user, ownership checks, validation errors."""
from __future__ import annotations

from typing import Optional

from fastapi import Depends, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session
from typing_extensions import Annotated

from .auth import Principal
from .db import Job, Study, User
from .jobdoc import JobDocumentError, JobFacts, ValidatorUnavailable, analyse_many

bearer = HTTPBearer(auto_error=False, description="API token from `frazil-service users add NAME`.")


async def get_ctx(request: Request):
    return request.app.state.ctx


async def current_user(request: Request,
                 creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(bearer)]) -> Principal:
    ctx = request.app.state.ctx
    if creds is not None and creds.credentials:
        p = ctx.auth.from_token(creds.credentials)
        if p is None:
            raise HTTPException(401, "invalid token", headers={"WWW-Authenticate": "Bearer"})
        return p
    if request.headers.get("authorization"):
        raise HTTPException(401, "malformed Authorization header (want: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})
    if ctx.auth.open_mode():
        return ctx.auth.local
    raise HTTPException(401, "authentication required: Authorization: Bearer <token>",
                        headers={"WWW-Authenticate": "Bearer"})


UserDep = Annotated[Principal, Depends(current_user)]


def visible_job(s: Session, job_id: str, user: Principal) -> Job:
    job = s.get(Job, job_id)
    if job is None or (not user.is_admin and job.owner_id != user.id):
        raise HTTPException(404, f"no job '{job_id}'")  # 404, not 403: ids do not leak
    return job


def visible_study(s: Session, study_id: str, user: Principal) -> Study:
    st = s.get(Study, study_id)
    if st is None or (not user.is_admin and st.owner_id != user.id):
        raise HTTPException(404, f"no study '{study_id}'")
    return st


def owner_names(s: Session, ids) -> dict[int, str]:
    ids = set(ids)
    if not ids:
        return {}
    return dict(s.execute(select(User.id, User.name).where(User.id.in_(ids))).all())


def _invalid(e: JobDocumentError, loc_prefix: tuple) -> RequestValidationError:
    return RequestValidationError([{
        "type": "job_document",
        "loc": (*loc_prefix, *e.loc),
        "msg": e.why,
        "input": None,
        "field": e.field,
    }])


def analyse_all_or_422(ctx, user: Principal, docs: list, loc_prefixes: list[tuple]) -> list[JobFacts]:
    """Stages each job's input file (insertion.packing, insertion.from_job: this user's
    only), then validates all of them with one run of the engine's validator; a 422 names
    the first bad document's field, a 503 says the validator could not run."""
    settings = ctx.settings
    from .packings import stage_input
    items = []
    with ctx.db.read() as s:
        for doc, prefix in zip(docs, loc_prefixes):
            try:
                items.append((doc, stage_input(settings, s, user, doc)))
            except JobDocumentError as e:
                raise _invalid(e, prefix) from None
    try:
        return analyse_many(items, str(settings.job_schema), settings.engine_command(), settings.worker_memory_bytes)
    except JobDocumentError as e:
        raise _invalid(e, loc_prefixes[e.index]) from None
    except ValidatorUnavailable as e:
        raise HTTPException(503, f"cannot check jobs now: {e}") from None


def analyse_or_422(ctx, user: Principal, doc, loc_prefix: tuple) -> JobFacts:
    return analyse_all_or_422(ctx, user, [doc], [loc_prefix])[0]
