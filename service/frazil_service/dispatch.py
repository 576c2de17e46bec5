"""Dispatch over Zenoh (proto/keys.md): the work queryable, job status and statistics,
engine liveliness, and job control.

One Zenoh session, which `Dispatcher` opens and closes; its callbacks run on Zenoh's
threads and belong to one concern each:

- engine_registry.py: `frazil/v1/engines/*` liveliness and announcements, the claims that
  bind an engine id to one worker process (issue 27, finding 1), what /v1/engines lists
  (finding 9).
- assignments.py: which engine and token hold which job; the checks every status,
  statistic and file offer passes (docs/security.md; finding 10), and the Cancel owed to
  an assignment that no longer holds its job.
- work_handout.py: the work queryable `frazil/v1/work/request`.
- status_updates.py: what an engine's status (`frazil/v1/jobs/*/status`) does to its job.
- progress_buffer.py: progress, ETA and statistics (`.../stats`), coalesced in memory and
  written every `stats_flush_s`, and the job's record of the stream.
- maintenance.py: running jobs whose engine is gone (liveliness, or not back within
  `reattach_grace_s` of a restart) or never spoke (FIRST_STATUS_S) go back to the queue;
  max_job_wall_s.
- file_transfer.py: the files of workers that do not share DATA.

The session is the closed fabric of fabric_config.py: mutual TLS with the role
certificates of fabric_credentials.py (made under DATA on first start) and the
access-control rules of the roles.
"""
from __future__ import annotations

import json
import logging
import pathlib
import threading
import time
from typing import Callable, Optional

from sqlalchemy import select

from . import fabric_config
from .announce import declare_announcer
from .assignments import DROP_REASONS, Assignments  # noqa: F401 - DROP_REASONS: metrics.py imports it here
from .db import Database
from .engine_registry import EngineInfo, EngineRegistry, WorkRefused  # noqa: F401 - re-exported
from .fabric_credentials import FabricCredentials
from .file_transfer import FileTransfers
from .maintenance import Maintenance
from .models import Job
from .progress_buffer import ProgressBuffer
from .settings import Settings
from .status_updates import StatusUpdates
from .work_handout import WorkHandout, ensure_data_id

log = logging.getLogger("frazil.dispatch")


class Dispatcher:
    """The Zenoh session's life cycle, and the parts that answer on it, wired together."""

    def __init__(self, settings: Settings, db: Database, metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.session = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._decls = []
        self.ready = threading.Event()
        self.credentials = FabricCredentials(settings.fabric_dir)
        self.registry = EngineRegistry(metrics)
        self.assignments = Assignments(db, self.registry, metrics, cancel=self.cancel)
        self.progress = ProgressBuffer(settings, db, self.assignments)
        self.transfers = FileTransfers(settings, db, self.assignments, metrics, finished=self.finish_transferred)
        self.statuses = StatusUpdates(settings, db, self.assignments, self.progress, self.transfers, metrics)
        self.work = WorkHandout(settings, db, self.registry, self.assignments, self.transfers,
                                self.statuses.finish, metrics)
        self.maintenance = Maintenance(settings, db, self.registry, self.assignments, self.transfers,
                                       self.cancel, self._stop, metrics)
        self.registry.on_gone = self.maintenance.engine_gone

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        import zenoh
        from frazil_proto import keys

        self.maintenance.started_at = time.monotonic()
        self.credentials.ensure(self.settings.fabric_hosts or None)
        self.work.data_id = ensure_data_id(self.settings.data_dir)
        self.transfers.load()
        if self.settings.zenoh_config:
            conf = zenoh.Config.from_file(str(self.settings.zenoh_config))
        else:
            conf = zenoh.Config.from_json5(json.dumps(self.session_config()))
        self.session = zenoh.open(conf)
        self.registry.session = s = self.session
        self._decls = [
            s.declare_subscriber(keys.job_wildcard("status"), self.statuses.on_status),
            s.declare_subscriber(keys.job_wildcard("stats"), self.progress.on_stats),
            s.liveliness().declare_subscriber(keys.ENGINES_WILDCARD, self.registry.on_liveliness, history=True),
            s.declare_queryable(keys.WORK_REQUEST, self.work.on_work),
            *declare_announcer(s, self.db, self.settings),
            *self.transfers.declarations(s),
        ]
        self.transfers.start()
        for name, target, args in (("frazil-_initial_engines", self.registry.initial_engines, ()),
                                   ("frazil-_flush_loop", self.progress.flush_loop, (self._stop,)),
                                   ("frazil-_maintenance_loop", self.maintenance.loop, ())):
            t = threading.Thread(target=target, args=args, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        self.ready.set()
        log.info("zenoh session open (%s): %s", "own config" if self.settings.zenoh_config else "closed fabric",
                 self.settings.zenoh_config or self.settings.zenoh_endpoints())

    def stop(self) -> None:
        self._stop.set()
        self.transfers.stop()
        for t in self._threads:
            t.join(timeout=5)
        self.progress.flush()
        for d in self._decls:
            try:
                d.undeclare()
            except Exception:  # noqa: BLE001
                pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
            self.session = None

    # ------------------------------------------------------------------ what the API and the tests ask

    def alive_engines(self) -> list[EngineInfo]:
        return self.registry.alive_engines()

    def jobs_run(self, engine_id: str) -> int:
        return self.registry.jobs_run(engine_id)

    def is_alive(self, engine_id: str) -> bool:
        return self.registry.is_alive(engine_id)

    def proven(self, engine_id: str) -> bool:
        return self.registry.proven(engine_id)

    def listed_engines(self, everyone: bool) -> list[EngineInfo]:
        return self.registry.listed_engines(everyone)

    def hand_out(self, eid: str, secret: str = "", data_id: str = "") -> bytes:
        return self.work.hand_out(eid, secret, data_id)

    def apply_status(self, job_id: str, state: str, progress: float, eta_s: float, message: str,
                     engine_id: Optional[str] = None, token: Optional[str] = None,
                     authentic: Optional[Callable[[str], bool]] = None) -> Optional[str]:
        return self.statuses.apply_status(job_id, state, progress, eta_s, message, engine_id, token, authentic)

    def finish_transferred(self, job_id: str, engine_id: str, token: str, message: str) -> bool:
        return self.statuses.finish_transferred(job_id, engine_id, token, message)

    def sweep(self) -> None:
        self.maintenance.sweep()

    # ------------------------------------------------------------------ control

    def cancel(self, job_id: str, reason: str = "cancelled by the user", control_token: Optional[str] = None) -> None:
        """Tells the engine to stop; the Cancel carries the job's control token (the engine
        ignores a Cancel without it). Callers that deleted the row pass the token."""
        from frazil_proto import codec, keys
        if self.session is None:
            return
        if control_token is None:
            with self.db.read() as s:
                control_token = s.execute(select(Job.control_token).where(Job.id == job_id)).scalar() or ""
        payload = codec.encode_control(job_id, codec.ControlCommand.Cancel, reason, token=control_token)
        self.session.put(keys.job_control(job_id), payload, **keys.put_qos(keys.job_control(job_id)))

    # ------------------------------------------------------------------ fabric configs

    def session_config(self) -> dict:
        return fabric_config.service_session(self.settings, self.credentials)

    def client_config_path(self, role: str = "recorder") -> pathlib.Path:
        return fabric_config.role_config_path(self.settings, self.credentials, role)
