"""/v1/studies: parameter studies (base job x sweep axes), presets, status, comparison
plots and the summary table; tags, notes and sharing (who may do what: sharing.py, through
deps.visible_study and owned_study)."""
from __future__ import annotations

import csv
import io
import shutil
import time
from collections import Counter
from typing import Optional

from fastapi import APIRouter, Header, HTTPException, Query, Response
from fastapi.exceptions import RequestValidationError
from sqlalchemy import select
from typing_extensions import Annotated

from frazil_proto.recording_index import RECORDING_NAME

from ... import calibration_report, crud, plots, restitution, sharing, study_members
from ... import queue as q
from ... import studies as st
from ...errors import FieldError
from ...events import BadEventId, StudyCursor, StudyEvents
from ...follow import StudyRecording
from ...job_files import STOP_WAIT_S, delete_job_files
from ...models import Calibration, Job, Study
from ...plot_cache import cached_png
from ...results import NoResult, series_source
from ...schemas import (CLASSIC_PLOTS, PlotName, Preset, RecordPatch, SeriesFormat, Sharing, StudyCreate,
                        StudyDetail, StudyMember, StudyMembersAdd, StudyPage, StudyPublic, StudySummary, SummaryRow,
                        ts)
from ...sharing import Access
from ...streams import slots_of
from ..admission import analyse_all_or_422, check_quota
from . import calibrations
from ..deps import CtxDep, CurrentUser, SessionDep, SettingsDep, owned_study, visible_study

router = APIRouter(prefix="/v1/studies", tags=["studies"])
PNG = {"content": {"image/png": {}}, "description": "PNG image"}


def study_links(study_id: str) -> dict[str, str]:
    base = f"/v1/studies/{study_id}"
    return {"self": base, "summary": f"{base}/summary", "summary_csv": f"{base}/summary?format=csv",
            "jobs": f"/v1/jobs?study={study_id}",
            "plots": f"{base}/plots/{{name}}.png",
            **{f"plot_{p}": f"{base}/plots/{p}.png" for p in CLASSIC_PLOTS}}


# A calibration's state as a study's (the members alone may all have ended between trials).
CALIBRATION_STUDY_STATE = {"running": "running", "finishing": "running", "finished": "finished",
                           "failed": "failed", "cancelled": "cancelled"}


def _study_out(study: Study, owner: str, members: list[Job], detail: bool = False,
               tags: Optional[list[str]] = None, share: Optional[dict] = None,
               cal: Optional[Calibration] = None, cal_out=None):
    counts = Counter(j.state for j in members)
    progress = sum(1.0 if j.state == q.FINISHED else (j.progress or 0.0) for j in members) / max(len(members), 1)
    state = st.study_state(dict(counts))
    if cal is not None:
        state = CALIBRATION_STUDY_STATE.get(cal.state, state)
        progress = (calibration_report.progress(cal, cal_out) if cal_out is not None
                    else (1.0 if state != "running" else min(progress, 0.99)))
    data = dict(id=study.id, name=study.name, owner=owner, preset=study.preset, size=study.size,
                state=state, progress=progress, counts={k: counts.get(k, 0) for k in q.STATES},
                jobs=len(members), created_at=ts(study.created_at), tags=tags or [], note=study.note or "",
                links=study_links(study.id))
    if detail:
        return StudyDetail(spec=study.spec, sharing=share, calibration=cal_out,
                           members=[StudyMember(id=j.id, label=j.label, state=j.state, progress=j.progress,
                                                eta_s=j.eta_s if j.eta_s is not None and j.eta_s >= 0 else None,
                                                engine_id=j.engine_id)
                                    for j in members], **data)
    return StudyPublic(**data)


def study_detail(s, study: Study, user, members: Optional[list[Job]] = None, ctx=None) -> StudyDetail:
    """A study's detail as this user sees it (the sharing for its owner only); a calibration
    study's trials and best parameters with ctx (calibration_report.py)."""
    share = sharing.study_sharing(s, study) if sharing.study_access(s, study, user) == Access.OWNER else None
    members = crud.study_members(s, study.id) if members is None else members
    cal = s.get(Calibration, study.id)
    cal_out = calibration_report.report(ctx, cal, members) if cal is not None and ctx is not None else None
    return _study_out(study, crud.owner_name(s, study.owner_id), members, detail=True,
                      tags=crud.study_tags(s, [study.id])[study.id], share=share, cal=cal, cal_out=cal_out)


def _twins(ctx, user, facts, rerun: bool) -> dict[int, Job]:
    """Member index -> the finished job of the same content hash the user may read, for
    the members that need not run (issue 29; none with rerun)."""
    if rerun:
        return {}
    out = {}
    with ctx.db.read() as s:
        for k, f in enumerate(facts):
            twin = crud.finished_twin(s, user, f.content_hash)
            if twin is not None:
                out[k] = twin
    return out


def member_styles(spec: dict, members: list[Job]) -> dict[str, dict]:
    """Two axes (the paper's case): colour by the first axis' value, line style by the
    second (dashed for its first value, e.g. frictionless); otherwise the default cycle."""
    axes = spec.get("axes") or []
    if len(axes) != 2:
        return {}
    n2 = len(axes[1]["values"])
    swept = len(axes[0]["values"]) * n2
    styles = ["--", "-", ":", "-."]
    out = {}
    for j in members:
        if j.study_index is None or j.study_index >= swept:
            continue  # a member added later (a continuation, a rerun): the default cycle
        i1, i2 = divmod(j.study_index, n2)
        out[j.id] = {"color": f"C{i1 % 10}", "linestyle": styles[i2 % len(styles)]}
    return out


@router.get("/presets", operation_id="list_study_presets", response_model=list[Preset], summary="Named studies (the founding paper's) and their sizes")
def presets(user: CurrentUser):
    return [Preset(name=name, jobs=len(st.PAPER_RESTITUTION) * len(st.PAPER_FRICTION), **p)
            for name, p in st.PRESETS.items()]


@router.post("", operation_id="create_study", status_code=201, response_model=StudyDetail, summary="Create a study: expand base x axes into jobs",
             responses={422: {"description": "Invalid spec or member document (detail names member and field)"},
                        429: {"description": "Quota exceeded"}})
def create_study(body: StudyCreate, user: CurrentUser, response: Response, ctx: CtxDep):
    if body.calibrate is not None:
        study, _ = calibrations.create_calibration(body, user, ctx)
        response.headers["Location"] = study_links(study.id)["self"]
        with ctx.db.read() as s:
            return study_detail(s, study, user, [], ctx)
    try:
        if body.preset is not None:
            if body.base is not None or body.axes:
                raise st.StudyError(["body", "preset"], "a preset study takes no base or axes")
            size = body.size or st.PRESETS.get(body.preset, {}).get("default_size", "reduced")
            spec = st.preset_spec(body.preset, size)
            name = body.name or spec["base"]["name"]
        else:
            if body.size is not None:
                raise st.StudyError(["body", "size"], "size applies to a preset")
            size = None
            spec = {"base": body.base or {}, "axes": [a.model_dump(exclude_none=True) for a in body.axes]}
            name = body.name or str(spec["base"].get("name", "study"))
        n = 1
        for ax in spec["axes"]:
            n *= len(ax["values"])
            if n > ctx.settings.max_study_jobs:
                raise st.StudyError(["body", "axes"], f"more than max_study_jobs = {ctx.settings.max_study_jobs} jobs")
        members = st.expand(spec["base"], spec["axes"])
    except st.StudyError as e:
        raise RequestValidationError([{"type": "study", "loc": tuple(e.loc), "msg": e.msg, "input": None}]) from None
    facts = analyse_all_or_422(ctx, user, [m.document for m in members],
                               [("body", "members", m.index) for m in members])

    def model_label(index: int, field: str) -> Optional[str]:
        profiles = facts[index].restitution  # the engine's label of the member's model (issue 30)
        return restitution.label_of(profiles, field) if profiles else None

    members = st.expand(spec["base"], spec["axes"], model_label)
    same = _twins(ctx, user, facts, body.rerun)
    now = time.time()
    study_id = q.new_study_id()
    with ctx.db.write() as s:
        check_quota(s, user, ctx.settings, [f for k, f in enumerate(facts) if k not in same])
        study = Study(id=study_id, owner_id=user.id, name=name[:200], preset=body.preset, size=size, spec=spec,
                      created_at=now, note="", shared_everyone=False)
        s.add(study)
        s.flush()
        jobs = study_members.insert(ctx, s, user, study_id, name, [
            study_members.NewMember(m.index, st.member_id(study_id, m.index, len(members)), m.label, f)
            for m, f in zip(members, facts)], body.priority, same, now)
    ctx.metrics.jobs_submitted.inc(len(jobs) - len(same))
    response.headers["Location"] = study_links(study_id)["self"]
    return _study_out(study, user.name, jobs, detail=True, share={"users": [], "everyone": False})


@router.post("/{study_id}/members", operation_id="add_study_members", status_code=201, response_model=StudyDetail,
             summary="Add member jobs to one of your studies (each may be a branch: insertion.from_job)",
             responses={404: {"description": "No such study of yours"},
                        422: {"description": "An invalid member document (the message names member and field)"},
                        429: {"description": "Quota exceeded"}})
def add_study_members(study_id: str, body: StudyMembersAdd, user: CurrentUser, response: Response, ctx: CtxDep):
    with ctx.db.read() as s:
        study = owned_study(s, study_id, user, "add members to it")
        have = len(crud.study_members(s, study_id))
        if s.get(Calibration, study_id) is not None:
            raise RequestValidationError([{"type": "study", "loc": ("body", "members"), "input": None,
                                           "msg": "a calibration study's members are its trials: start a new "
                                                  "study (or branch a trial's job) instead"}])
    if have + len(body.members) > ctx.settings.max_study_jobs:
        raise RequestValidationError([{"type": "study", "loc": ("body", "members"), "input": None,
                                       "msg": f"{have} members + {len(body.members)} new exceed max_study_jobs = "
                                              f"{ctx.settings.max_study_jobs}"}])
    facts = analyse_all_or_422(ctx, user, [m.job for m in body.members],
                               [("body", "members", k, "job") for k in range(len(body.members))])
    same = _twins(ctx, user, facts, body.rerun)
    now = time.time()
    with ctx.db.write() as s:
        study = owned_study(s, study_id, user, "add members to it")  # again: it may have gone meanwhile
        check_quota(s, user, ctx.settings, [f for k, f in enumerate(facts) if k not in same])
        first = crud.next_member_index(s, study_id)
        # After every member there already: the FIFO keeps them in index order too.
        jobs = study_members.insert(ctx, s, user, study_id, study.name, [
            study_members.NewMember(first + k, st.member_id(study_id, first + k, first + k + 1), m.label, f)
            for k, (m, f) in enumerate(zip(body.members, facts))], body.priority, same, now)
        out = study_detail(s, study, user, ctx=ctx)
    ctx.metrics.jobs_submitted.inc(len(jobs) - len(same))
    response.headers["Location"] = study_links(study_id)["self"]
    return out


@router.get("", operation_id="list_studies", response_model=StudyPage, summary="List studies (yours; an admin sees all)")
def list_studies(user: CurrentUser, s: SessionDep,
                 tag: Annotated[Optional[list[Annotated[str, Query(max_length=64)]]],
                                Query(max_length=32, description="Studies with every one of these tags")] = None,
                 shared: Annotated[bool, Query(description="Also the studies shared with you")] = False,
                 limit: Annotated[int, Query(ge=1, le=500)] = 50,
                 offset: Annotated[int, Query(ge=0, le=10 ** 9)] = 0):
    total, rows = crud.list_studies(s, user, limit, offset, tags=tag, shared=shared)
    names = crud.owner_names(s, [r.owner_id for r in rows])
    tags = crud.study_tags(s, [r.id for r in rows])
    items = [_study_out(r, names.get(r.owner_id, "?"), crud.study_members(s, r.id), tags=tags[r.id],
                        cal=s.get(Calibration, r.id)) for r in rows]
    return StudyPage(total=total, limit=limit, offset=offset, items=items)


@router.get("/{study_id}", operation_id="get_study", response_model=StudyDetail,
            summary="Study status and its member jobs (a calibration's: its trials and best parameters too)")
def get_study(study_id: str, user: CurrentUser, ctx: CtxDep):
    with ctx.db.read() as s:
        return study_detail(s, visible_study(s, study_id, user), user, ctx=ctx)


@router.patch("/{study_id}", operation_id="patch_study", response_model=StudyDetail,
              summary="Set a study's tags and note (owner only; what is given replaces what was)",
              responses={403: {"description": "The study is only shared with you"}})
def patch_study(study_id: str, body: RecordPatch, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        study = owned_study(s, study_id, user, "tag it or change its note")
        if body.tags is not None:
            crud.set_study_tags(s, study_id, body.tags)
        if body.note is not None:
            study.note = body.note
        s.flush()
        return study_detail(s, study, user, ctx=ctx)


@router.get("/{study_id}/sharing", operation_id="get_study_sharing", response_model=Sharing,
            summary="Who the study is shared with, read-only (owner only)",
            responses={403: {"description": "The study is only shared with you"}})
def get_study_sharing(study_id: str, user: CurrentUser, s: SessionDep):
    return Sharing(**sharing.study_sharing(s, owned_study(s, study_id, user, "see who it is shared with")))


@router.put("/{study_id}/sharing", operation_id="put_study_sharing", response_model=Sharing,
            summary="Share the study and its members read-only with named users or everyone (replaces; owner only)",
            description="Those it is shared with may read the study and its members (as a shared job), never "
                        "anything else of the owner's; never cancel, delete, patch, re-share or add members.",
            responses={403: {"description": "The study is only shared with you"},
                       422: {"description": "A user name that is not a user of this server (field names it)"}})
def put_study_sharing(study_id: str, body: Sharing, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        study = owned_study(s, study_id, user, "share it")
        try:
            sharing.set_study_sharing(s, study, body.users, body.everyone)
        except sharing.UnknownUser as e:
            raise FieldError(422, f"users[{e.index}]: no user {e.name!r} on this server", field=f"users[{e.index}]",
                             loc=["body", "users", e.index], kind="unknown_user") from None
        s.flush()
        return Sharing(**sharing.study_sharing(s, study))


@router.post("/{study_id}/cancel", operation_id="cancel_study", response_model=StudyDetail, summary="Cancel every queued or running member")
def cancel_study(study_id: str, user: CurrentUser, ctx: CtxDep):
    tell = []
    with ctx.db.write() as s:
        study = owned_study(s, study_id, user, "cancel it")
        members = crud.study_members(s, study_id)
        for job in members:
            if job.state in q.ACTIVE:
                if job.state == q.RUNNING:
                    tell.append(job.id)
                q.transition(job, q.CANCELLED, message=f"study cancelled by {user.name}")
        cal = s.get(Calibration, study_id)
        if cal is not None and cal.state in ("running", "finishing"):
            # No trial is asked for after this; the table so far stays (calibration_driver.py).
            cal.state, cal.message, cal.updated_at = "cancelled", f"cancelled by {user.name}", time.time()
    if ctx.dispatcher is not None:
        for job_id in tell:
            ctx.dispatcher.cancel(job_id, f"study cancelled by {user.name}")
    with ctx.db.read() as s:
        return study_detail(s, s.get(Study, study_id), user, ctx=ctx)


@router.delete("/{study_id}", operation_id="delete_study", status_code=204, summary="Delete a study, its jobs and their files")
def delete_study(study_id: str, user: CurrentUser, ctx: CtxDep):
    with ctx.db.write() as s:
        study = owned_study(s, study_id, user, "delete it")
        members = crud.study_members(s, study_id)
        tell = [(j.id, j.engine_id or "", j.assignment_token or "", j.control_token or "")
                for j in members if j.state == q.RUNNING]
        ids = [j.id for j in members]
        crud.delete_study(s, study, members)
    if ctx.dispatcher is not None:
        for job_id, _, _, control_token in tell:
            ctx.dispatcher.cancel(job_id, f"deleted by {user.name}", control_token)
        # Issue 27, finding 14: a running member's folder goes once its engine stopped
        # writing it (at most STOP_WAIT_S in all), as for DELETE /v1/jobs/{id}.
        end = time.monotonic() + STOP_WAIT_S
        for job_id, engine_id, token, _ in tell:
            if ctx.engine_stops is not None:
                ctx.engine_stops.wait(job_id, engine_id, token, max(0.0, end - time.monotonic()),
                                      ctx.dispatcher.is_alive)
            ctx.dispatcher.transfers.forget(job_id)
    for job_id in ids:
        delete_job_files(ctx.settings, job_id)
    shutil.rmtree(ctx.settings.data_dir / "studies" / study_id, ignore_errors=True)
    return Response(status_code=204)


@router.get("/{study_id}/summary", operation_id="get_study_summary", response_model=StudySummary,
            summary="Per job: final kinetic energy, mean speed, packing fraction, coordination, wall time",
            responses={200: {"content": {"text/csv": {}}}})
def study_summary(study_id: str, user: CurrentUser, s: SessionDep, format: SeriesFormat = SeriesFormat.json):
    study = visible_study(s, study_id, user)
    members = crud.study_members(s, study_id)
    axes = st.axis_columns(study.spec)
    rows = [{**st.summary_row(j), **st.axis_values(j, axes)} for j in members]
    name = study.name
    if format == SeriesFormat.csv:
        buf = io.StringIO()
        cols = [*SummaryRow.model_fields, *axes]
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
        return Response(buf.getvalue(), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{study_id}-summary.csv"'})
    return StudySummary(study_id=study_id, name=name, axes=axes, rows=[SummaryRow(**r) for r in rows])


@router.get("/{study_id}/plots/{name}.png", operation_id="get_study_plot", response_class=Response, responses={200: PNG},
            summary="Comparison plot overlaying every member (the paper's Figure 1 panels)")
def study_plot(study_id: str, name: PlotName, user: CurrentUser, s: SessionDep, settings: SettingsDep):
    study = visible_study(s, study_id, user)
    members = crud.study_members(s, study_id)
    title = f"{study.name}: {plots.series_title(name.value)[0]}"
    if name == PlotName.cor_profile:
        entries = []
        for j in members:
            profiles = restitution.of_job(settings, j)  # the engine's (issue 30)
            entries.append((profiles["pair"]["label"], profiles["pair"], profiles.get("wall")))
        return Response(plots.cor_plot(entries, title=title), media_type="image/png")
    sources = []
    for j in members:
        src = series_source(settings.job_dir(j.id))
        if src is not None:
            sources.append((j, src))
    done = bool(members) and all(j.state in q.TERMINAL for j in members)
    cache = settings.data_dir / "studies" / study_id / f"{name.value}.png" if done else None
    mtime = max((src.mtime() for _, src in sources), default=0.0) if done else None

    styles = member_styles(study.spec, members)

    def render():
        data = []
        for j, src in sources:
            try:
                data.append((j.label or j.id, src.read([name.value]),
                             styles.get(j.id, {})))
            except NoResult:
                continue
        return plots.series_plot(name.value, data, title=title)

    return Response(cached_png(cache, mtime, render), media_type="image/png")


# ----------------------------------------------------------------------------- live (issue 28)

def _study_owner(ctx, study_id: str, user) -> int:
    with ctx.db.read() as s:
        return visible_study(s, study_id, user).owner_id


@router.get("/{study_id}/recording.rrd", operation_id="get_study_recording",
            summary="Every member's Rerun recording in one stream (one recording per member, side by side)",
            description="One Rerun stream: one stream header, then the whole messages of each member's "
                        "recording, interleaved at message boundaries; each member keeps its own recording id. "
                        "Without follow: what is committed now. With `follow=true`: goes on as the members' "
                        "recordings grow, and ends once every member's recording is final (or the member ended "
                        "without one). A stream either way: see max_streams_per_user (docs/service.md).",
            response_class=Response, responses={200: {"content": {"application/octet-stream": {}}},
                                                400: {"description": "Range together with follow=true"},
                                                429: {"description": "Too many open streams (max_streams_per_user)"}})
async def study_recording(study_id: str, user: CurrentUser, ctx: CtxDep,
                          follow: Annotated[bool, Query(description="Go on as the recordings grow, to their end")] = False,
                          range_header: Annotated[Optional[str], Header(alias="range", max_length=1000)] = None):
    if follow and range_header is not None:
        raise HTTPException(400, "Range cannot be combined with follow=true: a followed recording is sent whole")
    owner_id = _study_owner(ctx, study_id, user)
    settings = ctx.settings
    if not follow:
        with ctx.db.read() as s:
            ids = s.execute(select(Job.id).where(Job.study_id == study_id, Job.owner_id == owner_id)).scalars().all()
        if not any((settings.job_dir(j) / RECORDING_NAME).is_file() for j in ids):
            raise HTTPException(404, f"no recording yet for any member of study {study_id}")
    return StudyRecording(slots_of(ctx), user.id, settings.stream_send_timeout_s, settings.stream_idle_s, ctx.db,
                          settings.jobs_dir, study_id, owner_id, follow)


@router.get("/{study_id}/events", operation_id="get_study_events", response_class=Response,
            summary="Server-Sent Events of a study: members' state changes and final summaries, study progress, end",
            description="`event: state` (every member's state changes), `summary` (a member's final summary when "
                        "it finishes), `study` (counts by state, progress, ETA; when they changed), `end` once "
                        "every member ended. Reconnect with `Last-Event-ID`. docs/service.md.",
            responses={200: {"content": {"text/event-stream": {}}},
                       400: {"description": "Last-Event-ID that is not an id of this stream"},
                       429: {"description": "Too many open streams (max_streams_per_user)"}})
async def study_events(study_id: str, user: CurrentUser, ctx: CtxDep,
                       last_event_id: Annotated[Optional[str], Header(alias="last-event-id", max_length=200)] = None):
    try:
        cursor = StudyCursor.parse(last_event_id)
    except BadEventId as e:
        raise FieldError(400, str(e), field="Last-Event-ID", loc=["header", "last-event-id"], kind="event_id") from None
    owner_id = _study_owner(ctx, study_id, user)
    settings = ctx.settings
    return StudyEvents(slots_of(ctx), user.id, settings.stream_send_timeout_s, settings.stream_idle_s, ctx.db,
                       study_id, owner_id, cursor)
