"""Harness of the service tests (imported by conftest.py and the tests; a unique module
name, so it cannot clash with another suite's conftest).

Fixtures in conftest.py:

- `app_client`: the app in-process (TestClient) with a tmp SQLite file and no Zenoh, for
  the REST, auth, validation and study tests (no engine needed).
- `cluster`: the real thing as subprocesses: `frazil-service serve` on free ports with a
  tmp data dir, Zenoh on loopback, and real engine workers (`frazil-engine serve`, from
  $FRAZIL_ENGINE_BIN or build/bin) sharing the data dir. Everything is killed at teardown.
"""
from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
from typing import Optional

import httpx

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "proto" / "python"))
sys.path.insert(0, str(ROOT / "service"))
sys.path.insert(0, str(ROOT / "tests"))  # fabric_testbed: the closed fabric's test credentials

BUILD = ROOT / os.environ.get("FRAZIL_BUILD_DIR", "build")
ENGINE = pathlib.Path(os.environ.get("FRAZIL_ENGINE_BIN", BUILD / "bin" / "frazil-engine"))

# Small jobs so that each end-to-end test takes seconds.
TINY_JOB = {"name": "tiny", "insertion": {"grid": [4, 4, 3], "base_height": 0.03},
            "time": {"duration": 0.03},
            "output": {"diagnostics_every": 100, "snapshot_interval": 0.01, "checkpoint_interval": 0.01}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout=30.0, interval=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(interval)
    return pred()


def engine_has_serve() -> bool:
    if not ENGINE.is_file():
        return False
    try:
        r = subprocess.run([str(ENGINE), "serve", "--help"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0 and "zenoh" in (r.stdout + r.stderr).lower()


def venv_command(script: str, module: str) -> list[str]:
    """A console script of this checkout's venv, else its module under this interpreter."""
    exe = ROOT / ".venv" / "bin" / script
    if exe.is_file():
        return [str(exe)]
    return [sys.executable, "-m", module]


def service_argv() -> list[str]:
    return venv_command("frazil-service", "frazil_service")


def stop_process(proc: subprocess.Popen, sig=signal.SIGKILL, timeout: float = 20.0) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class ServiceProc:
    def __init__(self, data: pathlib.Path, env: Optional[dict] = None):
        self.data = data
        self.http_port = free_port()
        self.zenoh_port = free_port()
        self.endpoint = f"tls/127.0.0.1:{self.zenoh_port}"
        self.env = {**os.environ, "FRAZIL_RECORD": "false", "FRAZIL_REATTACH_GRACE_S": "8",
                    "FRAZIL_STATS_FLUSH_S": "0.2", "PYTHONUNBUFFERED": "1", **(env or {})}
        self.proc: Optional[subprocess.Popen] = None
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.log = data / f"service-{self.http_port}.log"
        self.starts = 0
        self.record = False

    def start(self, timeout=30.0):
        self.starts += 1
        logf = open(self.log, "a")
        self.proc = subprocess.Popen(
            [*service_argv(), "serve", "--host", "127.0.0.1", "--port", str(self.http_port), "--data", str(self.data),
             "--zenoh-listen", self.endpoint, *([] if self.record else ["--no-record"])],
            env=self.env, stdout=logf, stderr=subprocess.STDOUT)

        def up():
            if self.proc.poll() is not None:
                raise AssertionError(f"service exited rc={self.proc.returncode}:\n{self.log.read_text()[-3000:]}")
            try:
                return httpx.get(self.url + "/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        assert wait_for(up, timeout), f"service did not come up:\n{self.log.read_text()[-3000:]}"

    def wait_recorder(self, timeout: float = 60.0) -> None:
        """Waits until the recorder this service runs (record=True) has subscribed: a job
        started before that loses its first messages live (they are in no recorder's queue),
        which a test that counts what was recorded live must not mistake for a drop."""
        assert self.record, "the service runs no recorder (ServiceProc.record is False)"
        seen = lambda: "subscribed to" in self.log.read_text(errors="replace")  # noqa: E731
        assert wait_for(seen, timeout, 0.1), f"the service's recorder did not subscribe:\n{self.log.read_text()[-3000:]}"

    def kill(self, sig=signal.SIGKILL):
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def credentials(self):
        """The service's own fabric credentials under DATA/fabric (made now if the service has
        not started yet: the same code, so the service keeps them)."""
        from frazil_service.fabric_credentials import FabricCredentials
        self.data.mkdir(parents=True, exist_ok=True)
        return FabricCredentials(self.data / "fabric").ensure()

    def client_config(self, role: str = "engine") -> pathlib.Path:
        """A worker's (or recorder's) Zenoh config with that role's certificate, as the service
        writes DATA/zenoh-ROLE.json5, plus a connect retry for service restarts."""
        import fabric_testbed
        conf = fabric_testbed.client_config(role, self.endpoint, self.credentials())
        return fabric_testbed.write(self.data / f"zenoh-{role}-{self.zenoh_port}.json5", conf)


class WorkerProc:
    """A worker on the service's DATA, or (data=) on a data dir of its own, whose files then
    travel over the fabric."""

    def __init__(self, service: ServiceProc, engine_id: str, real: bool, data: Optional[pathlib.Path] = None,
                 threads: int = 1):
        self.engine_id = engine_id
        self.data = data or service.data
        self.data.mkdir(parents=True, exist_ok=True)
        self.log = self.data / f"worker-{engine_id}.log"
        cfg = service.client_config()
        argv = [str(ENGINE), "serve", "--zenoh", str(cfg), "--data", str(self.data), "--engine-id", engine_id,
                "--threads", str(threads), "--poll-interval", "0.2"]
        self.proc = subprocess.Popen(argv, stdout=open(self.log, "a"), stderr=subprocess.STDOUT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def kill(self, sig=signal.SIGKILL):
        stop_process(self.proc, sig)


class FrameCounter:
    """Every job's published frame steps, as any viewer subscribed to them sees them (a
    Zenoh session of its own with the given role's config)."""

    def __init__(self, config: pathlib.Path):
        import threading
        import zenoh
        from frazil_proto import keys
        self.session = zenoh.open(zenoh.Config.from_file(str(config)))
        self.steps: dict[str, set] = {}
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(keys.job_wildcard("frames"), self._on)

    def _on(self, sample):
        from frazil_proto import codec
        f = codec.decode_frame(sample.payload.to_bytes())
        with self._lock:
            self.steps.setdefault(f.job_id, set()).add(int(f.step))

    def of(self, job_id: str) -> set:
        with self._lock:
            return set(self.steps.get(job_id, ()))

    def close(self):
        self._sub.undeclare()
        self.session.close()


class RecorderProc:
    """frazil-record --all as its own process, as a lab runs it beside the service."""

    def __init__(self, service: ServiceProc, name: str = "recorder"):
        self.log = service.data / f"{name}-{free_port()}.log"
        argv = [*venv_command("frazil-record", "frazil_viewer"), "--zenoh", str(service.client_config("recorder")),
                "--all", "--data", str(service.data)]
        self.proc = subprocess.Popen(argv, stdout=open(self.log, "a"), stderr=subprocess.STDOUT,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def wait_line(self, text: str, timeout: float = 30.0) -> None:
        def seen():
            if self.proc.poll() is not None:
                raise AssertionError(f"frazil-record exited rc={self.proc.returncode}:\n{self.log.read_text()}")
            return text in self.log.read_text()
        assert wait_for(seen, timeout), f"no {text!r} from frazil-record:\n{self.log.read_text()[-3000:]}"

    def kill(self, sig=signal.SIGKILL):
        stop_process(self.proc, sig)


class Cluster:
    def __init__(self, tmp: pathlib.Path, real_worker: bool, env: Optional[dict] = None):
        self.data = tmp / "data"
        self.data.mkdir()
        self.real_worker = real_worker
        self.service = ServiceProc(self.data, env)
        self.workers: dict[str, WorkerProc] = {}
        self.recorders: list[RecorderProc] = []
        self._clients: list[httpx.Client] = []

    def start(self):
        self.service.start()
        return self

    def add_worker(self, engine_id: str, wait=True, client: Optional[httpx.Client] = None,
                   data: Optional[pathlib.Path] = None, threads: int = 1) -> WorkerProc:
        w = WorkerProc(self.service, engine_id, self.real_worker, data, threads)
        self.workers[engine_id] = w
        if wait:
            c = client or self.client()
            assert wait_for(lambda: engine_id in [e["engine_id"] for e in c.get("/v1/engines").json()], 30), \
                f"worker {engine_id} not seen:\n{w.log.read_text()[-2000:] if w.log.exists() else ''}"
        return w

    def add_recorder(self) -> RecorderProc:
        r = RecorderProc(self.service, f"recorder{len(self.recorders) + 1}")
        self.recorders.append(r)
        r.wait_line("subscribed to")
        return r

    def client(self, token: Optional[str] = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        c = httpx.Client(base_url=self.service.url, headers=headers, timeout=30)
        self._clients.append(c)
        return c

    def add_user(self, name: str, admin=False) -> str:
        r = subprocess.run([*service_argv(), "users", "add", name, *(["--admin"] if admin else []),
                            "--data", str(self.data)], capture_output=True, text=True, env=self.service.env, timeout=60)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip().splitlines()[0]

    def wait_state(self, client: httpx.Client, job_id: str, states=("finished",), timeout=60.0) -> dict:
        last = {}

        def done():
            nonlocal last
            last = client.get(f"/v1/jobs/{job_id}").json()
            return last.get("state") in states

        ok = wait_for(done, timeout, 0.1)
        assert ok, f"job {job_id} stuck: {last}\n{self.logs()}"
        return last

    def logs(self) -> str:
        out = [f"--- service\n{self.service.log.read_text()[-4000:] if self.service.log.exists() else ''}"]
        for w in self.workers.values():
            out.append(f"--- {w.engine_id}\n{w.log.read_text()[-2000:] if w.log.exists() else ''}")
        for r in self.recorders:
            out.append(f"--- {r.log.name}\n{r.log.read_text()[-2000:] if r.log.exists() else ''}")
        return "\n".join(out)

    def lines_of(self, job_id: str, last: int = 40) -> list:
        """The service's (and its recorder's) log lines that name job_id, the last few."""
        text = self.service.log.read_text(errors="replace") if self.service.log.exists() else ""
        return [line for line in text.splitlines() if job_id in line][-last:]

    def close(self):
        for c in self._clients:
            c.close()
        for w in self.workers.values():
            w.kill(signal.SIGTERM)
        for r in self.recorders:
            r.kill(signal.SIGTERM)
        self.service.kill(signal.SIGTERM)


def started_cluster(tmp: pathlib.Path, real_worker: bool):
    """What every `cluster` fixture yields: the real worker or nothing (a missing engine is a
    failure, not a skip), the cluster started, and closed at teardown."""
    assert real_worker, f"{ENGINE} with a 'serve' command is needed: run `make build`"
    c = Cluster(tmp, real_worker)
    try:
        yield c.start()
    finally:
        c.close()


def run_one_handed_out(ctx, dispatcher, engine_id: str, work: pathlib.Path) -> bool:
    """Plays a worker on the service's DATA without Zenoh: takes the next job the dispatcher
    hands out, runs it with the real engine (`frazil-engine run`), puts its files in the
    job's folder as a worker there writes them, and reports it finished. False when no job
    is queued."""
    from frazil_service.models import Job
    env = dispatcher.hand_out(engine_id)
    if not env:
        return False
    job_id = json.loads(env)["job_id"]
    with ctx.db.read() as s:
        doc = s.get(Job, job_id).document
    run = work / f"run-{job_id}"
    run.mkdir(parents=True)
    (run / "job.json").write_text(json.dumps(doc))
    subprocess.run([str(ENGINE), "run", str(run / "job.json"), "--out", str(run / "out")], check=True,
                   capture_output=True)
    dest = ctx.settings.job_dir(job_id)
    dest.mkdir(parents=True, exist_ok=True)
    for f in (run / "out").iterdir():
        f.replace(dest / f.name)
    dispatcher.apply_status(job_id, "finished", 1.0, 0.0, "")
    return True

