"""/v1/jobs: submit, list, get, cancel, delete, tag and share (the job itself); then its
files: result, series, plots, recording. Queries are crud.py's, admission checks
api/admission.py's, who may do what sharing.py's (through deps.visible_job, owned_job)."""
from __future__ import annotations

import hashlib
import pathlib
import time
from typing import Optional

import anyio
from fastapi import APIRouter, Header, HTTPException, Query, Response
from typing_extensions import Annotated

from frazil_proto import diagnostics
from frazil_proto.recording_index import RECORDING_NAME, complete_length, read_index

from ... import crud, plots, record_query, restitution, sharing
from ... import queue as q
from ...branch import ContinuationError, plan_continuation
from ...crud import next_member_index
from ...errors import FieldError
from ...events import BadEventId, JobCursor, JobEvents
from ...file_snapshot import FileSnapshot
from ...follow import JobFollow, ended_long_ago
from ...job_files import STOP_WAIT_S, delete_job_files, placed_inputs
from ...jobdoc import JobDocumentError, load_schema
from ...models import Job, Study
from ...plot_cache import cached_png
from ...results import (RESULT, NoResult, SeriesSource, provenance, series_csv, series_json, series_source,
                        xdmf_for_download)
from ...schemas import (CLASSIC_PLOTS, ContinueCreate, JobCreate, JobDetail, JobPage, JobPublic, PlotName,
                        RecordingState, RecordPatch, SeriesFormat, SeriesOut, Sharing, State, ts)
from ...sharing import Access
from ...settings import Settings
from ...streams import slots_of
from ...studies import job_name, member_id
from ..admission import analyse_as_is, analyse_or_422, check_quota
from ..deps import CtxDep, CurrentUser, DatabaseDep, SessionDep, SettingsDep, owned_job, visible_job

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

PNG = {"content": {"image/png": {}}, "description": "PNG image"}


def job_links(job_id: str) -> dict[str, str]:
    base = f"/v1/jobs/{job_id}"
    return {"self": base, "result": f"{base}/result.h5", "xdmf": f"{base}/result.xdmf", "series": f"{base}/series",
            "series_csv": f"{base}/series.csv", "recording": f"{base}/recording.rrd", "impacts": f"{base}/impacts",
            "plots": f"{base}/plots/{{name}}.png",
            **{f"plot_{p}": f"{base}/plots/{p}.png" for p in (*CLASSIC_PLOTS, "impacts")}}


def recording_state(job_id: str, job_dir: pathlib.Path) -> Optional[RecordingState]:
    path = job_dir / RECORDING_NAME
    try:
        length, final = complete_length(path, path.stat().st_size)
        index = read_index(path)
    except (OSError, ValueError):
        return None
    # Issue 28: what the live stream dropped, what was filled in from result.h5, and
    # whether the final recording holds every snapshot (the recorder's index says).
    counts = {} if index is None else {"dropped": index.dropped, "filled": index.filled, "complete": index.complete}
    return RecordingState(href=job_links(job_id)["recording"], final=final, bytes=length, **counts)


def job_out(job: Job, owner: str, detail: bool = False, job_dir: Optional[pathlib.Path] = None,
            tags: Optional[list[str]] = None, share: Optional[dict] = None, fields: Optional[dict] = None):
    """A job's answer. `tags`: its tags; `share`: who it is shared with (given to its owner
    only); `fields`: the values a list's where= and field= asked for."""
    data = dict(
        id=job.id, name=job.name, owner=owner, study_id=job.study_id, label=job.label, state=job.state,
        priority=job.priority, progress=job.progress, eta_s=job.eta_s if job.eta_s is not None and job.eta_s >= 0 else None,
        engine_id=job.engine_id, attempt=job.attempt, lost=job.lost, message=job.message or "",
        particles=job.particles, steps=job.steps, created_at=ts(job.created_at), started_at=ts(job.started_at),
        finished_at=ts(job.finished_at), summary=job.summary, wall_seconds=job.wall_seconds,
        lineage=job.lineage, tags=tags or [], note=job.note or "", fields=fields, links=job_links(job.id))
    if detail:
        # Issue 29: `job` is the filled document the engine validated (every default, the
        # seed, schema_version), `submitted` the document as it came; rows older than
        # migration 0003 got their filled document from the schema's defaults in 0006.
        filled = job.filled_document if isinstance(job.filled_document, dict) else job.document
        prov = provenance(job_dir) if job_dir is not None and job.state == q.FINISHED else None
        return JobDetail(job=filled, submitted=job.document, content_hash=job.content_hash, provenance=prov,
                         sharing=share, recording=recording_state(job.id, job_dir) if job_dir else None, **data)
    return JobPublic(**data)


def detail_of(s, job: Job, user, settings: Settings) -> JobDetail:
    """A job's detail as this user sees it (the sharing for its owner only)."""
    owner = crud.owner_name(s, job.owner_id)
    share = sharing.job_sharing(s, job) if sharing.job_access(s, job, user) == Access.OWNER else None
    return job_out(job, owner, detail=True, job_dir=settings.job_dir(job.id), tags=crud.job_tags(s, [job.id])[job.id],
                   share=share)


@router.post("", operation_id="create_job", status_code=201, response_model=JobDetail, summary="Submit a job",
             description="201 with the new job; or 200 with a finished job you may read whose content hash "
                         "(filled document and engine commit) equals this one's, and `Content-Location` naming "
                         "it: nothing runs (`rerun: true` runs it anyway).",
             responses={200: {"description": "The same job has already run: that job (Content-Location)"},
                        422: {"description": "Invalid job document: detail[0].field names the field"},
                        429: {"description": "Quota exceeded"}, 413: {"description": "Request too large"}})
def create_job(body: JobCreate, user: CurrentUser, response: Response, ctx: CtxDep):
    facts = analyse_or_422(ctx, user, body.job, ("body", "job"))
    if not body.rerun:
        # Issue 29: the same filled document on the same engine build gives the same bits
        # (docs/engine.md), so a finished twin the user may read is the answer: nothing runs.
        with ctx.db.read() as s:
            twin = crud.finished_twin(s, user, facts.content_hash)
            if twin is not None:
                out = detail_of(s, twin, user, ctx.settings)
                ctx.metrics.jobs_deduplicated.inc()
                response.status_code = 200
                response.headers["Content-Location"] = job_links(twin.id)["self"]
                return out
    now = time.time()
    job_id = q.new_job_id()
    with ctx.db.write() as s:
        check_quota(s, user, ctx.settings, [facts])
        job = crud.new_job(user, facts, body.priority, now, job_id=job_id)
        with placed_inputs(ctx.settings, [(job_id, facts)]):
            s.add(job)
            s.flush()
    ctx.metrics.jobs_submitted.inc()
    response.headers["Location"] = job_links(job_id)["self"]
    return job_out(job, user.name, detail=True)


@router.post("/{job_id}/continue", operation_id="continue_job", status_code=201, response_model=JobDetail,
             summary="Continue a finished job to a later end time (a new job, from the parent's final checkpoint)",
             description="The new job's document is the parent's with `time.duration = until`; it starts from the "
                         "parent's final checkpoint with every contact's history, so its result equals one run to "
                         "`until` bit for bit. A continuation of a study member joins that study.",
             responses={404: {"description": "No such job of yours"},
                        422: {"description": "until is not later than the parent's end (field until), or the "
                                             "parent has not finished or has no final checkpoint (field job)"},
                        429: {"description": "Quota exceeded"}})
def continue_job(job_id: str, body: ContinueCreate, user: CurrentUser, response: Response, ctx: CtxDep):
    with ctx.db.read() as s:
        parent = visible_job(s, job_id, user)
        try:
            plan = plan_continuation(ctx.settings, parent, body.until, body.name)
        except ContinuationError as e:
            loc = ["path", "job_id"] if e.field == "job" else ["body", e.field]
            raise FieldError(422, f"{e.field}: {e.msg}", field=e.field, loc=loc, kind="continuation") from None
        # A job shared with this user continues into a job of their own, never into the
        # owner's study (issue 29: a share is read-only).
        owner = sharing.job_access(s, parent, user) == Access.OWNER
        study_id = parent.study_id if owner else None
        parent_label, parent_name = parent.label, parent.name
    try:
        facts = analyse_as_is(ctx, plan.document, plan.validation_input)
    except JobDocumentError as e:
        # The parent's document was valid: what the engine refuses now is the new end
        # (e.g. the particle-step bound), or the parent's document under today's rules.
        field = "until" if e.field.startswith("time") else "job"
        raise FieldError(422, f"{field}: the continued job is not valid: {e.field}: {e.why}", field=field,
                         loc=["body", "until"] if field == "until" else ["path", "job_id"], kind="continuation") from None
    facts.input_file, facts.checkpoint_file, facts.lineage = None, plan.checkpoint, plan.lineage
    name = body.name or f"{parent_name} to {body.until:g} s"
    now = time.time()
    with ctx.db.write() as s:
        check_quota(s, user, ctx.settings, [facts])
        if study_id is not None and s.get(Study, study_id) is not None:
            # A continuation belongs to its parent's study: its overlay plots and summary.
            index = next_member_index(s, study_id)
            label = f"{parent_label or parent_name} to {body.until:g} s"
            new_id = member_id(study_id, index, index + 1)
            study_name = s.get(Study, study_id).name
            job = crud.new_job(user, facts, body.priority, now, job_id=new_id, study_id=study_id, index=index,
                               label=label, name=body.name or job_name(study_name, label))
        else:
            job = crud.new_job(user, facts, body.priority, now, job_id=q.new_job_id(), name=name)
        with placed_inputs(ctx.settings, [(job.id, facts)]):
            s.add(job)
            s.flush()
    ctx.metrics.jobs_submitted.inc()
    response.headers["Location"] = job_links(job.id)["self"]
    return job_out(job, user.name, detail=True)


@router.get("", operation_id="list_jobs", response_model=JobPage, summary="List jobs (yours; an admin sees all)",
            description="`where=PATH OP VALUE` (OP: == != < <= > >=) or `where=PATH in V1,V2` on the filled "
                        "document, repeatable (all must hold); `field=PATH` adds that value to each job's "
                        "`fields`; `tag=T`: jobs with every such tag; `shared=true`: also the jobs shared with "
                        "you. docs/service.md, \"Query the record\".",
            responses={422: {"description": "A where= or field= naming no field of the job schema, or not an "
                                            "expression: `field` names it"}})
def list_jobs(user: CurrentUser, s: SessionDep, settings: SettingsDep,
              state: Annotated[Optional[list[State]], Query(description="Filter; repeat for several")] = None,
              owner: Annotated[Optional[str], Query(max_length=64)] = None,
              study: Annotated[Optional[str], Query(max_length=140)] = None,
              where: Annotated[Optional[list[Annotated[str, Query(max_length=2000)]]],
                               Query(max_length=32, description="PATH OP VALUE; repeat for several")] = None,
              field: Annotated[Optional[list[Annotated[str, Query(max_length=200)]]],
                               Query(max_length=64, description="PATH: its value in each job's fields")] = None,
              tag: Annotated[Optional[list[Annotated[str, Query(max_length=64)]]],
                             Query(max_length=32, description="Jobs with every one of these tags")] = None,
              shared: Annotated[bool, Query(description="Also the jobs shared with you")] = False,
              limit: Annotated[int, Query(ge=1, le=1000)] = 50,
              offset: Annotated[int, Query(ge=0, le=10 ** 9)] = 0):
    schema = load_schema(str(settings.job_schema))
    try:
        conds = record_query.conditions(where or [], schema)
        columns = [record_query.check_path(schema, f)[0] for f in field or []]
    except record_query.QueryError as e:
        which = "where" if any(e.field in w for w in where or []) else "field"
        raise FieldError(422, f"{which}: {e.msg}", field=e.field, loc=["query", which], kind="query") from None
    total, rows = crud.list_jobs(s, user, [st.value for st in state] if state else None, owner, study, limit, offset,
                                 where=record_query.where_clause(conds), tags=tag, shared=shared)
    names = crud.owner_names(s, [j.owner_id for j in rows])
    tags = crud.job_tags(s, [j.id for j in rows])
    asked = [(c.path, c.parts) for c in conds] + [(f, p) for f, p in zip(field or [], columns)]

    def fields_of(j: Job) -> Optional[dict]:
        if not asked:
            return None
        doc = j.filled_document if isinstance(j.filled_document, dict) else j.document
        return {path: record_query.value_at(doc, parts) for path, parts in asked}

    items = [job_out(j, names.get(j.owner_id, "?"), tags=tags[j.id], fields=fields_of(j)) for j in rows]
    return JobPage(total=total, limit=limit, offset=offset, items=items)


@router.get("/{job_id}", operation_id="get_job", response_model=JobDetail,
            summary="A job: state, progress, ETA, engine, attempt, summary",
            description="Answers with an `ETag`; a poll sending it back as `If-None-Match` gets 304 and no body "
                        "while the job is unchanged.",
            responses={304: {"description": "Not modified (If-None-Match matched the ETag)"}})
async def get_job(job_id: str, user: CurrentUser, db: DatabaseDep, settings: SettingsDep,
                  if_none_match: Annotated[Optional[str], Header(max_length=1000)] = None):
    # The status-polling hot path: a short indexed read done inline (no thread hop, so no
    # SessionDep here), and the model serialised once (a returned Response skips
    # FastAPI's re-validation).
    with db.engine.connect() as conn:
        row = crud.job_row_with_owner(conn, job_id)
        access = sharing.job_access(conn, row, user)  # the owner's case costs no query
        if access == Access.NONE:
            raise HTTPException(404, f"no job '{job_id}'")
        tags = crud.job_tags(conn, [job_id])[job_id]
        share = sharing.job_sharing(conn, row) if access == Access.OWNER else None
    out = job_out(row, row.owner_name, detail=True, job_dir=settings.job_dir(row.id), tags=tags, share=share)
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


@router.post("/{job_id}/cancel", operation_id="cancel_job", response_model=JobDetail, summary="Cancel a queued or running job",
             responses={409: {"description": "The job has already ended"}})
def cancel_job(job_id: str, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        job = owned_job(s, job_id, user, "cancel it")
        if job.state in q.TERMINAL:
            raise HTTPException(409, f"job {job_id} is already {job.state}")
        tell = job.state == q.RUNNING  # a running job's engine must be told
        q.transition(job, q.CANCELLED, message=f"cancelled by {user.name}")
        out = detail_of(s, job, user, ctx.settings)
    if tell and ctx.dispatcher is not None:
        ctx.dispatcher.cancel(job_id, f"cancelled by {user.name}")
    return out


@router.delete("/{job_id}", operation_id="delete_job", status_code=204,
               summary="Delete a job and its files (a running job is cancelled first, and removed once its engine stopped)",
               responses={409: {"description": "The job's engine has not stopped within the wait; the job is "
                                               "cancelled and its files are kept: delete it again later"}})
def delete_job(job_id: str, user: CurrentUser, ctx: CtxDep):
    # Issue 27, finding 14: the folder goes only once the job's engine has stopped writing
    # it (else its last checkpoint re-created the folder, owned by no job). A running job is
    # cancelled first; a job cancelled moments ago may still be stopping: both wait for the
    # engine's last status (job_files.EngineStops), at most STOP_WAIT_S.
    holder = None
    with ctx.db.write() as s:
        job = owned_job(s, job_id, user, "delete it")
        running = job.state == q.RUNNING
        stopping = (job.state == q.CANCELLED and job.engine_id and job.assignment_token
                    and time.time() - (job.updated_at or 0) < STOP_WAIT_S)
        if (running or stopping) and ctx.dispatcher is not None and ctx.engine_stops is not None:
            holder = (job.engine_id or "", job.assignment_token or "", job.control_token or "")
            if running:
                q.transition(job, q.CANCELLED, message=f"deleted by {user.name}")
        else:
            s.delete(job)
    if holder is not None:
        engine_id, token, control_token = holder
        if running:
            ctx.dispatcher.cancel(job_id, f"deleted by {user.name}", control_token)
        if not ctx.engine_stops.wait(job_id, engine_id, token, STOP_WAIT_S, ctx.dispatcher.is_alive):
            raise HTTPException(409, f"job {job_id} is cancelled, but its engine {engine_id} has not said it "
                                     f"stopped within {STOP_WAIT_S:g} s; its files are kept until it has: "
                                     "delete the job again later")
        with ctx.db.write() as s:
            job = s.get(Job, job_id)
            if job is not None:
                s.delete(job)
    if ctx.dispatcher is not None:
        ctx.dispatcher.transfers.forget(job_id)   # nothing fetched for it lands in its folder again
    delete_job_files(ctx.settings, job_id)
    return Response(status_code=204)


@router.patch("/{job_id}", operation_id="patch_job", response_model=JobDetail,
              summary="Set a job's tags and note (owner only; what is given replaces what was)",
              responses={403: {"description": "The job is only shared with you"}, 404: {"description": "No such job"}})
def patch_job(job_id: str, body: RecordPatch, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        job = owned_job(s, job_id, user, "tag it or change its note")
        if body.tags is not None:
            crud.set_job_tags(s, job_id, body.tags)
        if body.note is not None:
            job.note = body.note
        s.flush()
        return detail_of(s, job, user, ctx.settings)


@router.get("/{job_id}/sharing", operation_id="get_job_sharing", response_model=Sharing,
            summary="Who the job is shared with, read-only (owner only)",
            responses={403: {"description": "The job is only shared with you"}})
def get_job_sharing(job_id: str, user: CurrentUser, s: SessionDep):
    return Sharing(**sharing.job_sharing(s, owned_job(s, job_id, user, "see who it is shared with")))


@router.put("/{job_id}/sharing", operation_id="put_job_sharing", response_model=Sharing,
            summary="Share the job read-only with named users or everyone (replaces; owner only)",
            description="Those it is shared with may see, fetch, plot, follow, branch and rerun it; never "
                        "cancel, delete, patch or re-share it. Takes effect at the next request.",
            responses={403: {"description": "The job is only shared with you"},
                       422: {"description": "A user name that is not a user of this server (field names it)"}})
def put_job_sharing(job_id: str, body: Sharing, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        job = owned_job(s, job_id, user, "share it")
        try:
            sharing.set_job_sharing(s, job, body.users, body.everyone)
        except sharing.UnknownUser as e:
            raise FieldError(422, f"users[{e.index}]: no user {e.name!r} on this server", field=f"users[{e.index}]",
                             loc=["body", "users", e.index], kind="unknown_user") from None
        s.flush()
        return Sharing(**sharing.job_sharing(s, job))


# ----------------------------------------------------------------------------- results

# Each route of a job's files reads its row once (SessionDep, closed before the answer is
# sent) and then only files of its folder.


@router.get("/{job_id}/result.h5", operation_id="get_job_result", summary="Download result.h5 (layout: docs/engine.md)",
            response_class=FileSnapshot, responses={200: {"content": {"application/x-hdf5": {}}}})
def download_result(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    job = visible_job(s, job_id, user)
    path = settings.job_dir(job_id) / "result.h5"
    if job.state != q.FINISHED:
        raise HTTPException(404, f"no result for job {job_id} (state {job.state})")
    try:
        return FileSnapshot(path, media_type="application/x-hdf5", filename=f"{job_id}.h5")
    except (FileNotFoundError, IsADirectoryError):
        raise HTTPException(404, f"no result for job {job_id} (state {job.state})") from None


@router.get("/{job_id}/result.xdmf", operation_id="get_job_result_xdmf",
            summary="The XDMF index of result.h5's snapshots, its paths naming result.h5 (ParaView: open it next "
                    "to the fetched result.h5)",
            response_class=Response, responses={200: {"content": {"application/xml": {}}}})
def download_xdmf(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    job = visible_job(s, job_id, user)
    if job.state != q.FINISHED:
        raise HTTPException(404, f"no result for job {job_id} (state {job.state})")
    try:
        body = xdmf_for_download(settings.job_dir(job_id) / "result.xdmf", "result.h5")
    except NoResult as e:
        raise HTTPException(404, f"job {job_id}: {e}") from None
    return Response(body, media_type="application/xml",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}.xdmf"'})


def _series_source(job: Job, settings: Settings) -> SeriesSource:
    src = series_source(settings.job_dir(job.id))
    if src is None:
        raise HTTPException(404, f"no series yet for job {job.id} (state {job.state})")
    return src


def _series(job: Job, settings: Settings, names: Optional[str]):
    wanted = [n.strip() for n in names.split(",") if n.strip()] if names else None
    # A misspelt name was dropped without a word (issue 29): it is a 422 that lists them all.
    unknown = [n for n in wanted or () if n not in diagnostics.series()]
    if unknown:
        raise FieldError(422, f"names: no series {', '.join(map(repr, unknown))}; the series are "
                              f"{', '.join(diagnostics.series())} (proto/diagnostics.json)",
                         field="names", loc=["query", "names"], kind="unknown_series")
    src = _series_source(job, settings)
    try:
        data = src.read(wanted)
    except NoResult as e:
        raise HTTPException(404, str(e)) from None
    return src, data


@router.get("/{job_id}/series", operation_id="get_job_series", response_model=SeriesOut,
            summary="Diagnostics over time (result.h5 /series; before it exists: the statistics stream so far)",
            responses={200: {"content": {"text/csv": {}}}})
def get_series(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep,
               names: Annotated[Optional[str], Query(max_length=2000, description="Comma-separated series names")] = None,
               format: SeriesFormat = SeriesFormat.json):
    src, data = _series(visible_job(s, job_id, user), settings, names)
    if format == SeriesFormat.csv:
        return Response(series_csv(data), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{job_id}-series.csv"'})
    rows = len(next(iter(data.values()))) if data else 0
    return SeriesOut(job_id=job_id, source=src.kind, rows=rows, series=series_json(data))


@router.get("/{job_id}/series.csv", operation_id="get_job_series_csv", summary="Diagnostics over time as CSV", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def get_series_csv(job_id: str, user: CurrentUser, s: SessionDep, settings: SettingsDep,
                   names: Annotated[Optional[str], Query(max_length=2000)] = None):
    _, data = _series(visible_job(s, job_id, user), settings, names)
    return Response(series_csv(data), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}-series.csv"'})


@router.get("/{job_id}/plots/{name}.png", operation_id="get_job_plot", response_class=Response, responses={200: PNG},
            summary="Any series over time (proto/diagnostics.json; kinetic energies on a log axis), or the COR profile used")
def job_plot(job_id: str, name: PlotName, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    job = visible_job(s, job_id, user)
    d = settings.job_dir(job_id)
    label = job.label or job.name
    if name == PlotName.cor_profile:
        profiles = restitution.of_job(settings, job)  # the engine's (issue 30)
        png = plots.cor_plot([(label, profiles["pair"], profiles.get("wall"))], title=f"{job_id}: restitution e(v0)")
        return Response(png, media_type="image/png")
    src = _series_source(job, settings)
    cache = d / "plots" / f"{name.value}.png" if src.kind == RESULT else None  # the stream's still grows

    def render():
        try:
            data = src.read()
        except NoResult as e:
            raise HTTPException(404, str(e)) from None
        return plots.series_plot(name.value, [(label, data)], title=f"{job_id}: {plots.series_title(name.value)[0]}")

    return Response(cached_png(cache, src.mtime() if cache else None, render), media_type="image/png")


@router.get("/{job_id}/recording.rrd", operation_id="get_job_recording", summary="The Rerun recording made by the viewer bridge",
            description="While the recorder still writes it, the part complete at this moment (a valid "
                        ".rrd); header `X-Frazil-Recording-Final` says whether more will come. With "
                        "`follow=true`: a chunked stream of the whole recording, from its first byte, that "
                        "goes on with every byte the recorder commits and ends once the recording is final "
                        "(the same bytes as the final file; `X-Frazil-Follow: true`). A follow is a stream: "
                        "see max_streams_per_user, stream_idle_s, stream_send_timeout_s (docs/service.md).",
            response_class=FileSnapshot, responses={200: {"content": {"application/octet-stream": {}}},
                                                    400: {"description": "Range together with follow=true"},
                                                    429: {"description": "Too many open streams (max_streams_per_user)"}})
async def recording(job_id: str, user: CurrentUser, ctx: CtxDep,
                    follow: Annotated[bool, Query(description="Stream the recording as it is written, to its end")] = False,
                    range_header: Annotated[Optional[str], Header(alias="range", max_length=1000)] = None):
    # Async with short inline reads (as get_job): a follow holds no thread (streams.py).
    settings = ctx.settings
    with ctx.db.read() as s:
        job = visible_job(s, job_id, user)
        state, finished_at = job.state, job.finished_at
    path = settings.job_dir(job_id) / RECORDING_NAME
    if follow:
        if range_header is not None:
            raise HTTPException(400, "Range cannot be combined with follow=true: a followed recording is sent "
                                     "whole, from its first byte to its final one (for a part, ask without follow)")
        # A job of a second or two can end before a recorder that is behind has opened its
        # file: within the grace the recording may still come, so wait for it here (no thread
        # is held) rather than tell a viewer started at submission that there is none.
        while state in q.TERMINAL and not path.is_file() and not ended_long_ago(state, finished_at, time.time()):
            await anyio.sleep(0.1)
        if state in q.TERMINAL and not path.is_file():
            raise HTTPException(404, f"no recording for job {job_id} (state {state})")
        return JobFollow(slots_of(ctx), user.id, settings.stream_send_timeout_s, settings.stream_idle_s, ctx.db,
                         settings.job_dir(job_id), job_id)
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


@router.get("/{job_id}/events", operation_id="get_job_events", response_class=Response,
            summary="Server-Sent Events of a job: state changes, progress with ETA, statistics rows, end",
            description="`event: state` (every state change once, from the job's history), `progress` (when it "
                        "changed), `summary` (each statistics row as it is recorded), `end` (then the stream "
                        "closes); each `data:` is one JSON object, each event has an `id:`. Reconnect with "
                        "`Last-Event-ID` for every event after that one and none before. Heartbeat comments "
                        "while idle. docs/service.md has the fields and the limits.",
            responses={200: {"content": {"text/event-stream": {}}},
                       400: {"description": "Last-Event-ID that is not an id of this stream"},
                       429: {"description": "Too many open streams (max_streams_per_user)"}})
async def job_events(job_id: str, user: CurrentUser, ctx: CtxDep,
                     last_event_id: Annotated[Optional[str], Header(alias="last-event-id", max_length=200)] = None):
    try:
        cursor = JobCursor.parse(last_event_id)
    except BadEventId as e:
        raise FieldError(400, str(e), field="Last-Event-ID", loc=["header", "last-event-id"], kind="event_id") from None
    with ctx.db.read() as s:
        visible_job(s, job_id, user)
    settings = ctx.settings
    return JobEvents(slots_of(ctx), user.id, settings.stream_send_timeout_s, settings.stream_idle_s, ctx.db,
                     settings.job_dir(job_id), job_id, cursor, settings.stats_flush_s)
