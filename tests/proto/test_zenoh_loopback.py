"""C++ -> Python over real Zenoh sessions on 127.0.0.1 (no mocks).

The C++ program engine/transport/tests/loopback_engine.cpp (built as
frazil-zenoh-loopback) plays the engine worker; this test plays the service: it listens
(peer mode, multicast scouting off), answers the worker's work request, subscribes to the
job's frames/stats/status, queries latest_frame and the engine's announcement, checks the
liveliness token, and in the second test cancels a running job.

The binary is $FRAZIL_LOOPBACK_BIN, else build/bin/frazil-zenoh-loopback. If the variable
is set, a missing binary is a failure; if not, the tests are skipped (build first).
"""
from __future__ import annotations

import json
import os
import pathlib
import select
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

import fabric_testbed  # noqa: E402
from frazil_proto import codec, keys  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]


def loopback_bin() -> pathlib.Path:
    env = os.environ.get("FRAZIL_LOOPBACK_BIN")
    if env:
        p = pathlib.Path(env)
        assert p.is_file(), f"FRAZIL_LOOPBACK_BIN={env} does not exist"
        return p
    p = ROOT / os.environ.get("FRAZIL_BUILD_DIR", "build") / "bin" / "frazil-zenoh-loopback"
    if not p.is_file():
        pytest.skip(f"{p} not built (cmake --build the engine, or set FRAZIL_LOOPBACK_BIN)")
    return p


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


class Service:
    """The service side: one listening peer session with the job's subscriptions."""

    def __init__(self, job_id: str):
        # The closed fabric (tests/fabric_testbed.py): TLS, the service's certificate and ACL.
        self.endpoint = fabric_testbed.tls_endpoint(free_port())
        self.session = zenoh.open(fabric_testbed.zenoh_config(fabric_testbed.listening_config(self.endpoint)))
        self.job_id = job_id
        self.frames, self.stats, self.status = [], [], []
        self.work_requests = []
        self.lock = threading.Lock()

        def keep(dst):
            def cb(sample):
                data = sample.payload.to_bytes()
                with self.lock:
                    dst.append((time.perf_counter(), str(sample.key_expr), data))
            return cb

        # Subscribers first, then the work queryable: the worker starts publishing only
        # after its work request was answered, and declarations arrive in order.
        self.subs = [
            self.session.declare_subscriber(keys.job_frames(job_id), keep(self.frames)),
            self.session.declare_subscriber(keys.job_stats(job_id), keep(self.stats)),
            self.session.declare_subscriber(keys.job_status(job_id), keep(self.status)),
        ]

        def on_work(query):
            self.work_requests.append(str(query.parameters))
            envelope = {"schema_version": 1, "job_id": job_id, "job": {"name": "loopback"}}
            query.reply(keys.WORK_REQUEST, json.dumps(envelope).encode())

        self.work = self.session.declare_queryable(keys.WORK_REQUEST, on_work)

    def statuses(self):
        with self.lock:
            return [codec.decode_status(d) for _, _, d in self.status]

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.work.undeclare()
        self.session.close()


class Worker:
    def __init__(self, endpoint: str, *args: str):
        import tempfile
        fd, self.config = tempfile.mkstemp(suffix=".json5")
        os.close(fd)
        fabric_testbed.write(pathlib.Path(self.config), fabric_testbed.client_config("engine", endpoint))
        self.proc = subprocess.Popen(
            [str(loopback_bin()), "--zenoh", self.config, "--engine", "loopback-engine", *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def read_result(self, timeout=60.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.2)
            if ready:
                line = self.proc.stdout.readline()
                if not line:
                    break
                if line.startswith("RESULT "):
                    return json.loads(line[len("RESULT "):])
        self.proc.kill()
        raise AssertionError(f"worker gave no RESULT: rc={self.proc.poll()} stderr={self.proc.stderr.read()}")

    def quit(self) -> int:
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        try:
            return self.proc.wait(timeout=20)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            os.unlink(self.config)


def expected_positions(n: int, step: int) -> np.ndarray:
    # The same float32 operations in the same order as loopback_engine.cpp.
    i = np.arange(n, dtype=np.float32)[:, None]
    k = (np.arange(3, dtype=np.float32) / np.float32(4))[None, :]
    return (i + k) + np.float32(step) / np.float32(1024)


@pytest.fixture
def service():
    s = Service(f"loop-{os.getpid()}")
    yield s
    s.close()


def test_frames_stats_status_and_queries(service):
    n_frames, n = 50, 100_000
    worker = Worker(service.endpoint, "--frames", str(n_frames), "--particles", str(n))
    try:
        result = worker.read_result()
        assert wait_for(lambda: any(s.state == codec.JobState.Finished for s in service.statuses()))
        assert service.work_requests and "engine_id=loopback-engine" in service.work_requests[0]

        # Every frame arrived, in order, intact, radii only in the first. Wait for the
        # count, not just for the status: order holds per publisher only, so the
        # (express) finished status can overtake the last frames.
        assert wait_for(lambda: len(service.frames) >= n_frames)
        with service.lock:
            frames = list(service.frames)
        assert result["frames"] == n_frames and not result["cancelled"]
        assert len(frames) == n_frames, str([codec.decode_frame(d).step for _, _, d in frames])
        received = sum(len(d) for _, _, d in frames)
        assert received == result["bytes"]
        for idx, (_, key, data) in enumerate(frames):
            assert key == keys.job_frames(service.job_id)
            f = codec.decode_frame(data)
            assert f.job_id == service.job_id and f.step == idx * 100 and f.count == n
            assert (f.radii is not None) == (idx == 0)
            if idx in (0, 1, n_frames - 1):  # full check on a few; cheap spot checks on all
                np.testing.assert_array_equal(f.ids, np.arange(n, dtype=np.uint32))
                pos = expected_positions(n, f.step)
                np.testing.assert_array_equal(f.positions, pos)
                np.testing.assert_array_equal(f.velocities, -pos)
                np.testing.assert_array_equal(f.angular_velocities, np.float32(f.step))
            else:
                assert f.angular_velocities[-1, 2] == np.float32(f.step)
        radii = codec.decode_frame(frames[0][2]).radii
        np.testing.assert_array_equal(radii, np.float32(0.001) + np.arange(n, dtype=np.float32) * np.float32(1e-6))

        assert wait_for(lambda: len(service.stats) >= n_frames // 10)
        with service.lock:
            stats = [codec.decode_stats(d) for _, _, d in service.stats]
        assert [s.step for s in stats] == [f * 100 for f in range(0, n_frames, 10)]
        assert stats[-1].values == {"kinetic_energy_translational": 20.0, "max_speed": 40.0}
        states = [s.state_name for s in service.statuses()]
        assert states == ["running", "finished"]

        # A late subscriber asks for the latest frame: it comes with radii.
        replies = list(service.session.get(keys.job_latest_frame(service.job_id), timeout=5.0))
        assert len(replies) == 1 and replies[0].ok is not None
        latest = codec.decode_frame(replies[0].ok.payload.to_bytes())
        assert latest.step == (n_frames - 1) * 100 and latest.radii is not None
        np.testing.assert_array_equal(latest.radii, radii)

        # The engine is alive (liveliness token) and says who it is.
        tokens = [str(r.ok.key_expr) for r in service.session.liveliness().get(keys.ENGINES_WILDCARD, timeout=5.0)
                  if r.ok is not None]
        assert tokens == [keys.engine("loopback-engine")]
        ann = [codec.decode_announcement(r.ok.payload.to_bytes())
               for r in service.session.get(keys.engine("loopback-engine"), timeout=5.0) if r.ok is not None]
        assert [a.engine_id for a in ann] == ["loopback-engine"]

        span = frames[-1][0] - frames[0][0]
        print(f"\nloopback: {n_frames} frames x {received / n_frames / 1e6:.2f} MB; "
              f"C++ put {result['bytes'] / 1e6:.1f} MB in {result['seconds']:.3f} s "
              f"({result['bytes'] / 1e6 / result['seconds']:.0f} MB/s); "
              f"Python received first..last in {span:.3f} s")
    finally:
        assert worker.quit() == 0

    # The token goes with the worker's session.
    assert wait_for(lambda: not [r for r in service.session.liveliness().get(keys.ENGINES_WILDCARD, timeout=1.0)
                                 if r.ok is not None], timeout=10)


def test_cancel_stops_the_job(service):
    worker = Worker(service.endpoint, "--frames", "5000", "--particles", "1000", "--interval-ms", "2")
    try:
        assert wait_for(lambda: len(service.frames) >= 5)
        service.session.put(keys.job_control(service.job_id),
                            codec.encode_control(service.job_id, "cancel", "test"),
                            **keys.put_qos(keys.job_control(service.job_id)))
        result = worker.read_result()
        assert result["cancelled"] and result["frames"] < 5000
        assert wait_for(lambda: any(s.state == codec.JobState.Cancelled for s in service.statuses()))
        assert [s.state_name for s in service.statuses()] == ["running", "cancelled"]
    finally:
        assert worker.quit() == 0
