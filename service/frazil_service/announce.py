"""The queryable `frazil/v1/announce/jobs/{id}`: the service vouches for the jobs it knows.

Recorders and viewers ask it before they open a recording for a job id seen on the fabric,
and take the particle count from its reply (frazil_proto.announce), so that messages for
ids the service never issued open nothing, and a frame's particle ids are bounded by what
the service accepted. Runs on a Zenoh thread: one indexed read.
"""
from __future__ import annotations

import logging

from frazil_proto import announce, keys

from .db import Database
from .models import Job

log = logging.getLogger("frazil.announce")


def declare_announcer(session, db: Database):
    def on_query(query) -> None:
        try:
            job_id = keys.parse_announce_key(str(query.key_expr))
        except ValueError:
            query.reply_err(f"ask for one job: {keys.ANNOUNCE_JOBS}/{{job id}}".encode())
            return
        try:
            with db.read() as s:
                job = s.get(Job, job_id)
                found = None if job is None else announce.Announcement(job.id, int(job.particles), job.state)
        except Exception:  # noqa: BLE001  (never let it reach Zenoh's thread)
            log.exception("announce query for %s", job_id)
            query.reply_err(b"service error")
            return
        if found is None:
            query.reply_err(f"no job {job_id}".encode())
        else:
            query.reply(keys.announce(job_id), announce.encode(found))

    return session.declare_queryable(keys.ANNOUNCE_WILDCARD, on_query)
