"""Dispatch over Zenoh (proto/keys.md): the work queryable, job status and statistics,
engine liveliness, and job control.

One Zenoh session. Callbacks run on Zenoh's threads:

- `frazil/v1/work/request?engine_id=E` (queryable): one lock and one write transaction
  take the next fairly-chosen queued job for E and reply with its envelope; an empty
  payload means no work. An engine that asks for work is running nothing, so a job the
  database still gives it lost its final status (e.g. sent while the service was down):
  it becomes finished if its result.h5 exists, else it goes back to the queue.
- `frazil/v1/jobs/*/status`: state changes are written at once; progress and ETA, and
  the statistics of `.../stats` (the latest row is the job's summary), are coalesced in
  memory and written every `stats_flush_s`.
- `frazil/v1/engines/*` liveliness (with history, so tokens alive at start-up are seen):
  a token that vanishes re-queues the running job of its engine, counting an attempt.
  After a restart, running jobs whose engine does not reappear within
  `reattach_grace_s` are re-queued the same way; the others are simply re-attached.
"""
from __future__ import annotations

import json
import logging
import pathlib
import shutil
import threading
import time
from dataclasses import dataclass, field
from typing import Optional

from sqlalchemy import select, update

from . import queue as q
from .announce import declare_announcer
from .db import Database, Job
from .results import clean, result_summary
from .settings import Settings

log = logging.getLogger("frazil.dispatch")


@dataclass
class EngineInfo:
    engine_id: str
    alive_since: float
    host: str = ""
    version: str = ""
    threads: int = 0
    last_request: Optional[float] = None
    jobs_run: int = 0


@dataclass
class _Pending:
    progress: Optional[float] = None
    eta_s: Optional[float] = None
    stats: Optional[dict] = None
    step: int = -1
    at: float = field(default_factory=time.time)


class Dispatcher:
    def __init__(self, settings: Settings, db: Database, metrics=None):
        self.settings, self.db, self.metrics = settings, db, metrics
        self.session = None
        self.engines: dict[str, EngineInfo] = {}
        self._gone: set[str] = set()
        self._lock = threading.RLock()        # engines dict
        self._work_lock = threading.Lock()    # serialises hand-outs
        self._pending: dict[str, _Pending] = {}
        self._pending_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._decls = []
        self.started_at = time.monotonic()
        self.ready = threading.Event()

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        import zenoh
        from frazil_proto import keys

        self.started_at = time.monotonic()
        if self.settings.zenoh_config:
            conf = zenoh.Config.from_file(str(self.settings.zenoh_config))
        else:
            conf = zenoh.Config.from_json5(json.dumps(self.settings.zenoh_config_dict()))
        self.session = zenoh.open(conf)
        s = self.session
        self._decls = [
            s.declare_subscriber(keys.job_wildcard("status"), self._on_status),
            s.declare_subscriber(keys.job_wildcard("stats"), self._on_stats),
            s.liveliness().declare_subscriber(keys.ENGINES_WILDCARD, self._on_liveliness, history=True),
            s.declare_queryable(keys.WORK_REQUEST, self._on_work),
            declare_announcer(s, self.db),
        ]
        for target in (self._initial_engines, self._flush_loop, self._maintenance_loop):
            t = threading.Thread(target=target, name=f"frazil-{target.__name__}", daemon=True)
            t.start()
            self._threads.append(t)
        self.ready.set()
        log.info("zenoh session open: %s", self.settings.zenoh_config or self.settings.zenoh_config_dict())

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        self._flush()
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

    # ------------------------------------------------------------------ engines

    def alive_engines(self) -> list[EngineInfo]:
        with self._lock:
            return list(self.engines.values())

    def is_alive(self, engine_id: str) -> bool:
        with self._lock:
            return engine_id in self.engines

    def _on_liveliness(self, sample) -> None:
        import zenoh
        from frazil_proto import keys
        try:
            eid = keys.parse_engine_key(str(sample.key_expr))
        except ValueError:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._gone.discard(eid)
                if eid not in self.engines:
                    self.engines[eid] = EngineInfo(eid, time.time())
            log.info("engine %s alive", eid)
            threading.Thread(target=self._fetch_announcement, args=(eid,), daemon=True).start()
        else:
            with self._lock:
                self.engines.pop(eid, None)
                self._gone.add(eid)  # so a late start-up liveliness get does not revive it
            log.warning("engine %s gone", eid)
            # A worker stopping on SIGTERM publishes status Queued ("interrupted") and then
            # closes its session; its publisher thread may deliver that status just after
            # the token goes. A short grace lets it arrive, so the stop is not counted.
            t = threading.Timer(self.settings.lost_grace_s, self._engine_lost_if_gone,
                                args=(eid, f"engine {eid} vanished (liveliness token lost)"))
            t.daemon = True
            t.start()
        self._gauge()

    def _initial_engines(self) -> None:
        """The liveliness get at start-up (the subscriber's history gives the same tokens;
        this also covers a router that does not replay them)."""
        from frazil_proto import keys
        try:
            replies = list(self.session.liveliness().get(keys.ENGINES_WILDCARD, timeout=2.0))
        except Exception as e:  # noqa: BLE001
            log.debug("liveliness get: %s", e)
            return
        for r in replies:
            if r.ok is None:
                continue
            try:
                eid = keys.parse_engine_key(str(r.ok.key_expr))
            except ValueError:
                continue
            with self._lock:
                new = eid not in self.engines and eid not in self._gone
                if new:
                    self.engines[eid] = EngineInfo(eid, time.time())
            if new:
                log.info("engine %s alive (liveliness get)", eid)
                self._fetch_announcement(eid)
        self._gauge()

    def _fetch_announcement(self, eid: str) -> None:
        from frazil_proto import codec, keys
        try:
            for reply in self.session.get(keys.engine(eid), timeout=3.0):
                if reply.ok is None:
                    continue
                try:
                    ann = codec.decode_announcement(reply.ok.payload.to_bytes())
                except codec.WireError:
                    continue
                with self._lock:
                    info = self.engines.get(eid)
                    if info is not None:
                        info.host, info.version, info.threads = ann.host, ann.version, ann.threads
                return
        except Exception as e:  # noqa: BLE001 - the session may be closing
            log.debug("announcement of %s: %s", eid, e)

    def _engine_lost_if_gone(self, eid: str, reason: str) -> None:
        if self._stop.is_set() or self.is_alive(eid):
            return
        try:
            self._engine_lost(eid, reason)
        except Exception:  # noqa: BLE001
            log.exception("engine %s lost", eid)

    def _engine_lost(self, eid: str, reason: str) -> None:
        with self.db.write() as s:
            jobs = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            for job in jobs:
                new = q.requeue(job, counted=True, reason=reason, max_attempts=self.settings.max_attempts)
                log.warning("job %s: %s -> %s", job.id, reason, new)
                self._count("requeued" if new == q.QUEUED else "failed_lost")

    def _gauge(self) -> None:
        if self.metrics is not None:
            self.metrics.engines_alive.set(len(self.engines))

    def _count(self, event: str) -> None:
        if self.metrics is not None:
            self.metrics.dispatch_events.labels(event).inc()

    # ------------------------------------------------------------------ work requests

    def _on_work(self, query) -> None:
        from frazil_proto import keys
        try:
            eid = keys.check_id(query.parameters.get("engine_id") or "")
        except ValueError:
            query.reply(keys.WORK_REQUEST, b"")
            return
        try:
            payload = self.hand_out(eid)
        except Exception:  # noqa: BLE001 - never leave a worker without an answer
            log.exception("work request of %s", eid)
            payload = b""
        query.reply(keys.WORK_REQUEST, payload)

    def hand_out(self, eid: str) -> bytes:
        """The envelope of the next job for engine eid (now running there), or b''."""
        now = time.time()
        with self._lock:
            info = self.engines.get(eid)
            if info is not None:
                info.last_request = now
        with self._work_lock, self.db.write() as s:
            stale = s.execute(select(Job).where(Job.state == q.RUNNING, Job.engine_id == eid)).scalars().all()
            for job in stale:
                self._resolve_stale(job, eid)
            job = q.pick_next(s, eid, now)
            if job is None:
                return b""
            envelope = {"schema_version": 1, "job_id": job.id, "job": job.document}
            log.info("job %s -> engine %s (attempt %d)", job.id, eid, job.attempt)
        self._count("dispatched")
        with self._lock:
            if eid in self.engines:
                self.engines[eid].jobs_run += 1
        return json.dumps(envelope, separators=(",", ":")).encode()

    def _resolve_stale(self, job: Job, eid: str) -> None:
        res = self.settings.job_dir(job.id) / "result.h5"
        if res.is_file():
            self._finish(job, "")
            log.info("job %s: engine %s is idle and the result exists: finished", job.id, eid)
        else:
            q.requeue(job, counted=False, reason=f"engine {eid} asked for work while running it (status lost)",
                      max_attempts=self.settings.max_attempts)
            log.warning("job %s: engine %s asked for work while running it: re-queued", job.id, eid)

    # ------------------------------------------------------------------ status and statistics

    def _on_status(self, sample) -> None:
        from frazil_proto import codec
        try:
            st = codec.decode_status(sample.payload.to_bytes())
        except (codec.WireError, Exception) as e:  # noqa: BLE001
            log.warning("bad status on %s: %s", sample.key_expr, e)
            return
        try:
            self.apply_status(st.job_id, st.state_name, st.progress, st.eta_s, st.message)
        except Exception:  # noqa: BLE001
            log.exception("status of %s", st.job_id)

    def apply_status(self, job_id: str, state: str, progress: float, eta_s: float, message: str) -> None:
        if state == q.RUNNING:
            with self._pending_lock:
                p = self._pending.setdefault(job_id, _Pending())
                p.progress, p.eta_s = progress, eta_s
            return
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if job is None:
                self._forget_files(job_id)
                return
            if job.state != q.RUNNING:
                return  # e.g. cancelled here before the engine confirmed, or re-queued
            if state == q.FINISHED:
                self._finish(job, message)
                self._count("finished")
            elif state == q.FAILED:
                q.transition(job, q.FAILED, message=message or "failed")
                self._count("failed")
            elif state == q.CANCELLED:
                q.transition(job, q.CANCELLED, message=message or "cancelled by the engine")
                self._count("cancelled")
            elif state == q.QUEUED:
                q.requeue(job, counted=False, reason=message or "interrupted", max_attempts=self.settings.max_attempts)
                self._count("requeued_interrupted")
        log.info("job %s: engine says %s %s", job_id, state, message)

    def _finish(self, job: Job, message: str) -> None:
        res = self.settings.job_dir(job.id) / "result.h5"
        summary, wall, step = job.summary, job.wall_seconds, job.summary_step
        if res.is_file():
            try:
                summary, wall, step = result_summary(res)
            except Exception as e:  # noqa: BLE001
                log.warning("job %s: cannot read result.h5: %s", job.id, e)
        q.transition(job, q.FINISHED, message=message, summary=summary, wall_seconds=wall,
                     summary_step=max(step, job.summary_step))
        with self._pending_lock:
            self._pending.pop(job.id, None)

    def _forget_files(self, job_id: str) -> None:
        """A job deleted here whose engine still wrote files (e.g. its cancel checkpoint)."""
        from frazil_proto import keys
        try:
            keys.check_id(job_id)
        except ValueError:
            return
        d = self.settings.job_dir(job_id)
        if d.is_dir():
            shutil.rmtree(d, ignore_errors=True)

    def _on_stats(self, sample) -> None:
        from frazil_proto import codec
        try:
            st = codec.decode_stats(sample.payload.to_bytes())
        except Exception as e:  # noqa: BLE001
            log.warning("bad stats on %s: %s", sample.key_expr, e)
            return
        values = dict(st.values)
        values.setdefault("time", st.time)
        values.setdefault("step", float(st.step))
        with self._pending_lock:
            p = self._pending.setdefault(st.job_id, _Pending())
            if st.step >= p.step:
                p.stats, p.step = values, st.step

    def _flush(self) -> None:
        with self._pending_lock:
            pending, self._pending = self._pending, {}
        if not pending:
            return
        now = time.time()
        with self.db.write() as s:
            for job_id, p in pending.items():
                vals: dict = {"updated_at": now}
                if p.progress is not None:
                    vals["progress"] = float(p.progress)
                    vals["eta_s"] = float(p.eta_s)
                if vals.keys() - {"updated_at"}:
                    s.execute(update(Job).where(Job.id == job_id, Job.state == q.RUNNING).values(**vals))
                if p.stats is not None:
                    s.execute(update(Job).where(Job.id == job_id, Job.summary_step <= p.step)
                              .values(summary=clean(p.stats), summary_step=p.step))

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.settings.stats_flush_s):
            try:
                self._flush()
            except Exception:  # noqa: BLE001
                log.exception("flushing progress")

    # ------------------------------------------------------------------ maintenance

    def _maintenance_loop(self) -> None:
        while not self._stop.wait(1.0):
            try:
                self.sweep()
            except Exception:  # noqa: BLE001
                log.exception("maintenance")

    def sweep(self) -> None:
        """Running jobs whose engine is not alive, once the start-up grace is over."""
        if time.monotonic() - self.started_at < self.settings.reattach_grace_s:
            return
        with self.db.read() as s:
            rows = s.execute(select(Job.id, Job.engine_id).where(Job.state == q.RUNNING)).all()
        orphans = {eid for _, eid in rows if eid and not self.is_alive(eid)}
        for eid in orphans:
            self._engine_lost(eid, f"engine {eid} is not alive (not seen since the service started)")

    # ------------------------------------------------------------------ control

    def cancel(self, job_id: str, reason: str = "cancelled by the user") -> None:
        from frazil_proto import codec, keys
        import zenoh
        if self.session is None:
            return
        self.session.put(keys.job_control(job_id), codec.encode_control(job_id, codec.ControlCommand.Cancel, reason),
                         congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.INTERACTIVE_HIGH,
                         express=True)

    def client_config_path(self) -> pathlib.Path:
        """A Zenoh config file for workers, the recorder or a viewer (written to DATA)."""
        path = self.settings.data_dir / "zenoh-client.json5"
        path.write_text(json.dumps(self.settings.client_zenoh_config_dict(), indent=2) + "\n")
        return path
