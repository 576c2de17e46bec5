"""/v1/engines, /v1/me, /healthz, /metrics."""
from __future__ import annotations

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy import text

from ... import __version__, crud
from ...schemas import EngineOut, Health, Me, ts
from ..deps import CtxDep, CurrentUser, SessionDep

router = APIRouter()


@router.get("/v1/engines", operation_id="list_engines", response_model=list[EngineOut], tags=["engines"],
            summary="Engine workers alive (liveliness) and, for an admin, the job each runs")
def engines(user: CurrentUser, ctx: CtxDep):
    if ctx.dispatcher is None:
        return []
    # Users see only engines that proved themselves (alive and bound to a process that asks
    # for work or reports), a bounded number: anyone with an engine certificate can declare
    # liveliness tokens (issue 27, finding 9). Admins see every tracked engine.
    alive = ctx.dispatcher.listed_engines(everyone=user.is_admin)
    running: dict = {}
    if user.is_admin:  # another user's job id is theirs to know (issue 15, finding 10)
        with ctx.db.read() as s:
            running = crud.running_job_by_engine(s)
    return [EngineOut(engine_id=e.engine_id, alive_since=ts(e.alive_since), host=e.host, version=e.version,
                      commit=e.commit, threads=e.threads, job_id=running.get(e.engine_id), last_request=ts(e.last_request),
                      jobs_run=ctx.dispatcher.jobs_run(e.engine_id))
            for e in alive]


@router.get("/v1/me", operation_id="get_me", response_model=Me, tags=["users"], summary="Who the token belongs to, and quota use")
def me(user: CurrentUser, ctx: CtxDep, s: SessionDep):
    n, cost = crud.active_load(s, user.id)
    quota = not user.is_admin
    return Me(name=user.name, is_admin=user.is_admin, auth="open" if ctx.auth.open_mode() else "token",
              queued_or_running=n, particle_steps_active=cost,
              quota_jobs=ctx.settings.max_queued_jobs if quota else None,
              quota_particle_steps=ctx.settings.max_particle_steps if quota else None)


@router.get("/healthz", operation_id="get_health", response_model=Health, tags=["service"], summary="Liveness: database and Zenoh")
def healthz(ctx: CtxDep):
    try:
        with ctx.db.read() as s:
            s.execute(text("SELECT 1"))
        db = "ok"
    except Exception as e:  # noqa: BLE001
        db = f"error: {type(e).__name__}"
    d = ctx.dispatcher
    z = "off" if d is None else ("ok" if d.session is not None else "closed")
    status = "ok" if db == "ok" and z != "closed" else "degraded"
    body = Health(status=status, database=db, zenoh=z, engines=len(d.alive_engines()) if d else 0, version=__version__)
    if status != "ok":
        return Response(body.model_dump_json(), status_code=503, media_type="application/json")
    return body


@router.get("/metrics", operation_id="get_metrics", tags=["service"], summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}}})
def metrics(ctx: CtxDep):
    return Response(generate_latest(ctx.metrics.registry), media_type=CONTENT_TYPE_LATEST)
