"""The API's typed dependencies (as the FastAPI full-stack template's app/api/deps.py):
the service context and its parts, a database session, the current user; and the
access checks every route of a job or study makes (sharing.py decides: one the user may not
read is a 404; a change to one only shared with them, a 403)."""
from __future__ import annotations

from typing import Iterator, Optional

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from typing_extensions import Annotated

from .. import crud, sharing
from ..auth import Principal
from ..context import Context
from ..db import Database
from ..models import Job, Study
from ..settings import Settings
from ..sharing import Access

bearer = HTTPBearer(auto_error=False, description="API token from `frazil-service users add NAME`.")


# Async, like every dependency below that does not block: FastAPI calls it on the event
# loop (a sync one would cost a thread hop, also on GET /v1/jobs/{id}, the polling path).
async def get_ctx(request: Request) -> Context:
    return request.app.state.ctx


CtxDep = Annotated[Context, Depends(get_ctx)]


async def get_settings(ctx: CtxDep) -> Settings:
    return ctx.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


async def get_database(ctx: CtxDep) -> Database:
    return ctx.db


DatabaseDep = Annotated[Database, Depends(get_database)]


def get_session(db: DatabaseDep) -> Iterator[Session]:
    """A read session (db.read()); writes take db.write() in the route, which serialises
    them behind the database's write lock for as short a time as the route needs."""
    with db.read() as s:
        yield s


# scope="function": the session closes when the route returns, before the answer is sent,
# so a download streaming a file holds no pooled connection.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]


async def current_user(ctx: CtxDep, request: Request,
                       creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(bearer)]) -> Principal:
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


CurrentUser = Annotated[Principal, Depends(current_user)]


def visible_job(s: Session, job_id: str, user: Principal) -> Job:
    """A job this user may read (sharing.job_access): their own, one shared with them, any
    for an admin; else 404, not 403: ids do not leak."""
    job = crud.visible_job(s, job_id, user)
    if job is None:
        raise HTTPException(404, f"no job '{job_id}'")
    return job


def owned_job(s: Session, job_id: str, user: Principal, doing: str = "change it") -> Job:
    """A job this user may change (cancel, delete, patch, share, continue into its study):
    their own, or any for an admin. A job only shared with them is a 403 (they know it
    exists), any other a 404."""
    job = s.get(Job, job_id)
    access = sharing.job_access(s, job, user)
    if access == Access.NONE:
        raise HTTPException(404, f"no job '{job_id}'")
    if access < Access.OWNER:
        raise HTTPException(403, f"job '{job_id}' is shared with you read-only: only its owner may {doing}")
    return job


def visible_study(s: Session, study_id: str, user: Principal) -> Study:
    st = crud.visible_study(s, study_id, user)
    if st is None:
        raise HTTPException(404, f"no study '{study_id}'")
    return st


def owned_study(s: Session, study_id: str, user: Principal, doing: str = "change it") -> Study:
    st = s.get(Study, study_id)
    access = sharing.study_access(s, st, user)
    if access == Access.NONE:
        raise HTTPException(404, f"no study '{study_id}'")
    if access < Access.OWNER:
        raise HTTPException(403, f"study '{study_id}' is shared with you read-only: only its owner may {doing}")
    return st
