"""The REST contract of the Frazil service: its request and response models (pydantic v2),
defined once, here, and imported by both sides: the service (frazil_service.schemas) answers
with them and the client (frazil_client) reads with them (issue 30: the client installs
without the service, so the models cannot live in the service).

Nothing here imports the service, FastAPI, SQLAlchemy or Zenoh: this package ships in the
client's distribution (client/pyproject.toml) with pydantic as its only dependency. The job
schema (proto/job.schema.json) is package data (job.schema.json, a git symlink to the one
file in proto/), and the job states are proto's JobState enum (_job_state.py, a symlink to
the FlatBuffers-generated class of proto/v1/common.fbs): one source for each.
"""
from __future__ import annotations

import datetime as dt
import enum
import functools
import importlib.resources
import json
import pathlib
from typing import Annotated, Any, Optional

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema

from ._job_state import JobState
from .calibration import (CalibrationCurve, CalibrationOut, CalibrationParameter, CalibrationSpec,  # noqa: F401
                          CalibrationTarget, CalibrationTargetValue, CalibrationTrial, SensitivityRow)

__all__ = ["JOB_STATES", "TERMINAL", "STUDY_TERMINAL", "MAX_PRIORITY", "JobState", "JobDocument", "State", "job_schema_path", "job_schema", "openapi_job_schema", "SeriesFormat", "JobCreate", "ContinueCreate", "Lineage", "JobPublic", "RecordingState", "JobDetail", "Page", "JobPage", "Axis", "StudyCreate", "NewStudyMember", "StudyMembersAdd", "StudyMember", "StudyPublic", "StudyDetail", "StudyPage", "Preset", "SummaryRow", "StudySummary", "SeriesOut", "ImpactKindCounts", "ImpactsOut", "PackingOut", "EngineOut", "Me", "Health", "TAG_PATTERN", "MAX_TAGS", "Tag", "RecordPatch", "Sharing", "ProvenanceSegment", "Provenance", "CalibrationCurve", "CalibrationOut", "CalibrationParameter", "CalibrationSpec", "CalibrationTarget", "CalibrationTargetValue", "CalibrationTrial", "SensitivityRow"]

# The job states are defined once, by the JobState enum of proto/v1/common.fbs; their JSON
# names (job API, service database) are the enum names in lower case, in enum order, as
# frazil_proto.codec.JOB_STATES (tests/service/test_contract.py holds them equal).
JOB_STATES = tuple(name.lower() for name, value in sorted(
    ((k, v) for k, v in vars(JobState).items() if not k.startswith("_") and isinstance(v, int)),
    key=lambda kv: kv[1]))
# The states a job does not leave; a study also ends finished_partly or empty.
TERMINAL = tuple(JOB_STATES[s] for s in (JobState.Finished, JobState.Failed, JobState.Cancelled))
STUDY_TERMINAL = (*TERMINAL, "finished_partly", "empty")


def job_schema_path() -> pathlib.Path:
    """The job schema (proto/job.schema.json) as installed with this package: in a checkout
    (editable install) the symlink into proto/, in a wheel the copy pip made of it."""
    return pathlib.Path(str(importlib.resources.files(__name__).joinpath("job.schema.json")))


@functools.lru_cache(maxsize=1)
def job_schema() -> dict:
    """The job schema, as JSON Schema draft-07 (the engine's and the service's validator)."""
    return json.loads(job_schema_path().read_text())


def openapi_job_schema(schema: Optional[dict] = None) -> dict:
    """The job schema rewritten for OpenAPI 3.1 (JSON Schema 2020-12): definitions inlined,
    tuple `items` as `prefixItems`, no $schema/$id. Same documents accepted."""
    schema = job_schema() if schema is None else schema
    defs = schema.get("definitions", {})

    def conv(node):
        if isinstance(node, list):
            return [conv(n) for n in node]
        if not isinstance(node, dict):
            return node
        if "$ref" in node:
            target = conv(defs[node["$ref"].rsplit("/", 1)[-1]])
            rest = {k: conv(v) for k, v in node.items() if k != "$ref"}
            if not rest:
                return target
            return {**rest, "allOf": [target]} if "allOf" not in rest else {**rest, "allOf": rest["allOf"] + [target]}
        out = {}
        for k, v in node.items():
            if k in ("$schema", "$id", "definitions"):
                continue
            if k == "items" and isinstance(v, list):
                out["prefixItems"] = conv(v)
                continue
            if k == "properties":
                out[k] = {name: conv(sub) for name, sub in v.items()}
                continue
            out[k] = conv(v)
        return out

    return conv(schema)


# A job document (proto/job.schema.json). The service validates it against that schema
# and the engine's checks (frazil_service.jobdoc.analyse); OpenAPI shows the schema itself.
JobDocument = Annotated[dict[str, Any], WithJsonSchema(openapi_job_schema())]

# A job's state: the JobState enum of proto/v1/common.fbs, by its JSON names.
State = enum.Enum("State", {n: n for n in JOB_STATES}, type=str, module=__name__)

MAX_PRIORITY = 10





class SeriesFormat(str, enum.Enum):
    json = "json"
    csv = "csv"


# Tags of a job or a study (issue 29): at most MAX_TAGS, each 1-64 characters of this set.
TAG_PATTERN = r"^[A-Za-z0-9_.:-]{1,64}$"
MAX_TAGS = 32
Tag = Annotated[str, Field(min_length=1, max_length=64, pattern=TAG_PATTERN)]


class RecordPatch(BaseModel):
    """PATCH /v1/jobs/{id} and /v1/studies/{id}: what is given replaces what was (owner only)."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"tags": ["fe-sweep", "paper:fig1"], "note": "the frictional half of the sweep"}]})
    tags: Optional[list[Tag]] = Field(None, max_length=MAX_TAGS, description=f"At most {MAX_TAGS} tags, each 1-64 "
                                      "characters of A-Z a-z 0-9 _ . : - (duplicates are dropped).")
    note: Optional[Annotated[str, Field(max_length=10000)]] = Field(None, description="Free text, at most 10,000 "
                                                                                         "characters.")


class Sharing(BaseModel):
    """Who may read a job or a study besides its owner (issue 29): named users, or everyone on
    the server. Read-only: see, fetch, plot, follow, branch, rerun; never cancel, delete,
    patch or re-share."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"users": ["bob"], "everyone": False}]})
    users: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(default_factory=list, max_length=1000)
    everyone: bool = False


class ProvenanceSegment(BaseModel):
    """One attempt of a run (a resumed job has one per worker that ran part of it)."""
    model_config = ConfigDict(extra="allow")
    kind: Optional[str] = Field(None, description="start or resume")
    worker_id: Optional[str] = None
    host: Optional[str] = None
    simd: Optional[str] = Field(None, description="The instruction-set path of the force loop")
    threads: Optional[int] = None
    started: Optional[str] = None
    first_step: Optional[int] = None
    last_step: Optional[int] = None
    wall_seconds: Optional[float] = None


class Provenance(BaseModel):
    """How a finished job ran, from its result.h5 (the engine writes it)."""
    model_config = ConfigDict(extra="allow")
    engine_version: Optional[str] = None
    commit: Optional[str] = Field(None, description="The engine's git commit (from build_info)")
    build_info: Optional[str] = None
    wall_seconds: Optional[float] = None
    simd_path: Optional[str] = Field(None, description="The instruction-set path of the last segment")
    threads: Optional[int] = None
    host: Optional[str] = None
    worker_id: Optional[str] = None
    segments: list[ProvenanceSegment] = Field(default_factory=list)


class JobCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"job": {"restitution": {"model": "higa", "e_max": 0.89, "v_c": 0.5},
                              "material": {"friction": 0.0}, "insertion": {"grid": [20, 20, 20]},
                              "time": {"duration": 0.5}}, "priority": 0}]})
    job: JobDocument = Field(description="The job document (proto/job.schema.json, docs/job-reference.md).")
    priority: int = Field(0, ge=-MAX_PRIORITY, le=MAX_PRIORITY,
                          description="Orders this user's own queued jobs (higher first); users share workers fairly.")
    rerun: bool = Field(False, description="Run it even when a finished job you may see has the same content hash "
                                           "(without: that job is answered, 200, and nothing runs).")


class ContinueCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"until": 0.8}]})
    until: float = Field(gt=0, allow_inf_nan=False,
                         description="s. The continuation's end time, later than the parent's end (its time.duration).")
    name: Optional[Annotated[str, Field(max_length=200)]] = Field(
        None, description="The new job's name (default: the parent's, with the new end).")
    priority: int = Field(0, ge=-MAX_PRIORITY, le=MAX_PRIORITY)


class Lineage(BaseModel):
    """Where a job starts from, when it starts from another job."""
    kind: str = Field(description="continue (POST /v1/jobs/{id}/continue) or branch (insertion.from_job)")
    parent: str = Field(description="The parent job's id")
    parent_time: float = Field(description="s. The parent's time the job starts from")
    patch: Optional[dict[str, Any]] = Field(
        None, description="A branch's merge patch on the parent's filled document (the submitted document without "
                          "insertion); null for a continuation, whose document differs from the parent's only in "
                          "time.duration (and name)")


class JobPublic(BaseModel):
    id: str
    name: str
    owner: str
    study_id: Optional[str] = None
    label: Optional[str] = None
    state: State
    priority: int
    progress: float = Field(description="0..1")
    eta_s: Optional[float] = Field(None, description="Seconds left (engine estimate); null if unknown.")
    engine_id: Optional[str] = None
    attempt: int = Field(description="Current attempt (1 = first run); engine losses so far: lost.")
    lost: int
    message: str
    particles: int
    steps: int
    created_at: dt.datetime
    started_at: Optional[dt.datetime] = None
    finished_at: Optional[dt.datetime] = None
    summary: Optional[dict[str, Optional[float]]] = Field(
        None, description="The latest statistics row (kinetic_energy, mean_speed, packing_fraction, ...).")
    wall_seconds: Optional[float] = None
    lineage: Optional[Lineage] = Field(None, description="The parent this job starts from; null for a job that "
                                                         "starts from t = 0 of its own document.")
    tags: list[str] = Field(default_factory=list)
    note: str = ""
    fields: Optional[dict[str, Any]] = Field(None, description="In a list with where= or field=: the value of "
                                             "each such PATH in the job's filled document (null where it has none).")
    links: dict[str, str] = Field(default_factory=dict)


class RecordingState(BaseModel):
    href: str
    final: bool = Field(description="True once the recorder has closed the recording; false while the job "
                                    "runs (a download is then the part complete so far, itself a valid .rrd).")
    bytes: int = Field(description="Bytes a download returns now.")
    dropped: int = Field(0, description="Frames the live stream dropped while the recorder was behind (every "
                                        "segment); each is filled in from result.h5 before the recording is final.")
    filled: int = Field(0, description="Frames filled in from result.h5 before the recording was made final.")
    complete: Optional[bool] = Field(None, description="Once final: whether every snapshot of result.h5 has a "
                                                       "frame in the recording; null while not final, or when "
                                                       "there was no result (a failed or cancelled job).")


class JobDetail(JobPublic):
    job: dict[str, Any] = Field(description="The filled document the engine validated and runs: every default, "
                                            "the seed and schema_version (for a branch: the patch merged on the "
                                            "parent's filled document, then filled).")
    submitted: dict[str, Any] = Field(default_factory=dict, description="The document as submitted (for a branch: "
                                      "the merged one, as stored before the engine filled it).")
    content_hash: Optional[str] = Field(None, description="sha256 of the canonical filled document and the engine "
                                        "commit (docs/service.md, \"Same job, same result\"); null for jobs older "
                                        "than it.")
    provenance: Optional[Provenance] = Field(None, description="How it ran, from result.h5; null until there is one.")
    sharing: Optional[Sharing] = Field(None, description="Who else may read it: shown to its owner only.")
    calibration: Optional[CalibrationOut] = Field(None, description="A calibration study's trials, best "
                                                  "parameters and calibrated run; null for other studies.")
    recording: Optional[RecordingState] = Field(None, description="The Rerun recording, once there is one.")


class Page(BaseModel):
    total: int
    limit: int
    offset: int


class JobPage(Page):
    items: list[JobPublic]


class Axis(BaseModel):
    model_config = ConfigDict(extra="forbid")
    field: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$",
                                description="Dotted path in the job document, e.g. material.friction or restitution.")]
    values: list[Any] = Field(min_length=1, max_length=1000)
    labels: Optional[list[Annotated[str, Field(max_length=100)]]] = Field(None, description="Legend text per value.")


class StudyCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"preset": "paper", "size": "reduced"},
                     {"name": "friction sweep", "base": {"insertion": {"grid": [10, 10, 10]}},
                      "axes": [{"field": "material.friction", "values": [0, 0.1, 0.3]}]}]})
    name: Optional[Annotated[str, Field(max_length=200)]] = None
    preset: Optional[str] = Field(None, description="A named study (GET /v1/studies/presets); excludes base and axes.")
    calibrate: Optional[CalibrationSpec] = Field(None, description="A calibration study (docs/calibration.md): "
                                                 "trials of the base job with these parameters, chosen by an "
                                                 "optimiser to match these targets; excludes preset and axes.")
    size: Optional[str] = Field(None, description="Preset size: paper, reduced or tiny.")
    base: Optional[JobDocument] = Field(None, description="The job every member starts from (default {}).")
    axes: list[Axis] = Field(default_factory=list, max_length=8)
    priority: int = Field(0, ge=-MAX_PRIORITY, le=MAX_PRIORITY)
    rerun: bool = Field(False, description="Run every member, even one whose content hash equals a finished job's "
                                           "you may read (without: that member is made finished at once from "
                                           "that job's files, and does not run).")


class NewStudyMember(BaseModel):
    model_config = ConfigDict(extra="forbid")
    label: Annotated[str, Field(min_length=1, max_length=200, description="The member's case, as in legends")]
    job: JobDocument = Field(description="The member's job document; may be a branch (insertion.from_job).")


class StudyMembersAdd(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"members": [{"label": "friction 0.1, from 0.5 s",
                      "job": {"insertion": {"kind": "hdf5", "from_job": "job-3f9a2c01bb7e"},
                              "material": {"friction": 0.1}, "time": {"duration": 0.2}}}]}]})
    members: list[NewStudyMember] = Field(min_length=1, max_length=1000)
    priority: int = Field(0, ge=-MAX_PRIORITY, le=MAX_PRIORITY)
    rerun: bool = Field(False, description="As StudyCreate.rerun.")


class StudyMember(BaseModel):
    id: str
    label: Optional[str]
    state: State
    progress: float
    eta_s: Optional[float] = Field(None, description="Seconds left (engine estimate); null if unknown.")
    engine_id: Optional[str] = None


class StudyPublic(BaseModel):
    id: str
    name: str
    owner: str
    preset: Optional[str] = None
    size: Optional[str] = None
    state: str = Field(description="queued, running, finished, failed, cancelled, finished_partly or empty")
    progress: float
    counts: dict[str, int]
    jobs: int
    created_at: dt.datetime
    tags: list[str] = Field(default_factory=list)
    note: str = ""
    links: dict[str, str] = Field(default_factory=dict)


class StudyDetail(StudyPublic):
    spec: dict[str, Any]
    members: list[StudyMember]
    sharing: Optional[Sharing] = Field(None, description="Who else may read it: shown to its owner only.")
    calibration: Optional[CalibrationOut] = Field(None, description="A calibration study's trials, best "
                                                  "parameters and calibrated run; null for other studies.")


class StudyPage(Page):
    items: list[StudyPublic]


class Preset(BaseModel):
    name: str
    description: str
    sizes: list[str]
    default_size: str
    jobs: int


class SummaryRow(BaseModel):
    # One more column per swept axis, named by its PATH (StudySummary.axes), numbers as
    # numbers (issue 29): hence extra fields.
    model_config = ConfigDict(extra="allow")
    job_id: str
    label: Optional[str]
    state: State
    particles: int
    steps: int
    time: Optional[float] = None
    kinetic_energy: Optional[float] = None
    mean_speed: Optional[float] = None
    packing_fraction: Optional[float] = None
    packing_fraction_p99: Optional[float] = None
    coordination_number: Optional[float] = None
    wall_seconds: Optional[float] = None


class StudySummary(BaseModel):
    study_id: str
    name: str
    axes: list[str] = Field(default_factory=list, description="The columns of the swept axes, each a PATH of the "
                            "filled document (an axis that sets a sub-document, such as restitution, gives one "
                            "column per field its values set: restitution.model, restitution.e, ...).")
    rows: list[SummaryRow]


class SeriesOut(BaseModel):
    job_id: str
    source: str = Field(description="result: result.h5 /series (a finished run); stream: the run so far, as "
                                     "the engine's statistics stream carried it (every diagnostics row, not "
                                     "decimated; rows sent while the service was down are missing until result.h5)")
    rows: int
    series: dict[str, list[Optional[float]]]


class ImpactKindCounts(BaseModel):
    speed: list[list[int]] = Field(description="[W][52]: under 1e-4 m/s, the 50 log bins, 10 m/s and over")
    restitution: list[list[int]] = Field(description="[W][20]: the restitution bins")
    total: list[int] = Field(description="[W]: new contacts in each window")


class ImpactsOut(BaseModel):
    """A job's impact statistics per contact at first touch (proto/impacts.json)."""
    job_id: str
    source: str = Field(description="result: result.h5 /impacts (a finished run); stream: the run so far, the "
                                     "impact statistics of the statistics stream (rows sent while the service "
                                     "was down are missing until result.h5)")
    definition: str = Field("proto/impacts.json", description="where the bins and the window rule are defined")
    window: str
    speed_unit: str
    speed_edges: list[float] = Field(description="51 edges, m/s (log-spaced, 10 per decade, 1e-4 to 10)")
    speed_labels: list[str] = Field(description="52 column labels, underflow and overflow included")
    restitution_edges: list[float] = Field(description="21 edges over [0, 1]")
    restitution_labels: list[str]
    windows: int
    time: list[float] = Field(description="[W] s: the end of each window (the /series times)")
    pair: ImpactKindCounts = Field(description="particle-particle contacts")
    wall: ImpactKindCounts = Field(description="particle-wall contacts (ground and side walls)")


class PackingOut(BaseModel):
    id: str
    name: str
    particles: int
    datasets: list[str] = Field(description="positions, and radii and velocities where the upload had them")
    bytes: int
    created_at: dt.datetime


class EngineOut(BaseModel):
    engine_id: str
    alive_since: dt.datetime
    host: str
    version: str
    commit: str = Field("", description="The git commit the engine was built from (its announcement); empty "
                        "for engines built before they said it.")
    threads: int
    job_id: Optional[str] = Field(None, description="The job it runs now; null when idle, and always null "
                                  "for a user who is not an admin.")
    last_request: Optional[dt.datetime] = None
    jobs_run: int


class Me(BaseModel):
    name: str
    is_admin: bool
    auth: str = Field(description="open (no token needed) or token")
    queued_or_running: int
    particle_steps_active: float
    quota_jobs: Optional[int]
    quota_particle_steps: Optional[float]


class Health(BaseModel):
    status: str
    database: str
    zenoh: str
    engines: int
    version: str
