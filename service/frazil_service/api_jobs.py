"""/v1/jobs: submit, list, get, cancel, delete; results, series, plots, recording."""
from __future__ import annotations

import contextlib
import hashlib
import os
import pathlib
import shutil
import tempfile
import time
from typing import Optional

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Response
from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session
from typing_extensions import Annotated

from frazil_proto.recording_index import RECORDING_NAME, complete_length

from . import plots
from . import queue as q
from .auth import Principal
from .db import Job, User
from .deps import UserDep, analyse_or_422, get_ctx, owner_names, visible_job
from .file_snapshot import FileSnapshot
from .jobdoc import JobFacts, restitution_with_defaults
from .packings import place_input
from .results import NoResult, read_series, series_csv, series_file, series_json
from .schemas import (CLASSIC_PLOTS, JobCreate, JobDetail, JobPage, JobPublic, PlotName, RecordingState, SeriesFormat, SeriesOut,
                      State, ts)

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

PNG = {"content": {"image/png": {}}, "description": "PNG image"}


def job_links(job_id: str) -> dict[str, str]:
    base = f"/v1/jobs/{job_id}"
    return {"self": base, "result": f"{base}/result.h5", "series": f"{base}/series",
            "series_csv": f"{base}/series.csv", "recording": f"{base}/recording.rrd",
            "plots": f"{base}/plots/{{name}}.png",
            **{f"plot_{p}": f"{base}/plots/{p}.png" for p in CLASSIC_PLOTS}}


def recording_state(job_id: str, job_dir: pathlib.Path) -> Optional[RecordingState]:
    path = job_dir / RECORDING_NAME
    try:
        length, final = complete_length(path, path.stat().st_size)
    except (OSError, ValueError):
        return None
    return RecordingState(href=job_links(job_id)["recording"], final=final, bytes=length)


def job_out(job: Job, owner: str, detail: bool = False, job_dir: Optional[pathlib.Path] = None):
    data = dict(
        id=job.id, name=job.name, owner=owner, study_id=job.study_id, label=job.label, state=job.state,
        priority=job.priority, progress=job.progress, eta_s=job.eta_s if job.eta_s is not None and job.eta_s >= 0 else None,
        engine_id=job.engine_id, attempt=job.attempt, lost=job.lost, message=job.message or "",
        particles=job.particles, steps=job.steps, created_at=ts(job.created_at), started_at=ts(job.started_at),
        finished_at=ts(job.finished_at), summary=job.summary, wall_seconds=job.wall_seconds,
        links=job_links(job.id))
    if detail:
        return JobDetail(job=job.document, recording=recording_state(job.id, job_dir) if job_dir else None, **data)
    return JobPublic(**data)


def active_load(s: Session, owner_id: int) -> tuple[int, float]:
    n, cost = s.execute(select(func.count(), func.coalesce(func.sum(Job.cost), 0.0))
                        .where(Job.owner_id == owner_id, Job.state.in_(q.ACTIVE))).one()
    return int(n), float(cost)


def check_quota(s: Session, user: Principal, settings, facts: list[JobFacts]) -> None:
    if user.is_admin:
        return
    n, cost = active_load(s, user.id)
    add = sum(f.particle_steps for f in facts)
    if n + len(facts) > settings.max_queued_jobs:
        raise HTTPException(429, f"quota: {n} queued or running jobs + {len(facts)} new exceed "
                            f"max_queued_jobs = {settings.max_queued_jobs}")
    if cost + add > settings.max_particle_steps:
        raise HTTPException(429, f"quota: particles x steps of your queued and running jobs ({cost:.3g}) + "
                            f"this request ({add:.3g}) exceed max_particle_steps = {settings.max_particle_steps:.3g}")


def new_job(user: Principal, facts: JobFacts, priority: int, now: float, job_id: Optional[str] = None,
            study_id: Optional[str] = None, index: Optional[int] = None, label: Optional[str] = None,
            name: Optional[str] = None) -> Job:
    doc = facts.document
    return Job(id=job_id or q.new_job_id(), owner_id=user.id, study_id=study_id, study_index=index, label=label,
               name=(name or str(doc.get("name", "job")))[:200], state=q.QUEUED, priority=priority, document=doc,
               particles=facts.particles, steps=facts.steps, cost=facts.particle_steps, created_at=now,
               updated_at=now, attempt=0, lost=0, requeues=0, progress=0.0, eta_s=-1.0, message="",
               summary=None, summary_step=-1)


@contextlib.contextmanager
def placed_inputs(ctx, jobs: list[tuple[str, JobFacts]]):
    """Puts each job's staged input at DATA/jobs/{id}/input.h5 before its row is committed
    (a worker may take it at once), and takes the folders away again if the commit fails."""
    placed = []
    try:
        for job_id, facts in jobs:
            if facts.input_file is not None:
                place_input(ctx.settings, job_id, facts.input_file)
                placed.append(job_id)
        yield
    except BaseException:
        for job_id in placed:
            delete_files(ctx, job_id)
        raise


@router.post("", operation_id="create_job", status_code=201, response_model=JobDetail, summary="Submit a job",
             responses={422: {"description": "Invalid job document: detail[0].field names the field"},
                        429: {"description": "Quota exceeded"}, 413: {"description": "Request too large"}})
def create_job(body: JobCreate, user: UserDep, response: Response, ctx=Depends(get_ctx)):
    facts = analyse_or_422(ctx, user, body.job, ("body", "job"))
    now = time.time()
    job_id = q.new_job_id()
    with ctx.db.write() as s:
        check_quota(s, user, ctx.settings, [facts])
        job = new_job(user, facts, body.priority, now, job_id=job_id)
        with placed_inputs(ctx, [(job_id, facts)]):
            s.add(job)
            s.flush()
    ctx.metrics.jobs_submitted.inc()
    response.headers["Location"] = job_links(job_id)["self"]
    return job_out(job, user.name, detail=True)


@router.get("", operation_id="list_jobs", response_model=JobPage, summary="List jobs (yours; an admin sees all)")
def list_jobs(user: UserDep, ctx=Depends(get_ctx),
              state: Annotated[Optional[list[State]], Query(description="Filter; repeat for several")] = None,
              owner: Annotated[Optional[str], Query(max_length=64)] = None,
              study: Annotated[Optional[str], Query(max_length=140)] = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 50,
              offset: Annotated[int, Query(ge=0, le=10 ** 9)] = 0):
    with ctx.db.read() as s:
        cond = []
        if not user.is_admin:
            cond.append(Job.owner_id == user.id)
        if owner is not None:
            uid = s.execute(select(User.id).where(User.name == owner)).scalar_one_or_none()
            cond.append(Job.owner_id == (uid if uid is not None else -1))
        if state:
            cond.append(Job.state.in_([st.value for st in state]))
        if study is not None:
            cond.append(Job.study_id == study)
        total = s.execute(select(func.count()).select_from(Job).where(*cond)).scalar_one()
        rows = s.execute(select(Job).where(*cond).order_by(Job.created_at.desc(), Job.id)
                         .limit(limit).offset(offset)).scalars().all()
        names = owner_names(s, [j.owner_id for j in rows])
        items = [job_out(j, names.get(j.owner_id, "?")) for j in rows]
    return JobPage(total=total, limit=limit, offset=offset, items=items)


@router.get("/{job_id}", operation_id="get_job", response_model=JobDetail,
            summary="A job: state, progress, ETA, engine, attempt, summary",
            description="Answers with an `ETag`; a poll sending it back as `If-None-Match` gets 304 and no body "
                        "while the job is unchanged.",
            responses={304: {"description": "Not modified (If-None-Match matched the ETag)"}})
async def get_job(job_id: str, user: UserDep, ctx=Depends(get_ctx),
                  if_none_match: Annotated[Optional[str], Header(max_length=1000)] = None):
    # The status-polling hot path: a short indexed read done inline (no thread hop), and
    # the model serialised once (a returned Response skips FastAPI's re-validation).
    with ctx.db.engine.connect() as conn:
        row = conn.execute(_JOB_BY_ID, {"id": job_id}).first()
    if row is None or (not user.is_admin and row.owner_id != user.id):
        raise HTTPException(404, f"no job '{job_id}'")
    out = job_out(row, row.owner_name, detail=True, job_dir=ctx.settings.job_dir(row.id))
    body = out.model_dump_json().encode()
    etag = '"' + hashlib.blake2b(body, digest_size=12).hexdigest() + '"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if if_none_match is not None and etag_matches(if_none_match, etag):
        return Response(status_code=304, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


def etag_matches(if_none_match: str, etag: str) -> bool:
    """RFC 9110 13.1.2: weak comparison against a list of tags, or *."""
    tags = [t.strip() for t in if_none_match.split(",")]
    return "*" in tags or any(t.removeprefix("W/") == etag for t in tags)


# Core (not ORM) select of one job with its owner's name: a third of the ORM's cost.
_JOB_BY_ID = (select(*Job.__table__.columns, User.name.label("owner_name"))
              .join(User, User.id == Job.owner_id).where(Job.id == bindparam("id")))


def cancel_job_row(ctx, job: Job, reason: str) -> bool:
    """Cancels a queued or running job (inside a write transaction); True if an engine must be told."""
    was = job.state
    q.transition(job, q.CANCELLED, message=reason)
    return was == q.RUNNING


@router.post("/{job_id}/cancel", operation_id="cancel_job", response_model=JobDetail, summary="Cancel a queued or running job",
             responses={409: {"description": "The job has already ended"}})
def cancel_job(job_id: str, user: UserDep, ctx=Depends(get_ctx)):
    with ctx.db.write() as s:
        job = visible_job(s, job_id, user)
        if job.state in q.TERMINAL:
            raise HTTPException(409, f"job {job_id} is already {job.state}")
        tell = cancel_job_row(ctx, job, f"cancelled by {user.name}")
        owner = owner_names(s, [job.owner_id]).get(job.owner_id, "?")
        out = job_out(job, owner, detail=True, job_dir=ctx.settings.job_dir(job.id))
    if tell and ctx.dispatcher is not None:
        ctx.dispatcher.cancel(job_id, f"cancelled by {user.name}")
    return out


def delete_files(ctx, job_id: str) -> None:
    d = ctx.settings.job_dir(job_id)
    if d.is_dir():
        shutil.rmtree(d, ignore_errors=True)


@router.delete("/{job_id}", operation_id="delete_job", status_code=204, summary="Delete a job and its files (a running job is cancelled first)")
def delete_job(job_id: str, user: UserDep, ctx=Depends(get_ctx)):
    with ctx.db.write() as s:
        job = visible_job(s, job_id, user)
        tell = job.state == q.RUNNING
        control_token = job.control_token or ""  # the row goes; the engine needs it to stop
        s.delete(job)
    if tell and ctx.dispatcher is not None:
        ctx.dispatcher.cancel(job_id, f"deleted by {user.name}", control_token)
    delete_files(ctx, job_id)
    return Response(status_code=204)


# ----------------------------------------------------------------------------- results

def _job_and_dir(ctx, job_id: str, user: Principal) -> tuple[Job, pathlib.Path]:
    with ctx.db.read() as s:
        job = visible_job(s, job_id, user)
        s.expunge(job)
    return job, ctx.settings.job_dir(job_id)


@router.get("/{job_id}/result.h5", operation_id="get_job_result", summary="Download result.h5 (layout: docs/engine.md)",
            response_class=FileSnapshot, responses={200: {"content": {"application/x-hdf5": {}}}})
def download_result(job_id: str, user: UserDep, ctx=Depends(get_ctx)):
    job, d = _job_and_dir(ctx, job_id, user)
    path = d / "result.h5"
    if job.state != q.FINISHED:
        raise HTTPException(404, f"no result for job {job_id} (state {job.state})")
    try:
        return FileSnapshot(path, media_type="application/x-hdf5", filename=f"{job_id}.h5")
    except (FileNotFoundError, IsADirectoryError):
        raise HTTPException(404, f"no result for job {job_id} (state {job.state})") from None


def _series(ctx, job_id: str, user: Principal, names: Optional[str]):
    job, d = _job_and_dir(ctx, job_id, user)
    path = series_file(d, job.state == q.FINISHED)
    if path is None:
        raise HTTPException(404, f"no series yet for job {job_id} (state {job.state})")
    wanted = [n.strip() for n in names.split(",") if n.strip()] if names else None
    try:
        data = read_series(path, wanted)
    except NoResult as e:
        raise HTTPException(404, str(e)) from None
    return job, path, data


@router.get("/{job_id}/series", operation_id="get_job_series", response_model=SeriesOut,
            summary="Diagnostics over time (result.h5 /series; while running: the last checkpoint)",
            responses={200: {"content": {"text/csv": {}}}})
def get_series(job_id: str, user: UserDep, ctx=Depends(get_ctx),
               names: Annotated[Optional[str], Query(max_length=2000, description="Comma-separated series names")] = None,
               format: SeriesFormat = SeriesFormat.json):
    job, path, data = _series(ctx, job_id, user, names)
    if format == SeriesFormat.csv:
        return Response(series_csv(data), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{job_id}-series.csv"'})
    rows = len(next(iter(data.values()))) if data else 0
    return SeriesOut(job_id=job_id, source="result" if path.name == "result.h5" else "checkpoint", rows=rows,
                     series=series_json(data))


@router.get("/{job_id}/series.csv", operation_id="get_job_series_csv", summary="Diagnostics over time as CSV", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def get_series_csv(job_id: str, user: UserDep, ctx=Depends(get_ctx),
                   names: Annotated[Optional[str], Query(max_length=2000)] = None):
    _, _, data = _series(ctx, job_id, user, names)
    return Response(series_csv(data), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}-series.csv"'})


def _cached_png(path: Optional[pathlib.Path], source_mtime: Optional[float], render) -> bytes:
    if path is not None and source_mtime is not None and path.is_file() and path.stat().st_mtime >= source_mtime:
        return path.read_bytes()
    png = render()
    if path is not None and source_mtime is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # A name of its own: two requests rendering the same plot at once must not write
            # into one temporary file, or the rename could publish a mix of both.
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(png)
                os.replace(tmp, path)
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass
    return png


@router.get("/{job_id}/plots/{name}.png", operation_id="get_job_plot", response_class=Response, responses={200: PNG},
            summary="Any series over time (proto/diagnostics.json; kinetic energies on a log axis), or the COR profile used")
def job_plot(job_id: str, name: PlotName, user: UserDep, ctx=Depends(get_ctx)):
    job, d = _job_and_dir(ctx, job_id, user)
    label = job.label or job.name
    if name == PlotName.cor_profile:
        schema = str(ctx.settings.job_schema)
        doc = job.document
        model = restitution_with_defaults(doc.get("restitution", {"model": "constant", "e": 0.5}), schema)
        wall = doc.get("wall", {}).get("restitution")
        wall_model = restitution_with_defaults(wall, schema) if wall else None
        png = plots.cor_plot([(label, model, wall_model)], title=f"{job_id}: restitution e(v0)")
        return Response(png, media_type="image/png")
    path = series_file(d, job.state == q.FINISHED)
    if path is None:
        raise HTTPException(404, f"no series yet for job {job_id} (state {job.state})")
    cache = d / "plots" / f"{name.value}.png" if path.name == "result.h5" else None

    def render():
        try:
            data = read_series(path)
        except NoResult as e:
            raise HTTPException(404, str(e)) from None
        return plots.series_plot(name.value, [(label, data)], title=f"{job_id}: {plots.series_title(name.value)[0]}")

    return Response(_cached_png(cache, path.stat().st_mtime if cache else None, render), media_type="image/png")


@router.get("/{job_id}/recording.rrd", operation_id="get_job_recording", summary="The Rerun recording made by the viewer bridge",
            description="While the recorder still writes it, the part complete at this moment (a valid "
                        ".rrd); header `X-Frazil-Recording-Final` says whether more will come.",
            response_class=FileSnapshot, responses={200: {"content": {"application/octet-stream": {}}}})
def recording(job_id: str, user: UserDep, ctx=Depends(get_ctx)):
    _, d = _job_and_dir(ctx, job_id, user)
    path = d / RECORDING_NAME
    try:
        snap = FileSnapshot(path, media_type="application/octet-stream", filename=f"{job_id}.rrd")
    except (FileNotFoundError, IsADirectoryError):
        raise HTTPException(404, f"no recording for job {job_id}") from None
    try:
        # Read after the descriptor is open: the committed length only grows, and every
        # byte it counts is already in the file.
        length, final = complete_length(path, snap.length)
    except ValueError as e:
        snap.close()
        raise HTTPException(500, f"recording index of job {job_id}: {e}") from None
    snap.length = length
    snap.headers["content-length"] = str(length)
    snap.headers["x-frazil-recording-final"] = "true" if final else "false"
    return snap
