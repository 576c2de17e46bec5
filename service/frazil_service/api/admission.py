"""What a submission (a job, or a study's members) must pass before its jobs are stored:
valid job documents with their input files staged (422 naming the field, 503 when the
validator cannot run), and the user's quotas (429): jobs, charged particle-steps with the
cell grid's share, expected output bytes (issue 27, findings 12 and 13)."""
from __future__ import annotations

from typing import Optional

from fastapi import HTTPException
from fastapi.exceptions import RequestValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from .. import crud, untrusted_files
from ..auth import Principal
from ..content_hash import content_hash, engine_commit
from ..context import Context
from ..errors import FieldError
from ..models import Job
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
    hash_all(ctx, facts)
    return facts


def hash_all(ctx: Context, facts: list[JobFacts]) -> None:
    """Each job's content hash (issue 29): its filled document and the validator's commit."""
    commit = engine_commit(ctx.settings.engine_command())
    for f in facts:
        f.content_hash = content_hash(f.full, commit)


def analyse_or_422(ctx: Context, user: Principal, doc, loc_prefix: tuple) -> JobFacts:
    return analyse_all_or_422(ctx, user, [doc], [loc_prefix])[0]


def analyse_as_is(ctx: Context, doc, input_file=None) -> JobFacts:
    """A document the service made itself (a continuation's: its parent's, already merged
    and staged), validated as it is, with input_file (the service's own) for an hdf5
    insertion; nothing is staged or merged again. JobDocumentError, or a 503."""
    settings = ctx.settings
    try:
        facts = analyse_many([(doc, input_file)], str(settings.job_schema), settings.engine_command(),
                             settings.worker_memory_bytes)
    except ValidatorUnavailable as e:
        raise HTTPException(503, f"cannot check jobs now: {e}") from None
    hash_all(ctx, facts)
    return facts[0]


# ----------------------------------------------------------------------------- what a job costs

# What a job's files take (issue 27, finding 12), measured 2026-12-24 on result.h5 files
# with a snapshot every step (48 and 1,200 particles): a snapshot is 80 B per particle
# (positions, velocities, angular velocities, radii: ten doubles) and about 2.5 KB of HDF5
# and XDMF beside it; it exists twice while result.h5 is assembled from the snapshot files
# (and while a worker without DATA offers them). A diagnostics row is about 1.45 KB (the
# series and the impact counts) in result.h5 and again in checkpoint.h5, and 1.5 KB of
# JSON in the service's stream record. A checkpoint holds each particle's state and
# contacts (215 B a particle measured in flight; 1 KB allowed for a bed's contacts), twice
# while the next one is renamed into place.
# A snapshot's 80 B per particle is untrusted_files.SNAPSHOT_BYTES_PER_PARTICLE, which
# bounds what a worker may offer; the counts of rows and snapshots are its OutputBounds'.
SNAPSHOT_OVERHEAD_BYTES = 4096.0
ROW_BYTES = 5120.0
CHECKPOINT_BYTES_PER_PARTICLE = 1024.0
JOB_FIXED_BYTES = 65536.0


def output_terms(facts: JobFacts) -> dict[str, float]:
    """The expected bytes of a job's files by the field that sets them, from the rows and
    snapshots it writes (untrusted_files.OutputBounds: one count for the quota and for the
    bound on a worker's offers)."""
    n = float(facts.particles)
    written = untrusted_files.OutputBounds.of_job(facts.particles, facts.steps, facts.full)
    return {
        "output.snapshot_interval": 2 * written.snapshots
        * (untrusted_files.SNAPSHOT_BYTES_PER_PARTICLE * n + SNAPSHOT_OVERHEAD_BYTES),
        "output.diagnostics_every": written.rows * ROW_BYTES,
        "insertion": 2 * CHECKPOINT_BYTES_PER_PARTICLE * n + JOB_FIXED_BYTES,
    }


def cost_terms(facts: JobFacts, settings: Settings) -> dict[str, float]:
    """The charged particle-steps by the field that sets them: the particles', and the
    cell grid's (the domain's area and the particles' height over the cell size), each
    over every step (issue 27, finding 13)."""
    steps = float(facts.steps)
    return {"insertion": steps * float(facts.particles),
            "domain.size_x": steps * settings.cell_step_weight * float(facts.cells)}


def charge(facts: list[JobFacts], settings: Settings) -> None:
    """Sets each job's charged cost and expected output bytes (what its record keeps)."""
    for f in facts:
        f.charged_cost = sum(cost_terms(f, settings).values())
        f.output_bytes = sum(output_terms(f).values())


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB"


def _over_quota(status: int, field: str, detail: str) -> FieldError:
    return FieldError(status, f"{field}: {detail}", field=field, loc=["body", *field.split(".")], kind="quota")


def check_quota(s: Session, user: Principal, settings: Settings, facts: list[JobFacts],
                jobs: Optional[int] = None) -> None:
    """Charges the new jobs (charge), then, unless the user is an admin: 429 if they would
    take the user past max_queued_jobs, max_particle_steps (the charged cost of queued and
    running jobs) or max_output_bytes (the expected bytes of every job of theirs that still
    has files). Each names the field that makes the job dear and the figures (a job that
    alone exceeds a quota says so). Inside the write transaction that adds the jobs. `jobs`:
    how many of them count as queued at once (default all; a calibration's `parallel`)."""
    charge(facts, settings)
    if user.is_admin:
        return
    for f in facts:
        cost, out = cost_terms(f, settings), output_terms(f)
        if sum(cost.values()) > settings.max_particle_steps:
            field = max(cost, key=cost.get)
            raise _over_quota(429, field, f"this job costs {sum(cost.values()):.3g} particle-steps "
                              f"({f.steps} steps x ({f.particles} particles + {settings.cell_step_weight:g} x "
                              f"{f.cells:.3g} cells of the neighbour-search grid)), more than max_particle_steps = "
                              f"{settings.max_particle_steps:.3g}; use fewer steps, or a smaller domain")
        if sum(out.values()) > settings.max_output_bytes:
            field = max(out, key=out.get)
            raise _over_quota(429, field, f"this job would write about {_gb(sum(out.values()))} (snapshots "
                              f"{_gb(out['output.snapshot_interval'])}, series {_gb(out['output.diagnostics_every'])}, "
                              f"checkpoints {_gb(out['insertion'])}), more than max_output_bytes = "
                              f"{_gb(settings.max_output_bytes)}; write snapshots or diagnostics less often")
    n, cost = crud.active_load(s, user.id)
    add = sum(f.charged_cost for f in facts)
    new_jobs = len(facts) if jobs is None else jobs
    if n + new_jobs > settings.max_queued_jobs:
        raise HTTPException(429, f"quota: {n} queued or running jobs + {new_jobs} new exceed "
                            f"max_queued_jobs = {settings.max_queued_jobs}")
    if cost + add > settings.max_particle_steps:
        raise _over_quota(429, "insertion", f"quota: the charged particle-steps of your queued and running jobs "
                          f"({cost:.3g}) + this request ({add:.3g}) exceed max_particle_steps = "
                          f"{settings.max_particle_steps:.3g}; wait for them to end, or cancel some")
    used = float(s.execute(select(func.coalesce(func.sum(Job.output_bytes), 0.0))
                           .where(Job.owner_id == user.id)).scalar_one())
    new = sum(f.output_bytes for f in facts)
    if used + new > settings.max_output_bytes:
        raise _over_quota(429, "output.snapshot_interval", f"quota: the expected output of your jobs ({_gb(used)}) "
                          f"+ this request ({_gb(new)}) exceed max_output_bytes = {_gb(settings.max_output_bytes)}; "
                          "delete jobs you no longer need (DELETE /v1/jobs/{id})")
