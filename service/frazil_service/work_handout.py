"""The work queryable `frazil/v1/work/request?engine_id=E;secret=S;data_id=D` (proto/keys.md).

- One lock and one write transaction take the next fairly-chosen queued job for E
  (queue.pick_next) and reply with its envelope; an empty payload means no work.
- An engine that asks for work is running nothing, so a job the database still gives it
  lost its final status (e.g. sent while the service was down): it becomes finished if
  its result.h5 exists, else it goes back to the queue.
- A work request under an engine id that still holds running jobs re-queues them only if
  it repeats the secret that engine sent when it got them (so a peer posing as that
  engine cannot take its job away).
- An engine id is bound to the secret of its first work request (a claim,
  engine_registry.py); a request under a bound id with another secret is refused with an
  error reply and gets nothing, idle worker or busy (issue 27, finding 1).
- Workers that do not share DATA (their work requests carry no matching `data_id`) get
  their inputs and send their files over the fabric (file_transfer.py).
"""
from __future__ import annotations

import hmac
import json
import logging
import os
import pathlib
import time
from typing import Callable

from sqlalchemy import select

from . import queue as q
from .assignments import count_event
from .engine_registry import WorkRefused, secret_hash
from .models import Job

log = logging.getLogger("frazil.dispatch")


def ensure_data_id(data_dir: pathlib.Path) -> str:
    """DATA/data-id: random, made once. A worker whose data dir holds the same one shares
    this DATA (proto/keys.md, files over the fabric)."""
    import secrets
    from frazil_proto.file_transfer import DATA_ID_FILE
    path = pathlib.Path(data_dir) / DATA_ID_FILE
    try:
        return path.read_text().strip()
    except FileNotFoundError:
        tmp = path.with_name(path.name + f".{secrets.token_hex(4)}.tmp")
        tmp.write_text(secrets.token_hex(16) + "\n")
        try:
            os.link(tmp, path)  # never replaces one another process made first
        except FileExistsError:
            pass
        tmp.unlink()
        return path.read_text().strip()


class WorkHandout:
    """`finish(job, message)` finishes a job inside the hand-out's transaction
    (StatusUpdates.finish)."""

    def __init__(self, settings, db, registry, assignments, transfers, finish: Callable, metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.registry, self.assignments, self.transfers, self._finish = registry, assignments, transfers, finish
        self.data_id = ""  # this DATA's data-id (ensure_data_id), read when the service starts

    def on_work(self, query) -> None:
        from frazil_proto import keys
        try:
            eid = keys.check_id(query.parameters.get("engine_id") or "")
        except ValueError:
            query.reply(keys.WORK_REQUEST, b"")
            return
        secret = query.parameters.get("secret") or ""
        try:
            if not secret:
                self.assignments.drop("wrong_engine")
                raise WorkRefused(f"a work request must carry the worker's secret (engine_id={eid};secret=...); "
                                  "frazil-engine serve sends one")
            payload = self.hand_out(eid, secret, query.parameters.get("data_id") or "")
        except WorkRefused as e:
            query.reply_err(str(e).encode())
            return
        except Exception:  # noqa: BLE001 - never leave a worker without an answer
            log.exception("work request of %s", eid)
            payload = b""
        query.reply(keys.WORK_REQUEST, payload)

    def hand_out(self, eid: str, secret: str = "", data_id: str = "") -> bytes:
        """The envelope of the next job for engine eid (now running there), or b''.

        `secret` is what the engine sends with every work request (random per process):
        jobs still running on eid are resolved as stale only when it matches the one they
        were handed out with; otherwise the request is dropped (someone else asks under
        eid) and answered with no work. `data_id` is what the engine found in its data dir's
        data-id: this DATA's means a shared DATA, anything else that files travel over the
        fabric (the envelope then lists the job's inputs)."""
        now = time.time()
        a = self.assignments
        self.registry.requested(eid, now)
        presented = secret_hash(secret)
        with a.hand_out_lock, self.db.write() as s:
            stale = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            if any(not hmac.compare_digest((job.engine_secret_hash or "").encode(), (presented or "").encode())
                   for job in stale):
                log.warning("work request under engine id %s does not repeat that engine's secret: dropped "
                            "(its running jobs %s stay)", eid, ", ".join(j.id for j in stale))
                a.drop("wrong_engine")
                # The running job's process holds the id (also just after a service restart).
                self.registry.claim_seen(eid, stale[0].engine_secret_hash)
                if presented is None:
                    return b""
                raise WorkRefused(f"engine id {eid} is running a job handed to another worker process; start this "
                                  "worker with an --engine-id of its own")
            if presented is not None:
                try:
                    self.registry.claim(eid, presented)  # WorkRefused when another process holds eid
                except WorkRefused:
                    a.drop("wrong_engine")
                    raise
            for job in stale:
                self._resolve_stale(job, eid)
            job = q.pick_next(s, eid, now, engine_secret_hash=presented)
            if job is None:
                return b""
            if presented is not None:
                a.handed_out(job.id, job.assignment_token)
            envelope = {"schema_version": 1, "job_id": job.id, "job": job.document,
                        "token": job.assignment_token, "control_token": job.control_token}
            # A new assignment: what an earlier one had begun to send is void.
            self.transfers.forget(job.id)
            if not (self.data_id and hmac.compare_digest(data_id.encode(), self.data_id.encode())):
                envelope["transfer"] = "fabric"
                envelope["files"] = self.transfers.input_files(job.id)
            log.info("job %s -> engine %s (attempt %d)", job.id, eid, job.attempt)
        count_event(self.metrics, "dispatched")
        self.registry.handed_out(eid)
        return json.dumps(envelope, separators=(",", ":")).encode()

    def _resolve_stale(self, job: Job, eid: str) -> None:
        if self.transfers.finishing(job.id):
            return  # finished there; its result is on its way (file_transfer.py)
        res = self.settings.job_dir(job.id) / "result.h5"
        if res.is_file():
            self._finish(job, "")
            log.info("job %s: engine %s is idle and the result exists: finished", job.id, eid)
        else:
            q.requeue(job, counted=False, reason=f"engine {eid} asked for work while running it (status lost)",
                      max_attempts=self.settings.max_attempts)
            log.warning("job %s: engine %s asked for work while running it: re-queued", job.id, eid)
