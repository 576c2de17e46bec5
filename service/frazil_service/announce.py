"""The queryable `frazil/v1/announce/jobs/{id}`: the service vouches for the jobs it knows.

Recorders and viewers ask it before they open a recording for a job id seen on the fabric,
and take the particle count from its reply (frazil_proto.announce), so that messages for
ids the service never issued open nothing, and a frame's particle ids are bounded by what
the service accepted. The reply also names the job's current assignment (engine id and
token; issue 27, finding 6): a recorder logs only messages that carry that token, which an
engine certificate never sees (only the recorder role may ask here, docs/security.md). A
query on a wildcard (`announce/jobs/*`) gets one reply per running job it matches: the
recorder's list of the jobs it may record. Runs on a Zenoh thread: one indexed read.
"""
from __future__ import annotations

import logging

import zenoh
from sqlalchemy import select

from frazil_proto import announce, keys

from . import queue as q
from .db import Database
from .models import Job

log = logging.getLogger("frazil.announce")

# A wildcard query lists running jobs only; at most this many (one reply each).
MAX_LISTED = 4096


def _announcement(job: Job) -> announce.Announcement:
    return announce.Announcement(job.id, int(job.particles), job.state, job.engine_id or "",
                                 job.assignment_token or "")


def declare_announcer(session, db: Database):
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

    return session.declare_queryable(keys.ANNOUNCE_WILDCARD, on_query)
