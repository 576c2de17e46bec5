"""A finished job as a starting point (issue 26; docs/service.md, "Continue and branch"):
branches (`insertion.from_job`, optionally `insertion.at`) and continuations
(`POST /v1/jobs/{id}/continue`).

A **branch** document is an RFC 7396 merge patch on the parent's filled document (every
default filled in, as the engine's validator returned it when the parent was submitted),
except `insertion`, which the branch's own replaces whole (kind hdf5, from_job, at). The
merged document is what is validated, stored and run, so a branch keeps the parent's
material, contact model, restitution, domain and output unless the patch changes them.
Two rules beyond RFC 7396: an object whose `model` the patch changes (restitution,
contact.damping, ...) is replaced whole, as the old model's parameters mean nothing to
the new one; and the walls keep only what the parent set for them itself, so that walls
that took the particles' material and restitution still do after the patch
(branch_base).

The branch's input.h5 is the parent's final checkpoint.h5 (hard linked: the engine carries
the contacts' history where the contact model is unchanged), or, with `at` earlier than
the parent's end, that snapshot of the parent's result.h5 as a particle file (positions,
radii, velocities, angular velocities; contacts start fresh). A parent that finished
without a final checkpoint (before the engine kept one) is branched from its final
snapshot.

A **continuation** is a new job whose document is the parent's with `time.duration`
raised; the parent's final checkpoint becomes its own checkpoint.h5, which the worker
continues from, so the result is bitwise that of one run to the new end.

Nothing here writes to the parent's folder or record: a refusal leaves the parent as it
was, and a link shares the parent's bytes (the engine replaces a job's files by rename).
"""
from __future__ import annotations

import copy
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Any, Optional

from frazil_proto import file_transfer as ft

from . import packings, untrusted_files
from .jobdoc import JobDocumentError, with_defaults

DISCRIMINATOR = "model"  # an object whose model changes is replaced whole, not merged


@dataclass
class Staged:
    """A submitted document made ready for the validator: the document to validate, store
    and run (the merged one for a branch), its staged input file, and its lineage."""
    document: Any
    input_file: Optional[pathlib.Path] = None
    lineage: Optional[dict] = None


def merge_patch(target: Any, patch: Any) -> Any:
    """RFC 7396 (JSON Merge Patch): objects merge key by key, null removes a key, anything
    else replaces; plus the model rule above. Neither argument is modified."""
    if not isinstance(patch, dict):
        return copy.deepcopy(patch)
    if not isinstance(target, dict) or (
            DISCRIMINATOR in patch and DISCRIMINATOR in target and patch[DISCRIMINATOR] != target[DISCRIMINATOR]):
        target = {}
    out = copy.deepcopy(target)
    for key, value in patch.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = merge_patch(out.get(key), value)
    return out


# ----------------------------------------------------------------------------- the parent's files

def final_checkpoint(job_dir: pathlib.Path) -> Optional[pathlib.Path]:
    """The job's checkpoint.h5 if it is the final one of a finished run (attribute
    finished), else None."""
    import h5py
    path = job_dir / ft.CHECKPOINT_FILE
    if not path.is_file():
        return None
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") not in ("frazil-checkpoint", b"frazil-checkpoint"):
                return None
            return path if bool(f.attrs.get("finished", False)) else None
    except (OSError, ValueError):
        return None


def snapshot_times(result: pathlib.Path) -> list[tuple[int, float]]:
    """(step, time) of every snapshot in a result.h5, in time order; the file is opened as
    untrusted (a worker wrote it: hard links only, issue 27, finding 2)."""
    with untrusted_files.open_file(result) as f:
        snaps = untrusted_files.member(f, "snapshots")
        if snaps is None:
            raise KeyError("no /snapshots")
        out = []
        for k in snaps.keys():
            t = untrusted_files.read_scalar_attr(untrusted_files.member(snaps, k, f"snapshots/{k}"), "time")
            if t is None:
                raise ValueError(f"snapshot {k} has no time")
            out.append((int(k), t))
    return sorted(out, key=lambda st: st[0])


def _result_attr_job(result: pathlib.Path) -> Optional[dict]:
    import h5py
    try:
        with h5py.File(result, "r") as f:
            raw = f.attrs.get("job")
    except OSError:
        return None
    if isinstance(raw, bytes):
        raw = raw.decode()
    try:
        doc = json.loads(raw) if isinstance(raw, str) else None
    except ValueError:
        return None
    return doc if isinstance(doc, dict) else None


def filled_document(settings, job) -> dict:
    """The parent's document with every default filled in: as stored at its submission, or
    (jobs older than migration 0003) the engine's own, from its result.h5, or failing that
    the schema's defaults."""
    if isinstance(job.filled_document, dict):
        return copy.deepcopy(job.filled_document)
    doc = _result_attr_job(settings.job_dir(job.id) / "result.h5")
    if doc is not None:
        return doc
    return with_defaults(job.document, str(settings.job_schema))


def _time_step(filled: dict) -> float:
    dt = (filled.get("time") or {}).get("dt")
    return float(dt) if isinstance(dt, (int, float)) and dt > 0 else 5e-6


def _fmt(t: float) -> str:
    return f"{t:.6g}"


def _nearest(times: list[float], at: float, k: int = 3) -> str:
    near = sorted(sorted(times, key=lambda t: (abs(t - at), t))[:k])
    return ", ".join(_fmt(t) for t in near)


def finished_parent(session, user, job_id: Any, field: str):
    """The finished job `job_id` that this user may read (their own, one shared with them:
    issue 29, a share may be branched; any job for an admin), or JobDocumentError naming
    `field`: any other job is one this user does not have."""
    from . import queue as q
    from . import sharing
    from .models import Job
    job = session.get(Job, job_id) if isinstance(job_id, str) else None
    if sharing.job_access(session, job, user) == sharing.Access.NONE:
        raise JobDocumentError(field, f"you have no job '{job_id}'")
    if job.state != q.FINISHED:
        raise JobDocumentError(field, f"job '{job_id}' has not finished (state {job.state}); "
                                      f"a job starts from a finished one only")
    return job


# ----------------------------------------------------------------------------- branch

def branch_base(filled: dict, stored: Any) -> dict:
    """What a branch's patch is merged on: the parent's filled document without its
    insertion (the branch's own replaces it), and with only the wall fields the parent set
    itself (its stored document's `wall`). The filled document spells out the wall's
    material and restitution, most of them copies of the particles' (the wall takes the
    particles' values by default); kept, they would pin the walls to the parent's values
    when a patch changes the particles' friction or restitution. A branch's own stored
    document keeps the same rule, so the wall's explicit fields carry down a lineage."""
    base = {k: copy.deepcopy(v) for k, v in filled.items() if k not in ("insertion", "wall")}
    wall = stored.get("wall") if isinstance(stored, dict) else None
    if isinstance(wall, dict) and wall:
        base["wall"] = copy.deepcopy(wall)
    return base


def stage_branch(settings, session, user, doc: dict) -> Staged:
    """A branch document (insertion.from_job set): merged on its parent's filled document,
    its input staged from the parent's final checkpoint or from the snapshot at `at`."""
    ins = doc["insertion"]
    jid = ins.get("from_job")
    parent = finished_parent(session, user, jid, "insertion.from_job")
    jdir = settings.job_dir(parent.id)
    result = jdir / "result.h5"
    try:
        snaps = snapshot_times(result)
    except (OSError, KeyError, ValueError) as e:
        raise JobDocumentError("insertion.from_job", f"the result of job '{jid}' is not readable: {e}") from None
    if not snaps:
        raise JobDocumentError("insertion.from_job", f"job '{jid}' has no snapshot to start from")
    filled = filled_document(settings, parent)
    dt = _time_step(filled)
    end_step, end_time = snaps[-1]
    at = ins.get("at")
    step: Optional[int] = None  # None: the final state
    parent_time = end_time
    if at is not None:
        if not isinstance(at, (int, float)) or isinstance(at, bool) or not math.isfinite(at) or at < 0:
            raise JobDocumentError("insertion.at", "must be a time >= 0 in seconds")
        match = [(s, t) for s, t in snaps if abs(t - at) <= dt / 2]
        if not match:
            raise JobDocumentError(
                "insertion.at", f"job '{jid}' has no snapshot at {_fmt(at)} s (matched within dt/2 = {_fmt(dt / 2)} s); "
                                f"the nearest are at {_nearest([t for _, t in snaps], at)} s "
                                f"({len(snaps)} snapshots from {_fmt(snaps[0][1])} to {_fmt(end_time)} s)")
        s_at, parent_time = match[0]
        if s_at != end_step:
            step = s_at
    source: Optional[pathlib.Path] = final_checkpoint(jdir) if step is None else None
    if source is None:
        # A snapshot as a particle file: the one asked for, or the final state of a parent
        # that finished without a final checkpoint.
        try:
            source = packings.from_job_file(settings, parent.owner_id, parent.id, result,
                                            step if step is not None else end_step)
        except (packings.PackingError, OSError, KeyError, ValueError) as e:
            raise JobDocumentError("insertion.from_job",
                                   f"the state of job '{jid}' at {_fmt(parent_time)} s is not usable: {e}") from None
    patch = {k: v for k, v in doc.items() if k != "insertion"}
    merged = merge_patch(branch_base(filled, parent.document), patch)
    merged["insertion"] = {"kind": "hdf5", **copy.deepcopy(ins)}
    lineage = {"kind": "branch", "parent": parent.id, "parent_time": parent_time, "patch": patch}
    return Staged(document=merged, input_file=source, lineage=lineage)


def stage_submission(settings, session, user, doc: Any) -> Staged:
    """What a submitted document starts from: a branch (from_job), a packing of this user's
    (packing), or nothing to stage."""
    ins = doc.get("insertion") if isinstance(doc, dict) else None
    if isinstance(ins, dict) and ins.get("kind", "hdf5") == "hdf5" and "from_job" in ins:
        return stage_branch(settings, session, user, doc)
    if isinstance(ins, dict) and "at" in ins:
        raise JobDocumentError("insertion.at", "applies to insertion.from_job only (a snapshot time of that job)")
    return Staged(document=doc, input_file=packings.stage_input(settings, session, user, doc))


# ----------------------------------------------------------------------------- continuation

@dataclass
class Continuation:
    document: dict
    checkpoint: pathlib.Path       # the parent's final checkpoint, the new job's checkpoint.h5
    validation_input: Optional[pathlib.Path]  # what the validator reads for an hdf5 insertion
    lineage: dict


class ContinuationError(ValueError):
    """A continuation refused: `field` is the request's field at fault (job or until)."""

    def __init__(self, field: str, msg: str):
        super().__init__(msg)
        self.field, self.msg = field, msg


def plan_continuation(settings, parent, until: float, name: Optional[str]) -> Continuation:
    """The continuation of a finished job to `until` seconds, or ContinuationError."""
    from . import queue as q
    if parent.state != q.FINISHED:
        raise ContinuationError("job", f"job '{parent.id}' has not finished (state {parent.state}); "
                                       "only a finished job can be continued")
    jdir = settings.job_dir(parent.id)
    checkpoint = final_checkpoint(jdir)
    if checkpoint is None:
        raise ContinuationError("job", f"job '{parent.id}' has no final checkpoint (it finished before the engine "
                                       "kept one); branch from its final state instead: POST /v1/jobs with "
                                       "insertion.from_job")
    try:
        end = snapshot_times(jdir / "result.h5")[-1][1]
    except (OSError, KeyError, ValueError, IndexError):
        end = float((filled_document(settings, parent).get("time") or {}).get("duration", 0.0))
    dt = _time_step(filled_document(settings, parent))
    if not math.isfinite(until) or until < end + dt / 2:
        raise ContinuationError("until", f"must be later than the end of job '{parent.id}', {_fmt(end)} s "
                                         f"(got {_fmt(until)} s)")
    doc = copy.deepcopy(parent.document)
    if not isinstance(doc.get("time"), dict):
        doc["time"] = {}
    doc["time"]["duration"] = until
    if name is not None:
        doc["name"] = name
    source = jdir / packings.JOB_INPUT_FILE
    return Continuation(document=doc, checkpoint=checkpoint,
                        validation_input=source if source.is_file() else None,
                        lineage={"kind": "continue", "parent": parent.id, "parent_time": end, "patch": None})
