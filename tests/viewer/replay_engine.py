"""A stand-in engine worker for the recorder tests: replays a real result.h5 over Zenoh.

It speaks the v1 contract of proto/keys.md for one job: publishes frames (radii in the first
frame and after a SendRadii control), statistics (every /series row), status (Running with
progress, then Finished), serves `latest_frame` (always with radii; an error reply before
the first frame), and records the control messages it receives. Frames are the result's snapshots, float32 as on the wire, and every
message carries the assignment's engine id and token as the real worker's do. There is no
service in these tests, so it also answers the service's `announce` query for its job with
that assignment (`vouch_for`, which the real-worker test uses too), and, as the service
does (issue 28), its `document` and `snapshots` queryables: the job document, and the
result's snapshots once the job is finished, which the recorder fills in before it makes a
recording final.

Used where no `frazil-engine serve` binary is built; with one, tests/viewer/test_live.py
also records the real worker.
"""
from __future__ import annotations

import json
import pathlib
import secrets
import threading
import time
from typing import Optional

import h5py
import numpy as np
import zenoh

from frazil_proto import announce, codec, keys


def peer_config(listen: Optional[str] = None, connect: Optional[str] = None, role: str = "recorder") -> zenoh.Config:
    """The closed fabric (tests/fabric_testbed.py): a listening side with the service's
    certificate and access control, or a client of the given role."""
    import fabric_testbed
    if listen:
        return fabric_testbed.zenoh_config(fabric_testbed.listening_config(listen))
    return fabric_testbed.zenoh_config(fabric_testbed.client_config(role, connect))


def config_json5(connect: str, role: str = "recorder") -> str:
    import fabric_testbed
    return json.dumps(fabric_testbed.client_config(role, connect))


class Result:
    """The messages one result.h5 makes, in step order."""

    def __init__(self, path: pathlib.Path):
        self.path = pathlib.Path(path)
        with h5py.File(path, "r") as f:
            self.job = json.loads(f.attrs["job"])
            self.series = {n: f["series"][n][:] for n in f["series"]}
            self.snapshots = []
            for key in sorted(f["snapshots"], key=int):
                s = f["snapshots"][key]
                self.snapshots.append(dict(step=int(s.attrs["step"]), time=float(s.attrs["time"]),
                                           positions=s["positions"][:].astype(np.float32),
                                           velocities=s["velocities"][:].astype(np.float32),
                                           radii=s["radii"][:].astype(np.float32)))

    def events(self):
        """('stats', step, time, values) and ('frame', snapshot) in step order, stats first."""
        names = [n for n in self.series if n not in ("time", "step")]
        steps = self.series["step"].astype(np.int64)
        rows = [("stats", int(steps[i]), float(self.series["time"][i]),
                 {n: float(self.series[n][i]) for n in names}) for i in range(len(steps))]
        frames = [("frame", s) for s in self.snapshots]
        out, i = [], 0
        for fr in frames:
            while i < len(rows) and rows[i][1] <= fr[1]["step"]:
                out.append(rows[i])
                i += 1
            out.append(fr)
        out.extend(rows[i:])
        return out


class StandInService:
    """The service's announce queryables for one job: `announce/jobs/{id}` (that assignment),
    `.../document` (document: a dict, or a callable giving one or None; with the engine's
    restitution profiles: the restitution.json the engine wrote beside `result`, as the
    service stores them at admission) and `.../snapshots` (from the result.h5 at `result`
    once `ready()`), answered as service/frazil_service/announce.py does."""

    def __init__(self, session: zenoh.Session, job_id: str, particles: int, token: str, engine_id: str = "replay",
                 result: Optional[pathlib.Path] = None, document=None, ready=None):
        self.job_id, self.particles = job_id, particles
        self.result = pathlib.Path(result) if result is not None else None
        self.document = document
        self.ready = ready if ready is not None else (lambda: self.result is not None and self.result.is_file())
        self.document_queries = 0
        self.snapshot_queries: list = []          # the steps asked for
        payload = announce.encode(announce.Announcement(job_id, particles, "running", engine_id, token))
        self.decls = [
            session.declare_queryable(keys.announce(job_id), lambda q: q.reply(keys.announce(job_id), payload)),
            session.declare_queryable(keys.announce_document(job_id), self._on_document),
            session.declare_queryable(keys.announce_snapshots(job_id), self._on_snapshots),
        ]

    def _on_document(self, query):
        self.document_queries += 1
        doc = self.document() if callable(self.document) else self.document
        if doc is None:
            query.reply_err(b"no document")
            return
        profiles = self.result.parent / "restitution.json" if self.result is not None else None
        restitution = json.loads(profiles.read_text()) if profiles is not None and profiles.is_file() else None
        query.reply(keys.announce_document(self.job_id), json.dumps({"job_id": self.job_id, "document": doc,
                                                                     "restitution": restitution}))

    def _on_snapshots(self, query):
        step = query.parameters.get("step")
        ready = bool(self.ready())
        if step is None:
            steps, times = [], []
            if ready:
                with h5py.File(self.result, "r") as f:
                    for k in sorted(f["snapshots"], key=int):
                        steps.append(int(f["snapshots"][k].attrs["step"]))
                        times.append(float(f["snapshots"][k].attrs["time"]))
            query.reply(keys.announce_snapshots(self.job_id), json.dumps(
                {"job_id": self.job_id, "state": "finished" if ready else "running", "ready": ready,
                 "steps": steps, "times": times}))
            return
        self.snapshot_queries.append(int(step))
        if not ready:
            query.reply_err(b"no result yet")
            return
        with h5py.File(self.result, "r") as f:
            if str(int(step)) not in f["snapshots"]:
                query.reply_err(f"no snapshot at step {step}".encode())
                return
            snap = f["snapshots"][str(int(step))]
            n = snap["positions"].shape[0]
            frame = codec.encode_frame(self.job_id, int(step), float(snap.attrs["time"]), np.arange(n, dtype=np.uint32),
                                       snap["positions"][:], snap["velocities"][:], radii=snap["radii"][:])
        query.reply(keys.announce_snapshots(self.job_id), frame)

    def undeclare(self):
        for d in self.decls:
            try:
                d.undeclare()
            except Exception:
                pass


def vouch_for(session: zenoh.Session, job_id: str, particles: int, token: str, engine_id: str = "replay",
              **kw) -> StandInService:
    """Answers `frazil/v1/announce/jobs/{job_id}` (and its document and snapshots) as the
    service would (the job runs on engine_id under that assignment token); keep the result."""
    return StandInService(session, job_id, particles, token, engine_id, **kw)


class ReplayEngine:
    def __init__(self, session: zenoh.Session, job_id: str, result: Result, data_dir: pathlib.Path,
                 serve_latest: bool = True, radii_in_first_frame: bool = True, token: Optional[str] = None,
                 engine_id: str = "replay"):
        self.session, self.job_id, self.result = session, job_id, result
        self.token = token or secrets.token_hex(16)
        self.engine_id = engine_id
        self.latest_queries = 0
        self.data_dir = pathlib.Path(data_dir)
        self.serve_latest = serve_latest
        self.radii_in_first_frame = radii_in_first_frame
        self.pub_frames = session.declare_publisher(keys.job_frames(job_id), **keys.put_qos(keys.job_frames(job_id)))
        self.pub_stats = session.declare_publisher(keys.job_stats(job_id), **keys.put_qos(keys.job_stats(job_id)))
        self.pub_status = session.declare_publisher(keys.job_status(job_id), **keys.put_qos(keys.job_status(job_id)))
        self.controls: list = []
        self._send_radii = False
        self._latest: Optional[dict] = None
        self._lock = threading.Lock()
        self.frames_sent = 0
        self.control_sub = session.declare_subscriber(keys.job_control(job_id), self._on_control)
        self.queryable = session.declare_queryable(keys.job_latest_frame(job_id), self._on_latest)
        self.finished = False                  # once its Finished status went out: the result is "here"
        self.announcer = vouch_for(session, job_id, result.snapshots[0]["positions"].shape[0], self.token, engine_id,
                                   result=result.path, document=result.job, ready=lambda: self.finished)

    def _on_control(self, sample):
        c = codec.decode_control(sample.payload.to_bytes())
        with self._lock:
            self.controls.append(c)
            if c.command == codec.ControlCommand.SendRadii:
                self._send_radii = True

    def _on_latest(self, query):
        with self._lock:
            self.latest_queries += 1
            latest = self._latest
        if latest is None or not self.serve_latest:
            query.reply_err(b"no frame yet")
            return
        query.reply(keys.job_latest_frame(self.job_id), self._encode(latest, radii=True))

    def _encode(self, snap: dict, radii: bool) -> bytes:
        n = snap["positions"].shape[0]
        return codec.encode_frame(self.job_id, snap["step"], snap["time"], np.arange(n, dtype=np.uint32),
                                  snap["positions"], snap["velocities"], radii=snap["radii"] if radii else None,
                                  engine_id=self.engine_id, token=self.token)

    def wait_for_subscribers(self, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(p.matching_status.matching for p in (self.pub_frames, self.pub_stats, self.pub_status)):
                return True
            time.sleep(0.02)
        return False

    def status(self, state, progress: float = 0.0, message: str = "") -> None:
        if state == codec.JobState.Finished:
            self.finished = True
        self.pub_status.put(codec.encode_status(self.job_id, state, progress, -1.0, message,
                                                engine_id=self.engine_id, token=self.token))

    def play(self, start: int = 0, stop: Optional[int] = None, pause_s: float = 0.005) -> int:
        """Publishes events[start:stop]; returns the index after the last one."""
        events = self.result.events()
        stop = len(events) if stop is None else stop
        for k in range(start, stop):
            ev = events[k]
            if ev[0] == "stats":
                self.pub_stats.put(codec.encode_stats(self.job_id, ev[1], ev[2], ev[3],
                                                      engine_id=self.engine_id, token=self.token))
            else:
                snap = ev[1]
                with self._lock:
                    radii = self._send_radii or (self.frames_sent == 0 and self.radii_in_first_frame)
                    self._send_radii = False
                    self._latest = snap
                self.pub_frames.put(self._encode(snap, radii))
                self.frames_sent += 1
                self.status(codec.JobState.Running, progress=(k + 1) / len(events))
                time.sleep(pause_s)
        return stop

    def run_all(self, pause_s: float = 0.005) -> None:
        self.status(codec.JobState.Running)
        self.play(pause_s=pause_s)
        self.status(codec.JobState.Finished, 1.0)

    def close(self) -> None:
        for d in (self.pub_frames, self.pub_stats, self.pub_status, self.control_sub, self.queryable,
                  self.announcer):
            try:
                d.undeclare()
            except Exception:
                pass
