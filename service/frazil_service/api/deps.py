"""The API's typed dependencies (as the FastAPI full-stack template's app/api/deps.py):
the service context and its parts, a database session, the current user; and the
ownership checks every route of a job or study makes (another user's is a 404)."""
from __future__ import annotations

from typing import Iterator, Optional

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from typing_extensions import Annotated

from .. import crud
from ..auth import Principal
from ..context import Context
from ..db import Database
from ..models import Job, Study
from ..settings import Settings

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
    job = crud.visible_job(s, job_id, user)
    if job is None:
        raise HTTPException(404, f"no job '{job_id}'")  # 404, not 403: ids do not leak
    return job


def visible_study(s: Session, study_id: str, user: Principal) -> Study:
    st = crud.visible_study(s, study_id, user)
    if st is None:
        raise HTTPException(404, f"no study '{study_id}'")
    return st
