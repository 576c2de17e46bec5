"""The queryable `frazil/v1/announce/jobs/{id}`: the service vouches for the jobs it knows.

Recorders and viewers ask it before they open a recording for a job id seen on the fabric,
and take the particle count from its reply (frazil_proto.announce), so that messages for
ids the service never issued open nothing, and a frame's particle ids are bounded by what
the service accepted. The reply also names the job's current assignment (engine id and
token; issue 27, finding 6): a recorder logs only messages that carry that token, which an
engine certificate never sees (only the recorder role may ask here, docs/security.md). A
query on a wildcard (`announce/jobs/*`) gets one reply per running job it matches: the
recorder's list of the jobs it may record. Runs on a Zenoh thread: one indexed read.

Two more queryables below it carry what a recorder off the server needs (issue 28), so
that a recorder reads nothing of the server's DATA:

- `frazil/v1/announce/jobs/{id}/document`: `{"job_id", "document", "restitution"}`, the
  job's filled document (every default in: the cameras and the domain need them) and the
  engine's restitution profiles and labels (restitution.py), which the COR profile draws.
- `frazil/v1/announce/jobs/{id}/snapshots`: `{"job_id", "state", "ready", "steps",
  "times"}`, the snapshots of the job's result.h5 (ready: the job is finished and its
  result is here; a worker's files may still be in transfer after its Finished status);
  with `?step=N`, that snapshot as a v1 Frame (frazil_proto.codec), which the recorder
  logs where the live stream dropped it before it makes the recording final.

Each query costs one job: a wildcard gets an error reply, a snapshot query reads one
snapshot (at most the job's particle count, as the service accepted it), the listing at
most MAX_LISTED_SNAPSHOTS, and at most MAX_SNAPSHOT_READS snapshots are read at once (a
query beyond that gets an error reply saying to ask again). result.h5 is a worker's file
and is read as untrusted (issue 27, finding 2).
"""
from __future__ import annotations

import json
import logging
import threading

import numpy as np
import zenoh
from sqlalchemy import select

from frazil_proto import announce, codec, keys

from . import queue as q
from . import restitution, untrusted_files
from .branch import filled_document, snapshot_times
from .packings import snapshot_state
from .db import Database
from .models import Job

log = logging.getLogger("frazil.announce")

# A wildcard query lists running jobs only; at most this many (one reply each).
MAX_LISTED = 4096
# Issue 28: what one query of `document` or `snapshots` may cost.
MAX_LISTED_SNAPSHOTS = 100_000           # a listing's steps (admission bounds a job's snapshots far below)
MAX_SNAPSHOT_READS = 2                   # snapshots read at once, over every query


def _announcement(job: Job) -> announce.Announcement:
    return announce.Announcement(job.id, int(job.particles), job.state, job.engine_id or "",
                                 job.assignment_token or "")


def declare_announcer(session, db: Database, settings=None) -> list:
    """The announce queryable and (with settings: where the jobs' folders are) its
    `document` and `snapshots` queryables; returns the declarations."""
    def on_query(query) -> None:
        asked = str(query.key_expr)
        try:
            job_id = keys.parse_announce_key(asked)
        except ValueError:
            job_id = None
        try:
            if job_id is not None:
                with db.read() as s:
                    job = s.get(Job, job_id)
                    found = [] if job is None else [_announcement(job)]
            else:
                wanted = zenoh.KeyExpr(asked)
                with db.read() as s:
                    rows = s.execute(select(Job).where(Job.state == q.RUNNING).limit(MAX_LISTED)).scalars().all()
                    found = [_announcement(j) for j in rows if wanted.intersects(zenoh.KeyExpr(keys.announce(j.id)))]
        except Exception:  # noqa: BLE001  (never let it reach Zenoh's thread)
            log.exception("announce query for %s", asked)
            query.reply_err(b"service error")
            return
        if job_id is not None and not found:
            query.reply_err(f"no job {job_id}".encode())
            return
        for a in found:
            query.reply(keys.announce(a.job_id), announce.encode(a))

    decls = [session.declare_queryable(keys.ANNOUNCE_WILDCARD, on_query)]
    if settings is not None:
        decls += _declare_job_files(session, db, settings)
    return decls


def _asked_job(query, topic: str):
    """The job id a document or snapshots query names; None (after an error reply) when it
    names none, or a wildcard: one query, one job."""
    try:
        job_id, asked = keys.parse_announce_sub_key(str(query.key_expr))
    except ValueError:
        asked, job_id = None, None
    if asked != topic:
        query.reply_err(f"ask {topic} of one job: {keys.ANNOUNCE_JOBS}/{{id}}/{topic}".encode())
        return None
    return job_id


def _frame(job_id: str, step: int, time_s: float, snap: dict, particles: int) -> bytes:
    """One snapshot as the v1 Frame an engine would have published at that step."""
    pos = np.asarray(snap.get("positions"))
    n = pos.shape[0] if pos.ndim == 2 else -1
    if n < 0 or pos.shape != (n, 3) or np.asarray(snap.get("velocities")).shape != (n, 3):
        raise ValueError(f"snapshot {step}: positions and velocities are not n x 3")
    if n > particles:
        raise ValueError(f"snapshot {step}: {n} particles, the job has {particles}")
    radii = snap.get("radii")
    if radii is not None and np.asarray(radii).shape != (n,):
        raise ValueError(f"snapshot {step}: radii are not n values")
    ang = snap.get("angular_velocities")
    if ang is not None and np.asarray(ang).shape != (n, 3):
        ang = None
    return codec.encode_frame(job_id, step, time_s, np.arange(n, dtype=np.uint32), pos, snap["velocities"],
                              radii=radii, angular_velocities=ang)


def _declare_job_files(session, db: Database, settings) -> list:
    reads = threading.BoundedSemaphore(MAX_SNAPSHOT_READS)

    def job_row(job_id: str):
        with db.read() as s:
            return s.get(Job, job_id)

    def on_document(query) -> None:
        job_id = _asked_job(query, "document")
        if job_id is None:
            return
        try:
            job = job_row(job_id)
            if job is None:
                query.reply_err(f"no job {job_id}".encode())
                return
            # The engine's restitution profiles and labels ride along: the recorder has no
            # engine, and draws e(v0) as the engine sampled it (issue 30).
            payload = json.dumps({"job_id": job_id, "document": filled_document(settings, job),
                                  "restitution": restitution.of_job(settings, job)}).encode()
        except Exception:  # noqa: BLE001  (never let it reach Zenoh's thread)
            log.exception("document query for %s", job_id)
            query.reply_err(b"service error")
            return
        query.reply(keys.announce_document(job_id), payload)

    def on_snapshots(query) -> None:
        job_id = _asked_job(query, "snapshots")
        if job_id is None:
            return
        step = query.parameters.get("step")
        try:
            job = job_row(job_id)
            if job is None:
                query.reply_err(f"no job {job_id}".encode())
                return
            result = settings.job_dir(job_id) / "result.h5"
            if step is None:
                ready = job.state == q.FINISHED and result.is_file()
                listed = snapshot_times(result) if ready else []
                if len(listed) > MAX_LISTED_SNAPSHOTS:
                    query.reply_err(f"{len(listed)} snapshots: more than {MAX_LISTED_SNAPSHOTS}".encode())
                    return
                payload = json.dumps({"job_id": job_id, "state": job.state, "ready": ready,
                                      "steps": [st for st, _ in listed], "times": [t for _, t in listed]})
                query.reply(keys.announce_snapshots(job_id), payload.encode())
                return
            try:
                step = int(step)
            except ValueError:
                query.reply_err(f"step {step!r} is not an integer".encode())
                return
            if not result.is_file():
                query.reply_err(f"job {job_id} has no result here".encode())
                return
            if not reads.acquire(blocking=False):
                query.reply_err(b"busy: ask again")
                return
            try:
                times = dict(snapshot_times(result))
                if step not in times:
                    query.reply_err(f"job {job_id} has no snapshot at step {step}".encode())
                    return
                payload = _frame(job_id, step, times[step], snapshot_state(result, step), int(job.particles))
            finally:
                reads.release()
        except (KeyError, ValueError, OSError, untrusted_files.UntrustedFileError) as exc:
            query.reply_err(f"job {job_id}: cannot read its snapshots: {exc}".encode())
            return
        except Exception:  # noqa: BLE001  (never let it reach Zenoh's thread)
            log.exception("snapshots query for %s", job_id)
            query.reply_err(b"service error")
            return
        query.reply(keys.announce_snapshots(job_id), payload)

    return [session.declare_queryable(f"{keys.ANNOUNCE_JOBS}/*/document", on_document),
            session.declare_queryable(f"{keys.ANNOUNCE_JOBS}/*/snapshots", on_snapshots)]
