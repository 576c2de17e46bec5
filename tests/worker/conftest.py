"""Fixtures for the engine worker tests: a listening Zenoh peer playing the service side,
and real `frazil-engine serve` processes connecting to it (no mocks). The fabric is the
closed one (tests/fabric_testbed.py): the hub listens with the service's certificate and
access control, workers connect with the engine role's."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))  # fabric_testbed: the closed fabric's test credentials
import fabric_testbed  # noqa: E402
from frazil_proto import codec, keys  # noqa: E402

STATE = {0: "queued", 1: "running", 2: "finished", 3: "failed", 4: "cancelled"}


def engine_bin() -> pathlib.Path:
    p = pathlib.Path(os.environ.get("FRAZIL_ENGINE_BIN", ROOT / "build" / "bin" / "frazil-engine"))
    assert p.is_file(), f"{p} is missing: run `make build` first (or set FRAZIL_ENGINE_BIN)"
    return p


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout=60.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Hub:
    """The service side of the wire: listens, records every job's frames, stats and status."""

    def __init__(self, endpoint: str | None = None):
        self.endpoint = endpoint or fabric_testbed.tls_endpoint(free_port())
        self.session = zenoh.open(fabric_testbed.zenoh_config(fabric_testbed.listening_config(self.endpoint)))
        self.lock = threading.Lock()
        self.frames: dict[str, list] = {}
        self.stats: dict[str, list] = {}
        self.status: dict[str, list] = {}
        self.work: list[bytes] = []  # envelopes handed out on work/request, oldest first
        self.work_requests: list[str] = []

        def keep(dst, decode):
            def cb(sample):
                job, _ = keys.parse_job_key(str(sample.key_expr))
                msg = decode(sample.payload.to_bytes())
                with self.lock:
                    dst.setdefault(job, []).append(msg)
            return cb

        self.subs = [
            self.session.declare_subscriber(keys.job_wildcard("frames"), keep(self.frames, codec.decode_frame)),
            self.session.declare_subscriber(keys.job_wildcard("stats"), keep(self.stats, codec.decode_stats)),
            self.session.declare_subscriber(keys.job_wildcard("status"), keep(self.status, codec.decode_status)),
        ]

        def on_work(query):
            with self.lock:
                self.work_requests.append(str(query.parameters))
                payload = self.work.pop(0) if self.work else b""
            query.reply(keys.WORK_REQUEST, payload)

        self.queryable = self.session.declare_queryable(keys.WORK_REQUEST, on_work)
        # Every closed session with a worker. Zenoh's TLS link reads and writes one rustls
        # stream from two tasks at once (eclipse-zenoh/zenoh#2557, open in 1.10): now and
        # then a link fails ("TX task failed: handshake not complete"), the worker
        # reconnects, and what was in flight on the old link is lost.
        self.transport_closes = 0

        def on_transport(event):
            if event.kind == zenoh.SampleKind.DELETE:
                with self.lock:
                    self.transport_closes += 1

        self.transport_listener = self.session.info.declare_transport_events_listener(on_transport)

    def config_file(self, tmp: pathlib.Path) -> pathlib.Path:
        return fabric_testbed.write(tmp / f"zenoh-{free_port()}.json5",
                                    fabric_testbed.client_config("engine", self.endpoint))

    def push(self, engine_id: str, envelope) -> None:
        data = envelope if isinstance(envelope, bytes) else json.dumps(envelope).encode()
        self.session.put(keys.engine_jobs(engine_id), data, **keys.put_qos(keys.engine_jobs(engine_id)))

    def states(self, job: str) -> list[str]:
        with self.lock:
            return [STATE[s.state] for s in self.status.get(job, [])]

    def last_status(self, job: str):
        with self.lock:
            items = self.status.get(job, [])
            return items[-1] if items else None

    def status_if(self, job: str, state: str):
        """The job's last status if it is `state`, else None."""
        s = self.last_status(job)
        return s if s is not None and STATE[s.state] == state else None

    def wait_state(self, job: str, state: str, timeout=90.0):
        return wait_for(lambda: self.status_if(job, state), timeout,
                        f"job {job} to become {state} (states so far: {self.states(job)})")

    def push_until_state(self, worker: "Worker", envelope: dict, state: str, timeout=30.0):
        """Pushes the envelope and returns the job's status once it is `state`. Pushes it
        again, at most twice, only when the session with a worker closed meanwhile (the
        link bug above: the envelope or its status may have been lost with the link); the
        service's own hand-out re-queues work in that case the same way. Fails with the
        worker's log otherwise."""
        job = envelope["job_id"]
        for attempt in range(3):
            closes = self.transport_closes
            self.push(worker.engine_id, envelope)
            worker.wait(lambda: self.status_if(job, state) or self.transport_closes != closes, timeout,
                        f"job {job} to become {state}", context=lambda: f"(states so far: {self.states(job)})")
            if self.status_if(job, state):
                return self.status_if(job, state)
            # The link closed: wait for the worker to be back, then push again.
            worker.wait(lambda: self.engine_alive(worker.engine_id), 30, f"worker {worker.engine_id} back on the fabric")
        raise AssertionError(f"job {job}: the link to the worker closed three times; worker log:\n{worker.output()}")

    def engine_alive(self, engine_id: str) -> bool:
        replies = list(self.session.liveliness().get(keys.engine(engine_id), timeout=1.0))
        return any(r.ok is not None for r in replies)

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.queryable.undeclare()
        self.transport_listener.undeclare()
        self.session.close()


class Worker:
    def __init__(self, hub: Hub, tmp: pathlib.Path, data: pathlib.Path, engine_id: str, *extra: str):
        self.engine_id = engine_id
        self.log = open(tmp / f"{engine_id}-{free_port()}.log", "w+")
        self.proc = subprocess.Popen(
            [str(engine_bin()), "serve", "--zenoh", str(hub.config_file(tmp)), "--data", str(data),
             "--engine-id", engine_id, "--threads", "1", "--poll-interval", "0.2", *extra],
            stdout=self.log, stderr=subprocess.STDOUT)
        wait_for(lambda: hub.engine_alive(engine_id) or self.proc.poll() is not None, 30, f"engine {engine_id}")
        assert self.proc.poll() is None, self.output()

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def wait(self, pred, timeout: float, what: str, *, context=lambda: ""):
        """wait_for(pred) while this worker lives. A death or a timeout fails with the
        worker's exit status and log (and `context()`, read then), which say why far better
        than the timeout alone."""
        try:
            v = wait_for(lambda: pred() or self.proc.poll() is not None, timeout, what)
        except AssertionError as e:
            raise AssertionError(f"{e} {context()}; worker {self.engine_id} log:\n{self.output()}") from None
        if self.proc.poll() is not None:
            raise AssertionError(f"worker {self.engine_id} died (exit {self.proc.returncode}) waiting for "
                                 f"{what} {context()}; its log:\n{self.output()}")
        return v

    def terminate(self, timeout=60.0) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


@pytest.fixture
def hub():
    h = Hub()
    yield h
    h.close()


@pytest.fixture
def workers(hub, tmp_path):
    started: list[Worker] = []

    def start(engine_id: str, data: pathlib.Path | None = None, *extra: str) -> Worker:
        w = Worker(hub, tmp_path, data or tmp_path / "data", engine_id, *extra)
        started.append(w)
        return w

    yield start
    for w in started:
        w.kill()


def envelope(job_id: str, job: dict) -> dict:
    return {"schema_version": 1, "job_id": job_id, "job": job}


# A small settling job: 48 spheres dropped from low, in contact within the run.
SMALL_JOB = {
    "insertion": {"grid": [4, 4, 3], "base_height": 0.02},
    "time": {"duration": 0.04},
    "output": {"diagnostics_every": 100, "snapshot_interval": 0.01, "checkpoint_interval": 0.01},
}
